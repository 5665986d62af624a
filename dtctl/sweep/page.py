"""The self-contained HTML page of a sweep (``DIR/sweep.html``): inline SVG and styles, no script, no request."""

from __future__ import annotations

import numpy as np

from dtctl import __version__
from dtctl.sweep.figures import CATEGORY_LABELS, analytic_column, categories

# The page template is dtctl/templates/html/sweep.html.j2 (interop: one jinja environment for every page).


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
    from dtctl.templates import environment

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
    return environment().get_template("sweep.html.j2").render(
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
