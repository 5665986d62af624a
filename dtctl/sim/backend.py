"""Which engine runs a batch: the numpy engine or the compiled (numba) kernel.

Both give the same results (``tests/test_kernel.py``: bit for bit on the
polynomial cases, within 1e-9 relative on the flexible link, where numpy's
SIMD ``tanh`` and the C library's differ in the last bit).  The kernel costs
2-8 s of JIT once per case and then runs 40-500 times faster; the numpy engine
has no start-up cost and covers every plant.

``engine="auto"`` (the default of ``dtctl simulate`` and ``dtctl report``) uses
the kernel when it is already compiled for the case (it lives in the caller's
compiled model, ``compiled.built``: see :class:`dtctl.sim.prepared.PreparedCase`), when the numpy
engine's estimated time for the batch exceeds :data:`AUTO_SECONDS` (the JIT's cost), or when it
exceeds :data:`CACHED_LOAD_SECONDS` and the loop's machine code is in the disk cache
(:func:`loop_cached`, a probe that neither compiles nor imports numba); otherwise,
and always for the plants the kernel does not cover (``zoh-reference``:
see :mod:`dtctl.sim.registry`), the numpy engine.  A ``plant_case`` runs on
the kernel (one more compiled loop per plant).  The test-bed runs on its own
compiled loop (:mod:`dtctl.sim.testbed_kernel`, one per board precision) by
the same rule: ``auto`` takes it when it is built, when the numpy engine
would take longer than :data:`AUTO_SECONDS` (its JIT costs about 10 s), or longer than
:data:`CACHED_LOAD_SECONDS` with the loop in the disk cache.

A command that runs several scenarios (``dtctl simulate`` of a case, a report task) first
asks :func:`plan_engines`, which judges the scenarios one compiled loop covers together.

One run of the case's own plant or of a ``plant_case`` goes, with ``auto``, to the whole loop in C
(:mod:`dtctl.codegen.cloop`, :func:`c_loop_runs`) when a C compiler is on the PATH and the horizon is
at most :data:`C_LOOP_MAX_STEPS`: always on the test-bed, off it when the numpy engine would take
longer than :data:`C_LOOP_SECONDS`.  It computes what the numba loop computes, bit for bit (the C
library's elementary functions in both), and compiles in 0.1-0.3 s per structure of run instead of
the numba loop's 6-10 s.  ``engine="c"`` runs the same loop with numpy's elementary functions (bit
for bit with the numpy engine).
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace

from dtctl.sim.engine import BatchResult, RunSpec, run_batch
from dtctl.sim.registry import ENGINES, engines_for

AUTO_SECONDS = 4.0
"""With ``engine="auto"``, a batch the numpy engine would take longer than this (estimated) goes to the kernel."""

CACHED_LOAD_SECONDS = 1.0
"""With ``engine="auto"``, a batch goes to a loop whose machine code is in the disk cache (:func:`loop_cached`) when the
numpy engine would take longer than this: the loop's load cost instead of its JIT.  Measured in a fresh process (2-core
Xeon, load 1): flexlink's kernel 0.77 s (import numba 0.16 s, code generation and the load from the cache 0.61 s), its
test-bed loop 0.87 s; a run then costs a few hundredths (docs/speed.md, "Session 8")."""

NUMPY_SECONDS_PER_STEP = {"discrete": 2.5e-4, "zoh": 2.5e-3, "testbed": 1.4e-3}
"""Measured cost of one step of the numpy engine at B = 1 (ch3 discrete, flexlink ZOH with 10 substeps, the flexlink test-bed with 5; 2-core Xeon)."""

OBSERVER_COST = {"ekf": 6.0, "joint-ekf": 6.0, "luenberger": 3.0}
"""The factor an observer with a prediction model multiplies the numpy engine's cost of a step by, per observer type.

