"""The worker side of a sweep: run a block of cells, return their metrics.

Everything here is importable by a spawned process or a dask worker: the
functions are module-level, their arguments plain data (a
:class:`~dtctl.sweep.plan.SweepPlan` and a value array).  The symbolic
analysis, the compilation of a case and the JIT of its kernel take seconds;
:func:`prepared_case` keeps one :class:`~dtctl.sim.prepared.PreparedCase`
per case text for the life of the process (the kernel lives in it), the only
state kept between calls.

The engine is the plan's (``plan.engine``, chosen once by
:func:`~dtctl.sweep.plan.make_plan` and recorded in the manifest): the
compiled kernel (:func:`dtctl.sim.kernel.run_batch_compiled`) or the numpy
engine.  Each run's arithmetic is the same whatever the batch it is in and
the number of threads (``plan.parallel``: numba's ``prange`` over the runs),
so the tables do not depend on the runner (``tests/test_sweep_engine.py``).
"""

from __future__ import annotations

import hashlib

import numpy as np

from dtctl.errors import DtctlError

BASE_COLUMNS = (
    ("steps", "int"),
    ("stable", "bool"),
    ("unstable_at", "int"),
    ("zero_dynamics_stable", "bool"),
    ("zero_dynamics_radius", "float"),
    ("loop_stable", "bool"),
    ("loop_radius", "float"),
    ("loop_radius_true", "float"),
    ("max_error", "float"),
    ("steady_state_error", "float"),
    ("max_input", "float"),
    ("max_error_before_divergence", "float"),
    ("max_input_before_divergence", "float"),
    ("estimation_error", "float"),
    ("held_steps", "int"),
)
"""The metric columns of every sweep, with their kinds (named outputs add two float columns each)."""


class SweepWorkerError(DtctlError):
    """A batch of cells failed in a worker (carries the message only, so that it pickles)."""


PREPARED_CASES = 4
"""How many prepared cases a process keeps (the oldest is dropped first)."""

_PREPARED: dict = {}
"""(sha256 of the case text, file name) -> PreparedCase, for this process."""


def prepared_case(case_text: str, case_file: str):
    """The case of this text loaded, analyzed and compiled, once per process.

    Parameters
    ----------
    case_text : str
        The case file's text (already checked by :func:`dtctl.case.loader.load_case`
        in the process that made the plan).
    case_file : str
        The file name, for messages.

    Returns
    -------
    dtctl.sim.prepared.PreparedCase
        Its kernel, once compiled, stays in it (``compiled.built``).

    Raises
    ------
    SweepWorkerError
        When the text does not validate (only when it was never checked).
    """
    key = (hashlib.sha256(case_text.encode("utf-8")).hexdigest(), case_file)
    found = _PREPARED.get(key)
    if found is not None:
        return found
    import yaml
    from pydantic import ValidationError

    from dtctl.case.checks import check_simulable  # issue 18: no control law, no sweep (exit 1)
    from dtctl.case.loader import case_from_spec
    from dtctl.case.schema import CaseSpec
    from dtctl.sim.prepared import PreparedCase

    try:
        spec = CaseSpec.model_validate(yaml.safe_load(case_text))
    except (yaml.YAMLError, ValidationError) as exc:  # only when the text was never checked
        raise SweepWorkerError(f"{case_file}: the case text does not validate: {exc}") from None
    case = case_from_spec(spec, case_file)
    from dtctl.analysis import analyze

    analysis = analyze(case)
    check_simulable(case, analysis)
    found = PreparedCase(case, analysis, _compile(analysis))
    while len(_PREPARED) >= PREPARED_CASES:
        _PREPARED.pop(next(iter(_PREPARED)))
    _PREPARED[key] = found
    return found


def _compile(analysis):
    from dtctl.numeric.compile import compile_model

    return compile_model(analysis)


def prepared(case_text: str, case_file: str):
    """``(case, analysis, compiled)`` of :func:`prepared_case` (the same objects on every call).

    Parameters
    ----------
    case_text : str
    case_file : str

    Returns
    -------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    """
    found = prepared_case(case_text, case_file)
    return found.case, found.analysis, found.compiled


