"""The top-level library API: ``from dtctl import load_case, analyze, simulate, sweep``.

``load_case`` and ``analyze`` are :func:`dtctl.case.loader.load_case` and
:func:`dtctl.analysis.analyze`. This module adds the two that need more than
one call underneath: :func:`simulate` (one scenario, analyzed and compiled on
the way) and :func:`sweep` (a grid of runs of one scenario).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["simulate", "sweep"]


def _case(case):
    if isinstance(case, (str, Path)):
        from dtctl.case.loader import load_case

        return load_case(case)
    return case


def simulate(case, scenario: str | None = None, *, analysis=None, engine: str = "auto", plant: str | None = None):
    """Run one scenario of a case and record every signal.

    Parameters
    ----------
    case : Case or str or Path
        A loaded case, or the path of a case file.
    scenario : str, optional
        The scenario's name (default: the first in the file).
    analysis : AnalysisResult, optional
        Reuse an analysis of the case (made when absent).
    engine : {"auto", "numpy", "numba"}
        The engine (same results either way; see docs/simulation.md).
    plant : str, optional
        Override the scenario's plant (``discrete``, ``zoh``, ``zoh-reference``).

    Returns
    -------
    ScenarioResult
        ``run_dict()`` gives the metrics of ``dtctl simulate --json``;
        ``dtctl.results.to_dataframe`` / ``to_response`` give the signals.

    Raises
    ------
    CaseError
        For an unknown scenario or a plant the case cannot run.
    """
    from dtctl.errors import CaseError
    from dtctl.sim.scenario import simulate as run_scenario

    case = _case(case)
    if scenario is None:
        if not case.spec.scenarios:
            raise CaseError.single(case.file, "scenarios", "the case has no scenarios to simulate")
        scenario = next(iter(case.spec.scenarios))
    if analysis is None:
        from dtctl.analysis import analyze

        analysis = analyze(case)
    return run_scenario(case, analysis, scenario, engine=engine, plant=plant)


def sweep(case, scenario: str, grid, out, *, steps: int | None = None, duration: float | None = None, plant: str | None = None, refine=(), workers: int | None = None, metric: str = "max_error",
          engine: str = "auto", batch: int | None = None):
    """Run a scenario over a grid of values and write the sweep's files.

    Parameters
    ----------
    case : str or Path
        The case file (sweeps record the file, so a path is needed).
    scenario : str
        The scenario run in every cell.
    grid : sequence of str
        Axes as on the command line, e.g. ``["beta1=1.2:1.8:13", "T=0.005,0.01"]``.
    out : str or Path
        The directory written (``sweep.parquet`` or ``.csv``, ``heatmap.svg``,
        ``sweep.html``, ``boundary.json`` with ``refine``).
    steps : int, optional
        Horizon in samples (default: the scenario's).
    duration : float, optional
        Horizon in seconds instead of ``steps``.
    plant : str, optional
        Override of the scenario's plant.
    refine : sequence of (str, float)
        ``(axis, tolerance)`` pairs: bisect the stability frontier along axis.
    workers : int, optional
        Worker processes (default: this process).
    metric : str
        The metric drawn in the heatmap.
    engine : {"auto", "numpy", "numba"}
        Which engine runs the cells (``auto``: the kernel for a grid the numpy
        engine would take more than a few seconds over; docs/sweeps.md).
    batch : int, optional
        Cells per batch (default: from a timed pilot on the kernel, or the
        numpy engine's rule).

    Returns
    -------
    SweepReport
        ``to_dict()`` is the ``dtctl sweep --json`` summary; ``outcome.table``
        the table as columns.
    """
    from dtctl.sweep.api import run_definition
    from dtctl.sweep.grid import parse_grid
    from dtctl.sweep.plan import SweepDefinition

    if isinstance(grid, str):
        grid = [grid]
    definition = SweepDefinition(
        str(case), scenario, tuple(parse_grid(text) for text in grid),
        steps=steps, duration=duration, plant=plant, refine=tuple(refine), metric=metric,
        engine=engine, batch=batch,
    )
    return run_definition(definition, Path(out), workers=workers)
