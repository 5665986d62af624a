"""Collect everything a case report shows, by calling the library (analysis, simulation).

The renderer (:mod:`dtctl.report.html`) reads only what this returns.
"""

from __future__ import annotations

import datetime
import sys
from dataclasses import dataclass, field

import numpy as np

from dtctl import __version__
from dtctl.analysis import analyze, jury_map
from dtctl.case.loader import Case
from dtctl.numeric.compile import compile_model
from dtctl.sim.output import csv_columns, signal_table
from dtctl.sim.scenario import simulate

REGION_GRID = 121
"""Grid points per axis of the stability-region plot."""


@dataclass(frozen=True)
class ReportData:
    """What a case report shows (plain data, no sympy)."""

    case: Case
    analysis: dict
    runs: dict
    signals: dict
    region: dict | None
    provenance: dict
    notes: list = field(default_factory=list)


def _region(case: Case, free_result) -> dict | None:
    design = [s.name for s in case.model.design]
    if free_result is None or not design:
        return None
    if len(design) == 1:
        name = design[0]
        return {"kind": "interval", "name": name, "interval": free_result.to_dict()["stability_region"][name], "default": case.model.values[case.model.symbol(name)]}
    x_name, y_name = _region_axes(design)
    intervals = free_result.to_dict()["stability_region"]
    x_default = case.model.values[case.model.symbol(x_name)]
    y_default = case.model.values[case.model.symbol(y_name)]
    x_grid = _axis_grid(intervals[x_name], x_default)
    y_grid = _axis_grid(intervals[y_name], y_default)
    stable = jury_map(free_result, x_name, x_grid, y_name, y_grid)
    return {"kind": "plane", "x_name": x_name, "y_name": y_name, "x_grid": x_grid, "y_grid": y_grid, "stable": stable,
            "design": (x_default, y_default), "intervals": intervals}


def _region_axes(design):
    """Prefer (beta1, T) as the thesis draws it; else the first two design symbols."""
    if "T" in design:
        other = [d for d in design if d != "T"]
        return other[0], "T"
    return design[0], design[1]


def _axis_grid(interval, default):
    upper = interval["upper"] if interval["upper"] is not None else 2 * abs(default) + 1
    lower = interval["lower"] if interval["lower"] is not None else -upper
    span = upper - lower
    return np.linspace(lower - 0.25 * span, upper + 0.25 * span, REGION_GRID)


def collect(case: Case, scenarios=None, command: str = "") -> ReportData:
    """Analyze and simulate ``case`` for its report.

    Parameters
    ----------
    case : Case
    scenarios : sequence of str, optional
        Scenario names to run; None (the default) runs all of the case's.
    command : str
        The command line, recorded in the report.

    Returns
    -------
    ReportData
    """
    result = analyze(case)
    free_result = None
    notes = []
    if result.zero is not None and case.model.design:
        free_result = analyze(case, free=[s.name for s in case.model.design][:2])
    runs, signals = {}, {}
    names = list(case.spec.scenarios) if scenarios is None else list(scenarios)
    if names and result.form is not None:
        compiled = compile_model(result)
        for name in names:
            run = simulate(case, result, name, compiled=compiled)
            runs[name] = run.run_dict()
            table = signal_table(run)
            signals[name] = {column: table[:, i] for i, column in enumerate(csv_columns(run))}
    analysis = (free_result or result).to_dict()
    provenance = {
        "dtctl": __version__,
        "python": sys.version.split()[0],
        "case_file": case.file,
        "sha256": case.sha256,
        "command": command,
        "seed": "none (deterministic runs)",
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }
    return ReportData(case, analysis, runs, signals, _region(case, free_result), provenance, notes)
