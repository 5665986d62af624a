"""Rich rendering of result dictionaries (the only module besides main that imports rich)."""

from __future__ import annotations

import contextlib
import sys

from rich.console import Console
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

MAX_EXPRESSION_CHARS = 600
"""Longer expressions are shortened on screen (``--json`` always has them whole)."""


def _short(text: str | None) -> str:
    if text is None:
        return "-"
    return text if len(text) <= MAX_EXPRESSION_CHARS else text[: MAX_EXPRESSION_CHARS - 20] + f" ... ({len(text)} chars)"


def _number(value: float) -> str:
    return f"{value:.6g}"


def analysis_console() -> Console:
    """The console ``dtctl analyze`` prints on: stdout, rich's defaults, no ``:name:`` emoji codes.

    An analysis prints expressions and case names, where a ``:name:`` is text, not an emoji;
    and without them rich does not load its table of 3,600 emoji codes (a millisecond or two
    of a cold ``dtctl analyze``, docs/speed.md).  A panel's title takes no console setting
    (rich reads a string title as markup with emoji on), so the title is given as a ``Text``.
    """
    return Console(emoji=False)


def render_analysis(data: dict, console: Console | None = None) -> None:
    """Print the analysis of one case as tables.

    Parameters
    ----------
    data : dict
        ``AnalysisResult.to_dict()``.
    console : rich.console.Console, optional
        Defaults to a console on stdout.
    """
    if isinstance(data["relative_degree"], list):  # several inputs and outputs (issue 17)
        from dtctl.cli.mimo_render import render_mimo_analysis

        return render_mimo_analysis(data, console)
    console = console or analysis_console()
    g = data["relative_degree"]
    zd = data["zero_dynamics"]
    verdict = "no internal dynamics" if zd["minimum_phase"] is None else ("minimum phase" if zd["minimum_phase"] else "[bold red]NOT minimum phase[/]")
    head = f"n = {data['n']}, relative degree g = {g if g is not None else 'undefined'}"
    if data["linearization"]:
        head += f" ({data['linearization']} linearization), {verdict}"
    if data.get("relative_degree_reason"):
        head += f"\n[yellow]{data['relative_degree_reason']}[/]"
    console.print(Panel(head, title=Text(data["case"], style="bold"), expand=False))  # a Text title: no markup or emoji pass over the name

    coords = Table(title="Coordinates and control law", show_lines=True)
    coords.add_column("quantity", style="bold")
    coords.add_column("expression")
    for i, text in enumerate(data["xi"]):
        coords.add_row(f"xi{i + 1} = y(k+{i})", _short(text))
    for i, text in enumerate(data["internal"]):
        tag = " (constructed)" if data.get("internal_constructed") else ""
        coords.add_row(f"eta{i + 1}{tag}", _short(text))
    if data["A"] is not None:
        coords.add_row(f"A(x) in y(k+{g}) = A + B u", _short(data["A"]))
        coords.add_row("B(x)", _short(data["B"]))
    elif data.get("S") is not None:
        coords.add_row("S(x, u) (not affine)", _short(data["S"]))
    if data["diffeomorphism_rank"] is not None:
        coords.add_row("rank d(xi, eta)/dx", str(data["diffeomorphism_rank"]))
    console.print(coords)

    if zd["jacobian"] is not None:
        table = Table(title="Zero dynamics at the equilibrium")
        table.add_column("eigenvalue")
        table.add_column("|z|", justify="right")
        for re, im in zd["eigenvalues"]:
            modulus = (re * re + im * im) ** 0.5
            style = "red" if modulus >= 1 else ""
            table.add_row(f"{re:.6g}{im:+.6g}j" if im else f"{re:.6g}", f"[{style}]{modulus:.6g}[/]" if style else f"{modulus:.6g}")
        console.print(table)
        if zd.get("map"):
            for name, text in zip(zd["map"]["eta"], zd["map"]["next"]):
                console.print(f"  {name}(k+1) = {_short(text)}")

    if data.get("jury"):
        jury = Table(title=f"Jury conditions (each > 0), free: {', '.join(data['jury']['free'])}", show_lines=True)
        jury.add_column("condition", style="bold")
        jury.add_column("expression")
        for label, text in zip(data["jury"]["labels"], data["jury"]["conditions"]):
            jury.add_row(label, _short(text))
        if data["jury"].get("method") == "eigenvalues":
            console.print(f"Stability intervals of {', '.join(data['jury']['free'])}: {data['jury']['note']}")
        else:
            console.print(jury)
        region = Table(title="Stability intervals (robust over the parameter bounds)")
        region.add_column("symbol")
        region.add_column("lower", justify="right")
        region.add_column("upper", justify="right")
        for name, interval in data["stability_region"].items():
            lower = "-inf" if interval["lower"] is None else _number(interval["lower"])
            upper = "+inf" if interval["upper"] is None else _number(interval["upper"])
            region.add_row(name, lower, upper)
        console.print(region)

    if data.get("attraction"):
        _render_attraction(data["attraction"], console)

    if data["tracking"] is not None:
        lyap = data["lyapunov"]
        table = Table(title="Tracking-error design (eqs 2.18, 2.25)")
        table.add_column("quantity", style="bold")
        table.add_column("value")
        table.add_row("poles", ", ".join(_number(p) for p in data["tracking"]["poles"]))
        table.add_row("alpha", ", ".join(_number(a) for a in data["tracking"]["alpha"]))
        table.add_row("Lambda", "; ".join(", ".join(_number(v) for v in row) for row in lyap["Lambda"]))
        table.add_row("residual", f"{lyap['residual']:.2e}")
        table.add_row("K^2, c^2", f"{_number(lyap['K2'])}, {_number(lyap['c2'])}")
        table.add_row("||A^k|| <= a1 a2^k", f"a1 = {_number(lyap['alpha1'])}, a2 = {_number(lyap['alpha2'])}")
        table.add_row("lambda_min(Q), ||Lambda||", f"{_number(lyap['lambda_min_Q'])}, {_number(lyap['Lambda_norm'])}")
        if lyap.get("steady_state"):
            steady = lyap["steady_state"]
            table.add_row(f"eq 2.40, mu = {_number(steady['mu'])}", f"beta = {_number(steady['beta'])}, steady-state ||e|| <= {_number(steady['bound'])}")
            table.add_row("assumptions", steady["assumptions"])
            for group, title in (("computed", "computed by dtctl"), ("chosen", "chosen by the user"), ("assumed", "assumed, not computed")):
                constants = steady.get("constants", {}).get(group, {})
                if constants:
                    table.add_row(title, "\n".join(f"{name}: {meaning}" for name, meaning in constants.items()))
        console.print(table)

    reg = data["regressor"]
    if reg is not None:
        table = Table(title=f"Regressor Y(k+1) = Psi(k)' theta, theta = ({', '.join(reg['theta'])})", show_lines=True)
        table.add_column("Y(k+1)")
        table.add_column("Psi(k)' row")
        for obs, row in zip(reg["observation"], reg["matrix"]):
            table.add_row(_short(obs), _short(", ".join(row)))
        console.print(table)

    if data.get("observer_loops"):  # issue 15 (obscase): cases with an observer
        from dtctl.cli.observer_render import render_observer_loops

        render_observer_loops(data["observer_loops"], console)


