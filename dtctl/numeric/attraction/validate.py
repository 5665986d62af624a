"""Checks of a certificate by evaluation and by simulation.

* :func:`with_dense_check`: W(q0) - W evaluated densely on the boundary W = c
  (2000 points on the ellipse in 2-D, the two end points in 1-D, random
  directions in higher dimension) and on interior shells; every value must be
  negative, or the region is withdrawn.
* :func:`validate_region`: starts sampled uniformly inside the set (all must
  converge: a divergence would be a bug) and on a grid over a box around it,
  giving the ratio of the certified set to the simulated basin in the box.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from dtctl.numeric.attraction.geometry import (
    decrease,
    in_set,
    inverse_sqrt,
    sphere_points,
    uniform_in_ellipsoid,
)
from dtctl.numeric.attraction.result import (
    AttractionResult,
    AttractionTolerances,
    BasinSample,
    refusal,
    smallest_margin,
)

CONVERGED = 1e-6
"""|eta| below this after the simulated steps counts as converged."""

DIVERGED = 1e8
"""|eta| above this (or non-finite) counts as diverged."""

CHECK_EVERY = 50
"""Steps between the convergence checks of :func:`converges`."""


def _box_points(box, grid, rng) -> np.ndarray:
    """Grid over the box (m <= 3) or grid**3 uniform points, shape (N, m)."""
    m = box.shape[0]
    if m > 3:
        return rng.uniform(box[:, 0], box[:, 1], size=(grid**3, m))
    axes = [np.linspace(lo, hi, grid) for lo, hi in box]
    return np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)


def converges(f, X, steps, check_every: int = CHECK_EVERY) -> np.ndarray:
    """Whether each start reaches |eta| < 1e-6 within ``steps`` iterations.

    The starts are iterated in chunks of ``check_every`` steps; after each
    chunk, starts below 1e-6 count as converged and those above 1e8 (or not
    finite) as diverged, and both are dropped from the batch.

    Parameters
    ----------
    f : callable
        The map, (N, m) -> (N, m).
    X : ndarray, shape (N, m)
    steps : int
    check_every : int, optional

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    X = np.array(X, dtype=float)
    decided = np.zeros(len(X), bool)
    converged = np.zeros(len(X), bool)
    done = 0
    with np.errstate(all="ignore"):
        while done < steps and not decided.all():
            index = np.flatnonzero(~decided)
            Y = X[index]
            chunk = min(check_every, steps - done)
            for _ in range(chunk):
                Y = f(Y)
            done += chunk
            norms = np.sqrt(np.einsum("ij,ij->i", Y, Y))
            small = norms < CONVERGED
            large = ~np.isfinite(norms) | (norms > DIVERGED)
            X[index] = Y
            converged[index[small]] = True
            decided[index[small | large]] = True
    return converged


def simulate_region(
    result: AttractionResult,
    q0_numeric: Callable[[np.ndarray], np.ndarray],
    *,
    box: np.ndarray | None = None,
    samples: int = 400,
    grid: int = 41,
    steps: int = 500,
    seed: int = 0,
) -> tuple[dict, BasinSample]:
    """:func:`validate_region`, also returning the simulated grid.

    Parameters
    ----------
    result : AttractionResult
        A certified result.
    q0_numeric : callable
        ``f(X)``, X of shape (N, m) -> shape (N, m).
    box : ndarray, shape (m, 2), optional
    samples, grid, steps, seed : int
        As in :func:`validate_region`.

    Returns
    -------
    figures : dict
        The keys of :func:`validate_region`.
    basin : BasinSample
        The grid points, which converged and which are certified.
    """
    if not result.certified:
        raise ValueError("validate_region needs a certified result")
    P = np.array(result.P, dtype=float)
    m = P.shape[0]
    rng = np.random.default_rng(seed)
    if box is None:
        half = np.ones(m) if result.unbounded else 3.0 * np.array(result.extent)
        box = np.stack([-half, half], axis=1)
    box = np.asarray(box, dtype=float).reshape(m, 2)
    if result.unbounded:
        starts = rng.uniform(box[:, 0], box[:, 1], size=(samples, m))
    else:
        starts = uniform_in_ellipsoid(P, result.level, samples, rng)
    inside_ok = converges(q0_numeric, starts, steps)
    points = _box_points(box, grid, rng)
    converged = converges(q0_numeric, points, steps)
    certified = np.ones(len(points), bool) if result.unbounded else in_set(P, result.level, points)
    figures = {
        "inside": int(samples),
        "inside_diverged": int(np.count_nonzero(~inside_ok)),
        "basin_ratio": float(certified.sum() / converged.sum()) if converged.any() else None,
        "box": box.tolist(),
        "grid_points": len(points),
        "grid_converged": int(converged.sum()),
        "grid_certified": int(certified.sum()),
        "grid_inside_diverged": int(np.count_nonzero(certified & ~converged)),
        "steps": int(steps),
    }
    return figures, BasinSample(points=points, converged=converged, certified=certified, box=box)


