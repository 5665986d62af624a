"""``dtctl sweep``: stability maps of a scenario over grids of values (a thin layer over :mod:`dtctl.sweep.api`)."""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import click

from dtctl.errors import CaseError, CaseIssue

PLANT_CHOICES = ("discrete", "zoh", "zoh-reference")


def _speed_column():
    from rich.progress import ProgressColumn
    from rich.text import Text

    class CellsPerSecond(ProgressColumn):
        """Cells per second of the running task (rich's estimate over the last samples)."""

        def render(self, task):
            speed = task.finished_speed or task.speed
            unit = task.fields.get("unit", "cells")
            return Text(f"- {unit}/s" if speed is None else f"{speed:,.1f} {unit}/s")

    return CellsPerSecond()


class _Progress:
    """A rich progress bar on stderr, one task per phase (cells, then each frontier)."""

    def __init__(self, enabled: bool):
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), _speed_column(),
            TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
            console=Console(stderr=True), disable=not enabled,
        )
        self.tasks = {}

    def __enter__(self):
        self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self.progress.__exit__(*exc)

    def __call__(self, phase, done, total):
        if phase not in self.tasks:
            unit = "cells" if phase == "cells" else "bisection steps"
            self.tasks[phase] = self.progress.add_task(phase, total=total, completed=done, unit=unit)
        self.progress.update(self.tasks[phase], completed=done, total=total)


def _definition(case, spec_file, scenario, grids, steps, duration, plant, batch, refine, metric, engine=None):
    from dtctl.sweep.grid import parse_grid
    from dtctl.sweep.plan import SweepDefinition
    from dtctl.sweep.spec import load_sweep_file

    flag_axes = [parse_grid(text) for text in grids]
    out_default = None
    if spec_file is not None:
        definition, spec = load_sweep_file(spec_file)
        if case is not None:
            definition = replace(definition, case=case)
        axes = list(definition.axes)
        for axis in flag_axes:  # a --grid replaces the file's axis of that name, or adds one
            names = [a.name for a in axes]
            if axis.name in names:
                axes[names.index(axis.name)] = axis
            else:
                axes.append(axis)
        definition = replace(definition, axes=tuple(axes))
        out_default = spec.out
    else:
        definition = SweepDefinition(case=case, scenario=scenario, axes=tuple(flag_axes))
    changes = {"scenario": scenario, "steps": steps, "duration": duration, "plant": plant, "batch": batch, "metric": metric, "engine": engine}
    changes = {k: v for k, v in changes.items() if v is not None}
    if steps is not None:
        changes["duration"] = None
    if duration is not None:
        changes["steps"] = None
    if refine:
        changes["refine"] = tuple(_refine_option(text) for text in refine)
    return replace(definition, **changes), out_default


def _refine_option(text: str) -> tuple:
    """``TOL`` (every axis) or ``AXIS=TOL`` -> (axis or "*", tolerance)."""
    from dtctl.sweep.grid import SweepInputError

    name, _, value = text.rpartition("=")
    try:
        tolerance = float(value)
    except ValueError:
        tolerance = float("nan")
    if not tolerance > 0 or tolerance == float("inf"):
        raise SweepInputError(f"--refine {text}", [CaseIssue("", "expected TOL or AXIS=TOL with a tolerance > 0")])
    return (name.strip() or "*", tolerance)


def _finite_duration(ctx, param, value):
    import math

    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"expected a finite number of seconds, got {value}", ctx=ctx, param=param)
    return value


