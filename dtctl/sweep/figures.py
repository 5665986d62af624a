"""Figures of a sweep as SVG text (matplotlib, no pyplot state, no network).

The functions take plain data - the table columns, the axes, the content of
``boundary.json`` - so that the HTML report can draw them from stored
results.  Each cell is shown with both verdicts, so that "did not diverge
within the horizon" and "is stable" are told apart.  The analytic verdict is
the whole closed loop linearized at rest (``loop_stable``,
:mod:`dtctl.numeric.loop`), not the zero dynamics alone:

* stable run, loop at rest stable: stable;
* stable run, loop at rest unstable: the horizon was too short to see it;
* diverged, loop at rest stable: a large-signal instability;
* diverged, loop at rest unstable.

Over the map: the analytic frontier (the contour where the loop's spectral
radius crosses 1), the zero-dynamics contour (Jury) when it is drawn apart,
the bisection-refined frontier points, and any published bounds (``marks``).
Tables written before the loop verdict existed (no ``loop_stable`` column)
are drawn with the zero-dynamics verdict, as then.
"""

from __future__ import annotations

import io
import itertools

import matplotlib
import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

CATEGORY_LABELS = (
    "stable; loop at rest stable",
    "stable within horizon; loop at rest UNSTABLE",
    "diverged; loop at rest stable (large signal)",
    "diverged; loop at rest unstable",
)
CATEGORY_COLORS = ("#4daf4a", "#ffd92f", "#984ea3", "#e41a1c")
MISSING_COLOR = "#ffffff"
MAX_SLICES = 6
"""Largest number of slices drawn for a sweep with more than two axes."""

_STYLE = {"svg.fonttype": "none", "svg.hashsalt": "dtctl-sweep", "font.size": 8, "axes.grid": False}


def to_svg(figure: Figure) -> str:
    """Serialize a figure to an ``<svg>`` element (no XML prolog, no date: reproducible)."""
    buffer = io.StringIO()
    with matplotlib.rc_context(_STYLE):
        figure.savefig(buffer, format="svg", bbox_inches="tight", metadata={"Date": None})
    text = buffer.getvalue()
    return text[text.index("<svg"):]


def analytic_column(table) -> str:
    """The table's analytic verdict column: ``loop_stable``, or ``zero_dynamics_stable`` in older tables.

    Parameters
    ----------
    table : dict
        Sweep table columns.

    Returns
    -------
    str
    """
    return "loop_stable" if "loop_stable" in table else "zero_dynamics_stable"


def analytic_radius_column(table) -> str:
    """The radius behind :func:`analytic_column`: ``loop_radius`` or ``zero_dynamics_radius``.

    Parameters
    ----------
    table : dict

    Returns
    -------
    str
    """
    return "loop_radius" if "loop_radius" in table else "zero_dynamics_radius"


def categories(stable, loop_stable) -> np.ndarray:
    """Cell category 0..3 (index into :data:`CATEGORY_LABELS`).

    Parameters
    ----------
    stable : ndarray of bool, shape (N,)
        The simulated verdict.
    loop_stable : ndarray of bool, shape (N,)
        The analytic verdict (the loop at rest; :func:`analytic_column`).
    """
    stable = np.asarray(stable, dtype=bool)
    analytic = np.asarray(loop_stable, dtype=bool)
    return np.where(stable, np.where(analytic, 0, 1), np.where(analytic, 2, 3)).astype(int)


def _edges(values: np.ndarray) -> np.ndarray:
    if len(values) == 1:
        half = 0.5 * max(abs(values[0]), 1.0) * 0.1
        return np.array([values[0] - half, values[0] + half])
    middle = 0.5 * (values[1:] + values[:-1])
    return np.concatenate([[2 * values[0] - middle[0]], middle, [2 * values[-1] - middle[-1]]])


def _gridded(table, axes, column, fixed, fill=np.nan):
    """Column ``column`` on the (axis 0, axis 1) grid of the slice ``fixed`` (other axes' indices): (Y, X)."""
    shape = tuple(len(v) for _, v in axes)
    grid = np.full(shape, fill, dtype=float)
    cells = np.asarray(table["cell"], dtype=np.int64)
    index = np.unravel_index(cells, shape)
    grid[index] = np.asarray(table[column], dtype=float)
    grid = grid[(slice(None), slice(None), *fixed)]
    return grid.T  # rows: axis 1 (y), columns: axis 0 (x)