def validate_region(
    result: AttractionResult,
    q0_numeric: Callable[[np.ndarray], np.ndarray],
    *,
    box: np.ndarray | None = None,
    samples: int = 400,
    grid: int = 41,
    steps: int = 500,
    seed: int = 0,
) -> dict:
    """Simulate from inside the certified set and over a box around it.

    Parameters
    ----------
    result : AttractionResult
        A certified result.
    q0_numeric : callable
        ``f(X)``, X of shape (N, m) -> shape (N, m).
    box : ndarray, shape (m, 2), optional
        Lower and upper bounds of the grid; default 3 times the set's
        bounding box (``[-1, 1]^m`` when unbounded).
    samples : int
        Starts drawn uniformly in the certified set (in the box when unbounded).
    grid : int
        Grid points per axis (m <= 3); for m > 3, ``grid**3`` uniform random points.
    steps : int
        Iterations; a start converges when |eta| < 1e-6 after them.
    seed : int

    Returns
    -------
    dict
        ``inside`` (starts), ``inside_diverged`` (starts that did not converge:
        any is a bug), ``basin_ratio`` (grid points in the certified set /
        grid points that converge, i.e. certified / simulated basin area inside
        the box; None if none converges), ``box``, ``grid_points``,
        ``grid_converged``, ``grid_certified``, ``grid_inside_diverged``,
        ``steps``.

    Raises
    ------
    ValueError
        If ``result`` is not certified.
    """
    figures, _ = simulate_region(result, q0_numeric, box=box, samples=samples, grid=grid, steps=steps, seed=seed)
    return figures


def _dense_margins(f, P, level, tol, seed) -> dict:
    """Sampled W(q0) - W on the boundary W = c and on interior shells (relative margins)."""
    rng = np.random.default_rng(seed)
    n = P.shape[0]
    root = inverse_sqrt(P)
    boundary = np.sqrt(level) * sphere_points(n, tol.boundary_points, rng) @ root
    with np.errstate(all="ignore"):
        on_boundary = decrease(f, P, boundary)
        fractions = np.linspace(0.0, 1.0, tol.interior_shells + 1)[1:]
        ratios = []
        for fraction in fractions:
            shell = np.sqrt(fraction * level) * sphere_points(n, tol.shell_points, rng) @ root
            ratios.append(np.max(decrease(f, P, shell)) / (fraction * level))
    worst_boundary = float(np.max(on_boundary)) if np.all(np.isfinite(on_boundary)) else math.inf
    worst_ratio = float(np.max(ratios)) if np.all(np.isfinite(ratios)) else math.inf
    return {
        "boundary_points": len(boundary),
        "boundary_margin": -worst_boundary / level,
        "interior_margin": -worst_ratio,
    }


def with_dense_check(result: AttractionResult, f, tol: AttractionTolerances, seed: int) -> AttractionResult:
    """Add the dense sampled check; a failure withdraws the region.

    Parameters
    ----------
    result : AttractionResult
        Certified and bounded.
    f : callable
        The compiled map.
    tol : AttractionTolerances
    seed : int

    Returns
    -------
    AttractionResult
        With ``boundary_margin`` and ``interior_margin`` in the re-check, or a
        refusal when a sampled point does not decrease.
    """
    P = np.array(result.P, dtype=float)
    dense = _dense_margins(f, P, result.level, tol, seed)
    recheck = {**result.validation["recheck"], **dense}
    if dense["boundary_margin"] <= 0 or dense["interior_margin"] <= 0:
        return refusal(result.method, f"re-check failed: W(q0) - W >= 0 at a sampled point of the "
                                      f"set (margins {dense})", smallest_margin(recheck))
    return replace(result, margin=smallest_margin(recheck), validation={"recheck": recheck})
