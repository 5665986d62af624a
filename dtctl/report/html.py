"""Render a case report and the index as self-contained HTML (inline SVG and CSS, no network)."""

from __future__ import annotations

import io
from pathlib import Path

import jinja2
import sympy

from dtctl.report import figures
from dtctl.report.checks import format_value
from dtctl.report.collect import time_unit
from dtctl.sim.output import atomic_write_text

STYLE = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#f4f4f4}code,.expr{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.85em;word-break:break-all}
.bad{color:#b00;font-weight:bold}.good{color:#070}.diff{background:#fff3cd}.figure{margin:.8em 0}.figure svg{max-width:100%;height:auto}
.verdict{font-size:1.05em;background:#f7f7f7;padding:.5em .8em;border-left:4px solid #888}.note{color:#555;font-size:.85em}
"""

_ENVIRONMENT = jinja2.Environment(autoescape=True)

CASE_TEMPLATE = _ENVIRONMENT.from_string(
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{ name }} - dtctl report</title><style>{{ style|safe }}</style></head>
<body>
<p><a href="index.html">all cases</a></p>
<h1>{{ name }}</h1><p>{{ title }}</p>
<p class="verdict">{{ verdict }}</p>

<h2>Model</h2>
<p>kind: <b>{{ kind }}</b>{% if discretization %}, discretized with <b>{{ discretization }}</b>{% endif %};
states {{ states|join(', ') }}; input {{ input }}; output <code>{{ output }}</code></p>
<table><tr><th>equation</th><th>case file</th><th>typeset</th></tr>
{% for row in equations %}<tr><td>{{ row.name }}</td><td class="expr">{{ row.text }}</td><td class="figure">{{ row.svg|safe }}</td></tr>{% endfor %}
</table>
<table><tr><th>parameter</th><th>value</th><th>unknown</th><th>bounds</th></tr>
{% for p in parameters %}<tr><td>{{ p.name }}</td><td>{{ p.value }}</td><td>{{ 'yes' if p.unknown else '' }}</td><td>{{ p.bounds or '' }}</td></tr>{% endfor %}
</table>
{% if constants %}<table><tr><th>constant / design</th><th>value</th></tr>{% for k, v in constants %}<tr><td>{{ k }}</td><td>{{ v }}</td></tr>{% endfor %}</table>{% endif %}

<h2>Analysis</h2>
<table>
<tr><th>relative degree</th><td>{{ a.relative_degree if a.relative_degree is not none else 'undefined: ' ~ a.relative_degree_reason }} ({{ a.linearization }})</td></tr>
{% for x in a.xi %}<tr><th>xi{{ loop.index }} = y(k+{{ loop.index0 }})</th><td class="expr">{{ x|truncate(800) }}</td></tr>{% endfor %}
{% for e in a.internal %}<tr><th>eta{{ loop.index }}</th><td class="expr">{{ e }}</td></tr>{% endfor %}
{% if a.A %}<tr><th>A(x)</th><td class="expr">{{ a.A|truncate(800) }}</td></tr><tr><th>B(x)</th><td class="expr">{{ a.B|truncate(800) }}</td></tr>{% endif %}
{% if a.diffeomorphism_rank is not none %}<tr><th>rank d(xi, eta)/dx</th><td>{{ a.diffeomorphism_rank }}</td></tr>{% endif %}
</table>
{% if eigen_svg %}<h3>Zero dynamics</h3><p>eigenvalues {{ eigen_text }}; spectral radius {{ '%.6g'|format(a.zero_dynamics.spectral_radius) }}:
{% if a.zero_dynamics.minimum_phase %}<span class="good">minimum phase</span>{% else %}<span class="bad">not minimum phase</span>{% endif %}</p>
{% if zero_map %}<table>{% for lhs, rhs in zero_map %}<tr><th>{{ lhs }}(k+1)</th><td class="expr">{{ rhs|truncate(600) }}</td></tr>{% endfor %}</table>{% endif %}
<div class="figure">{{ eigen_svg|safe }}</div>{% endif %}
{% if a.jury %}<h3>Jury conditions (each &gt; 0; free: {{ a.jury.free|join(', ') }})</h3>
<table>{% for label, c in jury_rows %}<tr><th>{{ label }}</th><td class="expr">{{ c|truncate(600) }}</td></tr>{% endfor %}</table>
<table><tr><th>symbol</th><th>lower</th><th>upper</th></tr>{% for n, i in a.stability_region.items() %}<tr><td>{{ n }}</td><td>{{ i.lower }}</td><td>{{ i.upper }}</td></tr>{% endfor %}</table>
{% endif %}
{% if region_svg %}<div class="figure">{{ region_svg|safe }}</div>{% endif %}
{% if attraction %}<h3>Certified region of attraction of the {{ attraction_title }} (W = z' P z &le; c)</h3>
<table>
<tr><th>certified</th><td class="{{ 'good' if attraction.certified else 'bad' }}">{{ 'yes' if attraction.certified else 'no' }}</td></tr>
<tr><th>method, solver</th><td>{{ attraction.method }}, {{ attraction.solver_status }}</td></tr>
{% if attraction.unbounded %}<tr><th>region</th><td>the whole space (a stable linear map)</td></tr>{% endif %}
{% if attraction.certified and not attraction.unbounded %}
<tr><th>coordinates</th><td>{{ attraction.coordinates|join(', ') }}</td></tr>
<tr><th>level c, ball radius</th><td>{{ '%.6g'|format(attraction.level) }}, {{ '%.6g'|format(attraction.ball_radius) }}</td></tr>
<tr><th>extent per coordinate</th><td>{% for name, v in attraction_extent %}{{ name }}: {{ '%.5g'|format(v) }}{{ ', ' if not loop.last }}{% endfor %}</td></tr>
<tr><th>re-check margin</th><td>{{ '%.2e'|format(attraction.margin) }}</td></tr>
{% endif %}
{% if attraction_validation %}<tr><th>validation</th><td>{{ attraction_validation }}</td></tr>{% endif %}
</table>
{% if attraction_svg %}<div class="figure">{{ attraction_svg|safe }}</div>{% endif %}{% endif %}
{% if a.lyapunov %}<h3>Tracking-error design and Lyapunov quantities (eqs 2.18, 2.25, 2.38-2.40)</h3>
<table><tr><th>poles</th><td>{{ a.tracking.poles }}</td></tr><tr><th>alpha</th><td>{{ a.tracking.alpha }}</td></tr>
<tr><th>Lambda</th><td>{{ a.lyapunov.Lambda }}</td></tr><tr><th>residual</th><td>{{ '%.2e'|format(a.lyapunov.residual) }}</td></tr>
<tr><th>K^2, c^2</th><td>{{ '%.6g'|format(a.lyapunov.K2) }}, {{ '%.6g'|format(a.lyapunov.c2) }}</td></tr>
<tr><th>lambda_min(Q), ||Lambda||</th><td>{{ '%.6g'|format(a.lyapunov.lambda_min_Q) }}, {{ '%.6g'|format(a.lyapunov.Lambda_norm) }}</td></tr>
<tr><th>||A^k|| &le; a1 a2^k</th><td>a1 = {{ '%.6g'|format(a.lyapunov.alpha1) }}, a2 = {{ '%.6g'|format(a.lyapunov.alpha2) }}</td></tr>
{% if a.lyapunov.steady_state %}<tr><th>eq 2.40, mu = {{ a.lyapunov.steady_state.mu }}</th><td>beta = {{ '%.6g'|format(a.lyapunov.steady_state.beta) }}, steady-state ||e|| &le; {{ '%.6g'|format(a.lyapunov.steady_state.bound) }}<br><span class="note">{{ a.lyapunov.steady_state.assumptions }}</span></td></tr>{% endif %}
</table>{% endif %}
{% if a.regressor %}<h3>Regressor Y(k+1) = Psi(k)' theta, theta = ({{ a.regressor.theta|join(', ') }})</h3>
<table><tr><th>Y(k+1)</th><th>Psi(k)'</th></tr>{% for obs, row in regressor_rows %}<tr><td class="expr">{{ obs|truncate(500) }}</td><td class="expr">{{ row|join(' ; ')|truncate(500) }}</td></tr>{% endfor %}</table>{% endif %}

{% if checks %}<h2>Published figures: checks</h2>
<table><tr><th>#</th><th>check</th><th>dtctl</th><th>published</th><th>tolerance</th><th>difference</th><th>expect</th><th>status</th><th>note</th></tr>
{% for c in checks %}<tr class="{{ c.row_class }}"><td>{{ c.index }}</td><td>{{ c.label }}</td><td>{{ c.value }}</td><td>{{ c.published }}</td><td>{{ c.tolerance }}</td><td>{{ c.difference }}</td><td>{{ c.expect }}</td><td class="{{ c.status_class }}">{{ c.status }}</td><td class="note">{{ c.note }}</td></tr>{% endfor %}
</table><p class="note">From the case's <code>published.checks</code>: a check marked <code>hold</code> that does not hold makes <code>dtctl report</code> exit with status 1; <code>differ</code> marks a figure dtctl does not reproduce (see docs/reproduction.md).</p>{% endif %}

{% if runs %}<h2>Closed-loop runs</h2>
<table><tr><th>scenario</th><th>controller</th><th>plant</th><th>stable</th><th>zero dynamics</th><th>max |e|</th><th>steady |e|</th><th>max |u|</th><th>|theta_hat - theta|</th>{% for o in output_names %}<th>max |e_{{ o }}|</th>{% endfor %}</tr>
{% for r in run_rows %}<tr><td>{{ r.name }}</td><td>{{ r.controller }}</td><td>{{ r.plant }}</td><td class="{{ 'good' if r.stable else 'bad' }} {{ 'diff' if r.stable_differs else '' }}">{{ r.stable_text }}</td>
<td class="{{ 'good' if r.zero_ok else 'bad' }}">{{ 'stable' if r.zero_ok else 'unstable' }}</td>
{% for cell in r.cells %}<td class="{{ 'diff' if cell.differs else '' }}">{{ cell.text }}</td>{% endfor %}</tr>{% endfor %}
</table><p class="note">Cells show dtctl's figure, then the thesis's in brackets where the case records one (<code>published</code>); highlighted where they differ by more than 10 % (or outside a check's tolerance).</p>
{% for name, svg in run_figures %}<h3>{{ name }}</h3><div class="figure">{{ svg|safe }}</div>{% endfor %}{% endif %}

<h2>How this report was made</h2>
<table>{% for k, v in provenance.items() %}<tr><th>{{ k }}</th><td><code>{{ v }}</code></td></tr>{% endfor %}</table>
</body></html>
"""
)

INDEX_TEMPLATE = _ENVIRONMENT.from_string(
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>dtctl reports</title><style>{{ style|safe }}</style></head>
<body><h1>dtctl reports</h1><table><tr><th>case</th><th>verdict</th></tr>
{% for name, verdict in rows %}<tr><td><a href="{{ name }}.html">{{ name }}</a></td><td>{{ verdict }}</td></tr>{% endfor %}
</table></body></html>
"""
)

MAX_TYPESET_CHARS = 400
"""LaTeX longer than this is not typeset (the case-file text column still shows it)."""

RUN_COLUMNS = ("max_error", "steady_state_error", "max_input", "estimation_error")
"""The metric columns of the runs table, in order."""


def _math_svg(latex: str) -> str:
    """Typeset a LaTeX fragment with matplotlib's mathtext ('' when mathtext cannot)."""
    if len(latex) > MAX_TYPESET_CHARS:
        return ""
    import matplotlib.pyplot as plt

    try:
        figure = plt.figure(figsize=(0.01, 0.01))
        figure.text(0, 0, f"${latex}$", fontsize=11)
        buffer = io.StringIO()
        figure.savefig(buffer, format="svg", bbox_inches="tight", pad_inches=0.02)
        text = buffer.getvalue()
        return text[text.index("<svg"):]
    except Exception:  # noqa: BLE001 - mathtext rejects some sympy LaTeX; the text column still shows it
        return ""
    finally:
        plt.close("all")


def verdict(data) -> str:
    """The one-line verdict of a case: relative degree, minimum phase, stable runs, published checks."""
    a = data.analysis
    parts = [f"relative degree {a['relative_degree'] if a['relative_degree'] is not None else 'undefined'}"]
    mp = a["zero_dynamics"]["minimum_phase"]
    parts.append("no internal dynamics" if mp is None else ("minimum phase" if mp else "NOT minimum phase"))
    if data.runs:
        stable = sum(1 for r in data.runs.values() if r["stable"])
        parts.append(f"{stable}/{len(data.runs)} runs stable")
    checks = getattr(data, "checks", [])
    if checks:
        evaluated = [c for c in checks if c.holds is not None]
        held = sum(1 for c in evaluated if c.check.expect == "hold" and c.holds)
        expected = sum(1 for c in evaluated if c.check.expect == "hold")
        differ = sum(1 for c in evaluated if c.check.expect == "differ")
        text = f"published checks: {held}/{expected} hold"
        if differ:
            text += f", {differ} expected to differ"
        parts.append(text)
    return "; ".join(parts)


def _names(spec) -> dict:
    """Every declared name as a plain symbol (definitions kept as names, not substituted)."""
    names = [*spec.states, *(spec.inputs or [spec.input]), *spec.parameters, *spec.constants, *spec.design, *spec.definitions, "k", "t"]
    return {name: sympy.Symbol(name) for name in names}


def _typeset(lhs: str, text, names: dict) -> str:
    """The SVG of ``lhs = text`` ('' when the text cannot be parsed or typeset)."""
    from dtctl.case.expr import parse_expression
    from dtctl.errors import ExpressionError

    if isinstance(text, list):  # MIMO (issue 17): a row of the input map, or the list of outputs
        return ""
    try:
        expr = parse_expression(text, names)
    except ExpressionError:
        return ""
    return _math_svg(f"{lhs} = {sympy.latex(expr, mul_symbol='dot')}")


def _equations(data) -> list[dict]:
    """Rows (name, case-file text, typeset SVG) of the model: dynamics or mechanics, definitions, output."""
    spec = data.case.spec
    names = _names(spec)
    latex = {name: sympy.latex(symbol) for name, symbol in names.items()}
    rows = []
    for name, text in spec.definitions.items():
        rows.append({"name": name, "text": str(text), "svg": _typeset(latex[name], text, names)})
    if spec.dynamics is not None:
        for state in spec.states:
            lhs = f"{latex[state]}(k+1)" if spec.kind == "discrete" else rf"\dot{{{latex[state]}}}"
            rows.append({"name": f"{state}{'(k+1)' if spec.kind == 'discrete' else ' (time derivative)'}", "text": str(spec.dynamics[state]),
                         "svg": _typeset(lhs, spec.dynamics[state], names)})
    else:
        mech = spec.mechanics
        for i, row in enumerate(mech.mass):
            for j, entry in enumerate(row):
                rows.append({"name": f"M[{i + 1},{j + 1}]", "text": str(entry), "svg": _typeset(f"M_{{{i + 1}{j + 1}}}", entry, names)})
        for i, entry in enumerate(mech.forces):
            rows.append({"name": f"F[{i + 1}]", "text": str(entry), "svg": _typeset(f"F_{{{i + 1}}}", entry, names)})
        for i, entry in enumerate(mech.input_map):
            rows.append({"name": f"G[{i + 1}]", "text": str(entry), "svg": _typeset(f"G_{{{i + 1}}}", entry, names)})
        accelerations = ", ".join(mech.velocities)
        rows.append({"name": "M(x) qdd + F(x) = G u", "text": f"positions {', '.join(mech.positions)}, velocities {accelerations}",
                     "svg": _math_svg(r"M(x)\,\ddot{q} + F(x) = G\,u")})
    rows.append({"name": "y", "text": str(spec.output), "svg": _typeset("y", spec.output, names)})
    for name, text in spec.outputs.items():
        rows.append({"name": name, "text": str(text), "svg": _typeset(latex.get(name, name), text, names) if name not in names else ""})
    return rows


def _cell(value, published, differs=None):
    text = "-" if value is None else (f"{value:.4g}" if isinstance(value, float) else str(value))
    if published is not None:
        text += f" [{format_value(published) if not isinstance(published, str) else published}]"
        if differs is None and isinstance(published, (int, float)) and not isinstance(published, bool) and isinstance(value, float):
            differs = abs(value - published) > 0.1 * max(abs(published), 1e-12)
    return {"text": text, "differs": bool(differs)}


def _check_rows(data) -> list[dict]:
    rows = []
    for index, outcome in enumerate(data.checks):
        check = outcome.check
        status = outcome.status
        rows.append({
            "index": index,
            "label": check.label,
            "value": format_value(outcome.value) if outcome.holds is not None else "-",
            "published": format_value(check.published),
            "tolerance": check.tolerance_text,
            "difference": "-" if outcome.difference is None else f"{outcome.difference:+.3g}",
            "expect": check.expect,
            "status": status + (f" ({outcome.reason})" if outcome.reason else ""),
            "status_class": "bad" if outcome.failed else ("good" if outcome.holds else ""),
            "row_class": "diff" if outcome.holds is False else "",
            "note": check.note,
        })
    return rows


def _scenario_checks(data) -> dict:
    """(scenario, metric) -> CheckOutcome of the scenario checks (for the runs table)."""
    return {(o.check.scenario, o.check.metric): o for o in data.checks if o.check.scenario is not None}


def _run_rows(data, published, output_names) -> list[dict]:
    by_metric = _scenario_checks(data)
    rows = []
    for name, run in data.runs.items():
        pub = published.get(name, {}) if isinstance(published.get(name), dict) else {}
        cells = []
        for key in (*RUN_COLUMNS, *(f"outputs.{o}.max_error" for o in output_names)):
            value = run["outputs"].get(key.split(".")[1], {}).get("max_error") if key.startswith("outputs.") else run[key]
            outcome = by_metric.get((name, key))
            if outcome is not None:
                cells.append(_cell(value, outcome.check.published, outcome.holds is False))
            else:
                cells.append(_cell(value, pub.get(key)))
        stable_check = by_metric.get((name, "stable"))
        stable_text = "yes" if run["stable"] else f"no (k = {run['unstable_at']})"
        if stable_check is not None:
            stable_text += f" [{'stable' if stable_check.check.published else 'unstable'}]"
        elif "stable" in pub:
            stable_text += f" [{'stable' if pub['stable'] else 'unstable'}]"
        rows.append({"name": name, "controller": run["controller"], "plant": run["plant"], "stable": run["stable"],
                     "stable_text": stable_text, "stable_differs": stable_check is not None and stable_check.holds is False,
                     "zero_ok": run["zero_dynamics_stable"], "cells": cells})
    return rows


def _region_svg(data, published) -> str:
    r = data.region
    if r is None:
        return ""
    if r["kind"] != "plane":
        return figures.interval_figure(r["name"], r["interval"], r["default"])
    bounds = []
    pub = published.get("bounds", {}) if isinstance(published.get("bounds"), dict) else {}
    for key, value in pub.items():
        symbol, _, end = key.rpartition("_")
        if end == "upper" and symbol == r["y_name"]:
            bounds.append(("y", value, f"thesis {symbol} < {value}"))
        elif end == "upper" and symbol == r["x_name"]:
            bounds.append(("x", value, f"thesis {symbol} < {value}"))
    return figures.region_figure(r["x_name"], r["x_grid"], r["y_name"], r["y_grid"], r["stable"], bounds, r["design"])


def _attraction_parts(data) -> dict:
    att = data.analysis.get("attraction")
    if not att:
        return {"attraction": None, "attraction_svg": "", "attraction_extent": [], "attraction_validation": "", "attraction_title": ""}
    validation = att.get("validation") or {}
    text = ""
    if "inside" in validation:
        ratio = validation["basin_ratio"]
        box = " x ".join(f"[{lo:.3g}, {hi:.3g}]" for lo, hi in validation["box"])
        text = (f"{validation['inside']} starts sampled in the set, {validation['inside_diverged']} did not converge; "
                f"{validation['grid_points']} starts over the box {box}: {validation['grid_converged']} converged, "
                f"{validation['grid_certified']} certified (basin ratio {'-' if ratio is None else f'{ratio:.3g}'}; {validation['steps']} steps)")
    svg = ""
    if att["certified"] and not att["unbounded"]:
        basin = getattr(data.attraction, "basin", None) if data.attraction is not None else None
        svg = figures.attraction_figure(att, basin)
    title = {"zero-dynamics": "zero dynamics", "tracking": "tracking-error loop with frozen estimates"}.get(att.get("map"), "map")
    return {"attraction": att, "attraction_svg": svg, "attraction_extent": list(zip(att.get("coordinates") or [], att.get("extent") or [])),
            "attraction_validation": text, "attraction_title": title}


def render_case(data) -> str:
    """The HTML text of one case report.

    Parameters
    ----------
    data : ReportData
        From :func:`dtctl.report.collect.collect`.

    Returns
    -------
    str
    """
    a = data.analysis
    spec = data.case.spec
    published = spec.published or {}
    output_names = sorted({n for r in data.runs.values() for n in r["outputs"]})
    eigen_svg = ""
    eigen_text = ""
    if a["zero_dynamics"]["eigenvalues"]:
        eigen_svg = figures.eigenvalue_figure(a["zero_dynamics"]["eigenvalues"])
        eigen_text = ", ".join(f"{re:.5g}{im:+.5g}j" if im else f"{re:.5g}" for re, im in a["zero_dynamics"]["eigenvalues"])
    zero_map = list(zip(a["zero_dynamics"]["map"]["eta"], a["zero_dynamics"]["map"]["next"])) if a["zero_dynamics"].get("map") else []
    drawn = getattr(data, "run_figures", {}) or {}
    run_figures = [(name, drawn.get(name) or figures.scenario_figure(table, f"{data.case.name}: {name}", time_unit(data.case)))
                   for name, table in data.signals.items()]
    parameters = [{"name": n, "value": p.value, "unknown": p.unknown, "bounds": list(p.bounds) if p.bounds else None} for n, p in spec.parameters.items()]
    constants = list(spec.constants.items()) + [(f"{k} (design)", v) for k, v in spec.design.items()]
    jury_rows = list(zip(a["jury"]["labels"], a["jury"]["conditions"])) if a.get("jury") else []
    regressor_rows = list(zip(a["regressor"]["observation"], a["regressor"]["matrix"])) if a.get("regressor") else []
    return CASE_TEMPLATE.render(
        style=STYLE, name=data.case.name, title=spec.title, verdict=verdict(data), kind=spec.kind,
        discretization=spec.discretization.method if spec.discretization else None, states=spec.states, input=spec.input,
        output=spec.output, equations=_equations(data), parameters=parameters, constants=constants, a=a,
        eigen_svg=eigen_svg, eigen_text=eigen_text, zero_map=zero_map, region_svg=_region_svg(data, published),
        jury_rows=jury_rows, regressor_rows=regressor_rows, checks=_check_rows(data),
        runs=data.runs, run_rows=_run_rows(data, published, output_names), output_names=output_names,
        run_figures=run_figures, provenance=data.provenance, **_attraction_parts(data),
    )


def write_reports(datas, out: Path) -> list[Path]:
    """Write one HTML file per case and ``index.html`` into ``out``; return the paths written.

    Parameters
    ----------
    datas : sequence of ReportData
    out : Path
        The folder (created when missing); every file is written atomically.

    Returns
    -------
    list of Path
    """
    out = Path(out)
    paths = []
    for data in datas:
        path = out / f"{data.case.name}.html"
        atomic_write_text(path, render_case(data))
        paths.append(path)
    index = out / "index.html"
    atomic_write_text(index, INDEX_TEMPLATE.render(style=STYLE, rows=[(d.case.name, verdict(d)) for d in datas]))
    return [*paths, index]
