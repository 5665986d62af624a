"""The self-contained HTML page of a sweep (``DIR/sweep.html``): inline SVG and styles, no script, no request."""

from __future__ import annotations

import jinja2
import numpy as np

from dtctl import __version__
from dtctl.sweep.figures import CATEGORY_LABELS, analytic_column, categories

_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; style-src 'unsafe-inline'; img-src data:">
<title>{{ title }}</title>
<style>
body { font-family: sans-serif; font-size: 14px; margin: 1.5em auto; max-width: 1150px; color: #222; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; }
td, th { border: 1px solid #bbb; padding: 2px 8px; text-align: right; }
th { background: #eee; } td.l, th.l { text-align: left; }
.notes { white-space: pre-wrap; background: #f6f6f6; padding: 0.6em; border-left: 3px solid #999; }
.figure svg { max-width: 100%; height: auto; }
</style></head><body>
<h1>{{ title }}</h1>
<table>
<tr><th class="l">case</th><td class="l">{{ d.case }} ({{ d.case_file }}, sha256 {{ d.case_sha256[:12] }})</td></tr>
<tr><th class="l">scenario</th><td class="l">{{ d.scenario }}{% if d.plant %} (plant: {{ d.plant }}){% endif %}</td></tr>
<tr><th class="l">horizon</th><td class="l">{{ horizon }}</td></tr>
<tr><th class="l">grid</th><td class="l">{% for a in d.axes %}{{ a['name'] }}: {{ a['values']|length }} values in [{{ '%g'|format(a['values']|min) }}, {{ '%g'|format(a['values']|max) }}]{% if not loop.last %}; {% endif %}{% endfor %}</td></tr>
<tr><th class="l">cells</th><td class="l">{{ done }} of {{ total }}{% if not complete %} (incomplete: run again with --resume){% endif %}</td></tr>
<tr><th class="l">made by</th><td class="l">dtctl {{ version }}{% if command %}: <code>{{ command }}</code>{% endif %}</td></tr>
</table>
{% if notes %}<div class="notes">{{ notes }}</div>{% endif %}
<h2>Outcome of the cells</h2>
<table><tr><th class="l">category</th><th>cells</th></tr>
{% for label, count in counts %}<tr><td class="l">{{ label }}</td><td>{{ count }}</td></tr>{% endfor %}
</table>
<div class="figure">{{ figure|safe }}</div>
{% if boundary %}<h2>Frontiers refined by bisection</h2>
{% for axis, kinds in boundary.axes.items() %}{% for kind, result in kinds.items() %}
<h3>{{ kind }} ({{ result.column }}) along {{ axis }}, tolerance {{ '%g'|format(result.tolerance) }}: {{ result.points|length }} frontier point(s), {{ result.evaluations }} extra cells</h3>
{% if result.points %}<table><tr>{% for name in result.points[0].at %}<th>{{ name }}</th>{% endfor %}<th>{{ axis }} lower</th><th>{{ axis }} upper</th><th>estimate</th><th class="l">below the frontier</th></tr>
{% for p in result.points %}<tr>{% for v in p.at.values() %}<td>{{ '%.6g'|format(v) }}</td>{% endfor %}<td>{{ '%.8g'|format(p.lower) }}</td><td>{{ '%.8g'|format(p.upper) }}</td><td>{{ '%.8g'|format(p.estimate) }}</td><td class="l">{{ 'stable' if p.stable_below else 'unstable' }}</td></tr>
{% endfor %}</table>{% endif %}
{% endfor %}{% endfor %}{% endif %}
</body></html>
"""


def render_page(definition: dict, table: dict, figure_svg: str, *, boundary=None, title: str = "", notes: str = "", complete: bool = True, command: str = "") -> str:
    """The HTML text of ``sweep.html``.

    Parameters
    ----------
    definition : dict
        ``SweepPlan.definition()``.
    table : dict
        The sweep table's columns.
    figure_svg : str
        The inline ``<svg>`` of :func:`dtctl.sweep.figures.sweep_figure`.
    boundary : dict, optional
        The content of ``boundary.json``.
    title, notes, command : str
    complete : bool

    Returns
    -------
    str
    """
    environment = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    found = categories(table["stable"], table[analytic_column(table)]) if len(table["cell"]) else np.zeros(0, dtype=int)
    counts = [(label, int(np.sum(found == i))) for i, label in enumerate(CATEGORY_LABELS)]
    total = 1
    for axis in definition["axes"]:
        total *= len(axis["values"])
    if definition.get("steps") is not None:
        horizon = f"{definition['steps']} samples"
    elif definition.get("duration") is not None:
        horizon = f"{definition['duration']:g} s (round(duration / T) samples per cell)"
    else:
        horizon = "the scenario's steps"
    return environment.from_string(_TEMPLATE).render(
        title=title or f"Sweep of {definition['case']} / {definition['scenario']}",
        d=definition,
        horizon=horizon,
        done=len(table["cell"]),
        total=total,
        complete=complete,
        version=__version__,
        command=command,
        notes=notes,
        counts=counts,
        figure=figure_svg,
        boundary=boundary,
    )
