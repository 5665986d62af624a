"""Stability frontiers along an axis, refined by bisection below the grid spacing.

Along a chosen axis, every line of the grid (the other axes fixed) is scanned
for neighbouring cells whose verdict differs (``stable`` for the simulated
runs, ``loop_stable`` for the analytic one - the whole closed loop
linearized at rest, :mod:`dtctl.numeric.loop` - and ``zero_dynamics_stable``
for the zero dynamics alone).  Each such bracket is
bisected - the midpoint is run as a new cell, the half whose ends still
differ is kept - until it is no wider than the tolerance.  All brackets of
one bisection step run together as one batch, on the sweep's runner.

What it guarantees: a change of verdict inside every reported interval
(``lower``, ``upper``), of width <= tolerance.  Where the verdict flips more
than once between two grid values, bisection finds one of the flips.
"""

from __future__ import annotations

import math

import numpy as np

from dtctl.sweep.worker import run_block

VERDICTS = {"simulated": ("stable", True), "analytic": ("loop_stable", False), "zero-dynamics": ("zero_dynamics_stable", False)}
"""Frontier kind -> (table column, whether its cells need a closed-loop run)."""


def _grid_flags(plan, table, column):
    shape = tuple(len(a) for a in plan.axes)
    flags = np.full(shape, -1, dtype=np.int8)  # -1: cell not in the table
    index = np.unravel_index(np.asarray(table["cell"], dtype=np.int64), shape)
    flags[index] = np.asarray(table[column], dtype=bool).astype(np.int8)
    return flags


def find_brackets(plan, table, axis: str, column: str) -> list[dict]:
    """Neighbouring grid cells along ``axis`` whose ``column`` verdict differs.

    Parameters
    ----------
    plan : SweepPlan
    table : dict
        The sweep table (``cell`` and ``column`` are used).
    axis : str
    column : str
        A boolean column.

    Returns
    -------
    list of dict
        ``{"point": ndarray (A,), "lower": v_i, "upper": v_i+1, "lower_flag": bool, "upper_flag": bool}``
        with the other axes' values in ``point`` (axis values sorted ascending).
    """
    a = plan.axis_names.index(axis)
    flags = np.moveaxis(_grid_flags(plan, table, column), a, -1)
    values = plan.axes[a].array
    order = np.argsort(values, kind="stable")
    others = [i for i in range(len(plan.axes)) if i != a]
    other_shape = flags.shape[:-1]
    brackets = []
    for line in np.ndindex(*other_shape) if other_shape else [()]:
        row = flags[line][order]
        for i in range(len(order) - 1):
            if row[i] < 0 or row[i + 1] < 0 or row[i] == row[i + 1]:
                continue
            point = np.empty(len(plan.axes))
            for j, k in zip(others, line):
                point[j] = plan.axes[j].array[k]
            point[a] = np.nan
            brackets.append({"point": point, "lower": float(values[order[i]]), "upper": float(values[order[i + 1]]), "lower_flag": bool(row[i]), "upper_flag": bool(row[i + 1])})
    return brackets


BLOCKS_PER_STEP = 4
"""A bisection step is cut into about this many blocks, so that several workers share it."""


def point_blocks(plan, points) -> list[np.ndarray]:
    """Row indices of ``points`` grouped into blocks for the runner.

    Points that share a horizon go together (with ``duration``, the same
    sampling period), then each group is cut into blocks of at most
    ``min(plan.batch, ceil(n / BLOCKS_PER_STEP))`` rows.  The blocks depend on
    the points only, never on the runner.

    Parameters
    ----------
    plan : SweepPlan
    points : ndarray, shape (C, A)

    Returns
    -------
    list of ndarray of int
    """
    n = len(points)
    if n == 0:
        return []
    names = plan.axis_names
    if plan.duration is not None and plan.period_symbol in names:
        periods = points[:, names.index(plan.period_symbol)]
        groups = [np.flatnonzero(periods == value) for value in np.unique(periods)]
    else:
        groups = [np.arange(n)]
    size = max(1, min(plan.batch, math.ceil(n / BLOCKS_PER_STEP)))
    return [group[s:s + size] for group in groups for s in range(0, len(group), size)]


def _evaluate(plan, runner, points, column, simulate):
    """The verdict ``column`` at each row of ``points`` (C, A)."""
    out = np.zeros(len(points), dtype=bool)
    blocks = point_blocks(plan, points)
    results = runner.map(run_block, plan, [(b, points[rows], simulate) for b, rows in enumerate(blocks)])
    try:
        for block, columns in results:
            out[blocks[block]] = np.asarray(columns[column], dtype=bool)
    finally:
        results.close()
    return out