_MAP_TITLES = {
    "zero-dynamics": "the zero dynamics",
    "tracking": "the tracking-error loop with frozen estimates (y_m = 0)",
    "map": "the map",
}


def _render_attraction(att: dict, console: Console) -> None:
    """The ``attraction`` entry of an analysis as a table."""
    what = _MAP_TITLES.get(att.get("map", "map"), att.get("map", "the map"))
    coordinates = att.get("coordinates") or []
    table = Table(title=f"Certified region of attraction of {what}: W = z' P z <= c, z = ({', '.join(coordinates)})")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    table.add_row("certified", "yes" if att["certified"] else "[red]no[/]")
    table.add_row("method, solver", f"{att['method']}, {att['solver_status']}")
    if att.get("frozen"):
        table.add_row("frozen estimates", ", ".join(f"{k} = {_number(v)}" for k, v in att["frozen"].items()))
    if att["unbounded"]:
        table.add_row("region", "the whole space (linear stable map)")
    elif att["certified"]:
        table.add_row("level c", _number(att["level"]))
        table.add_row("extent per coordinate", ", ".join(f"{name}: {_number(v)}" for name, v in zip(coordinates, att["extent"])) or ", ".join(_number(v) for v in att["extent"]))
        table.add_row("ball radius", _number(att["ball_radius"]))
        table.add_row("margin", f"{att['margin']:.2e}")
    validation = att.get("validation") or {}
    if "inside" in validation:
        ratio = validation["basin_ratio"]
        table.add_row(
            "validation",
            f"{validation['inside']} starts inside, {validation['inside_diverged']} did not converge; "
            f"basin ratio {'-' if ratio is None else f'{ratio:.3g}'} ({validation['steps']} steps)",
        )
    console.print(table)


