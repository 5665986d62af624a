"""Rich rendering of the analysis of a case with several inputs and outputs (issue 17)."""

from __future__ import annotations

from rich.console import Console
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from dtctl.cli.render import _number, _render_attraction, _short, analysis_console


def render_mimo_analysis(data: dict, console: Console | None = None) -> None:
    """Print the analysis of one MIMO case as tables.

    Parameters
    ----------
    data : dict
        ``MimoAnalysisResult.to_dict()``.
    console : rich.console.Console, optional
        Defaults to a console on stdout.
    """
    console = console or analysis_console()
    degrees = data["relative_degree"]
    zd = data["zero_dynamics"]
    verdict = "no internal dynamics" if zd["minimum_phase"] is None else ("minimum phase" if zd["minimum_phase"] else "[bold red]NOT minimum phase[/]")
    head = f"n = {data['n']}, m = {data['m']} inputs ({', '.join(data['inputs'])}), relative degrees g = {degrees}"
    if data["linearization"]:
        head += f" ({data['linearization']} linearization), {verdict}"
    if data["decoupling_rank"] is not None:
        head += f"\ndecoupling matrix rank {data['decoupling_rank']} at the equilibrium"
        if data.get("decoupling_condition"):
            head += f", condition number {_number(data['decoupling_condition'])}"
    if data.get("dynamic_extension"):
        head += f"\n[yellow]{data['dynamic_extension']['message']}[/]"
    if data.get("relative_degree_reason"):
        head += f"\n[yellow]{data['relative_degree_reason']}[/]"
    console.print(Panel(head, title=Text(data["case"], style="bold"), expand=False))  # a Text title: no markup or emoji pass over the name

    coords = Table(title="Coordinates and decoupling", show_lines=True)
    coords.add_column("quantity", style="bold")
    coords.add_column("expression")
    for i, row in enumerate(data["xi_per_output"]):
        for s, text in enumerate(row):
            coords.add_row(f"y{i + 1}(k+{s})", _short(text))
    for i, text in enumerate(data["internal"]):
        tag = " (constructed)" if data.get("internal_constructed") else ""
        coords.add_row(f"eta{i + 1}{tag}", _short(text))
    for i, text in enumerate(data.get("A_vector") or []):
        coords.add_row(f"A{i + 1}(x)", _short(text))
    for i, row in enumerate(data.get("decoupling_matrix") or []):
        for j, text in enumerate(row):
            coords.add_row(f"D{i + 1}{j + 1}(x) = dy{i + 1}/du{j + 1}", _short(text))
    console.print(coords)

    if zd["jacobian"] is not None:
        table = Table(title="Zero dynamics at the equilibrium")
        table.add_column("eigenvalue")
        table.add_column("|z|", justify="right")
        for re, im in zd["eigenvalues"]:
            table.add_row(f"{re:.6g}{im:+.6g}j" if im else f"{re:.6g}", f"{(re * re + im * im) ** 0.5:.6g}")
        console.print(table)
    if data.get("stability_region"):
        region = Table(title=f"Stability intervals, free: {', '.join(data['jury']['free'])}")
        region.add_column("symbol")
        region.add_column("lower", justify="right")
        region.add_column("upper", justify="right")
        for name, interval in data["stability_region"].items():
            lower = "-inf" if interval["lower"] is None else _number(interval["lower"])
            upper = "+inf" if interval["upper"] is None else _number(interval["upper"])
            region.add_row(name, lower, upper)
        console.print(region)
    if data.get("stability_frontiers"):
        frontier = Table(title="Zero-dynamics frontiers along the free symbols (numeric Jacobian, bisected)")
        frontier.add_column("symbol")
        frontier.add_column("frontier", justify="right")
        frontier.add_column("stable")
        for name, points in data["stability_frontiers"].items():
            for point in points or [None]:
                if point is None:
                    frontier.add_row(name, "none in the scan", "")
                    continue
                note = " (no linearization there)" if point["undefined"] else ""
                frontier.add_row(name, f"{point['value']:.10g}{note}", "below" if point["stable_below"] else "above")
        console.print(frontier)
    if data["tracking"] is not None:
        table = Table(title="Tracking-error design per channel (eqs 2.18, 2.25)")
        table.add_column("output")
        table.add_column("poles")
        table.add_column("alpha")
        for i, (poles, alpha) in enumerate(zip(data["tracking"]["poles"], data["tracking"]["alpha"])):
            table.add_row(f"y{i + 1}", ", ".join(_number(p) for p in poles), ", ".join(_number(a) for a in alpha))
        console.print(table)
        lyap = data["lyapunov"]
        console.print(f"stacked error: K^2 = {_number(lyap['K2'])}, c^2 = {_number(lyap['c2'])}, residual {lyap['residual']:.2e}")
        steady = lyap.get("steady_state")
        if steady:
            console.print(f"steady state (eq 2.40, stacked error): mu = {_number(steady['mu'])}, beta = {_number(steady['beta'])}, bound {_number(steady['bound'])}")
    if data.get("attraction"):
        _render_attraction(data["attraction"], console)  # the SISO table: level, extent per coordinate, ball radius, validation
        validation = data["attraction"].get("validation") or {}
        if "inside_W_ratio" in validation:  # the slow loops' validation (dtctl.numeric.attraction.mimo_certify.simulate_inside)
            outside = ", ".join(f"x{k}: {v:.0%}" for k, v in validation["outside_decreasing"].items())
            console.print(f"W decreased at every step from all but {validation['inside_diverged']} of {validation['inside']} starts inside "
                          f"(largest W(k)/W(0) = {validation['inside_W_ratio']:.4g} after {validation['steps']} steps); "
                          f"from the boundary scaled by {outside}")
    if data["regressor"] is not None:
        console.print(f"regressor ({data['regressor']['source']}): {len(data['regressor']['observation'])} rows, theta = {data['regressor']['theta']}")
