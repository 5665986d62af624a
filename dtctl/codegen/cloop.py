"""The whole closed loop compiled by the system's C compiler: the test-bed, ZOH and discrete plants, a plant_case.

``generate_controller(..., loop=True)`` writes the board's controller (the code
``dtctl codegen`` writes) together with the plant side (the test-bed's hardware,
the plant integrated in double or its map, the metrics) and the driver of the run
(:mod:`dtctl.codegen.loop_steps`); :func:`run_loop_c` compiles it (cached by
content under the dtctl cache directory, ``<cache>/c/``), sets the run's numbers
(the library's run-time constants), calls ``<prefix>_run`` once through ctypes and
returns what the numba loops return.

Why: a numba loop costs 6-10 CPU s to compile on an empty kernel cache, the C
compiler 0.15-0.3 s per kind of run (runs that differ only in numbers share one
library). With ``hooks=False`` (the default: what ``auto`` runs) the elementary
functions are the C library's, as the numba loops' are; with ``hooks=True``
numpy's, for a run to compare with the numpy engine bit for bit (``--engine c``).
``tests/test_codegen_loop.py`` holds both comparisons.
"""

from __future__ import annotations

import ctypes
import threading

import numpy as np

from dtctl.cache_paths import cache_dir, disk_cache_enabled
from dtctl.codegen.build import CompileError, compile_shared, compiler, install_numpy_hooks
from dtctl.codegen.generate import LOOP_PLANTS, generate_controller
from dtctl.codegen.sil import _structure
from dtctl.sim.engine import BatchResult, RunSpec, Trajectories, recording_interval

__all__ = ["c_loop_available", "c_loop_supports", "clear", "entries_info", "run_loop_c"]

FOLDER = "c"
"""Sub-folder of the dtctl cache directory with the compiled loops (``dtctl cache info`` lists it)."""

_PREFIX = "dtctl_loop"

_LOCK = threading.Lock()


def c_loop_available() -> bool:
    """Whether a C compiler is on the PATH (``$CC`` or ``cc``)."""
    try:
        compiler()
    except CompileError:
        return False
    return True


def c_loop_supports(spec: RunSpec) -> bool:
    """Whether the C loop covers ``spec`` without generating it: one run of the case's own plant (test-bed, ZOH or
    discrete) or of a ``plant_case`` (ZOH or discrete), with or without an observer (the board's ``step`` runs it).

    The generator may still refuse it (:class:`dtctl.codegen.generate.Unsupported`: a state no sensor gives,
    a model beyond <math.h>); :func:`run_loop_c` then raises.
    """
    if spec.plant not in LOOP_PLANTS or spec.batch != 1:
        return False
    plant_model = getattr(spec, "plant_model", None)
    if plant_model is not None and (spec.plant == "testbed" or not plant_model.symbols[0]):
        return False
    return not (spec.plant == "testbed" and (spec.testbed is None or spec.testbed.filter_type == "none"))


def _set_runtime(library, generated) -> None:
    """Write this run's values into the library's run-time constants (``generated.runtime``)."""
    real = ctypes.c_float if np.dtype(generated.dtype) == np.float32 else ctypes.c_double
    for name, (kind, value) in generated.runtime.items():
        ctype = {"real": real, "double": ctypes.c_double, "long": ctypes.c_long}[kind]
        if np.ndim(value) == 0:
            ctype.in_dll(library, f"DT_{name}").value = int(value) if kind == "long" else float(value)
            continue
        flat = np.asarray(value).reshape(-1)
        target = (ctype * max(flat.size, 1)).in_dll(library, f"DT_{name}")
        for i, item in enumerate(flat.tolist()):
            target[i] = item


def entries_info() -> dict:
    """``{"entries": count, "size_bytes": total, "path": folder}`` of the compiled C loops kept (nothing is created).

    For ``dtctl cache info``: an entry is a build folder holding its library.
    """
    folder = _build_folder()
    entries = size = 0
    if folder.is_dir():
        for library in folder.glob(f"*/lib{_PREFIX}.so"):
            if library.parent.name.startswith("."):  # a build in progress (or left by a killed process)
                continue
            try:
                size += sum(item.stat().st_size for item in library.parent.iterdir() if item.is_file())
                entries += 1
            except OSError:  # removed by another process meanwhile
                continue
    return {"path": str(folder), "entries": entries, "size_bytes": size}


def clear() -> int:
    """Remove every compiled C loop (safe when there is none); the number of libraries removed.

    For ``dtctl cache clear``.  A process that loaded a library keeps it (the file's pages stay mapped).
    """
    import shutil

    folder = _build_folder()
    removed = 0
    if folder.is_dir():
        for build in folder.iterdir():
            if build.is_dir():
                removed += (build / f"lib{_PREFIX}.so").is_file()
                shutil.rmtree(build, ignore_errors=True)
    return removed


def _build_folder():
    return cache_dir() / FOLDER


