"""The library entry point of ``dtctl sweep``: plan, run, refine, draw, write.

>>> from dtctl.sweep.api import run_definition                       # doctest: +SKIP
>>> from dtctl.sweep.grid import parse_grid
>>> from dtctl.sweep.plan import SweepDefinition
>>> definition = SweepDefinition("cases/flexlink.yaml", "fig4.8", (parse_grid("beta1=1.2:1.8:13"),), steps=400)
>>> report = run_definition(definition, "reports/sweeps/beta1", workers=2)   # doctest: +SKIP
>>> report.to_dict()["categories"]                                    # doctest: +SKIP
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dtctl.errors import CaseError, CaseIssue
from dtctl.sweep.boundary import refine
from dtctl.sweep.execute import SweepInterrupted, SweepOutcome, run_sweep
from dtctl.sweep.figures import CATEGORY_LABELS, analytic_column, categories, sweep_figure
from dtctl.sweep.page import render_page
from dtctl.sweep.plan import make_plan
from dtctl.sweep.runners import SerialRunner, make_runner
from dtctl.sweep.store import IGNORED_ON_RESUME, FolderLock, atomic_write_bytes
from dtctl.sweep.worker import metric_columns


@dataclass(frozen=True)
class SweepReport:
    """Everything a sweep wrote.

    Attributes
    ----------
    outcome : SweepOutcome
    boundary : dict or None
        The content of ``boundary.json`` (None without ``refine``).
    files : dict
        ``table``, ``heatmap``, ``html`` and (with refinement) ``boundary`` -> Path.
    """

    outcome: SweepOutcome
    boundary: dict | None
    files: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """A JSON-ready summary (``dtctl sweep --json``)."""
        table = self.outcome.table
        found = categories(table["stable"], table[analytic_column(table)])
        seconds = self.outcome.seconds
        frontiers = {}
        for axis, kinds in ((self.boundary or {}).get("axes") or {}).items():
            frontiers[axis] = {kind: [{**p["at"], axis: p["estimate"], "stable_below": p["stable_below"]} for p in result["points"]] for kind, result in kinds.items()}
        return {
            "case": self.outcome.plan.case_name,
            "scenario": self.outcome.plan.scenario,
            "axes": [a.to_dict() for a in self.outcome.plan.axes],
            "cells": self.outcome.cells_total,
            "cells_done": self.outcome.cells_done,
            "cells_computed": self.outcome.cells_computed,
            "complete": self.outcome.complete,
            "runner": self.outcome.runner,
            "engine": self.outcome.plan.engine,
            "batch": self.outcome.plan.batch,
            "seconds": seconds,
            "cells_per_second": self.outcome.cells_computed / seconds if seconds > 0 and self.outcome.cells_computed else None,
            "stable": int(np.sum(table["stable"])),
            "zero_dynamics_stable": int(np.sum(table["zero_dynamics_stable"])),
            "loop_stable": int(np.sum(table[analytic_column(table)])),
            "categories": {label: int(np.sum(found == i)) for i, label in enumerate(CATEGORY_LABELS)},
            "frontiers": frontiers,
            "tolerance": None if self.boundary is None else self.boundary["tolerance"],
            "files": {name: str(path) for name, path in self.files.items()},
        }


def _check_options(definition, plan):
    names = plan.axis_names
    floats = [name for name, kind in metric_columns(plan.output_names) if kind in ("float", "int")]
    if definition.metric not in floats:
        raise CaseError(plan.case_file, [CaseIssue("--metric", f"'{definition.metric}' is not a metric; expected one of {', '.join(floats)}")])
    tolerances = {}
    for name, tolerance in definition.refine:
        if not (isinstance(tolerance, (int, float)) and tolerance > 0):
            raise CaseError(plan.case_file, [CaseIssue("--refine", f"the tolerance must be > 0, found {tolerance}")])
        if name == "*":
            for axis in plan.axes:
                tolerances.setdefault(axis.name, float(tolerance))
        elif name not in names:
            raise CaseError(plan.case_file, [CaseIssue("--refine", f"'{name}' is not a grid axis ({', '.join(names)})")])
    for name, tolerance in definition.refine:  # an axis's own tolerance wins over "*"
        if name != "*":
            tolerances[name] = float(tolerance)
    return {name: tol for name, tol in tolerances.items() if len(plan.axes[names.index(name)]) > 1}


def _stored_boundary(out: Path, plan, tolerances: dict):
    """The boundary.json of the same sweep and tolerances, when resuming (None otherwise)."""
    path = Path(out) / "boundary.json"
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    strip = lambda d: {k: v for k, v in (d or {}).items() if k not in IGNORED_ON_RESUME}  # noqa: E731
    same = strip(stored.get("sweep")) == strip(json.loads(json.dumps(plan.definition()))) and stored.get("tolerance") == tolerances
    if not same:
        return None
    stored.pop("sweep")
    return stored


def write_outputs(plan, definition, table, out, *, boundary=None, complete=True, command="") -> dict:
    """Write ``heatmap.svg``, ``sweep.html`` (and ``boundary.json`` when given) atomically.

    Parameters
    ----------
    plan : SweepPlan
    definition : SweepDefinition
    table : dict
    out : Path
    boundary : dict, optional
    complete : bool
    command : str
        The command line, shown in the page.

    Returns
    -------
    dict
        Name -> Path of the files written.
    """
    out = Path(out)
    files = {}
    if boundary is not None:
        files["boundary"] = out / "boundary.json"
        atomic_write_bytes(files["boundary"], (json.dumps({**boundary, "sweep": plan.definition()}, indent=2) + "\n").encode("utf-8"))
    svg = sweep_figure(table, [(a.name, a.values) for a in plan.axes], definition.metric, boundary, definition.marks, definition.title)
    files["heatmap"] = out / "heatmap.svg"
    atomic_write_bytes(files["heatmap"], svg.encode("utf-8"))
    page = render_page(plan.definition(), table, svg, boundary=boundary, title=definition.title, notes=definition.notes, complete=complete, command=command)
    files["html"] = out / "sweep.html"
    atomic_write_bytes(files["html"], page.encode("utf-8"))
    return files


def run_definition(definition, out, *, workers=None, scheduler=None, resume: bool = False, progress=None, on_chunk=None, table_format=None, command: str = "") -> SweepReport:
    """Run a sweep from its definition and write every output file.

    Parameters
    ----------
    definition : SweepDefinition
    out : str or Path
        The sweep folder.
    workers : int, optional
        Local processes (``--workers``).
    scheduler : str or distributed.Client, optional
        A dask scheduler (``--scheduler``).
    resume : bool
        Keep the batches already stored in ``out`` (and its ``boundary.json`` when it was
        refined with the same tolerances); run the rest.
    progress : callable, optional
        ``progress(phase, done, total)``; phase ``"cells"`` for the grid, then one
        phase per frontier refinement.
    on_chunk : callable, optional
        ``on_chunk(chunk)`` after each stored batch (tests raise KeyboardInterrupt there).
    table_format : str, optional
        ``parquet`` or ``csv``.
    command : str

    Returns
    -------
    SweepReport

    Raises
    ------
    CaseError
        Bad input (exit status 2).
    SweepInterrupted
        After an interrupt; the stored batches, the partial table and figure are written.
    """
    from dtctl.io import prepare_output_folder

    if resume and definition.batch is None:
        definition = replace(definition, batch=_stored_batch(out))  # the batches already stored decide the cut
    plan = make_plan(definition)
    tolerances = _check_options(definition, plan)
    _check_horizon(plan)
    try:
        runner = make_runner(workers, scheduler)
    except ValueError as exc:
        raise CaseError(plan.case_file, [CaseIssue("--workers/--scheduler", str(exc))]) from None
    plan = replace(plan, parallel=use_threads(plan, runner))
    out = prepare_output_folder(out)
    with FolderLock(out):  # one writer per sweep folder (docs/errors.md)
        return _run_locked(plan, definition, tolerances, runner, out, resume, progress, on_chunk, table_format, command)


def _stored_batch(out) -> int | None:
    """The batch size of the sweep stored in ``out`` (None when there is none)."""
    from dtctl.sweep.store import MANIFEST

    try:
        stored = json.loads((Path(out) / MANIFEST).read_text(encoding="utf-8"))
        batch = stored["definition"]["batch"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return batch if isinstance(batch, int) and batch > 0 else None


def use_threads(plan, runner) -> bool:
    """Whether the kernel's loop runs on numba's threads: the kernel, a runner in this process, and it pays (:func:`dtctl.sweep.cost.threads_pay`).

    Processes and dask workers run one thread each (they are the parallelism;
    numba's default threading layer must not be entered from two threads).
    """
    if plan.engine != "numba" or not isinstance(runner, SerialRunner) or plan.mimo:  # the MIMO kernel is serial
        return False
    import numba

    from dtctl.sweep.cost import threads_pay
    from dtctl.sweep.worker import prepared_case

    kernel = prepared_case(plan.case_text, plan.case_file).kernel()
    return threads_pay(plan.cells, plan.cell_seconds, kernel, numba.get_num_threads())


MAX_HORIZON_STEPS = 10_000_000
"""Largest horizon of a cell, in samples (the limit of ``--steps``)."""


def _check_horizon(plan) -> None:
    """``--duration`` must give at most :data:`MAX_HORIZON_STEPS` samples in every cell."""
    if plan.duration is None:
        return
    periods = [min(axis.values) for target, axis in zip(plan.targets, plan.axes) if target.name == plan.period_symbol and target.kind == "design"]
    if not periods and plan.mimo:  # several inputs: the scenario's period (dtctl/sweep/mimo.py)
        from dtctl.sweep.mimo import base_arguments, prepared_mimo

        periods = [float(base_arguments(prepared_mimo(plan.case_text, plan.case_file), plan)["period"])]
    if not periods:
        from dtctl.case.loader import load_case
        from dtctl.sim.scenario import run_period

        case = load_case(plan.case_file)
        periods = [run_period(case, case.spec.scenarios[plan.scenario].design)]
    shortest = min(periods)
    steps = plan.duration / shortest if shortest > 0 else float("inf")
    if not steps <= MAX_HORIZON_STEPS:
        raise CaseError(plan.case_file, [CaseIssue("--duration", f"{plan.duration:g} s at T = {shortest:g} s is {steps:.3g} samples per cell; the limit is {MAX_HORIZON_STEPS:,} (as for --steps)")])


def _run_locked(plan, definition, tolerances, runner, out, resume, progress, on_chunk, table_format, command) -> SweepReport:
    if not resume:
        (out / "boundary.json").unlink(missing_ok=True)  # a fresh sweep: no frontier of an older one
    cells_progress = None if progress is None else (lambda done, total: progress("cells", done, total))
    boundary = None
    with runner:
        try:
            outcome = run_sweep(plan, out, runner=runner, resume=resume, progress=cells_progress, on_chunk=on_chunk, table_format=table_format)
        except SweepInterrupted as interrupted:
            write_outputs(plan, definition, interrupted.outcome.table, out, complete=False, command=command)
            raise
        if tolerances and outcome.complete:
            boundary = _stored_boundary(out, plan, tolerances) if resume else None
            try:
                boundary = boundary or refine(plan, outcome.table, tolerances, runner, progress=progress)
            except KeyboardInterrupt:
                write_outputs(plan, definition, outcome.table, out, complete=True, command=command)
                raise SweepInterrupted(outcome) from None
    files = {"table": outcome.table_path, **write_outputs(plan, definition, outcome.table, out, boundary=boundary, complete=outcome.complete, command=command)}
    return SweepReport(outcome=outcome, boundary=boundary, files=files)