def _overlay(axis, xs, ys, radius, boundary, names, slice_at, marks, zero_radius=None):
    handles = []
    contours = [(radius, "black", "--", "loop at rest: spectral radius = 1")]
    if zero_radius is not None:
        contours.append((zero_radius, "0.35", "-.", "Jury: zero-dynamics radius = 1"))
    for grid, color, dash, label in contours:
        if grid is None or len(xs) < 2 or len(ys) < 2:
            continue
        # an infinite radius (non-finite Jacobian) is unstable: any value above 1 draws the same contour
        levels = np.ma.masked_invalid(np.where(np.isposinf(grid), 10.0, grid))
        if levels.count() > 3 and levels.min() < 1.0 < levels.max():
            axis.contour(xs, ys, levels, levels=[1.0], colors=color, linewidths=1.3, linestyles=dash)
            handles.append(Line2D([], [], color=color, ls=dash, lw=1.3, label=label))
    x_name, y_name = names
    for along, per_kind in ((boundary or {}).get("axes") or {}).items():
        for kind, result in per_kind.items():
            style = _frontier_style(kind, along == y_name)
            px, py = [], []
            for point in result.get("points", []):
                at = point["at"]
                if any(name in slice_at and not np.isclose(at.get(name, np.nan), value) for name, value in slice_at.items()):
                    continue
                if along == x_name:
                    px.append(point["estimate"])
                    py.append(at.get(y_name, 0.0))
                elif along == y_name:
                    px.append(at.get(x_name, 0.0))
                    py.append(point["estimate"])
            if px:
                axis.plot(px, py, **style, zorder=5)
                label = f"{kind} frontier (bisection, along {along})"
                if label not in [h.get_label() for h in handles]:
                    handles.append(Line2D([], [], **style, label=label))
    for i, mark in enumerate(marks or ()):
        color, dash = _mark_style(i)
        if mark["axis"] == x_name:
            axis.axvline(mark["value"], color=color, lw=1.2, ls=dash)
        elif mark["axis"] == y_name:
            axis.axhline(mark["value"], color=color, lw=1.2, ls=dash)
        else:
            continue
        handles.append(Line2D([], [], color=color, lw=1.2, ls=dash, label=mark.get("label") or f"{mark['axis']} = {mark['value']}"))
    return handles


MARK_COLORS = ("tab:blue", "tab:orange", "tab:cyan", "tab:pink", "tab:brown", "tab:olive")


