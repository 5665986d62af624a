"""Figures of the HTML report, as inline SVG strings (matplotlib, Agg backend, no network).

Every function takes result dictionaries or arrays and draws; nothing here
computes an analysis or runs a simulation.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from dtctl.report.numbers import format_number

# svg.hashsalt: the SVG's element ids are hashes of this salt and the content, not of a random uuid,
# so that the same figure gives the same bytes (with SVG_METADATA: no date)
plt.rcParams.update({"svg.fonttype": "none", "font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "svg.hashsalt": "dtctl-report"})

SVG_METADATA = {"Date": None}
"""``savefig`` metadata of every SVG: no date, so that two renders of a figure are byte-identical."""


def tight_bbox(figure, pad: float | None = None):
    """The figure's tight bounding box (inches, padded by ``pad``, default ``savefig.pad_inches``), laid out on the Agg canvas.

    ``savefig(bbox_inches="tight")`` draws the whole figure twice (once to find
    the box, once to write it); passing the box measured here draws it once,
    about a quarter less CPU per run figure (issue 13 item 7).
    """
    box = figure.get_tightbbox(figure.canvas.get_renderer())
    return box.padded(plt.rcParams["savefig.pad_inches"] if pad is None else pad)


def to_svg(figure, close: bool = True, bbox=None) -> str:
    """Serialize a figure to an inline ``<svg>`` string (the same bytes for the same figure), and close it.

    Parameters
    ----------
    figure : matplotlib.figure.Figure
    close : bool
        Close the figure (False for a :class:`FigurePool`'s figure, drawn again later).
    bbox : matplotlib.transforms.Bbox, optional
        The tight box when measured already (:func:`tight_bbox`).
    """
    buffer = io.StringIO()
    box = tight_bbox(figure) if bbox is None else bbox
    figure.savefig(buffer, format="svg", bbox_inches=box, dpi=150, metadata=SVG_METADATA)  # dpi: the rasterized scatters only
    if close:
        plt.close(figure)
    text = buffer.getvalue()
    return text[text.index("<svg"):]


def eigenvalue_figure(eigenvalues, title: str = "Zero-dynamics eigenvalues") -> str:
    """Eigenvalues (list of [re, im]) against the unit circle."""
    figure, axis = plt.subplots(figsize=(3.6, 3.6))
    angle = np.linspace(0, 2 * np.pi, 400)
    axis.plot(np.cos(angle), np.sin(angle), color="0.5", lw=1, label="|z| = 1")
    points = np.array(eigenvalues, dtype=float).reshape(-1, 2)
    inside = np.hypot(points[:, 0], points[:, 1]) < 1
    axis.scatter(points[inside, 0], points[inside, 1], marker="x", s=60, color="tab:blue", label="inside")
    if np.any(~inside):
        axis.scatter(points[~inside, 0], points[~inside, 1], marker="x", s=60, color="tab:red", label="outside")
    axis.set_aspect("equal")
    axis.set_xlim(-1.3, 1.3)
    axis.set_ylim(-1.3, 1.3)
    axis.set_xlabel("Re z")
    axis.set_ylabel("Im z")
    axis.set_title(title)
    axis.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False)  # outside the data
    return to_svg(figure)


def region_figure(x_name, x_grid, y_name, y_grid, stable, bounds=(), design=None) -> str:
    """Shaded stability region of two free design symbols.

    Parameters
    ----------
    x_name, y_name : str
    x_grid : ndarray, shape (X,)
    y_grid : ndarray, shape (Y,)
    stable : ndarray of bool, shape (Y, X)
        Where every Jury condition holds over the parameter box.
    bounds : sequence of (axis, value, label)
        Published bounds to draw as lines (axis "x" or "y").
    design : tuple of float, optional
        The design point to mark.
    """
    figure, axis = plt.subplots(figsize=(5.2, 3.6))
    axis.contourf(x_grid, y_grid, stable.astype(float), levels=[0.5, 1.5], colors=["tab:green"], alpha=0.35)
    axis.contour(x_grid, y_grid, stable.astype(float), levels=[0.5], colors=["tab:green"], linewidths=1.2)
    for which, value, label in bounds:
        if which == "x":
            axis.axvline(value, color="tab:red", ls="--", lw=1, label=label)
        else:
            axis.axhline(value, color="tab:red", ls="--", lw=1, label=label)
    if design is not None:
        axis.plot(*design, marker="o", color="black", label="design")
    axis.set_xlabel(x_name)
    axis.set_ylabel(y_name)
    axis.set_title("Zero dynamics exponentially stable (Jury, robust over the bounds)")
    axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)  # outside the data
    return to_svg(figure)


def interval_figure(name, interval, default) -> str:
    """A one-dimensional stability interval as a bar.

    Parameters
    ----------
    name : str
        The free design symbol.
    interval : dict
        ``{"lower": float or None, "upper": float or None}``.
    default : float
        The design value, marked on the bar.
    """
    figure, axis = plt.subplots(figsize=(5.2, 1.2))
    lower = interval["lower"] if interval["lower"] is not None else default - 10 * abs(default or 1)
    upper = interval["upper"] if interval["upper"] is not None else default + 10 * abs(default or 1)
    axis.barh([0], [upper - lower], left=[lower], color="tab:green", alpha=0.4)
    axis.plot([default], [0], "ko")
    axis.set_yticks([])
    axis.set_xlabel(name)
    axis.set_title(f"stable for {name} in ({_fmt(interval['lower'])}, {_fmt(interval['upper'])})")
    return to_svg(figure)


def _fmt(value):
    return "-inf/+inf" if value is None else f"{value:.5g}"


SVG_MAX_BYTES = 250_000
"""A run figure whose SVG would be longer than this is embedded as a PNG (dense data: noisy signals over
many pixel columns).  The run figures of the shipped cases are 60-250 kB as SVG."""

PNG_ABOVE_POINTS = 6000
"""Points drawn above which :mod:`dtctl.report.mimo`'s figures are embedded as a PNG (the run figures of
:func:`scenario_figure` are chosen by their SVG's size, :data:`SVG_MAX_BYTES`)."""


def pixel_columns(axis) -> int:
    """The width of ``axis`` in SVG pixels (1/72 inch): the columns :func:`envelope` keeps the extremes of."""
    figure = axis.get_figure()
    return max(1, int(round(axis.get_position().width * figure.get_figwidth() * 72)))


def envelope(x: np.ndarray, values: np.ndarray, columns: int) -> np.ndarray:
    """Indices of the samples to draw: in each of ``columns`` equal columns of the x range, the minimum and the maximum.

    Sample i is in column ``floor((x[i] - x[0]) * columns / (x[-1] - x[0]))``
    (the last sample in the last column).

    A line through these points covers, in every pixel column, exactly the
    values the raw signal covers there (a one-sample spike stays visible),
    with at most two points per column (plus the first and the last sample).
    A non-finite sample keeps its place (the first of each column), so the
    line breaks where the raw one does.

    Parameters
    ----------
    x : ndarray, shape (K,)
        Non-decreasing abscissae (time or sample).
    values : ndarray, shape (K,)
    columns : int
        Pixel columns of the axis (:func:`pixel_columns`).

    Returns
    -------
    ndarray of int
        Sorted indices into ``values``: all of them when K <= 2 ``columns`` + 2
        or when ``x`` is not non-decreasing.
    """
    x = np.asarray(x, dtype=float)
    values = np.asarray(values, dtype=float)
    count = len(values)
    span = float(x[-1] - x[0]) if count else 0.0
    if count <= 2 * columns + 2 or not span > 0 or np.any(np.diff(x) < 0):
        return np.arange(count)
    column = np.minimum(((x - x[0]) * columns / span).astype(np.int64), columns - 1)
    starts = np.flatnonzero(np.diff(column)) + 1
    starts = np.concatenate(([0], starts))
    segment = np.repeat(np.arange(len(starts)), np.diff(np.concatenate((starts, [count]))))
    finite = np.isfinite(values)
    masked = np.where(finite, values, np.nan)
    keep = [np.array([0, count - 1])]
    for reduce in (np.fmin, np.fmax):
        extreme = reduce.reduceat(masked, starts)
        hits = np.flatnonzero(masked == extreme[segment])  # NaN never equals: an all-NaN column has no hit
        keep.append(hits[np.unique(segment[hits], return_index=True)[1]])
    gaps = np.flatnonzero(~finite)
    keep.append(gaps[np.unique(segment[gaps], return_index=True)[1]])
    return np.unique(np.concatenate(keep))


def _line(axis, t, values, *args, **kwargs) -> int:
    index = envelope(t, values, pixel_columns(axis))
    axis.plot(np.asarray(t)[index], np.asarray(values)[index], *args, **kwargs)
    return len(index)


class FigurePool:
    """Run-figure :class:`~matplotlib.figure.Figure` objects kept for the next run with as many panels.

    Making a six-panel figure and laying out its ticks and labels is half of
    drawing it; a figure drawn again after :meth:`subplots` emptied it gives
    the same bytes as a new one (tested).  Owned by the caller (one report
    task), closed with it::

        with FigurePool() as pool:
            svg = scenario_figure(table, title, pool=pool)
    """

    def __init__(self):
        self._figures: dict = {}

    def subplots(self, rows: int, figsize: tuple):
        """(figure, axes) of ``rows`` panels sharing x: a kept one emptied, or a new one."""
        key = (rows, tuple(figsize))
        if key not in self._figures:
            figure, axes = plt.subplots(rows, 1, figsize=figsize, sharex=True)
            self._figures[key] = (figure, np.atleast_1d(axes))
            return self._figures[key]
        figure, axes = self._figures[key]
        for axis in axes:
            for artist in [*axis.lines, *axis.collections, *axis.texts]:
                artist.remove()
            if axis.get_legend() is not None:
                axis.get_legend().remove()
            axis.set_title("")
            axis.set_xlabel("")
            axis.set_ylabel("")
            axis.set_prop_cycle(None)  # the colours start again at C0
            axis.relim()
            axis.set_autoscale_on(True)
        return figure, axes

    def close(self) -> None:
        """Close every kept figure."""
        for figure, _ in self._figures.values():
            plt.close(figure)
        self._figures.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


PANEL_LABELS = {
    "output": "output y",
    "tip": "named outputs",
    "errors": "errors",
    "eta": "internal eta",
    "theta": "estimates",
    "input": "input u",
}
"""The y-axis label of each panel of :func:`scenario_figure`."""


def _with_unit(label: str, unit: str | None) -> str:
    return f"{label} [{unit}]" if unit else label


def _sensible_limits(axis, arrays) -> None:
    """y limits from the values before a blow-up: a diverging run's last samples would set the scale.

    The scale is 20 times the 90th percentile of |value| over the first
    half of the drawn samples (at least the largest value of that half), so
    the growth that ends a diverging run is cut at the top of the panel.
    """
    finite = [np.asarray(a, dtype=float)[np.isfinite(a)] for a in arrays]
    finite = [a for a in finite if a.size]
    if not finite:
        return
    head = np.concatenate([a[: max(1, a.size // 2)] for a in finite])
    scale = max(20.0 * float(np.percentile(np.abs(head), 90)), float(np.max(np.abs(head))), 1e-12)
    every = np.concatenate(finite)
    lo, hi = float(np.min(every)), float(np.max(every))
    if max(abs(lo), abs(hi)) > scale:
        pad = 0.05 * (min(hi, scale) - max(lo, -scale) or 1.0)
        axis.set_ylim(max(lo, -scale) - pad, min(hi, scale) + pad)


def scenario_figure(table: dict, title: str, time_unit: str = "s", *, units: dict | None = None, truth: dict | None = None,
                    unstable_at: int | None = None, pool: FigurePool | None = None) -> str:
    """The panels of thesis Figures 2.2, 3.1 and 4.4 for one run, on a shared time axis.

    Legends sit outside the data (right of each panel); the estimate panel
    draws each parameter's true value as a dotted line; a diverged run is
    drawn up to the step it diverged at, marked by a red line, with its y axes
    scaled to what happened before the blow-up.

    Parameters
    ----------
    table : dict
        Column name -> ndarray (the CSV columns of ``dtctl simulate``).
    title : str
    time_unit : str
        The unit of the time axis t = k T (``"s"``), or ``""`` to draw
        against the sample k.
    units : dict, optional
        Signal name (``y``, ``u``, a named output) -> unit, for the axes.
    truth : dict, optional
        Unknown parameter name -> true value, drawn on the estimate panel.
    unstable_at : int, optional
        The step at which a diverging run was stopped.
    pool : FigurePool, optional
        Where to take the figure from (and leave it); a new figure, closed, otherwise.

    Returns
    -------
    str
        An inline ``<svg>``, or an ``<img>`` with a PNG when the SVG would be
        longer than :data:`SVG_MAX_BYTES`.
    """
    units = units or {}
    truth = truth or {}
    k = np.asarray(table["k"])
    cut = len(k) if unstable_at is None else min(len(k), int(unstable_at) + 1)
    view = {name: np.asarray(values)[:cut] for name, values in table.items()}
    t = view["t"] if time_unit else view["k"]
    outputs = [name for name in view if name.startswith("e_")]
    etas = [name for name in view if name.startswith("eta")]
    thetas = [name for name in view if name.startswith("theta_hat_")]
    panels = ["output", *(["tip"] if outputs else []), "errors", *(["eta"] if etas else []), *(["theta"] if thetas else []), "input"]
    figsize = (10.5, 1.55 * len(panels))
    if pool is None:
        figure, axes = plt.subplots(len(panels), 1, figsize=figsize, sharex=True)
        axes = np.atleast_1d(axes)
    else:
        figure, axes = pool.subplots(len(panels), figsize)
    drawn = 0
    y_unit = units.get("y")
    for axis, panel in zip(axes, panels):
        arrays = []
        if panel == "output":
            arrays = [view["y"], view["y_m"]]
            drawn += _line(axis, t, view["y"], label="y") + _line(axis, t, view["y_m"], "--", label="y_m")
            axis.set_ylabel(_with_unit(PANEL_LABELS[panel], y_unit), fontsize=8)
        elif panel == "tip":
            for name in outputs:
                arrays.append(view[name[2:]])
                drawn += _line(axis, t, view[name[2:]], label=name[2:])
            drawn += _line(axis, t, view["y_m"], "--", label="y_m")
            same = {units.get(name[2:]) for name in outputs}
            axis.set_ylabel(_with_unit(PANEL_LABELS[panel], same.pop() if len(same) == 1 else None), fontsize=8)
        elif panel == "errors":
            arrays = [view["e"], *(view[name] for name in outputs)]
            drawn += _line(axis, t, view["e"], label="e = y - y_m")
            for name in outputs:
                drawn += _line(axis, t, view[name], "--", label=name)
            axis.set_ylabel(_with_unit(PANEL_LABELS[panel], y_unit if not outputs else None), fontsize=8)
        elif panel == "eta":
            arrays = [view[name] for name in etas]
            for name in etas:
                drawn += _line(axis, t, view[name], label=name)
            axis.set_ylabel(PANEL_LABELS[panel], fontsize=8)
        elif panel == "theta":
            arrays = [view[name] for name in thetas]
            for index, name in enumerate(thetas):
                parameter = name.replace("theta_hat_", "")
                color = f"C{index % 10}"
                drawn += _line(axis, t, view[name], color=color, label=f"{parameter} estimate")
                if parameter in truth:
                    axis.axhline(truth[parameter], color=color, ls=":", lw=1.2, label=f"{parameter} true = {format_number(truth[parameter])}")
                    arrays.append(np.array([truth[parameter]]))
            axis.set_ylabel(PANEL_LABELS[panel], fontsize=8)
        else:
            arrays = [view["u"]]
            drawn += _line(axis, t, view["u"], label="u")
            axis.set_ylabel(_with_unit(PANEL_LABELS[panel], units.get("u")), fontsize=8)
        if unstable_at is not None:
            _sensible_limits(axis, arrays)
            axis.axvline(t[-1], color="tab:red", lw=1.2, label=f"diverged at k = {unstable_at}")
        axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)
    axes[-1].set_xlabel(f"t [{time_unit}]" if time_unit else "k (samples)")
    axes[0].set_title(title)
    box = tight_bbox(figure)
    svg = to_svg(figure, close=False, bbox=box)
    if len(svg) > SVG_MAX_BYTES:
        svg = to_png_img(figure, title, close=False, bbox=box)
    if pool is None:
        plt.close(figure)
    return svg


def to_png_img(figure, alt: str, close: bool = True, bbox=None) -> str:
    """A figure as an inline ``<img>`` holding a PNG (dense figures: smaller and faster than SVG).

    Parameters
    ----------
    figure : matplotlib.figure.Figure
    alt : str
        The image's alternative text.
    close : bool
        Close the figure.
    bbox : matplotlib.transforms.Bbox, optional
        The tight box when measured already.

    Returns
    -------
    str
    """
    import base64
    import html

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches=tight_bbox(figure) if bbox is None else bbox, dpi=110, metadata={"Software": None})
    if close:
        plt.close(figure)
    data = base64.b64encode(buffer.getvalue()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def signal_units(case) -> dict:
    """Signal name -> unit from the case's ``units`` block (``y``, ``u``, named outputs, ``time``).

    Parameters
    ----------
    case : Case

    Returns
    -------
    dict
        ``time`` is ``s`` for a continuous case unless the block says otherwise,
        and absent (the sample k) for a discrete one.
    """
    spec = case.spec
    block = spec.units
    out = {"time": "s"} if spec.kind == "continuous" else {}
    if block is None:
        return out
    if block.time:
        out["time"] = block.time
    if block.input:
        out["u"] = block.input
    out.update(block.outputs)
    for state, unit in block.states.items():
        out.setdefault(state, unit)
    return out


def run_figure(case, name: str, table: dict, metrics: dict | None = None, truth: dict | None = None, pool: FigurePool | None = None) -> str:
    """The panels of one run of ``case``, with its units, true values and divergence step.

    Parameters
    ----------
    case : Case
    name : str
        The scenario.
    table : dict
        Column name -> ndarray.
    metrics : dict, optional
        The run's ``simulate --json`` entry (for ``unstable_at``).
    truth : dict, optional
        Unknown parameter name -> true value.
    pool : FigurePool, optional
        A figure to reuse (:func:`scenario_figure`).

    Returns
    -------
    str
    """
    units = signal_units(case)
    time = units.get("time", "")
    discrete_time = case.spec.kind == "discrete" and time in ("", "samples", "sample")
    unstable_at = None if not metrics else metrics.get("unstable_at")
    return scenario_figure(table, f"{case.name}: {name}", "" if discrete_time else time, units=units, truth=truth, unstable_at=unstable_at,
                           pool=pool)


def _ellipse_points(Q: np.ndarray, level: float, count: int = 400) -> np.ndarray:
    """Boundary of {y' Q y <= level} in 2-D, shape (count, 2)."""
    eig, vec = np.linalg.eigh(Q)
    angle = np.linspace(0.0, 2 * np.pi, count)
    circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return np.sqrt(level) * circle @ np.diag(1.0 / np.sqrt(eig)) @ vec.T


def attraction_figure(attraction: dict, basin=None, axes_pair: tuple | None = None) -> str:
    """The certified set drawn over the simulated basin.

    1-D: the certified interval over the simulated starts; 2-D: the ellipse
    {z' P z <= c} over the grid of starts (converged / not converged);
    more coordinates: the shadow of the ellipsoid on ``axes_pair`` with the
    sampled starts projected.

    Parameters
    ----------
    attraction : dict
        ``AttractionResult.to_dict()`` of a certified, bounded result.
    basin : BasinSample, optional
        The validation's starts (``AttractionResult.basin``).
    axes_pair : tuple of int, optional
        The two coordinates drawn when there are more than two (default: the
        last two, the eta ones of a tracking loop).
    """
    from dtctl.numeric.attraction.geometry import projected_ellipse

    P = np.array(attraction["P"], dtype=float)
    level = float(attraction["level"])
    names = list(attraction.get("coordinates") or [f"z{i + 1}" for i in range(P.shape[0])])
    m = P.shape[0]
    if m == 1:
        figure, axis = plt.subplots(figsize=(5.2, 1.8))
        half = float(attraction["extent"][0])
        if basin is not None:
            x = basin.points[:, 0]
            axis.scatter(x[basin.converged], np.zeros(np.count_nonzero(basin.converged)), s=6, color="tab:green", label="converged", rasterized=True)
            axis.scatter(x[~basin.converged], np.zeros(np.count_nonzero(~basin.converged)), s=6, color="tab:red", label="not converged", rasterized=True)
        axis.plot([-half, half], [0.0, 0.0], lw=6, color="tab:blue", alpha=0.5, solid_capstyle="butt", label="certified")
        axis.set_yticks([])
        axis.set_xlabel(names[0])
        axis.set_title(f"certified |{names[0]}| <= {half:.4g}")
        axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)  # outside the data
        return to_svg(figure)
    i, j = axes_pair if axes_pair is not None else (m - 2, m - 1)
    Q = P[np.ix_([i, j], [i, j])] if m == 2 else projected_ellipse(P, level, i, j)
    figure, axis = plt.subplots(figsize=(5.2, 4.0))
    if basin is not None:
        points = basin.points[:, [i, j]]
        ok = basin.converged
        axis.scatter(points[ok, 0], points[ok, 1], s=4, color="tab:green", alpha=0.5, label="start converged", rasterized=True)
        axis.scatter(points[~ok, 0], points[~ok, 1], s=4, color="tab:red", alpha=0.5, label="start did not converge", rasterized=True)
    boundary = _ellipse_points(Q, level)
    axis.plot(boundary[:, 0], boundary[:, 1], color="tab:blue", lw=1.5, label="certified W <= c" if m == 2 else "certified set (shadow)")
    axis.plot([0], [0], "k+")
    axis.set_xlabel(names[i])
    axis.set_ylabel(names[j])
    title = "Certified region of attraction over the simulated basin"
    if m > 2:
        title += f"\n(projection of {m}-D samples on {names[i]}, {names[j]})"
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)  # outside the data
    return to_svg(figure)
