"""Which engine runs a batch: the numpy engine or the compiled (numba) kernel.

Both give the same results (``tests/test_kernel.py``: bit for bit on the
polynomial cases, within 1e-9 relative on the flexible link, where numpy's
SIMD ``tanh`` and the C library's differ in the last bit).  The kernel costs
2-8 s of JIT once per case and then runs 40-500 times faster; the numpy engine
has no start-up cost and covers every plant.

``engine="auto"`` (the default of ``dtctl simulate`` and ``dtctl report``) uses
the kernel when it is already compiled for the case (it lives in the caller's
compiled model, ``compiled.built``: see :class:`dtctl.sim.prepared.PreparedCase`), or when the numpy
engine's estimated time for the batch exceeds :data:`AUTO_SECONDS`; otherwise,
and always for the plants the kernel does not cover (``zoh-reference``:
see :mod:`dtctl.sim.registry`), the numpy engine.  A ``plant_case`` runs on
the kernel (one more compiled loop per plant).  The test-bed runs on its own
compiled loop (:mod:`dtctl.sim.testbed_kernel`, one per board precision) by
the same rule: ``auto`` takes it when it is built, or when the numpy engine
would take longer than :data:`AUTO_SECONDS` (its JIT costs about 10 s).

A command that runs several scenarios (``dtctl simulate`` of a case, a report task) first
asks :func:`plan_engines`, which judges the scenarios one compiled loop covers together.
"""

from __future__ import annotations

from dtctl.sim.engine import BatchResult, RunSpec, run_batch
from dtctl.sim.registry import ENGINES, engines_for

AUTO_SECONDS = 4.0
"""With ``engine="auto"``, a batch the numpy engine would take longer than this (estimated) goes to the kernel."""

NUMPY_SECONDS_PER_STEP = {"discrete": 2.5e-4, "zoh": 2.5e-3, "testbed": 1.4e-3}
"""Measured cost of one step of the numpy engine at B = 1 (ch3 discrete, flexlink ZOH with 10 substeps, the flexlink test-bed with 5; 2-core Xeon)."""


def kernel_supports(spec: RunSpec) -> bool:
    """Whether the compiled kernel covers this spec (:func:`dtctl.sim.registry.engines_for`: discrete or zoh, the case's own model)."""
    try:
        engines = engines_for(spec.controller, spec.plant, spec.estimator, getattr(spec, "plant_model", None) is not None)
    except ValueError:
        return False
    # issue 15: both kernels sequence the observers, measuring states or outputs y = C x (issue 13: with a plant_case plant too)
    return "numba" in engines


def _testbed_kernel_key(spec: RunSpec):
    """The ``compiled.built`` key of the test-bed kernel this spec runs on (:func:`dtctl.sim.testbed_kernel.compile_testbed_kernel`)."""
    from dtctl.sim.testbed_kernel import kernel_key

    return kernel_key(_board_dtype(spec), _observer_model(spec))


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
    return spec.steps * per_step * (1.0 + spec.batch / 100.0)


def choose_engine(spec: RunSpec, compiled, engine: str = "auto") -> str:
    """``"numpy"`` or ``"numba"`` for this spec.

    Parameters
    ----------
    spec : RunSpec
    compiled : dtctl.numeric.compile.CompiledModel
    engine : {"auto", "numpy", "numba"}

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
    from dtctl.sim.kernel import cached_kernel

    if spec.plant == "testbed":
        if _testbed_kernel_key(spec) in compiled.built:
            return "numba"
    elif cached_kernel(compiled) is not None:
        return "numba"
    return "numba" if estimated_numpy_seconds(spec) > AUTO_SECONDS else "numpy"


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
    under a second).  Observer runs (a loop per observer model) and the plants the kernel
    does not cover keep ``"auto"``.  The engines agree to rounding (docs/speed.md).

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel or None
        None (a case that cannot be simulated): every scenario keeps ``"auto"``.
    names : iterable of str
        The scenarios the command runs.
    steps : int, optional
        The command's ``--steps`` override (the estimates scale with it).

    Returns
    -------
    (dict, dict)
        Scenario name -> ``"numba"`` or ``"auto"``; scenario name -> :func:`loop_key` of the
        scenarios sent to a loop (None for the others).
    """
    from dtctl.sim.scenario import build_run

    names = list(names)
    engines = {name: "auto" for name in names}
    loops = {name: None for name in names}
    if compiled is None:
        return engines, loops
    groups: dict = {}
    for name in names:
        spec = build_run(case, analysis, compiled, name, record=False)
        if kernel_supports(spec) and getattr(spec, "observer", None) is None:
            seconds = estimated_numpy_seconds(spec) * (steps / max(spec.steps, 1) if steps is not None else 1.0)
            groups.setdefault(loop_key(spec), []).append((name, seconds))
    for key, members in groups.items():
        if sum(seconds for _, seconds in members) > GROUP_SECONDS:
            engines.update((name, "numba") for name, _ in members)
            loops.update((name, key) for name, _ in members)
    return engines, loops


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
    engine : {"auto", "numpy", "numba"}
    progress : callable, optional

    Returns
    -------
    (BatchResult, str)
        The result and the engine that ran it.
    """
    chosen = choose_engine(spec, compiled, engine)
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
        return run_testbed_compiled(spec, kernel, reference_values, progress=progress, compiled=compiled), "numba"
    if chosen == "numba":
        from dtctl.sim.kernel import compile_kernel, run_batch_compiled

        try:
            kernel = compile_kernel(analysis, compiled)
        except NotImplementedError:
            if engine == "numba":
                raise
            return run_batch(spec, compiled, reference_values, progress=progress), "numpy"
        return run_batch_compiled(spec, kernel, reference_values, progress=progress, compiled=compiled), "numba"
    return run_batch(spec, compiled, reference_values, progress=progress), "numpy"