def _mark_style(index: int) -> tuple:
    """Colour and dash pattern of the published bound number ``index``."""
    return MARK_COLORS[index % len(MARK_COLORS)], (":", "-.", "--")[index // len(MARK_COLORS) % 3]


def _frontier_style(kind: str, along_y: bool) -> dict:
    """Marker of a refined frontier point: circles/squares (simulated), plus/cross (analytic)."""
    if kind == "simulated":
        return {"marker": "s" if along_y else "o", "mfc": "white", "mec": "black", "ms": 4, "ls": "none"}
    if kind == "zero-dynamics":
        return {"marker": "1" if along_y else "2", "color": "0.35", "ms": 6, "ls": "none"}
    return {"marker": "x" if along_y else "+", "color": "black", "ms": 6, "ls": "none"}


def _map_panels(figure, row, rows, table, axes, metric, boundary, marks, fixed, slice_at):
    (x_name, x_values), (y_name, y_values) = axes[0], axes[1]
    xs, ys = np.asarray(x_values, dtype=float), np.asarray(y_values, dtype=float)
    x_order, y_order = np.argsort(xs), np.argsort(ys)
    pick = lambda grid: grid[np.ix_(y_order, x_order)]
    xs, ys = xs[x_order], ys[y_order]
    stable = pick(_gridded(table, axes, "stable", fixed))
    analytic = pick(_gridded(table, axes, analytic_column(table), fixed))
    radius = pick(_gridded(table, axes, analytic_radius_column(table), fixed))
    zero_radius = pick(_gridded(table, axes, "zero_dynamics_radius", fixed)) if "loop_radius" in table else None
    if zero_radius is not None and np.array_equal(np.nan_to_num(zero_radius < 1.0), np.nan_to_num(analytic > 0.5)):
        zero_radius = None  # the same frontier: drawn once
    values = pick(_gridded(table, axes, metric, fixed))
    known = np.isfinite(stable) & np.isfinite(analytic)
    category = np.where(known, np.where(stable > 0.5, np.where(analytic > 0.5, 0, 1), np.where(analytic > 0.5, 2, 3)), -1)
    x_edges, y_edges = _edges(xs), _edges(ys)
    suffix = "" if not slice_at else " (" + ", ".join(f"{k} = {v:g}" for k, v in slice_at.items()) + ")"

    left = figure.add_subplot(rows, 2, 2 * row + 1)
    cmap = ListedColormap([MISSING_COLOR, *CATEGORY_COLORS])
    left.pcolormesh(x_edges, y_edges, category, cmap=cmap, norm=BoundaryNorm([-1.5, -0.5, 0.5, 1.5, 2.5, 3.5], cmap.N), shading="flat")
    handles = _overlay(left, xs, ys, radius, boundary, (x_name, y_name), slice_at, marks, zero_radius)
    for panel in (left,):
        panel.xaxis.set_major_locator(MaxNLocator(6))
    left.set_xlabel(x_name)
    left.set_ylabel(y_name)
    left.set_title("simulated run and analytic verdict" + suffix)
    present = sorted({int(c) for c in category.ravel() if c >= 0})
    patches = [Patch(color=CATEGORY_COLORS[c], label=CATEGORY_LABELS[c]) for c in present]
    left.legend(handles=patches + handles, fontsize=6, loc="upper left", bbox_to_anchor=(0.0, -0.14), ncol=1, frameon=False)

    right = figure.add_subplot(rows, 2, 2 * row + 2)
    positive = np.where(np.isfinite(values) & (values > 0), values, np.nan)
    right.set_facecolor("0.75")  # diverged cells (no metric) show the background
    if np.isfinite(positive).any():
        mesh = right.pcolormesh(x_edges, y_edges, np.log10(positive), cmap="viridis", shading="flat")
        figure.colorbar(mesh, ax=right, label=f"log10 {metric}")
    more = _overlay(right, xs, ys, radius, boundary, (x_name, y_name), slice_at, marks, zero_radius)
    right.xaxis.set_major_locator(MaxNLocator(6))
    right.set_xlabel(x_name)
    right.set_ylabel(y_name)
    right.set_title(f"{metric} (grey: diverged)" + suffix)
    del more


def _profile(figure, table, axes, metric, boundary, marks):
    name, values = axes[0]
    xs = np.asarray(values, dtype=float)
    cells = np.asarray(table["cell"], dtype=np.int64)
    column = lambda key: _scatter(cells, table[key], len(xs))
    stable, radius, metric_values = column("stable"), column(analytic_radius_column(table)), column(metric)
    zero_radius = column("zero_dynamics_radius") if "loop_radius" in table else None
    order = np.argsort(xs)
    xs, stable, radius, metric_values = xs[order], stable[order], radius[order], metric_values[order]
    zero_radius = None if zero_radius is None else zero_radius[order]
    top = figure.add_subplot(2, 1, 1)
    ok = stable > 0.5
    positive = np.where(np.isfinite(metric_values) & (metric_values > 0), metric_values, np.nan)
    top.semilogy(xs[ok], positive[ok], "o-", ms=3, color="tab:green", label="stable run")
    diverged = stable < 0.5
    if diverged.any():
        floor = np.nanmin(positive) if np.isfinite(positive).any() else 1.0
        reached_key = f"{metric}_before_divergence"  # max |e|, max |u| of a diverged cell up to its divergence
        reached = column(reached_key)[order] if reached_key in table else np.full(xs.size, np.nan)
        shown = np.where(np.isfinite(reached) & (reached > 0), reached, floor)
        label = "diverged (value up to the divergence)" if np.isfinite(reached[diverged]).any() else "diverged"
        top.plot(xs[diverged], shown[diverged], "x", color="tab:red", label=label)
    top.set_ylabel(metric)
    bottom = figure.add_subplot(2, 1, 2, sharex=top)
    bottom.plot(xs, radius, "-", color="black", lw=1, label="loop at rest: spectral radius" if zero_radius is not None else "zero-dynamics spectral radius")
    if zero_radius is not None:
        bottom.plot(xs, zero_radius, "-.", color="0.35", lw=1, label="zero-dynamics spectral radius")
    bottom.axhline(1.0, color="black", ls="--", lw=0.8)
    bottom.set_ylabel("radius")
    bottom.set_xlabel(name)
    per_kind = ((boundary or {}).get("axes") or {}).get(name, {})
    for kind, result in per_kind.items():
        for point in result.get("points", []):
            for panel in (top, bottom):
                color, dash = {"simulated": ("tab:red", "-"), "zero-dynamics": ("0.35", "-.")}.get(kind, ("black", ":"))
                panel.axvline(point["estimate"], color=color, ls=dash, lw=1)
    handles = [Line2D([], [], color="tab:red", lw=1, label="simulated frontier (bisection)"), Line2D([], [], color="black", ls=":", lw=1, label="analytic frontier: loop at rest (bisection)")]
    if any(result.get("points") for kind, result in per_kind.items() if kind == "zero-dynamics"):
        handles.append(Line2D([], [], color="0.35", ls="-.", lw=1, label="zero-dynamics frontier (bisection)"))
    for i, mark in enumerate(marks or ()):
        if mark["axis"] == name:
            color, dash = _mark_style(i)
            for panel in (top, bottom):
                panel.axvline(mark["value"], color=color, ls=dash, lw=1.2)
            handles.append(Line2D([], [], color=color, ls=dash, lw=1.2, label=mark.get("label") or f"{mark['axis']} = {mark['value']}"))
    top.legend(handles=top.get_legend_handles_labels()[0] + handles, fontsize=6, loc="best")
    bottom.legend(fontsize=6, loc="best")


def _scatter(cells, values, size):
    out = np.full(size, np.nan)
    out[cells] = np.asarray(values, dtype=float)
    return out


def sweep_figure(table, axes, metric: str = "max_error", boundary=None, marks=(), title: str = "") -> str:
    """The stability map of a sweep, as SVG text.

    Parameters
    ----------
    table : dict
        Columns of the sweep table (``cell``, ``stable``, ``loop_stable``,
        ``loop_radius``, ``zero_dynamics_stable``, ``zero_dynamics_radius`` and
        ``metric``; tables without the loop columns use the zero dynamics).
    axes : sequence of (str, sequence of float)
        The grid axes in order (the first on x, the second on y).
    metric : str
        Column drawn as a heatmap (log scale).
    boundary : dict, optional
        The content of ``boundary.json``.
    marks : sequence of dict
        ``{"axis", "value", "label"}``: published bounds drawn as lines.
    title : str

    Returns
    -------
    str
        An ``<svg>`` element.
    """
    axes = [(name, list(values)) for name, values in axes]
    # an axis with one value is a fixed setting: dropping it keeps every cell number (C order)
    varying = [axis for axis in axes if len(axis[1]) > 1] or axes[:1]
    axes = varying
    if len(axes) == 1:
        figure = Figure(figsize=(6.4, 5.2))
        _profile(figure, table, axes, metric, boundary, marks)
    else:
        rest = axes[2:]
        combos = list(itertools.product(*[range(len(v)) for _, v in rest]))[:MAX_SLICES]
        figure = Figure(figsize=(11.0, 5.6 * len(combos)))
        for row, fixed in enumerate(combos):
            slice_at = {name: float(values[i]) for (name, values), i in zip(rest, fixed)}
            _map_panels(figure, row, len(combos), table, axes, metric, boundary, marks, fixed, slice_at)
    if title:
        figure.suptitle(title, fontsize=9)
    return to_svg(figure)
