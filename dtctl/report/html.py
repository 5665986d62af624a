"""Render a case report and the index as self-contained HTML (inline SVG and CSS, no network)."""

from __future__ import annotations

import html
import io
from pathlib import Path

import jinja2

from dtctl.report import figures
from dtctl.sim.output import atomic_write_text

STYLE = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#f4f4f4}code,.expr{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.85em;word-break:break-all}
.bad{color:#b00;font-weight:bold}.good{color:#070}.diff{background:#fff3cd}.figure{margin:.8em 0}.figure svg{max-width:100%;height:auto}
.verdict{font-size:1.05em;background:#f7f7f7;padding:.5em .8em;border-left:4px solid #888}
"""

CASE_TEMPLATE = jinja2.Template(
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{ name }} - dtctl report</title><style>{{ style }}</style></head>
<body>
<p><a href="index.html">all cases</a></p>
<h1>{{ name }}</h1><p>{{ title }}</p>
<p class="verdict">{{ verdict }}</p>

<h2>Model</h2>
<p>kind: <b>{{ kind }}</b>{% if discretization %}, discretized with <b>{{ discretization }}</b>{% endif %};
states {{ states|join(', ') }}; input {{ input }}; output <code>{{ output }}</code></p>
<table><tr><th>state</th><th>{{ 'next value' if kind == 'discrete' else 'time derivative / mechanics' }}</th><th>typeset</th></tr>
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
<div class="figure">{{ eigen_svg|safe }}</div>{% endif %}
{% if a.jury %}<h3>Jury conditions (each &gt; 0; free: {{ a.jury.free|join(', ') }})</h3>
<table>{% for label, c in jury_rows %}<tr><th>{{ label }}</th><td class="expr">{{ c|truncate(600) }}</td></tr>{% endfor %}</table>
<table><tr><th>symbol</th><th>lower</th><th>upper</th></tr>{% for n, i in a.stability_region.items() %}<tr><td>{{ n }}</td><td>{{ i.lower }}</td><td>{{ i.upper }}</td></tr>{% endfor %}</table>
{% endif %}
{% if region_svg %}<div class="figure">{{ region_svg|safe }}</div>{% endif %}
{% if a.lyapunov %}<h3>Tracking-error design and Lyapunov quantities (eqs 2.18, 2.25)</h3>
<table><tr><th>poles</th><td>{{ a.tracking.poles }}</td></tr><tr><th>alpha</th><td>{{ a.tracking.alpha }}</td></tr>
<tr><th>Lambda</th><td>{{ a.lyapunov.Lambda }}</td></tr><tr><th>residual</th><td>{{ '%.2e'|format(a.lyapunov.residual) }}</td></tr>
<tr><th>K^2, c^2</th><td>{{ '%.6g'|format(a.lyapunov.K2) }}, {{ '%.6g'|format(a.lyapunov.c2) }}</td></tr>
<tr><th>||A^k|| &le; a1 a2^k</th><td>a1 = {{ '%.6g'|format(a.lyapunov.alpha1) }}, a2 = {{ '%.6g'|format(a.lyapunov.alpha2) }}</td></tr></table>{% endif %}
{% if a.regressor %}<h3>Regressor Y(k+1) = Psi(k)' theta, theta = ({{ a.regressor.theta|join(', ') }})</h3>
<table><tr><th>Y(k+1)</th><th>Psi(k)'</th></tr>{% for obs, row in regressor_rows %}<tr><td class="expr">{{ obs|truncate(500) }}</td><td class="expr">{{ row|join(' ; ')|truncate(500) }}</td></tr>{% endfor %}</table>{% endif %}

{% if runs %}<h2>Closed-loop runs</h2>
<table><tr><th>scenario</th><th>controller</th><th>plant</th><th>stable</th><th>zero dynamics</th><th>max |e|</th><th>steady |e|</th><th>max |u|</th><th>|theta_hat - theta|</th>{% for o in output_names %}<th>max |e_{{ o }}|</th>{% endfor %}</tr>
{% for r in run_rows %}<tr><td>{{ r.name }}</td><td>{{ r.controller }}</td><td>{{ r.plant }}</td><td class="{{ 'good' if r.stable else 'bad' }}">{{ 'yes' if r.stable else 'no (k = ' ~ r.unstable_at ~ ')' }}</td>
<td class="{{ 'good' if r.zero_ok else 'bad' }}">{{ 'stable' if r.zero_ok else 'unstable' }}</td>
{% for cell in r.cells %}<td class="{{ 'diff' if cell.differs else '' }}">{{ cell.text }}</td>{% endfor %}</tr>{% endfor %}
</table><p>Cells show dtctl's figure, then the thesis's in brackets where the case records one (<code>published</code>); highlighted where they differ by more than 10 %.</p>
{% for name, svg in run_figures %}<h3>{{ name }}</h3><div class="figure">{{ svg|safe }}</div>{% endfor %}{% endif %}

<h2>How this report was made</h2>
<table>{% for k, v in provenance.items() %}<tr><th>{{ k }}</th><td><code>{{ v }}</code></td></tr>{% endfor %}</table>
</body></html>
"""
)

INDEX_TEMPLATE = jinja2.Template(
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>dtctl reports</title><style>{{ style }}</style></head>
<body><h1>dtctl reports</h1><table><tr><th>case</th><th>verdict</th></tr>
{% for name, verdict in rows %}<tr><td><a href="{{ name }}.html">{{ name }}</a></td><td>{{ verdict }}</td></tr>{% endfor %}
</table></body></html>
"""
)


def _math_svg(latex: str) -> str:
    """Typeset a LaTeX fragment with matplotlib's mathtext ('' when mathtext cannot)."""
    if len(latex) > 400:
        return ""
    try:
        import matplotlib.pyplot as plt

        figure = plt.figure(figsize=(0.01, 0.01))
        figure.text(0, 0, f"${latex}$", fontsize=11)
        buffer = io.StringIO()
        figure.savefig(buffer, format="svg", bbox_inches="tight", pad_inches=0.02)
        plt.close(figure)
        text = buffer.getvalue()
        return text[text.index("<svg"):]
    except Exception:  # noqa: BLE001 - mathtext rejects some sympy LaTeX; the text column still shows it
        import matplotlib.pyplot as plt

        plt.close("all")
        return ""


def verdict(data) -> str:
    """The one-line verdict of a case: relative degree, minimum phase, stable runs."""
    a = data.analysis
    parts = [f"relative degree {a['relative_degree'] if a['relative_degree'] is not None else 'undefined'}"]
    mp = a["zero_dynamics"]["minimum_phase"]
    parts.append("no internal dynamics" if mp is None else ("minimum phase" if mp else "NOT minimum phase"))
    if data.runs:
        stable = sum(1 for r in data.runs.values() if r["stable"])
        parts.append(f"{stable}/{len(data.runs)} runs stable")
    return "; ".join(parts)


def _equations(data):
    import sympy

    model = data.case.model
    spec = data.case.spec
    rows = []
    if spec.dynamics is not None:
        for x, expr in zip(model.states, (model.continuous_rhs if model.continuous_rhs is not None else model.f)):
            rows.append({"name": x.name, "text": str(spec.dynamics[x.name]), "svg": _math_svg(sympy.latex(expr))})
    else:
        mech = spec.mechanics
        rows.append({"name": "M(x)", "text": str(mech.mass), "svg": ""})
        rows.append({"name": "F(x)", "text": str(mech.forces), "svg": ""})
        rows.append({"name": "G", "text": str(mech.input_map), "svg": ""})
        for name, text in spec.definitions.items():
            rows.append({"name": name, "text": str(text), "svg": ""})
    return rows


def _cell(value, published):
    text = "-" if value is None else (f"{value:.4g}" if isinstance(value, float) else str(value))
    differs = False
    if published is not None:
        text += f" [{published}]"
        if isinstance(published, (int, float)) and isinstance(value, float):
            differs = abs(value - published) > 0.1 * max(abs(published), 1e-12)
    return {"text": text, "differs": differs}


def render_case(data) -> str:
    """The HTML text of one case report."""
    a = data.analysis
    spec = data.case.spec
    published = spec.published or {}
    output_names = sorted({n for r in data.runs.values() for n in r["outputs"]})
    run_rows = []
    for name, run in data.runs.items():
        pub = published.get(name, {}) if isinstance(published.get(name), dict) else {}
        cells = [_cell(run[key], pub.get(key)) for key in ("max_error", "steady_state_error", "max_input", "estimation_error")]
        cells += [_cell(run["outputs"].get(o, {}).get("max_error"), None) for o in output_names]
        run_rows.append({"name": name, "controller": run["controller"], "plant": run["plant"], "stable": run["stable"],
                         "unstable_at": run["unstable_at"], "zero_ok": run["zero_dynamics_stable"], "cells": cells})
    eigen_svg = ""
    eigen_text = ""
    if a["zero_dynamics"]["eigenvalues"]:
        eigen_svg = figures.eigenvalue_figure(a["zero_dynamics"]["eigenvalues"])
        eigen_text = ", ".join(f"{re:.5g}{im:+.5g}j" if im else f"{re:.5g}" for re, im in a["zero_dynamics"]["eigenvalues"])
    region_svg = ""
    if data.region is not None:
        r = data.region
        if r["kind"] == "plane":
            bounds = []
            pub = published.get("bounds", {}) if isinstance(published.get("bounds"), dict) else {}
            if "T_upper" in pub and r["y_name"] == "T":
                bounds.append(("y", pub["T_upper"], f"thesis T < {pub['T_upper']}"))
            if "beta1_upper" in pub and r["x_name"] == "beta1":
                bounds.append(("x", pub["beta1_upper"], f"thesis beta1 < {pub['beta1_upper']}"))
            region_svg = figures.region_figure(r["x_name"], r["x_grid"], r["y_name"], r["y_grid"], r["stable"], bounds, r["design"])
        else:
            region_svg = figures.interval_figure(r["name"], r["interval"], r["default"])
    run_figures = [(name, figures.scenario_figure(table, f"{data.case.name}: {name}")) for name, table in data.signals.items()]
    parameters = [{"name": n, "value": p.value, "unknown": p.unknown, "bounds": list(p.bounds) if p.bounds else None} for n, p in spec.parameters.items()]
    constants = list(spec.constants.items()) + [(f"{k} (design)", v) for k, v in spec.design.items()]
    jury_rows = list(zip(a["jury"]["labels"], a["jury"]["conditions"])) if a.get("jury") else []
    regressor_rows = list(zip(a["regressor"]["observation"], a["regressor"]["matrix"])) if a.get("regressor") else []
    return CASE_TEMPLATE.render(
        style=STYLE, name=data.case.name, title=html.escape(spec.title), verdict=verdict(data), kind=spec.kind,
        discretization=spec.discretization.method if spec.discretization else None, states=spec.states, input=spec.input,
        output=spec.output, equations=_equations(data), parameters=parameters, constants=constants, a=a,
        eigen_svg=eigen_svg, eigen_text=eigen_text, region_svg=region_svg, jury_rows=jury_rows, regressor_rows=regressor_rows,
        runs=data.runs, run_rows=run_rows, output_names=output_names, run_figures=run_figures, provenance=data.provenance,
    )


def write_reports(datas, out: Path) -> list[Path]:
    """Write one HTML file per case and ``index.html`` into ``out``; return the paths written."""
    out = Path(out)
    paths = []
    for data in datas:
        path = out / f"{data.case.name}.html"
        atomic_write_text(path, render_case(data))
        paths.append(path)
    index = out / "index.html"
    atomic_write_text(index, INDEX_TEMPLATE.render(style=STYLE, rows=[(d.case.name, verdict(d)) for d in datas]))
    return [*paths, index]