def metric_columns(output_names) -> list[tuple[str, str]]:
    """Names and kinds of the metric columns for a case with these named outputs.

    Parameters
    ----------
    output_names : sequence of str

    Returns
    -------
    list of (name, kind)
        kind is ``int``, ``bool`` or ``float``.
    """
    columns = list(BASE_COLUMNS)
    for name in output_names:
        columns += [(f"output.{name}.max_error", "float"), (f"output.{name}.steady_state_error", "float")]
    return columns


def loop_columns(spec, compiled, model) -> dict:
    """The closed-loop verdict columns of the runs of ``spec`` (:mod:`dtctl.numeric.loop`).

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
    compiled : dtctl.numeric.compile.CompiledModel
    model : dtctl.symbolic.model.SymbolicModel
        The case's model (its equilibrium; exact derivatives, compiled once per process).

    Returns
    -------
    dict
        ``loop_radius``, ``loop_radius_true`` (float, NaN where not computed)
        and ``loop_stable`` (bool; the zero-dynamics verdict where the loop is
        not computed, e.g. ``plant: testbed``).
    """
    from dtctl.numeric.loop import loop_verdict

    verdict = loop_verdict(spec, compiled, np.asarray(model.equilibrium, dtype=float), model)
    return {"loop_radius": verdict.radius, "loop_radius_true": verdict.radius_true, "loop_stable": verdict.column()}


def _cell_steps(plan, scenario_steps: int, period: np.ndarray) -> np.ndarray:
    if plan.steps is not None:
        return np.full(period.shape, plan.steps, dtype=np.int64)
    if plan.duration is not None:
        return np.maximum(1, np.rint(plan.duration / period)).astype(np.int64)
    return np.full(period.shape, scenario_steps, dtype=np.int64)


def run_points(plan, values, simulate: bool = True) -> dict:
    """Run the cells whose axis values are the rows of ``values``.

    Parameters
    ----------
    plan : SweepPlan
    values : ndarray, shape (C, A)
        Column a holds the values of axis a of ``plan.axes``.
    simulate : bool
        False: only the analytic verdicts (``zero_dynamics_radius``,
        ``zero_dynamics_stable``, ``loop_radius``, ``loop_radius_true``,
        ``loop_stable``), no closed-loop run.

    Returns
    -------
    dict
        Column name -> ndarray, shape (C,), for every column of
        :func:`metric_columns` (only the analytic ones when ``simulate`` is False).

    Raises
    ------
    SweepWorkerError
        When the case cannot be run (the message of the library error).
    """
    try:
        with one_blas_thread():
            if getattr(plan, "mimo", False):  # several inputs (issue 17)
                from dtctl.sweep.mimo import run_mimo_points

                return run_mimo_points(plan, values, simulate)
            return _run_points(plan, np.asarray(values, dtype=float).reshape(-1, len(plan.axes)), simulate)
    except DtctlError as exc:
        raise SweepWorkerError(str(exc)) from None


