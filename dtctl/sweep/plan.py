"""The plain-data definition of a sweep, checked once and sent to every worker.

A :class:`SweepPlan` holds the case file's text (so that a worker on another
machine needs no shared file system), the scenario, the axes and how cells are
cut into batches.  Batches (chunks) depend only on the grid and ``batch``,
never on the number of workers, so every way of running a sweep computes the
same batches.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dtctl.errors import CaseError, CaseIssue
from dtctl.sweep.axes import resolve_axes, substitute
from dtctl.sweep.grid import cell_count, cell_values, check_axes

PLANTS = ("discrete", "zoh", "zoh-reference")
"""Plants a sweep can run (``testbed`` is not available yet)."""

MAX_BATCH = 100_000
"""Largest number of cells of one batch."""


def default_batch(cells: int) -> int:
    """Cells per batch when not given: about 1/16 of the grid, between 50 and 1000.

    Depends on the grid only, so that every runner cuts the same batches.
    """
    return int(min(1000, max(50, math.ceil(cells / 16))))


@dataclass(frozen=True)
class SweepDefinition:
    """What the user asked for (from flags or a sweep file), before checking.

    Attributes
    ----------
    case : str
        Path of the case file.
    scenario : str
    axes : tuple of Axis
    steps : int or None
        Horizon in samples (default: the scenario's).
    duration : float or None
        Horizon in seconds instead: each cell runs round(duration / T) samples.
    plant : str or None
        Override of the scenario's plant.
    batch : int or None
        Cells per batch (default :func:`default_batch`).
    refine : tuple of (str, float)
        Bisection of the stability frontiers: ``(axis, tolerance)`` pairs, axis
        ``"*"`` for every axis with two or more values (empty: no refinement).
    metric : str
        The metric drawn in the heatmap.
    title : str
    notes : str
        Free text (e.g. what the thesis claims), copied into the HTML page.
    marks : tuple of dict
        ``{"axis", "value", "label"}``: published bounds drawn over the heatmap.
    engine : {"auto", "numpy", "numba"}
        Which engine runs the cells (:func:`dtctl.sweep.cost.choose_engine`).
    """

    case: str
    scenario: str
    axes: tuple
    steps: int | None = None
    duration: float | None = None
    plant: str | None = None
    batch: int | None = None
    refine: tuple = ()
    metric: str = "max_error"
    title: str = ""
    notes: str = ""
    marks: tuple = ()
    engine: str = "auto"


@dataclass(frozen=True)
class SweepPlan:
    """A checked sweep: plain data, picklable, the same for every worker.

    Attributes
    ----------
    case_file : str
    case_text : str
        The case file's text (parsed again by each worker process).
    case_sha256 : str
    case_name : str
    scenario : str
    axes : tuple of Axis
    targets : tuple of AxisTarget
    steps : int or None
    duration : float or None
    plant : str or None
    batch : int
    period_symbol : str or None
    state_names : tuple of str
    output_names : tuple of str
        The case's named outputs (each adds two metric columns).
    engine : str
        ``numpy`` or ``numba`` (the compiled kernel): part of the definition
        (the manifest records it; a resume with another engine is refused).
    parallel : bool
        Run the kernel's loop on numba's threads (``prange`` over the runs).
        Not part of the definition: each run's arithmetic does not depend on
        it.  Set by :func:`dtctl.sweep.api.run_definition` for a runner in
        this process.
    cell_seconds : float or None
        The measured cost of one cell (:func:`dtctl.sweep.cost.measured_batch`;
        None when the batch was given or the grid is small).
    mimo : bool
        A case with several inputs: the cells run in :mod:`dtctl.sweep.mimo`
        (the case text says so too; not part of the definition).
    """

    case_file: str
    case_text: str = field(repr=False)
    case_sha256: str
    case_name: str
    scenario: str
    axes: tuple
    targets: tuple
    steps: int | None
    duration: float | None
    plant: str | None
    batch: int
    period_symbol: str | None
    state_names: tuple
    output_names: tuple = ()
    engine: str = "numpy"
    parallel: bool = False
    cell_seconds: float | None = None
    mimo: bool = False

    @property
    def cells(self) -> int:
        """Number of cells of the grid."""
        return cell_count(self.axes)

    @property
    def chunks(self) -> int:
        """Number of batches the grid is cut into."""
        return math.ceil(self.cells / self.batch)

    @property
    def axis_names(self) -> tuple:
        """The axis names, in grid order."""
        return tuple(a.name for a in self.axes)

    def chunk_cells(self, chunk: int) -> np.ndarray:
        """Cell numbers of batch ``chunk``: shape (<= batch,)."""
        return np.arange(chunk * self.batch, min((chunk + 1) * self.batch, self.cells), dtype=np.int64)

    def chunk_values(self, chunk: int) -> np.ndarray:
        """Axis values of the cells of batch ``chunk``: shape (C, A)."""
        return cell_values(self.axes, self.chunk_cells(chunk))

    def definition(self) -> dict:
        """What identifies the sweep's results (written to the manifest, checked on resume)."""
        return {
            "case": self.case_name,
            "case_file": self.case_file,
            "case_sha256": self.case_sha256,
            "scenario": self.scenario,
            "axes": [a.to_dict() for a in self.axes],
            "steps": self.steps,
            "duration": self.duration,
            "plant": self.plant,
            "batch": self.batch,
            "engine": self.engine,
        }


def _horizon_issue(definition: SweepDefinition) -> str | None:
    if definition.steps is not None and definition.duration is not None:
        return "give the horizon as steps or as a duration, not both"
    if definition.steps is not None and not (isinstance(definition.steps, int) and 0 < definition.steps <= 10_000_000):
        return f"steps must be a whole number in 1..10000000, found {definition.steps!r}"
    if definition.duration is not None and not (math.isfinite(definition.duration) and definition.duration > 0):
        return f"duration must be a positive number of seconds, found {definition.duration!r}"
    if definition.batch is not None and not (isinstance(definition.batch, int) and 0 < definition.batch <= MAX_BATCH):
        return f"batch must be a whole number in 1..{MAX_BATCH}, found {definition.batch!r}"
    return None


def make_plan(definition: SweepDefinition, prepared=None) -> SweepPlan:
    """Check a sweep definition against its case and make the plan.

    Also chooses the engine (:func:`dtctl.sweep.cost.choose_engine`; the kernel is
    compiled here when it is chosen) and, when ``definition.batch`` is None and the
    grid has at least :data:`dtctl.sweep.cost.PILOT_MIN_CELLS` cells, the batch size
    from a timed pilot (:func:`dtctl.sweep.cost.measured_batch`).

    Parameters
    ----------
    definition : SweepDefinition
    prepared : callable, optional
        ``prepared(case_text, case_file) -> (case, analysis, compiled)``
        (default :func:`dtctl.sweep.worker.prepared`, cached per process).

    Returns
    -------
    SweepPlan

    Raises
    ------
    CaseError
        For a bad case file, scenario, axis, plant or horizon (exit status 2).
    """
    from dtctl.case.loader import load_case
    from dtctl.sim.scenario import build_run
    from dtctl.sweep import worker

    prepared = prepared or worker.prepared
    case = load_case(definition.case)  # the strict checks (duplicate keys, sizes) on the file itself
    file = case.file
    if definition.scenario not in case.spec.scenarios:
        known = ", ".join(case.spec.scenarios) or "none"
        raise CaseError.single(file, "scenarios", f"no scenario named '{definition.scenario}'; the case has: {known}")
    axes = check_axes(definition.axes)
    issue = _horizon_issue(definition)
    if issue:
        raise CaseError.single(file, "--steps/--duration", issue)
    scenario = case.spec.scenarios[definition.scenario]
    plant = definition.plant or scenario.plant
    if case.spec.inputs is not None:  # several inputs (issue 17): dtctl/sweep/mimo.py
        return _mimo_plan(definition, case, axes)
    if plant not in PLANTS:
        raise CaseError.single(file, f"scenarios.{definition.scenario}.plant", f"a sweep runs the plants {', '.join(PLANTS)}; found '{plant}'")
    targets = resolve_axes(case, definition.scenario, [a.name for a in axes])
    raw = Path(definition.case).read_bytes()
    text = raw.decode("utf-8")  # load_case has checked that it is UTF-8
    period = case.model.period
    period_symbol = getattr(period, "name", None)
    plan = SweepPlan(
        case_file=file,
        case_text=text,
        case_sha256=hashlib.sha256(raw).hexdigest(),
        case_name=case.name,
        scenario=definition.scenario,
        axes=axes,
        targets=targets,
        steps=definition.steps,
        duration=definition.duration,
        plant=definition.plant,
        batch=definition.batch or default_batch(cell_count(axes)),
        period_symbol=period_symbol,
        state_names=tuple(s.name for s in case.model.states),
        output_names=tuple(case.model.outputs),
    )
    for target, axis in zip(targets, axes):
        if target.name == period_symbol and target.kind == "design" and min(axis.values) <= 0:
            raise CaseError.single(file, "--grid", f"the sampling period {axis.name} must be positive; the grid has {min(axis.values)}")
    # build one cell now, so that a scenario the engine cannot run fails here and not in a worker
    if prepared is worker.prepared:
        found = worker.prepared_case(plan.case_text, plan.case_file)  # the kernel, once compiled, stays in it
    else:
        from dtctl.sim.prepared import PreparedCase

        found = PreparedCase(*prepared(plan.case_text, plan.case_file))
    case_w, analysis, compiled = found.case, found.analysis, found.compiled
    base = build_run(case_w, analysis, compiled, plan.scenario, batch=1, record=False)
    where = f"scenarios.{definition.scenario}"
    if base.plant_model is not None and plant not in ("discrete", "zoh"):  # the checks of simulate()
        raise CaseError.single(file, f"{where}.plant_case", f"a plant_case runs as plant: zoh or discrete, not {plant}")
    if plant.startswith("zoh") and base.plant_model is None and case.model.continuous_rhs is None:
        raise CaseError.single(file, f"{where}.plant", "plant: zoh needs a continuous case (kind: continuous)")
    substitute(base, compiled, targets, cell_values(axes, [0]), state_names=plan.state_names, period_symbol=period_symbol)
    if scenario.controller == "pd" and (base.kp is None or base.kd is None):
        gains = {t.name for t in targets if t.kind == "gain"}
        missing = [g for g, v in (("kp", base.kp), ("kd", base.kd)) if v is None and g not in gains]
        if missing:
            raise CaseError(file, [CaseIssue(f"scenarios.{plan.scenario}", f"a pd scenario needs {' and '.join(missing)} (in the case or as an axis)")])
    return _engine_and_batch(definition, plan, base, found)


def _mimo_plan(definition, case, axes) -> SweepPlan:
    """The plan of a case with several inputs (:mod:`dtctl.sweep.mimo`): numpy engine, the default batch."""
    from dtctl.sweep.mimo import mimo_plan_parts

    targets = resolve_axes(case, definition.scenario, [a.name for a in axes])
    raw = Path(definition.case).read_bytes()
    text = raw.decode("utf-8")
    parts = mimo_plan_parts(definition, case, text, targets)
    return SweepPlan(
        case_file=case.file, case_text=text, case_sha256=hashlib.sha256(raw).hexdigest(), case_name=case.name,
        scenario=definition.scenario, axes=axes, targets=targets, steps=definition.steps, duration=definition.duration,
        plant=definition.plant, batch=definition.batch or default_batch(cell_count(axes)),
        period_symbol=getattr(case.model.period, "name", None), state_names=tuple(s.name for s in case.model.states),
        output_names=parts["output_names"], engine=parts["engine"], mimo=True,
    )


def _engine_and_batch(definition, plan, base, found):
    """The plan with its engine (:func:`dtctl.sweep.cost.choose_engine`) and, when not given, a measured batch."""
    from dataclasses import replace

    from dtctl.sweep import cost

    horizon = cost.horizon_steps(plan, base.steps, float(np.ravel(base.period)[0]))
    run_base = replace(base, plant=plan.plant) if plan.plant is not None else base
    try:
        engine, _why = cost.choose_engine(definition.engine, run_base, plan, horizon, found.kernel)
    except ValueError as exc:
        raise CaseError.single(plan.case_file, "--engine", str(exc)) from None
    plan = replace(plan, engine=engine)
    if definition.batch is None and plan.cells >= cost.PILOT_MIN_CELLS:
        from dtctl.sweep.worker import run_points

        measured = cost.measured_batch(plan, horizon, run_points)
        plan = replace(plan, batch=measured.batch, cell_seconds=measured.cell_seconds)
    return plan