@click.command("sweep")
@click.argument("case", required=False, type=click.Path(dir_okay=False))
@click.option("--spec", "spec_file", type=click.Path(dir_okay=False), default=None, help="A sweep file (sweeps/*.yaml); flags given as well override it.")
@click.option("--scenario", default=None, metavar="NAME", help="The scenario whose runs are varied.")
@click.option("--grid", "grids", multiple=True, metavar="NAME=START:STOP:COUNT|A,B,C", help="A grid axis (repeatable): design symbol (T, beta1), truth (ML, truth.ML, truth.scale), initial.ML, initial_error.ML, x0.x1, kp, kd, reference.scale.")
@click.option("--out", default=None, type=click.Path(file_okay=False), help="Output folder (default: the sweep file's 'out', else reports/sweeps/<case>-<scenario>).")
@click.option("--workers", type=click.IntRange(1, 512), default=None, help="Run batches on N local processes.")
@click.option("--scheduler", default=None, metavar="ADDRESS", help="Run batches on a dask.distributed cluster (tcp://host:8786).")
@click.option("--resume", is_flag=True, help="Keep the batches already stored in the output folder; run the rest.")
@click.option("--steps", "--horizon", "steps", type=click.IntRange(1, 10_000_000), default=None, help="Horizon in samples (default: the scenario's).")
@click.option("--duration", type=click.FloatRange(min=0, min_open=True), default=None, callback=lambda ctx, param, v: _finite_duration(ctx, param, v), help="Horizon in seconds instead: round(duration / T) samples per cell.")
@click.option("--plant", type=click.Choice(PLANT_CHOICES), default=None, help="Override the scenario's plant.")
@click.option("--batch", type=click.IntRange(1, 100_000), default=None, help="Cells per batch (default: from a timed pilot, docs/sweeps.md).")
@click.option("--engine", type=click.Choice(["auto", "numpy", "numba"]), default=None, help="numba: the compiled kernel; auto (default): the kernel when the grid is large enough to pay for its JIT.")
@click.option("--refine", multiple=True, metavar="[AXIS=]TOL", help="Bisect the stable/unstable frontiers along every axis (TOL) or one axis (AXIS=TOL, repeatable) to that tolerance: boundary.json.")
@click.option("--metric", default=None, help="Metric of the heatmap (default max_error).")
@click.option("--csv", "as_csv", is_flag=True, help="Write sweep.csv even when pyarrow is installed.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout (no progress bar).")
def sweep(case, spec_file, scenario, grids, out, workers, scheduler, resume, steps, duration, plant, batch, refine, metric, as_csv, as_json, engine):
    """Run a scenario over a grid of values: a stability map (table, boundary, heatmap, HTML)."""
    from dtctl.cli.main import (
        run_guarded,  # here: main imports this module to register the command
    )

    if workers is not None and scheduler is not None:
        raise click.UsageError("give --workers or --scheduler, not both")
    if steps is not None and duration is not None:
        raise click.UsageError("give --steps or --duration, not both")
    if spec_file is None and (case is None or scenario is None):
        raise click.UsageError("give CASE and --scenario, or a sweep file with --spec")
    if scheduler is not None:
        from dtctl.sweep.runners import scheduler_address_problem

        problem = scheduler_address_problem(scheduler)
        if problem:
            raise click.BadParameter(f"{scheduler!r}: {problem}", param_hint="--scheduler")

    def action():
        from dtctl.sweep.api import run_definition
        from dtctl.sweep.execute import SweepInterrupted

        definition, out_default = _definition(case, spec_file, scenario, grids, steps, duration, plant, batch, refine, metric, engine)
        if not definition.axes:
            raise CaseError(definition.case, [CaseIssue("--grid", "a sweep needs at least one --grid NAME=START:STOP:COUNT")])
        folder = out or out_default or f"reports/sweeps/{_stem(definition.case)}-{definition.scenario}"
        command = "dtctl " + " ".join(sys.argv[1:])
        try:
            with _Progress(enabled=not as_json) as progress:
                report = run_definition(
                    definition, folder, workers=workers, scheduler=scheduler, resume=resume, progress=progress,
                    table_format="csv" if as_csv else None, command=command,
                )
        except SweepInterrupted as interrupted:
            click.echo(str(interrupted), err=True)
            sys.exit(130)
        summary = report.to_dict()
        if as_json:
            click.echo(json.dumps(summary, indent=2))
            return
        _render(summary)

    run_guarded(action)


def _stem(path: str) -> str:
    from pathlib import Path

    return Path(path).stem


def _render(summary: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    rate = summary["cells_per_second"]
    console.print(
        f"{summary['case']} / {summary['scenario']}: {summary['cells']} cells ({summary['cells_computed']} run now, {summary['runner']}"
        + (f", {rate:,.0f} cells/s" if rate else "") + f"); {summary['stable']} stable runs; the loop at rest stable in {summary['loop_stable']}"
        + f" (the zero dynamics alone: {summary['zero_dynamics_stable']})"
    )
    table = Table(title="cells by outcome")
    table.add_column("simulated run; analytic verdict")
    table.add_column("cells", justify="right")
    for label, count in summary["categories"].items():
        table.add_row(label, str(count))
    console.print(table)
    for axis, kinds in summary["frontiers"].items():
        for kind, points in kinds.items():
            if not points:
                console.print(f"{kind} frontier along {axis}: none in the grid")
                continue
            shown = ", ".join(
                f"{axis} = {p[axis]:.6g}" + "".join(f" @ {k} = {v:g}" for k, v in p.items() if k not in (axis, "stable_below"))
                for p in points[:8]
            )
            more = f" (+{len(points) - 8} more)" if len(points) > 8 else ""
            console.print(f"{kind} frontier along {axis} (tolerance {summary['tolerance'][axis]:g}): {shown}{more}")
    for name, path in summary["files"].items():
        console.print(f"{name}: {path}")