The observer's prediction (the model's RK4 and its tangent) dominates such a run on numpy: the
test-bed's fig6.9-ekf and fig6.9-joint took 6.8 and 6.1 CPU s for 700 samples, fig6.9-luenberger
2.9 s, against 1.0-1.7 s for a 700-sample test-bed or ZOH run without an observer (``bench_report.py``
at load 7); at load 1.5 fig6.9-ekf took 8.9 CPU s on numpy (imports and analysis included) and
flexlink-m1's ZOH runs with an EKF about 18 ms a step against 2.5 ms without.  An observer of
``type: filter`` (no prediction) costs nothing extra.  The report's scheduler weighs its tasks with it too."""

C_LOOP_SECONDS = 0.5
"""Off the test-bed, ``auto`` sends a run to the C loop when the numpy engine would take longer than this (estimated):
the C loop costs 0.2-0.4 s to generate and compile per structure of run (then a few milliseconds a run)."""

C_LOOP_MAX_STEPS = 200_000
"""``auto`` sends a test-bed run to the C loop up to this horizon: the loop holds the run's reference and noise
tables (16 bytes a sample); a longer run goes to the numba loop, which draws them window by window."""

OBSERVER_AUTO_SECONDS = 20.0
""":data:`AUTO_SECONDS` for a loop with an observer's prediction model.  Such a loop compiles the observer's
update, prediction and covariance too: 2-4 times a plain loop's JIT (the test-bed's EKF loop: 24.6 CPU s
for a cold ``simulate --engine numba`` of fig6.9-ekf against 8.9 s on numpy, load 1.5; 40 s in a cold
report at load 7; the flexible link's EKF loops on its plant cases: 13-48 s).  So ``auto`` compiles it
only for a run the numpy engine would take longer than this over (about its JIT's cost: a 1600-sample
joint-EKF test-bed run, estimated 13.6 s, stays on numpy), and loads it from the disk cache for any
run over :data:`CACHED_LOAD_SECONDS`."""


def kernel_supports(spec: RunSpec) -> bool:
    """Whether the compiled kernel covers this spec (:func:`dtctl.sim.registry.engines_for`: discrete or zoh, the case's own model)."""
    try:
        engines = engines_for(spec.controller, spec.plant, spec.estimator, getattr(spec, "plant_model", None) is not None)
    except ValueError:
        return False
    # issue 15: both kernels sequence the observers, measuring states or outputs y = C x (issue 13: with a plant_case plant too)
    return "numba" in engines


def _loop_built(spec: RunSpec, compiled) -> bool:
    """Whether the compiled loop of ``spec`` is already in ``compiled.built``, without importing numba.

    A kernel module that was never imported has built nothing: the test-bed kernel's key is
    :func:`dtctl.sim.testbed_kernel.kernel_key`; the case's kernel (:func:`dtctl.sim.kernel.cached_kernel`)
    holds one loop per ``plant_case`` plant and observer model, and only the spec's own loop counts
    (:meth:`dtctl.sim.kernel.Kernel.has_loop`): another loop of the case being compiled does not make
    this one free.
    """
    if spec.plant == "testbed":
        module = sys.modules.get("dtctl.sim.testbed_kernel")
        return module is not None and module.kernel_key(_board_dtype(spec), _observer_model(spec)) in compiled.built
    module = sys.modules.get("dtctl.sim.kernel")
    kernel = module.cached_kernel(compiled) if module is not None else None
    return kernel is not None and kernel.has_loop(plant_model=getattr(spec, "plant_model", None), observer_model=_observer_model(spec))


def _board_dtype(spec: RunSpec):
    import numpy as np

    return np.float32 if spec.testbed is not None and spec.testbed.float32 else np.float64


def _observer_model(spec: RunSpec):
    """The observer's prediction model (None: no observer, or ``filter``)."""
    observer = getattr(spec, "observer", None)
    return observer.model if observer is not None else None