def run_loop_c(spec: RunSpec, analysis, compiled, reference_values, *, case=None, hooks: bool = False, directory=None) -> BatchResult:
    """One run, the whole loop in C.

    Parameters
    ----------
    spec : RunSpec
        One run (B = 1) of a plant in :data:`dtctl.codegen.generate.LOOP_PLANTS`.
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    reference_values : callable
        As for :func:`dtctl.sim.engine.run_batch`.
    case : dtctl.case.loader.Case, optional
        For the generated comments only.
    hooks : bool
        numpy's elementary functions (bit for bit with the numpy engine) instead of <math.h>'s.
    directory : path, optional
        Build folder (default ``<dtctl cache>/c``; with ``DTCTL_NO_DISK_CACHE=1`` the C builds' folder
        under the temporary directory, as ``dtctl codegen``'s checks use).

    Returns
    -------
    BatchResult

    Raises
    ------
    ValueError
        For another plant or a batch.
    dtctl.codegen.generate.Unsupported
        What the generator does not cover (the message says what).
    dtctl.codegen.build.CompileError
        Without a C compiler, or when it rejects the code.
    """
    if spec.plant not in LOOP_PLANTS or (spec.plant == "testbed" and spec.testbed is None):
        raise ValueError(f"the C loop runs the {', '.join(LOOP_PLANTS)} plants (a test-bed with its configuration), not plant: {spec.plant}")
    if spec.batch != 1:
        raise ValueError(f"the C loop runs one run at a time (its constants are one run's); got a batch of {spec.batch}")
    generated = generate_controller(case, analysis, compiled, spec, prefix=_PREFIX, loop=True)
    if directory is None and disk_cache_enabled():
        directory = _build_folder()  # else (DTCTL_NO_DISK_CACHE=1) compile_shared's folder under the temporary directory
    path = compile_shared(generated.source, generated.header, generated.prefix, defines=("DT_SIL_HOOKS",) if hooks else (), directory=directory)
    library = ctypes.CDLL(str(path))
    if hooks:
        install_numpy_hooks(library, generated.dtype)
    state_f, input_f, output_f = generated.layout
    state = _structure("State", state_f, generated.dtype)()
    inputs = _structure("Inputs", input_f, generated.dtype)()
    outputs = _structure("Outputs", output_f, generated.dtype)()
    init, run = getattr(library, f"{_PREFIX}_init"), getattr(library, f"{_PREFIX}_run")
    init.restype, run.restype = None, ctypes.c_long

    from dtctl.sim.testbed import noise_stream

    n, g = compiled.n, compiled.g
    p, q = len(compiled.unknown_index), len(compiled.output_names)
    steps = int(spec.steps)
    every = recording_interval(spec.record)
    rows = steps // every + 1 if every else 1
    ym = np.array(np.asarray(reference_values(np.arange(steps + g + 1)), dtype=np.float64)[0], order="C")  # y_m(0..steps+g): the kernels' table
    noise = np.ascontiguousarray(noise_stream(spec.testbed)(steps + 1) if spec.plant == "testbed" else np.zeros(steps + 1), dtype=np.float64)
    x0 = np.array(spec.x0, dtype=np.float64).reshape(-1)[:n]
    plant_model = getattr(spec, "plant_model", None)
    if plant_model is None:
        x = x0.copy()
    else:  # at rest at the plant's equilibrium, the controller's states from x0 (ModelPlant.initial)
        x = np.array(plant_model.equilibrium, dtype=np.float64)
        x[np.asarray(plant_model.view_index, dtype=int)] = x0
    theta_seen = np.zeros(max(p, 1))
    if p:
        theta_seen[:p] = np.asarray(spec.theta0, dtype=float).reshape(-1, p)[0]
    errors, counts, max_input = np.zeros(2), np.zeros(4, dtype=np.int64), np.zeros(1)
    out_max, out_steady = np.zeros(max(q, 1)), np.zeros(max(q, 1))
    rec = [np.full((rows, n), np.nan), np.full(rows, np.nan), np.full(rows, np.nan), np.full((rows, max(p, 1)), np.nan),
           np.full((rows, max(q, 1)), np.nan), np.full((rows, n), np.nan)]
    arrays = [x, theta_seen, ym, noise, errors, out_max, out_steady, counts, max_input, *rec]
    pointer = ctypes.c_void_p
    with _LOCK:  # one library per source text: its run-time constants are the process's (threads run one at a time)
        _set_runtime(library, generated)
        init(ctypes.byref(state))
        stopped = int(run(ctypes.byref(state), ctypes.byref(inputs), ctypes.byref(outputs), *(pointer(a.ctypes.data) for a in arrays)))
    alive = stopped < 0
    nan = np.nan
    estimates = p > 0 and "#define DT_SHOW_THETA 1L" in generated.source  # an estimator, or the joint EKF (the kernel's rule)
    theta_true = np.asarray(spec.plant_values, dtype=float)[:, compiled.unknown_index]
    estimation_error = (np.array([np.linalg.norm(theta_seen[:p] - theta_true[0])]) if alive else np.array([nan])) if estimates else None
    trajectories = None
    if every:
        tr_x, tr_y, tr_u, tr_theta, tr_out, tr_xhat = rec
        y_m = ym[: steps + 1 : every][:rows].reshape(rows, 1).copy()
        x_hat = tr_xhat[:, None, :] if getattr(spec, "observer", None) is not None else None  # the state the law read
        trajectories = Trajectories(tr_x[:, None, :], tr_y[:, None], y_m, tr_u[:, None], tr_theta[:, None, :p], tr_out[:, None, :q], x_hat)
    dead = lambda a: np.array([a if alive else nan])  # noqa: E731
    return BatchResult(
        stable=np.array([alive]), unstable_at=np.array([stopped], dtype=np.int64), max_error=dead(errors[0]), steady_state_error=dead(errors[1]),
        max_input=dead(max_input[0]), estimation_error=estimation_error, held_steps=np.array([counts[0]], dtype=np.int64),
        output_max_error=(out_max[:q] if alive else np.full(q, nan)).reshape(1, q),
        output_steady_state_error=(out_steady[:q] if alive else np.full(q, nan)).reshape(1, q),
        trajectories=trajectories,
        diagnostics=({"dac_saturated_steps": np.array([counts[1]], dtype=int), "camera_saturated_steps": np.array([counts[2]], dtype=int)}
                     if spec.plant == "testbed" else None),
        max_error_before_divergence=np.array([nan if alive else errors[0]]),  # the online maxima up to the stop (decimated rows)
        max_input_before_divergence=np.array([nan if alive else max_input[0]]),
    )