@contextlib.contextmanager
def progress_bar(enabled: bool = True):
    """A rich progress bar on stderr (a silent stand-in when disabled)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn  # simulate's bar only (analyze never loads it)

    progress = Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
        TimeRemainingColumn(), console=Console(stderr=True), transient=True, disable=not enabled,
    )
    with progress:
        yield progress


def run_scenarios(loaded, names, out: str, as_json: bool, run, write, signal_format, steps: int | None = None) -> None:
    """Run ``names`` one after another behind a progress bar, write each one's files, print the table or the JSON.

    Parameters
    ----------
    loaded : Case
    names : list of str
    out : str
        The output folder.
    as_json : bool
        Print ``{"case", "scenarios"}`` as JSON (and no progress bar) instead of the table.
    run : callable
        ``run(name, progress)`` -> a scenario result (``run_dict()``); ``progress(k)`` reports step k.
    write : callable
        ``write(result, out, case_name, signal_format)``: the scenario's files.
    signal_format : str
    steps : int, optional
        The samples of every run when ``simulate --steps`` overrides the scenarios' (the bars' length).
    """
    import json

    import click

    results = {}
    with progress_bar(enabled=not as_json) as bar:
        for name in names:
            total = steps or (loaded.spec.scenarios[name].steps if name in loaded.spec.scenarios else 0)
            task = bar.add_task(name, total=total)
            result = run(name, lambda k, task=task: bar.update(task, completed=k))
            bar.update(task, completed=total)
            write(result, out, loaded.name, signal_format)
            results[name] = result.run_dict()
    payload = {"case": loaded.name, "scenarios": results}
    if as_json:
        click.echo(json.dumps(payload, indent=2))
    else:
        render_simulation(payload, out)


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.4g}"


def render_simulation(payload: dict, out: str, console: Console | None = None) -> None:
    """Print the metrics table of ``dtctl simulate`` (the columns of thesis Tables 2.1, 3.1, 4.1).

    Parameters
    ----------
    payload : dict
        ``{"case": name, "scenarios": {name: ScenarioResult.run_dict()}}``.
    out : str
        The folder the files were written to (named in the last line).
    console : rich.console.Console, optional
    """
    # a pipe or a log file gets the whole table rather than rich's 80 columns of ellipses
    console = console or Console(width=None if sys.stdout.isatty() else 220)
    table = Table(title=f"{payload['case']}: closed-loop runs")
    for column in ("scenario", "controller", "plant", "stable", "zero dyn.", "max |e|", "steady |e|", "max |u|", "|theta_hat - theta|"):
        table.add_column(column, justify="right" if column.startswith(("max", "steady", "|")) else "left")
    extra = sorted({name for run in payload["scenarios"].values() for name in run["outputs"]})
    for name in extra:
        table.add_column(f"max |e_{name}|", justify="right")
    for name, run in payload["scenarios"].items():
        stable = "yes" if run["stable"] else f"[red]no (k = {run['unstable_at']})[/]"
        zero = "stable" if run["zero_dynamics_stable"] else "[red]unstable[/]"
        row = [name, run["controller"], run["plant"], stable, zero, _fmt(run["max_error"]), _fmt(run["steady_state_error"]), _fmt(run["max_input"]), _fmt(run["estimation_error"])]
        row += [_fmt(run["outputs"].get(n, {}).get("max_error")) for n in extra]
        table.add_row(*row)
    console.print(table)
    for name, run in payload["scenarios"].items():  # the closed-loop verdict, in the report's words (dtctl.report.runs)
        if "loop_stable" in run and "inputs" in run:  # runs of several inputs (issue 17, mimoloop); SISO's table unchanged
            from dtctl.report.runs import loop_verdict

            verdict = loop_verdict(run)
            console.print(f"{name}: loop at rest {verdict['loop']}: {verdict['label']}")
    console.print(f"signals and metrics written to {out}/")