def estimated_numpy_seconds(spec: RunSpec) -> float:
    """A rough estimate of the numpy engine's time for ``spec`` (B = 1 cost, growing slowly with B)."""
    per_step = NUMPY_SECONDS_PER_STEP.get(spec.plant, NUMPY_SECONDS_PER_STEP["zoh"])
    if spec.plant == "zoh":
        per_step *= spec.substeps / 10
    if spec.plant == "testbed" and spec.testbed is not None:
        per_step *= spec.testbed.substeps / 5
    return spec.steps * per_step * (1.0 + spec.batch / 100.0) * observer_factor(spec)


def observer_factor(spec: RunSpec) -> float:
    """:data:`OBSERVER_COST` of the spec's observer (1 without one, or for ``type: filter``)."""
    if _observer_model(spec) is None:
        return 1.0
    return OBSERVER_COST.get(spec.observer.observer.type, 1.0)


def jit_bound(spec: RunSpec) -> float:
    """The numpy estimate above which ``auto`` compiles the spec's loop: :data:`AUTO_SECONDS`, or
    :data:`OBSERVER_AUTO_SECONDS` for a loop with an observer's prediction model."""
    return AUTO_SECONDS if _observer_model(spec) is None else OBSERVER_AUTO_SECONDS


def c_loop_runs(spec: RunSpec, compiled=None) -> bool:
    """Whether ``auto`` sends ``spec`` to the C loop (:mod:`dtctl.codegen.cloop`).

    A run the loop covers (:func:`dtctl.codegen.cloop.c_loop_supports`: one run of the case's own
    test-bed, ZOH or discrete plant, or of a ``plant_case``, observers included) of at most :data:`C_LOOP_MAX_STEPS` steps, with a
    C compiler at hand; off the test-bed only when the numpy engine would take longer than
    :data:`C_LOOP_SECONDS` and the spec's numba loop is not already built in this process.
    ``DTCTL_NO_C_LOOP=1`` turns the choice off (the numba loop and the numpy engine then run, as before).
    """
    if spec.plant not in ("testbed", "zoh", "discrete") or spec.steps > C_LOOP_MAX_STEPS:
        return False
    if os.environ.get("DTCTL_NO_C_LOOP", "").strip().lower() in ("1", "yes", "true", "on"):
        return False
    if spec.plant != "testbed" and (estimated_numpy_seconds(spec) <= C_LOOP_SECONDS or (compiled is not None and _loop_built(spec, compiled))):
        return False
    from dtctl.codegen.cloop import c_loop_available, c_loop_supports

    return c_loop_supports(spec) and c_loop_available()


