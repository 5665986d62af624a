"""Entry points: certify the region of attraction of a map, or of a case's zero dynamics."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
import sympy

from dtctl.numeric.attraction.maps import (
    NO_VALUES,
    compile_map,
    linearization,
    lyapunov_matrix,
    map_kind,
    prepare,
    spectral_radius,
)
from dtctl.numeric.attraction.result import (
    DEFAULT_TOLERANCES,
    LARGE_MAP_TOLERANCES,
    AttractionResult,
    AttractionTolerances,
    matrix_rows,
    refusal,
    smallest_margin,
)
from dtctl.numeric.attraction.sector import certify_sector
from dtctl.numeric.attraction.solve import SolveOptions
from dtctl.numeric.attraction.sos import certify_sos
from dtctl.numeric.attraction.validate import (
    CONVERGED,
    simulate_region,
    with_dense_check,
)

METHODS = ("auto", "sos", "sector", "linear")
"""Accepted values of ``certify_map(method=...)``."""

MIN_VALIDATION_STEPS = 500
"""Fewest iterations of the simulated validation."""

MAX_VALIDATION_STEPS = 200_000
"""Most iterations of the simulated validation."""


def certify_map(
    q0: Sequence[sympy.Expr],
    eta: Sequence[sympy.Symbol],
    values: Mapping = NO_VALUES,
    *,
    method: str = "auto",
    degree: int = 2,
    tolerances: AttractionTolerances | None = None,
    solver: str | None = None,
    solver_options: Mapping | None = None,
    validate: bool = True,
    seed: int = 0,
) -> AttractionResult:
    """Certified region of attraction {eta' P eta <= c} of eta(k+1) = q0(eta(k)).

    Parameters
    ----------
    q0 : sequence of sympy.Expr, length m
        The map, with q0(0) = 0; may contain other symbols given in ``values``.
    eta : sequence of sympy.Symbol, length m
    values : mapping of sympy.Symbol (or its name) to float, optional
        Substituted first (floats become exact rationals of their repr).
    method : {"auto", "sos", "sector", "linear"}
        ``auto``: ``linear`` for a linear map, ``sos`` for a polynomial map,
        else ``sector``.  A linear map is always handled exactly (``linear``).
    degree : int
        Minimum degree of the S-procedure multiplier s(eta) of ``sos`` (even;
        raised to 2 deg(q0) - 2, which the top-degree terms need).
    tolerances : AttractionTolerances, optional
        Default: ``DEFAULT_TOLERANCES`` for m <= 2, ``LARGE_MAP_TOLERANCES``
        (a coarser bisection) for m >= 3.
    solver : str, optional
        A cvxpy solver name; default CLARABEL with SCS as the fallback when
        CLARABEL errs or is inaccurate (never when it reports infeasible).
    solver_options : mapping, optional
        Keyword arguments of every ``Problem.solve`` (e.g. ``{"max_iters": 2}``).
    validate : bool
        Also simulate (:func:`validate_region` with its defaults) and store the
        figures in ``validation`` (and the grid in ``basin``).
    seed : int
        Seed of the random points of the checks.

    Returns
    -------
    AttractionResult
        ``certified: False`` with the reason in ``solver_status`` when the
        linearization is not stable, a solve is infeasible or inaccurate at
        every level, or a re-check fails.  ``coordinates`` are the names of
        ``eta``.

    Raises
    ------
    ValueError
        Bad ``method``, a symbol without value, q0(0) != 0, or ``sos`` /
        ``linear`` asked for a map that is not polynomial / linear.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    exprs, eta = prepare(q0, eta, values)
    tol = tolerances or (DEFAULT_TOLERANCES if len(eta) <= 2 else LARGE_MAP_TOLERANCES)
    kind, poly_degree = map_kind(exprs, eta)
    chosen = _choose_method(method, kind)
    E = linearization(exprs, eta)
    f = compile_map(exprs, eta)
    names = tuple(e.name for e in eta)
    radius = spectral_radius(E)
    if radius >= 1.0 - tol.stability:
        result = refusal(chosen, f"linearization at 0 not stable (spectral radius {radius:.6g} >= 1): "
                                 "no quadratic Lyapunov certificate exists")
        return replace(result, coordinates=names)
    solve = SolveOptions(solver, dict(solver_options or {}))
    if chosen == "linear":
        result = _certify_linear(E, tol)
    elif chosen == "sos":
        result = certify_sos(exprs, eta, E, f, max(degree, 2 * poly_degree - 2), tol, solve, seed)
    else:
        result = certify_sector(exprs, eta, E, tol, solve)
    if result.certified and not result.unbounded:
        result = with_dense_check(result, f, tol, seed)
    if result.certified and validate:
        simulation, basin = simulate_region(result, f, seed=seed, steps=validation_steps(radius, result))
        result = replace(result, validation={**result.validation, **simulation}, basin=basin)
    return replace(result, coordinates=names)


def validation_steps(radius: float, result: AttractionResult) -> int:
    """Iterations for the simulated validation: enough for the slowest linear mode to reach 1e-6.

    ``1.5 log(1e-6 / size) / log(radius)`` (size the set's largest extent, 1
    when unbounded), at least 500 and at most 200,000: a loop with poles
    near the unit circle (the flexible link's zero dynamics, radius 0.9992)
    needs tens of thousands of steps to converge.

    Parameters
    ----------
    radius : float
        Spectral radius of the linearization.
    result : AttractionResult

    Returns
    -------
    int
    """
    size = max((v for v in result.extent if math.isfinite(v)), default=1.0)
    if radius <= 0.0 or size <= CONVERGED:
        return MIN_VALIDATION_STEPS
    needed = 1.5 * math.log(CONVERGED / size) / math.log(radius)
    return int(min(MAX_VALIDATION_STEPS, max(MIN_VALIDATION_STEPS, math.ceil(needed))))


def _choose_method(method: str, kind: str) -> str:
    if kind == "linear":
        return "linear"
    if method == "linear":
        raise ValueError("method 'linear' needs a linear map")
    if method == "sos" and kind != "polynomial":
        raise ValueError("method 'sos' needs a polynomial map")
    if method == "auto":
        return "sos" if kind == "polynomial" else "sector"
    return method


def _certify_linear(E: np.ndarray, tol: AttractionTolerances) -> AttractionResult:
    """Unbounded region of a stable linear map, P from E'PE - P = -I (re-checked)."""
    P = lyapunov_matrix(E)
    eig_P = np.linalg.eigvalsh(P)
    decrease = np.linalg.eigvalsh(P - E.T @ P @ E)
    recheck = {"P_margin": float(eig_P.min() / eig_P.max()), "decrease_margin": float(decrease.min())}
    if min(recheck.values()) <= tol.psd_margin:
        return refusal("linear", f"re-check failed: {recheck}", smallest_margin(recheck))
    n = E.shape[0]
    return AttractionResult(
        certified=True, unbounded=True, P=matrix_rows(P), level=None, semi_axes=(math.inf,) * n,
        extent=(math.inf,) * n, ball_radius=math.inf, method="linear",
        solver_status="exact (discrete Lyapunov equation)", margin=smallest_margin(recheck),
        validation={"recheck": recheck},
    )


def attraction_of_zero_dynamics(zero, values: Mapping, **options) -> AttractionResult:
    """Certified region of attraction of a case's zero dynamics eta(k+1) = q0(eta(k)).

    Parameters
    ----------
    zero : ZeroDynamics
        ``analyze(case).zero``.
    values : mapping of sympy.Symbol (or name) to float
        Parameter and design values (e.g. ``case.model.values``).
    **options
        Keyword arguments of :func:`certify_map`.

    Returns
    -------
    AttractionResult
        ``map_kind`` ``"zero-dynamics"``; ``certified: False``, method
        ``"none"`` when q0 was not computed (see
        :func:`dtctl.numeric.attraction.closed_loop.zero_dynamics_loop` for
        models whose q0 the symbolic analysis does not give).
    """
    if zero.q0 is None:
        result = refusal("none", "zero-dynamics map q0 not available (it is computed only for "
                                 "small polynomial models): no region")
    else:
        result = certify_map(zero.q0, zero.eta_symbols, values, **options)
    return replace(result, map_kind="zero-dynamics", coordinates=tuple(s.name for s in zero.eta_symbols))
