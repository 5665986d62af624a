"""Stability interval of one free design symbol, robust over a parameter box.

A *margin* function ``margin(s)`` maps candidate values ``s`` of the free
symbol (vectorized, shape ``(S,)``) to the minimum, over all stability
conditions and all points of a parameter box (see :func:`box_points`), of the
condition values: ``margin(s) > 0`` means "stable for every parameter in the
box".  :func:`stability_interval` finds the connected set of such ``s``
containing a default value.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Interval", "box_points", "stability_interval"]

_MAX_BISECTIONS = 2000  # far more than the ~1100 halvings from 1e308 to 5e-324


def box_points(bounds: Sequence[tuple[float, float]], per_axis: int = 17) -> np.ndarray:
    """Grid points of a box, including all its corners.

    Parameters
    ----------
    bounds : sequence of (float, float), length q
        ``(lower, upper)`` of each parameter, ``lower <= upper``.
    per_axis : int, optional
        Number of equally spaced values per axis (``>= 2``; default 17).  A
        degenerate axis (``lower == upper``) contributes one value.

    Returns
    -------
    ndarray, shape (P, q)
        All grid points (``P = prod`` of per-axis counts); shape ``(1, 0)``
        for ``q = 0`` (the single empty parameter vector).

    Raises
    ------
    ValueError
        If a bound is not finite, ``lower > upper``, or ``per_axis < 2``.
    """
    if per_axis < 2:
        raise ValueError(f"per_axis must be >= 2 (to include the corners), got {per_axis}")
    axes = []
    for index, (lower, upper) in enumerate(bounds):
        lower, upper = float(lower), float(upper)
        if not (np.isfinite(lower) and np.isfinite(upper)) or lower > upper:
            raise ValueError(f"bounds[{index}] = ({lower}, {upper}) is not a finite interval")
        axes.append(np.unique(np.linspace(lower, upper, per_axis)))
    if not axes:
        return np.zeros((1, 0))
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([grid.ravel() for grid in grids], axis=1)


@dataclass(frozen=True)
class Interval:
    """A stability interval of one symbol.

    Attributes
    ----------
    lower : float or None
        Lower end point (None = unbounded below, or no interval).
    upper : float or None
        Upper end point (None = unbounded above, or no interval).
    contains_default : bool
        Whether the default value is stable; when False, ``lower`` and
        ``upper`` are both None and carry no information.
    method : str
        How the ends were found, e.g. ``"scan; lower: brentq; upper: unbounded"``.
    """

    lower: float | None
    upper: float | None
    contains_default: bool
    method: str

    def to_dict(self) -> dict:
        """Plain JSON-able dictionary (``None`` for an unbounded end)."""
        return {
            "lower": None if self.lower is None else float(self.lower),
            "upper": None if self.upper is None else float(self.upper),
            "contains_default": bool(self.contains_default),
            "method": self.method,
        }


class _NonFinite(Exception):
    """Raised inside brentq when the margin is not finite (fall back to bisection)."""


def _evaluate(margin: Callable[[np.ndarray], np.ndarray], values: np.ndarray) -> np.ndarray:
    """Evaluate ``margin`` on ``values`` with numpy warnings silenced.

    Parameters
    ----------
    margin : callable
        Vectorized margin, ``(S,) -> (S,)``.
    values : ndarray, shape (S,)
        Candidate values.

    Returns
    -------
    ndarray, shape (S,)
        Margin values as floats (non-finite entries kept).
    """
    with np.errstate(all="ignore"):
        result = np.asarray(margin(np.asarray(values, dtype=float)), dtype=float)
    return np.broadcast_to(result, values.shape).astype(float)


def _is_stable(margin_values: np.ndarray) -> np.ndarray:
    """Finite and strictly positive margins (non-finite counts as unstable)."""
    return np.isfinite(margin_values) & (margin_values > 0)


def _scan_values(default: float, scale: float, decades: int, points_per_decade: int) -> np.ndarray:
    """Sorted scan points ``default ± scale * r`` (log grid in r), 0 and default.

    Parameters
    ----------
    default : float
        Centre of the scan.
    scale : float
        Positive scale of the offsets.
    decades : int
        ``r`` runs over ``10^-decades .. 10^decades``.
    points_per_decade : int
        Log-grid density.

    Returns
    -------
    ndarray, shape (M,)
        Sorted, unique, finite scan points.
    """
    offsets = scale * np.logspace(-decades, decades, 2 * decades * points_per_decade + 1)
    values = np.concatenate([default - offsets[::-1], [0.0, default], default + offsets])
    return np.unique(values[np.isfinite(values)])


def _bisect_boolean(margin, stable_end: float, unstable_end: float, tol: float) -> float:
    """Bisect on the stable/unstable verdict between two points.

    Parameters
    ----------
    margin : callable
        Vectorized margin.
    stable_end, unstable_end : float
        A stable and an unstable point.
    tol : float
        Absolute/relative tolerance of the returned end point.

    Returns
    -------
    float
        Midpoint of the final bracket.
    """
    for _ in range(_MAX_BISECTIONS):
        middle = 0.5 * (stable_end + unstable_end)
        if abs(stable_end - unstable_end) <= tol * max(1.0, abs(middle)) or middle in (stable_end, unstable_end):
            break
        if _is_stable(_evaluate(margin, np.array([middle])))[0]:
            stable_end = middle
        else:
            unstable_end = middle
    return float(0.5 * (stable_end + unstable_end))


def _refine(margin, stable_end: float, unstable_end: float, tol: float) -> tuple[float, str]:
    """Locate the stability boundary between a stable and an unstable scan point.

    Uses ``brentq`` on the margin when it is finite at both points and along
    the iteration (a sign change through a pole also converges to the pole,
    which is the boundary); otherwise bisects on the boolean verdict.

    Returns
    -------
    (float, str)
        The boundary and ``"brentq"`` or ``"bisection"``.
    """

    def scalar(value: float) -> float:
        result = float(_evaluate(margin, np.array([value]))[0])
        if not np.isfinite(result):
            raise _NonFinite
        return result

    from scipy.optimize import brentq  # here: scipy.optimize costs ~1.7 s of start-up

    try:
        if scalar(stable_end) * scalar(unstable_end) <= 0.0:
            rtol = max(tol, 4.0 * np.finfo(float).eps)
            return float(brentq(scalar, stable_end, unstable_end, xtol=tol, rtol=rtol)), "brentq"
    except _NonFinite:
        pass
    return _bisect_boolean(margin, stable_end, unstable_end, tol), "bisection"


def _stable_run(stable: np.ndarray, start: int) -> tuple[int, int]:
    """First and last index of the run of True values containing ``start``."""
    first = start
    while first > 0 and stable[first - 1]:
        first -= 1
    last = start
    while last < stable.size - 1 and stable[last + 1]:
        last += 1
    return first, last


def stability_interval(
    margin: Callable[[np.ndarray], np.ndarray],
    default: float,
    *,
    scale: float | None = None,
    decades: int = 6,
    points_per_decade: int = 40,
    tol: float = 1e-12,
) -> Interval:
    """Connected interval of values ``s`` around ``default`` with ``margin(s) > 0``.

    The scan points are ``default ± scale * r`` for ``r`` on a log grid from
    ``10^-decades`` to ``10^decades`` (``points_per_decade`` per decade), plus
    ``s = 0`` and ``s = default``.  Non-finite margins count as unstable.  The
    maximal run of consecutive stable scan points containing ``default`` is
    located; each of its ends is refined between the last stable and the first
    unstable scan point with ``scipy.optimize.brentq`` on the margin (to
    ``tol`` absolute/relative), or, if the margin is not finite at an end or
    during the iteration, by bisection on the stable/unstable verdict.  An end
    with no unstable scan point beyond it is None (unbounded, as far as the
    scan reaches).  Stability changes finer than the scan spacing can be
    missed.

    If ``margin(default)`` is not ``> 0`` the result has
    ``contains_default=False`` and ``lower = upper = None`` (no search is made
    for another stable interval).

    Parameters
    ----------
    margin : callable
        Vectorized, ``margin(s: ndarray (S,)) -> ndarray (S,)``.
    default : float
        Default (nominal) value of the symbol.
    scale : float, optional
        Positive offset scale; defaults to ``|default|`` (1.0 if default is 0).
    decades : int, optional
        Half-width of the log grid in decades (default 6).
    points_per_decade : int, optional
        Log-grid density (default 40).
    tol : float, optional
        Absolute/relative tolerance of the refined ends (default 1e-12).

    Returns
    -------
    Interval

    Raises
    ------
    ValueError
        If ``default`` is not finite, or ``scale``, ``decades``,
        ``points_per_decade`` or ``tol`` is not positive.
    """
    default = float(default)
    if not np.isfinite(default):
        raise ValueError(f"default must be finite, got {default!r}")
    scale = (abs(default) or 1.0) if scale is None else float(scale)
    if not (np.isfinite(scale) and scale > 0) or decades <= 0 or points_per_decade <= 0 or not tol > 0:
        raise ValueError("scale, decades, points_per_decade and tol must be positive")
    values = _scan_values(default, scale, decades, points_per_decade)
    stable = _is_stable(_evaluate(margin, values))
    centre = int(np.searchsorted(values, default))
    if not stable[centre]:
        return Interval(lower=None, upper=None, contains_default=False, method="scan: default not stable")
    first, last = _stable_run(stable, centre)
    lower, lower_method = None, "unbounded"
    if first > 0:
        lower, lower_method = _refine(margin, values[first], values[first - 1], tol)
    upper, upper_method = None, "unbounded"
    if last < values.size - 1:
        upper, upper_method = _refine(margin, values[last], values[last + 1], tol)
    return Interval(
        lower=lower,
        upper=upper,
        contains_default=True,
        method=f"scan; lower: {lower_method}; upper: {upper_method}",
    )
