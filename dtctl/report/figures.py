"""Figures of the HTML report, as inline SVG strings (matplotlib, Agg backend, no network).

Every function takes result dictionaries or arrays and draws; nothing here
computes an analysis or runs a simulation.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

plt.rcParams.update({"svg.fonttype": "none", "font.size": 9, "axes.grid": True, "grid.alpha": 0.3})


def to_svg(figure) -> str:
    """Serialize a figure to an inline ``<svg>`` string and close it."""
    buffer = io.StringIO()
    figure.savefig(buffer, format="svg", bbox_inches="tight")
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
    axis.legend(loc="lower left", fontsize=7)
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
    axis.legend(fontsize=7, loc="best")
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


def scenario_figure(table: dict, title: str) -> str:
    """The panels of thesis Figures 2.2, 3.1 and 4.4 for one run.

    Parameters
    ----------
    table : dict
        Column name -> ndarray (the CSV columns of ``dtctl simulate``).
    title : str
    """
    t = table["t"]
    outputs = [name for name in table if name.startswith("e_")]
    etas = [name for name in table if name.startswith("eta")]
    thetas = [name for name in table if name.startswith("theta_hat_")]
    panels = ["output", *(["tip"] if outputs else []), "errors", *(["eta"] if etas else []), *(["theta"] if thetas else []), "input"]
    figure, axes = plt.subplots(len(panels), 1, figsize=(6.4, 1.6 * len(panels)), sharex=True)
    axes = np.atleast_1d(axes)
    for axis, panel in zip(axes, panels):
        if panel == "output":
            axis.plot(t, table["y"], label="y")
            axis.plot(t, table["y_m"], "--", label="y_m")
        elif panel == "tip":
            for name in outputs:
                axis.plot(t, table[name[2:]], label=name[2:])
            axis.plot(t, table["y_m"], "--", label="y_m")
        elif panel == "errors":
            axis.plot(t, table["e"], label="e = y - y_m")
            for name in outputs:
                axis.plot(t, table[name], "--", label=name)
        elif panel == "eta":
            for name in etas:
                axis.plot(t, table[name], label=name)
        elif panel == "theta":
            for name in thetas:
                axis.plot(t, table[name], label=name.replace("theta_hat_", "") + " estimate")
        else:
            axis.plot(t, table["u"], label="u")
        axis.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]" if t[-1] != table["k"][-1] else "k")
    axes[0].set_title(title)
    return to_svg(figure)