def choose_engine(spec: RunSpec, compiled, engine: str = "auto", *, c_loop: bool = True) -> str:
    """``"numpy"``, ``"numba"`` or ``"c"`` for this spec (``auto`` chooses ``"c"`` only by :func:`c_loop_runs`).

    Parameters
    ----------
    spec : RunSpec
    compiled : dtctl.numeric.compile.CompiledModel
    engine : {"auto", "numpy", "numba", "c"}
    c_loop : bool
        Whether ``auto`` may choose the C loop (False: the choice as it was without it).

    Returns
    -------
    str

    Raises
    ------
    ValueError
        For an unknown engine, or ``"numba"`` asked for a plant the kernel does not cover.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine in ("numpy", "c"):  # c: the generated C controller in the loop (dtctl/codegen, issue 16)
        return engine
    if not kernel_supports(spec):
        if engine == "numba":
            raise ValueError(f"the numba engine covers the discrete, zoh and testbed plants (the case's own model or a plant_case), not plant: {spec.plant}; use --engine numpy")
        return "numpy"
    if engine == "numba":
        return "numba"
    if c_loop and c_loop_runs(spec, compiled):
        return "c"
    if _loop_built(spec, compiled):
        return "numba"
    seconds = estimated_numpy_seconds(spec)
    if seconds > jit_bound(spec) or (seconds > CACHED_LOAD_SECONDS and loop_cached(spec, compiled)):
        return "numba"
    return "numpy"


# ---------------------------------------------------------------------------
# is a spec's loop in the disk cache?  (dtctl.sim.jitprobe.is_cached)
# ---------------------------------------------------------------------------


def _functions_fingerprint(functions: dict) -> str | None:
    """SHA-256 of lambdified model functions (:func:`dtctl.numeric.compile.lambdify_rows`): each one's generated source
    (the common-subexpression code printed from the one symbolic model) and its constant rows; None for any other function
    (entries that are not functions are skipped)."""
    import hashlib
    import inspect

    h = hashlib.sha256()
    for name in sorted(functions):
        function = functions[name]
        if not callable(function):  # data kept next to the functions (numeric/loop.py's "loop_pieces"): not printed into a loop
            continue
        expressions = getattr(function, "expressions", None)
        if expressions is None or not hasattr(function, "generated"):
            return None
        try:
            source = inspect.getsource(function.generated) if function.generated is not None else ""
        except (OSError, TypeError):
            return None
        constants = [f"{i} {e}" for i, e in enumerate(expressions) if getattr(e, "is_number", False)]
        h.update(f"{name}\0{len(expressions)}\0{source}\0{constants!r}\0".encode())
    return h.hexdigest()


def loop_identity(spec: RunSpec, compiled) -> str | None:
    """What the generated source of ``spec``'s compiled loop is made of, as text (for :func:`dtctl.sim.jitprobe.loop_alias`).

    The loop (the case's serial kernel, a ``plant_case`` plant's loop, a test-bed board's,
    each with or without an observer's prediction model) is generated from the model's
    printed functions and sizes; the lambdified numpy functions of the same model stand
    for them (:func:`_functions_fingerprint`: no scalar printing, no numba).  dtctl's own
    source is in the alias (:func:`dtctl.sim.jitprobe.loop_alias`).

    Returns
    -------
    str or None
        None when a part cannot be fingerprinted (the probe then says "not cached").
    """
    import numpy as np

    model = _functions_fingerprint(compiled.functions)
    if model is None:
        return None
    parts = ["testbed " + np.dtype(_board_dtype(spec)).name if spec.plant == "testbed" else "kernel serial", model, compiled.n, compiled.g,
             compiled.affine, compiled.regressor_rows, [s.name for s in compiled.value_symbols], np.asarray(compiled.unknown_index).tolist(),
             list(compiled.output_names)]
    plant_model = getattr(spec, "plant_model", None)
    if plant_model is not None and spec.plant != "testbed":
        plant = _functions_fingerprint(plant_model.functions)
        if plant is None:
            return None
        parts += ["plant", plant, list(plant_model.state_names), np.asarray(plant_model.view_index).tolist()]
    observer = _observer_model(spec)
    if observer is not None:
        functions = _functions_fingerprint(observer.functions)
        if functions is None:
            return None
        parts += ["observer", repr(observer.key), functions, observer.n, observer.p]
    return repr(parts)


def loop_cached(spec: RunSpec, compiled) -> bool:
    """Whether the machine code of ``spec``'s loop is in the disk cache (:func:`dtctl.sim.jitprobe.is_cached`).

    True once a run of this loop finished on the kernel with the disk cache on
    (:func:`run` records it) and until ``dtctl cache clear``; False with
    ``DTCTL_NO_DISK_CACHE``.  Neither compiles nor imports numba: a few milliseconds the
    first time per compiled model and loop (the alias is kept in ``compiled.built``), about
    1 ms after.
    """
    from dtctl.sim.jitprobe import is_cached

    return is_cached(_loop_alias(spec, compiled))


def _loop_alias(spec: RunSpec, compiled) -> str | None:
    from dtctl.cache_paths import disk_cache_enabled
    from dtctl.sim.jitprobe import loop_alias

    if compiled is None or not disk_cache_enabled() or not kernel_supports(spec):
        return None
    key = planned_loop(spec)  # one alias per compiled loop, as plan_engines groups the runs
    aliases = compiled.built.setdefault("loop_aliases", {})
    if key not in aliases:
        identity = loop_identity(spec, compiled)
        aliases[key] = None if identity is None else loop_alias(identity)
    return aliases[key]


def _remember(spec: RunSpec, compiled, dispatcher) -> None:
    """After a run on the kernel: record its loop for :func:`loop_cached` (once per compiled model and loop)."""
    from dtctl.sim.jitprobe import remember_cached

    alias = _loop_alias(spec, compiled)
    remembered = compiled.built.setdefault("loop_remembered", set())
    if alias is not None and alias not in remembered and remember_cached(alias, dispatcher):
        remembered.add(alias)


GROUP_SECONDS = 4.0
"""A command's scenarios that one compiled loop covers go to that loop when the numpy engine would take
longer than this over all of them together (:func:`plan_engines`; the same bound as
:data:`AUTO_SECONDS`, which ``auto`` applies to one run)."""


def loop_key(spec: RunSpec) -> tuple:
    """Which compiled loop runs ``spec``: the case's kernel, a ``plant_case`` plant's loop, or a test-bed board's."""
    plant_model = getattr(spec, "plant_model", None)
    board = bool(spec.testbed.float32) if getattr(spec, "testbed", None) is not None else None
    return (spec.plant == "testbed", board, None if plant_model is None else plant_model.file)


def plan_engines(case, analysis, compiled, names, *, steps: int | None = None) -> tuple[dict, dict]:
    """The engine of each of a command's scenarios, judged per compiled loop, and the loop of each.

    ``auto`` alone judges one run against a cold JIT, so the short runs of a test-bed or
    ``plant_case`` case each stay on numpy although a command (``dtctl simulate`` of the
    whole case, a report task) runs a dozen of them on the same loop.  Here the scenarios one
    compiled loop covers are judged together: when the numpy engine's estimate
    (:func:`estimated_numpy_seconds`) over all of them exceeds :data:`GROUP_SECONDS`, they
    all get ``"numba"`` (the loop is then compiled once, or loaded from the disk cache in
    under a second); when the loop's machine code is in the disk cache (:func:`loop_cached`)
    the bound is :data:`CACHED_LOAD_SECONDS` instead.  The runs of an observer with a prediction model make a group
    of their own per observer model (:func:`planned_loop`: that loop carries the observer's code), judged against
    :data:`OBSERVER_AUTO_SECONDS`, its JIT.  The plants the kernel does not cover keep ``"auto"``.  The engines
    agree to rounding (docs/speed.md).

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel or None
        None (a case that cannot be simulated): every scenario keeps ``"auto"``.
    names : iterable of str, or dict
        The scenarios the command runs; or name -> its RunSpec, already built by the
        caller (:func:`dtctl.sim.scenario.scenario_spec`: they are then not built again).
    steps : int, optional
        The command's ``--steps`` override (the estimates scale with it).

    Returns
    -------
    (dict, dict)
        Scenario name -> ``"numba"`` or ``"auto"`` (a run for the C loop, :func:`c_loop_runs`, keeps ``"auto"``: ``"c"``
        passed on as the engine would mean numpy's elementary functions); scenario name -> :func:`planned_loop` of the
        scenarios sent to a loop (None for the others).
    """
    from dtctl.sim.scenario import build_run

    specs = dict(names) if isinstance(names, dict) else None
    names = list(names)
    engines = {name: "auto" for name in names}
    loops = {name: None for name in names}
    if compiled is None:
        return engines, loops
    groups: dict = {}
    for name in names:
        spec = specs[name] if specs is not None else build_run(case, analysis, compiled, name, record=False)
        if c_loop_runs(spec if steps is None else replace(spec, steps=steps), compiled):
            continue  # "auto": choose_engine sends it to the C loop (0.1-0.3 s a structure; bit for bit the numba loop's)
        if kernel_supports(spec):
            seconds = estimated_numpy_seconds(spec) * (steps / max(spec.steps, 1) if steps is not None else 1.0)
            groups.setdefault(planned_loop(spec), []).append((name, seconds, spec))
    for key, members in groups.items():
        total = sum(seconds for _, seconds, _ in members)
        # the loop's JIT (GROUP_SECONDS; OBSERVER_AUTO_SECONDS for an observer's loop), or its load when its
        # machine code is on disk (CACHED_LOAD_SECONDS)
        bound = GROUP_SECONDS if _observer_model(members[0][2]) is None else OBSERVER_AUTO_SECONDS
        if total > bound or (total > CACHED_LOAD_SECONDS and loop_cached(members[0][2], compiled)):
            engines.update((name, "numba") for name, _, _ in members)
            loops.update((name, key) for name, _, _ in members)
    return engines, loops


def planned_loop(spec: RunSpec) -> tuple:
    """The compiled loop that runs ``spec``, as :func:`plan_engines` groups the scenarios: :func:`loop_key`, and for
    an observer with a prediction model that model's key too (one more loop per observer model, whatever the
    observer's type: the EKF, the joint EKF and the Luenberger observer of one model share it)."""
    observer = _observer_model(spec)
    return loop_key(spec) if observer is None else (loop_key(spec), "observer", observer.key)


def run(spec: RunSpec, analysis, compiled, reference_values, *, engine: str = "auto", progress=None) -> tuple[BatchResult, str]:
    """Run a batch with the chosen engine.

    Parameters
    ----------
    spec : RunSpec
    analysis : dtctl.analysis.AnalysisResult
        Needed by the kernel's code generation.
    compiled : dtctl.numeric.compile.CompiledModel
    reference_values : callable
        As for :func:`dtctl.sim.engine.run_batch`.
    engine : {"auto", "numpy", "numba", "c"}
    progress : callable, optional

    Returns
    -------
    (BatchResult, str)
        The result and the engine that ran it.
    """
    chosen = choose_engine(spec, compiled, engine)
    if chosen == "c" and spec.plant in ("testbed", "zoh", "discrete"):
        from dtctl.codegen.build import CompileError
        from dtctl.codegen.cloop import c_loop_supports, run_loop_c
        from dtctl.codegen.generate import Unsupported

        if engine == "c" and c_loop_supports(spec):  # numpy's elementary functions: bit for bit with the numpy engine
            return run_loop_c(spec, analysis, compiled, reference_values, hooks=True), "c"
        if engine != "c":  # auto: the C library's, as the numba loop's (bit for bit with it)
            try:
                return run_loop_c(spec, analysis, compiled, reference_values), "c"
            except (Unsupported, CompileError, OSError):  # the generator's refusal, the compiler's, a library that does not load:
                # the choice without the C loop
                chosen = choose_engine(spec, compiled, engine, c_loop=False)
    if chosen == "c":  # issue 16: software in the loop (dtctl/codegen/engine.py)
        from dtctl.codegen.engine import run_c

        return run_c(spec, analysis, compiled, reference_values, progress=progress), "c"
    if chosen == "numba" and spec.plant == "testbed":
        from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled

        try:
            kernel = compile_testbed_kernel(analysis, compiled, _board_dtype(spec), _observer_model(spec))
        except NotImplementedError:
            if engine == "numba":
                raise
            return run_batch(spec, compiled, reference_values, progress=progress), "numpy"
        result = run_testbed_compiled(spec, kernel, reference_values, progress=progress, compiled=compiled)
        _remember(spec, compiled, kernel.loop())
        return result, "numba"
    if chosen == "numba":
        from dtctl.sim.kernel import compile_kernel, run_batch_compiled

        try:
            kernel = compile_kernel(analysis, compiled, serial=False)  # the spec's own loop only (run_batch_compiled)
        except NotImplementedError:
            if engine == "numba":
                raise
            return run_batch(spec, compiled, reference_values, progress=progress), "numpy"
        result = run_batch_compiled(spec, kernel, reference_values, progress=progress, compiled=compiled)
        _remember(spec, compiled, kernel.loop(plant_model=getattr(spec, "plant_model", None), observer_model=_observer_model(spec)))
        return result, "numba"
    return run_batch(spec, compiled, reference_values, progress=progress), "numpy"