def one_blas_thread():
    """A context in which BLAS/LAPACK run on one thread (threadpoolctl; a no-op without it).

    A batch's linear algebra is on tiny matrices (the ZOH ``expm`` of the loop
    verdicts, 5 x 5 on the flexible link): OpenBLAS's threads only wait for
    each other there, 6x the CPU of one thread on a shared 2-core machine.
    The cores are the runner's to use (processes, or numba's threads).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _run_points(plan, values, simulate):
    from dataclasses import replace

    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sweep.axes import scaled_reference, substitute

    found = prepared_case(plan.case_text, plan.case_file)
    case, analysis, compiled = found.case, found.analysis, found.compiled
    run = _engine_runner(plan, found)
    count = values.shape[0]
    base = build_run(case, analysis, compiled, plan.scenario, batch=count, record=False)
    if plan.plant is not None:
        base = replace(base, plant=plan.plant)
    spec, scale = substitute(base, compiled, plan.targets, values, state_names=plan.state_names, period_symbol=plan.period_symbol)
    radius = compiled.zero_dynamics_radius(spec.plant_values)
    out = {"zero_dynamics_radius": radius, "zero_dynamics_stable": radius < 1.0}
    out.update(loop_columns(spec, compiled, case.model))
    if not simulate:
        return out
    steps = _cell_steps(plan, case.spec.scenarios[plan.scenario].steps, spec.period)
    columns = metric_columns(compiled.output_names)
    for name, kind in columns:
        if name not in out:
            out[name] = np.zeros(count, dtype={"int": np.int64, "bool": bool, "float": float}[kind])
    out["steps"][:] = steps
    for horizon in np.unique(steps):  # cells of one batch run together when they share a horizon
        rows = np.flatnonzero(steps == horizon)
        part = _take(spec, rows, int(horizon))
        part_scale = None if scale is None else scale[rows]
        # diverging cells are the point of a sweep: the engine's guard marks them unstable, and
        # the floating-point warnings of their last steps (inf - inf in the RK4 stages) are noise
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            result = run(part, scaled_reference(reference_function(case, part), part_scale))
        out["stable"][rows] = result.stable
        out["unstable_at"][rows] = result.unstable_at
        out["max_error"][rows] = result.max_error
        out["steady_state_error"][rows] = result.steady_state_error
        out["max_input"][rows] = result.max_input
        for name in ("max_error_before_divergence", "max_input_before_divergence"):  # a diverged cell's maxima (issue 11)
            reached = getattr(result, name)
            out[name][rows] = np.nan if reached is None else reached
        out["estimation_error"][rows] = np.nan if result.estimation_error is None else result.estimation_error
        out["held_steps"][rows] = result.held_steps
        for i, name in enumerate(compiled.output_names):
            out[f"output.{name}.max_error"][rows] = result.output_max_error[:, i]
            out[f"output.{name}.steady_state_error"][rows] = result.output_steady_state_error[:, i]
    return out


def _engine_runner(plan, found):
    """``run(spec, reference_values) -> BatchResult`` on the plan's engine."""
    if getattr(plan, "engine", "numpy") == "numba":
        from dtctl.sim.kernel import run_batch_compiled

        kernel = found.kernel()  # compiled on the first batch of this process, then kept
        parallel = bool(getattr(plan, "parallel", False))
        return lambda spec, reference: run_batch_compiled(spec, kernel, reference, parallel=parallel)
    from dtctl.sim.engine import run_batch

    return lambda spec, reference: run_batch(spec, found.compiled, reference)


def _take(spec, rows, steps):
    """The runs ``rows`` of a RunSpec, with a horizon of ``steps`` samples."""
    from dataclasses import replace

    pick = lambda a: a if a is None or np.ndim(a) == 0 else np.asarray(a)[rows]
    return replace(
        spec,
        steps=steps,
        x0=spec.x0[rows],
        plant_values=spec.plant_values[rows],
        controller_values=spec.controller_values[rows],
        theta0=spec.theta0[rows],
        period=spec.period[rows],
        kp=pick(spec.kp),
        kd=pick(spec.kd),
    )


def run_chunk(plan, chunk: int) -> tuple:
    """Run batch ``chunk`` of a plan: ``(chunk, columns)`` (what a runner sends to a worker).

    Parameters
    ----------
    plan : SweepPlan
    chunk : int

    Returns
    -------
    chunk : int
    columns : dict
        As :func:`run_points`.
    """
    return chunk, run_points(plan, plan.chunk_values(chunk))


def run_block(plan, block: int, values, simulate: bool = True) -> tuple:
    """Run arbitrary points (the bisection of a frontier): ``(block, columns)``.

    Parameters
    ----------
    plan : SweepPlan
    block : int
        An identifier returned with the result (results come back in any order).
    values : ndarray, shape (C, A)
    simulate : bool

    Returns
    -------
    block : int
    columns : dict
        As :func:`run_points`.
    """
    return block, run_points(plan, values, simulate)