def refine_axis(plan, table, axis: str, tolerance: float, runner, kind: str = "simulated", progress=None) -> dict:
    """Bisect every frontier of one verdict along ``axis`` to ``tolerance``.

    Parameters
    ----------
    plan : SweepPlan
    table : dict
        A complete sweep table.
    axis : str
    tolerance : float
        Width of the final intervals (in the axis's units), > 0.
    runner : a runner of :mod:`dtctl.sweep.runners`, already entered
    kind : str
        ``simulated`` (column ``stable``, closed-loop runs), ``analytic``
        (``loop_stable``, the loop at rest) or ``zero-dynamics``
        (``zero_dynamics_stable``), spectral radii only for the last two.
    progress : callable, optional
        ``progress(step, steps)`` after each bisection step.

    Returns
    -------
    dict
        ``{"column", "tolerance", "points": [...], "bisection_steps", "evaluations"}``; each
        point ``{"at": {other axis: value}, "lower", "upper", "estimate",
        "stable_below", "grid_lower", "grid_upper"}`` where ``estimate`` is the
        midpoint (within tolerance / 2 of a change of verdict) and ``stable_below``
        the verdict on the side of smaller values.
    """
    if not tolerance > 0:
        raise ValueError(f"tolerance must be > 0, found {tolerance}")
    column, simulate = VERDICTS[kind]
    a = plan.axis_names.index(axis)
    brackets = find_brackets(plan, table, axis, column)
    lower = np.array([b["lower"] for b in brackets], dtype=float)
    upper = np.array([b["upper"] for b in brackets], dtype=float)
    lower_flag = np.array([b["lower_flag"] for b in brackets], dtype=bool)
    points = np.array([b["point"] for b in brackets], dtype=float).reshape(len(brackets), len(plan.axes))
    widest = float(np.max(upper - lower)) if brackets else 0.0
    steps = max(0, math.ceil(math.log2(widest / tolerance))) if widest > tolerance else 0
    evaluations = 0
    for step in range(steps):
        active = np.flatnonzero(upper - lower > tolerance)
        if active.size == 0:
            break
        middle = 0.5 * (lower[active] + upper[active])
        trial = points[active].copy()
        trial[:, a] = middle
        verdict = _evaluate(plan, runner, trial, column, simulate)
        evaluations += len(active)
        same_as_lower = verdict == lower_flag[active]
        lower[active[same_as_lower]] = middle[same_as_lower]
        upper[active[~same_as_lower]] = middle[~same_as_lower]
        if progress is not None:
            progress(step + 1, steps)
    others = [i for i in range(len(plan.axes)) if i != a]
    found = []
    for i, bracket in enumerate(brackets):
        found.append({
            "at": {plan.axes[j].name: float(points[i, j]) for j in others},
            "lower": float(lower[i]),
            "upper": float(upper[i]),
            "estimate": float(0.5 * (lower[i] + upper[i])),
            "stable_below": bool(lower_flag[i]),
            "grid_lower": bracket["lower"],
            "grid_upper": bracket["upper"],
        })
    return {"column": column, "tolerance": float(tolerance), "points": found, "bisection_steps": steps, "evaluations": evaluations}


def refine(plan, table, tolerances: dict, runner, kinds=("simulated", "analytic", "zero-dynamics"), progress=None) -> dict:
    """Frontiers along each axis of ``tolerances``, for each verdict kind (``boundary.json``).

    Parameters
    ----------
    plan : SweepPlan
    table : dict
    tolerances : dict
        Axis name (with at least two values) -> bisection tolerance.
    runner : an entered runner
    kinds : sequence of str
    progress : callable, optional
        ``progress(description, step, steps)``.

    Returns
    -------
    dict
        ``{"tolerance": {axis: tol}, "axes": {axis: {kind: refine_axis(...)}}}``.
    """
    result = {"tolerance": {axis: float(tol) for axis, tol in tolerances.items()}, "axes": {}}
    for axis, tolerance in tolerances.items():
        per_kind = {}
        for kind in kinds:
            report = None if progress is None else (lambda s, n, axis=axis, kind=kind: progress(f"{kind} frontier along {axis}", s, n))
            per_kind[kind] = refine_axis(plan, table, axis, tolerance, runner, kind, report)
        result["axes"][axis] = per_kind
    return result
