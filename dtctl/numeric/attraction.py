"""Certified region of attraction of an autonomous discrete map eta(k+1) = q0(eta(k)).

The thesis (section 3.5, eqs 3.38-3.39) proves the zero dynamics locally
exponentially stable from its linearization E and speaks of "the largest level
set contained in dV <= 0" without computing it.  This module computes such a
set

    Omega = {eta : W(eta) = eta' P eta <= c}

with a certificate that W(q0(eta)) - W(eta) < 0 on {0 < W <= c}.  Omega is then
invariant (W decreases along trajectories) and, being compact with a strict
decrease except at 0, every trajectory starting in it converges to 0.

Methods
-------
``linear``
    q0(eta) = E eta with spectral radius < 1: P solves E'PE - P = -I and the
    region is the whole space (``unbounded``).
``sos`` (polynomial maps)
    Sum-of-squares / S-procedure certificate: with z(eta) the monomials of
    degree 1..d_z, a Gram matrix G >= floor I and a multiplier
    s(eta) = z_s' S z_s, S >= 0 (z_s of degree 1..d_s/2), such that the
    coefficients of ``-(W(q0) - W) - eps |eta|^2 - s (c - W)`` equal those of
    ``z' G z``.  On Omega, s >= 0 and c - W >= 0, so W(q0) - W <= -eps |eta|^2.
    The level c is bisected with P fixed (linear in s, G); then, with s fixed,
    P is re-chosen to maximize the smallest semi-axis sqrt(c / lambda_max(P))
    (a convex problem), and the two steps alternate.  The problem is solved in
    scaled coordinates eta = sigma zeta (sigma a rough, sampled estimate of the
    region's size: a conditioning device only, the certificate does not rely
    on it).
``sector`` (any smooth map)
    q0(eta) = E eta + r(eta) with, by Taylor's formula with integral
    remainder, |r(eta)| <= (L / 2) |eta|^2 where L = sqrt(sum_i ||H_i||_2^2)
    and H_i bounds entrywise the absolute second derivatives of q0_i over the
    box containing Omega, obtained by outward-rounded interval arithmetic on
    the symbolic second derivatives (over sub-boxes).  On Omega,
    |eta| <= rho = sqrt(c / lambda_min(P)), so r(eta) = Delta eta with
    ||Delta|| <= gamma(c) = L rho / 2, and the decrease follows from the
    robust LMI (S-procedure, lossless for one constraint)

        [[E'PE - P + lambda gamma^2 I, E'P], [PE, P - lambda I]] < 0,

    i.e. (E + Delta)' P (E + Delta) - P < 0 for all ||Delta|| <= gamma.  P is
    chosen as round as possible (minimum condition number) for several gamma
    below the largest feasible one, and the largest ball radius is kept.

Re-checks (numpy, every certificate)
------------------------------------
* eigenvalues of P (positive);
* ``sos``: the multiplier's Gram matrix is projected on the PSD cone (so s is
  exactly SOS), the target polynomial is recomputed from P, c, s, and the
  coefficient residual r = target - z'Gz is spread into a symmetric R with
  z'Rz = r; the target equals z'(G + R)z, which is PSD when
  lambda_min(G) - ||R||_2 > 0 (Weyl): this margin must exceed
  ``psd_margin * max(1, ||G||_2)``;
* ``sector``: the eigenvalues of the robust-LMI matrix are recomputed
  (largest below ``-psd_margin`` times its norm) and gamma(c) <= gamma is
  recomputed with a relative slack;
* all methods: a dense evaluation of W(q0) - W on the boundary W = c (2000
  points on the ellipse in 2-D, the two end points in 1-D, random directions
  in higher dimension) and on interior shells; all values must be negative.

``margin`` is the smallest of the dimensionless re-check margins (each must
be positive); the individual ones are in ``validation["recheck"]``.

What is not exact
-----------------
The coefficients of q0 are exact rationals (the values are converted from
their decimal representation) but are rounded to float for the solver and the
re-check (relative error ~1e-16, far below the margins).  The residual and
eigenvalue computations are floating point; the required margins (1e-9
relative) dominate their rounding errors.  The interval arithmetic rounds
outward by one ulp after each arithmetic operation and by
``rounding_ulps`` ulps after each elementary function, assuming numpy's
elementary functions are accurate to that many ulps.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from itertools import combinations_with_replacement
from types import MappingProxyType

import numpy as np
import scipy.linalg
import scipy.sparse
import sympy

from dtctl.numeric.compile import lambdify_rows
from dtctl.symbolic.zero_dynamics import ZeroDynamics

__all__ = [
    "AttractionResult",
    "AttractionTolerances",
    "attraction_of_zero_dynamics",
    "certify_map",
    "numeric_map",
    "validate_region",
]

METHODS = ("auto", "sos", "sector", "linear")
"""Accepted values of ``certify_map(method=...)``."""

_SCS_DEFAULTS = (("eps_abs", 1e-9), ("eps_rel", 1e-9), ("max_iters", 50_000))
_CONVERGED = 1e-6  # |eta| below this after the simulated steps counts as converged
_DIVERGED = 1e8  # |eta| above this (or non-finite) counts as diverged
_SHAPE_TRACE_WEIGHT = 1e-2  # tie-break of the P step: also shrink the other eigenvalues of P
_SECTOR_FRACTIONS = (0.2, 0.35, 0.5, 0.65, 0.8, 0.9, 1.0)  # candidate gamma / gamma_max
_NO_VALUES = MappingProxyType({})


# --------------------------------------------------------------------------------------
# results and tolerances
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AttractionTolerances:
    """Tolerances and effort of :func:`certify_map`.

    Attributes
    ----------
    stability : float
        The linearization's spectral radius must be below ``1 - stability``.
    decrease : float
        eps of the required decrease ``W(q0) - W <= -eps |eta|^2`` (P normalized
        to lambda_max(P) = 1, in the solver's scaled coordinates).
    gram_floor : float
        The solver is asked for Gram matrices ``G >= gram_floor I`` (strict
        feasibility, so that the re-check has room).
    psd_margin : float
        Relative margin every re-checked matrix inequality must have.
    lmi_floor : float
        The robust LMI is asked to be ``<= -lmi_floor I`` (with P >= I).
    level_rtol : float
        Relative tolerance of the bisection on the level c.
    alternations : int
        Maximum number of (level, shape) alternations of the ``sos`` method.
    radius_rtol : float
        The alternation stops when the ball radius improves by less than this.
    boundary_points : int
        Points of the dense boundary check.
    interior_shells, shell_points : int
        Interior shells W = f c (f in (0, 1)) and points on each.
    sector_slack : float
        Relative slack of ``gamma(c) <= gamma`` in the ``sector`` method.
    rounding_ulps : int
        Outward rounding of elementary functions in the interval arithmetic.
    level_range : tuple of float
        Smallest and largest level tried (normalized P, scaled coordinates).
    """

    stability: float = 1e-9
    decrease: float = 1e-6
    gram_floor: float = 1e-7
    psd_margin: float = 1e-9
    lmi_floor: float = 1e-6
    level_rtol: float = 1e-3
    alternations: int = 6
    radius_rtol: float = 1e-2
    boundary_points: int = 2000
    interior_shells: int = 10
    shell_points: int = 200
    sector_slack: float = 1e-9
    rounding_ulps: int = 4
    level_range: tuple = (1e-12, 1e12)


DEFAULT_TOLERANCES = AttractionTolerances()


@dataclass(frozen=True)
class AttractionResult:
    """A certified (or refused) region of attraction {eta' P eta <= c}.

    Attributes
    ----------
    certified : bool
        Whether the decrease certificate was found and passed every re-check.
    unbounded : bool
        The region is the whole space (a stable linear map).
    P : tuple of tuple of float, shape (n, n)
        W(eta) = eta' P eta, normalized to lambda_max(P) = 1; empty when not
        certified.
    level : float or None
        c; None when unbounded or not certified.
    semi_axes : tuple of float, length n
        sqrt(c / eig(P)), ascending (inf when unbounded; empty when not certified).
    extent : tuple of float, length n
        Half-width of the set along each coordinate, sqrt(c (P^-1)_ii).
    ball_radius : float
        Radius of the largest ball centred at 0 inside the set,
        sqrt(c / lambda_max(P)) (inf when unbounded, nan when not certified).
    method : str
        ``"sos"``, ``"sector"``, ``"linear"`` (or ``"none"``).
    solver_status : str
        The status of the solve behind the certificate, or why there is none.
    margin : float
        Smallest dimensionless re-check margin (positive when certified; nan
        when no re-check ran).
    validation : dict or None
        ``{"recheck": {...margins...}}`` plus, when simulated, the keys of
        :func:`validate_region`; None when not certified.
    """

    certified: bool
    unbounded: bool
    P: tuple
    level: float | None
    semi_axes: tuple
    extent: tuple
    ball_radius: float
    method: str
    solver_status: str
    margin: float
    validation: dict | None

    def to_dict(self) -> dict:
        """Plain JSON types (non-finite floats become None).

        Returns
        -------
        dict
            Keys ``certified, unbounded, P, level, semi_axes, extent,
            ball_radius, method, solver_status, margin, validation``.
        """
        return {
            "certified": bool(self.certified),
            "unbounded": bool(self.unbounded),
            "P": _plain([list(row) for row in self.P]),
            "level": _plain(self.level),
            "semi_axes": _plain(list(self.semi_axes)),
            "extent": _plain(list(self.extent)),
            "ball_radius": _plain(self.ball_radius),
            "method": str(self.method),
            "solver_status": str(self.solver_status),
            "margin": _plain(self.margin),
            "validation": _plain(self.validation),
        }


def _plain(value):
    """Recursively convert numpy scalars/arrays to JSON types; non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _refusal(method: str, status: str, margin: float = math.nan) -> AttractionResult:
    """A result with no region."""
    return AttractionResult(
        certified=False, unbounded=False, P=(), level=None, semi_axes=(), extent=(),
        ball_radius=math.nan, method=method, solver_status=status, margin=margin,
        validation=None,
    )


def _region(P: np.ndarray, level: float, method: str, status: str, recheck: dict) -> AttractionResult:
    """A certified bounded region {eta' P eta <= level}.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Normalized to lambda_max(P) = 1.
    level : float
    method, status : str
    recheck : dict
        Name -> dimensionless margin (plus informative entries).
    """
    eig = np.linalg.eigvalsh(P)
    inv = np.linalg.inv(P)
    return AttractionResult(
        certified=True, unbounded=False, P=_rows(P), level=float(level),
        semi_axes=tuple(sorted(float(np.sqrt(level / e)) for e in eig)),
        extent=tuple(float(np.sqrt(level * inv[i, i])) for i in range(P.shape[0])),
        ball_radius=float(np.sqrt(level / eig.max())), method=method,
        solver_status=status, margin=_smallest_margin(recheck), validation={"recheck": recheck},
    )


def _rows(matrix: np.ndarray) -> tuple:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(matrix))


def _smallest_margin(recheck: dict) -> float:
    margins = [v for k, v in recheck.items() if k.endswith("margin")]
    return float(min(margins)) if margins else math.nan


# --------------------------------------------------------------------------------------
# preparing the map
# --------------------------------------------------------------------------------------


def _exact(value):
    """A value as an exact sympy number (floats through their decimal repr)."""
    if isinstance(value, sympy.Basic):
        return value
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"value {value!r} is not finite")
    return sympy.Rational(repr(number))


def _prepare(q0, eta, values) -> tuple[tuple, tuple]:
    """Substitute ``values`` into q0 and check q0(0) = 0.

    Parameters
    ----------
    q0 : sequence of sympy.Expr, length m
    eta : sequence of sympy.Symbol, length m
    values : mapping of sympy.Symbol (or its name) to float

    Returns
    -------
    exprs : tuple of sympy.Expr, length m
        q0 in the symbols ``eta`` only.
    eta : tuple of sympy.Symbol
    """
    eta = tuple(eta)
    if not eta or not all(isinstance(e, sympy.Symbol) for e in eta) or len(set(eta)) != len(eta):
        raise ValueError("eta must be a non-empty sequence of distinct sympy symbols")
    if not all(isinstance(q, sympy.Basic) for q in q0):
        raise TypeError("q0 must be a sequence of sympy expressions")
    exprs = tuple(q0)
    if len(exprs) != len(eta):
        raise ValueError(f"q0 has {len(exprs)} components for {len(eta)} coordinates")
    by_name = {(k.name if isinstance(k, sympy.Symbol) else str(k)): v for k, v in dict(values).items()}
    others = set().union(*(q.free_symbols for q in exprs)) - set(eta)
    missing = sorted(s.name for s in others if s.name not in by_name)
    if missing:
        raise ValueError(f"q0 has symbols without a value: {', '.join(missing)}")
    exprs = tuple(q.xreplace({s: _exact(by_name[s.name]) for s in others}) for q in exprs)
    at_zero = [q.xreplace({e: sympy.Integer(0) for e in eta}) for q in exprs]
    if not all(v.is_Number and v == 0 for v in at_zero):
        raise ValueError(f"q0(0) = {tuple(at_zero)} is not 0: the origin is not a fixed point")
    return exprs, eta


def _linearization(exprs, eta) -> np.ndarray:
    """E = dq0/deta at 0, shape (m, m)."""
    jac = sympy.Matrix(exprs).jacobian(eta).xreplace({e: sympy.Integer(0) for e in eta})
    E = np.array(jac.evalf(), dtype=float)
    if not np.all(np.isfinite(E)):
        raise ValueError("the Jacobian of q0 at 0 is not finite")
    return E


def _kind(exprs, eta) -> tuple[str, int]:
    """("linear" | "polynomial" | "smooth", polynomial degree or 0)."""
    if not all(q.is_polynomial(*eta) for q in exprs):
        return "smooth", 0
    degree = max(sympy.Poly(q, *eta).total_degree() for q in exprs)
    return ("linear" if degree <= 1 else "polynomial"), degree


def numeric_map(q0: Sequence, eta: Sequence, values: Mapping = _NO_VALUES) -> Callable[[np.ndarray], np.ndarray]:
    """Vectorized numpy version of q0 (values substituted).

    Parameters
    ----------
    q0 : sequence of sympy.Expr, length m
    eta : sequence of sympy.Symbol, length m
    values : mapping of sympy.Symbol (or name) to float, optional
        Values of the other symbols of q0.

    Returns
    -------
    callable
        ``f(X)`` with X of shape (N, m) returns q0 at each row, shape (N, m).
    """
    exprs, eta = _prepare(q0, eta, values)
    return _compile(exprs, eta)


def _compile(exprs, eta) -> Callable[[np.ndarray], np.ndarray]:
    rows = lambdify_rows(eta, exprs)

    def evaluate(X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        with np.errstate(all="ignore"):
            return rows(*X.T)

    return evaluate


def _spectral_radius(E: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(E))))


def _lyapunov(E: np.ndarray) -> np.ndarray:
    """P with E'PE - P = -I, normalized to lambda_max(P) = 1, shape (n, n)."""
    P = scipy.linalg.solve_discrete_lyapunov(E.T, np.eye(E.shape[0]))
    P = 0.5 * (P + P.T)
    return P / np.linalg.eigvalsh(P).max()


# --------------------------------------------------------------------------------------
# public entry points
# --------------------------------------------------------------------------------------


def certify_map(
    q0: Sequence[sympy.Expr],
    eta: Sequence[sympy.Symbol],
    values: Mapping = _NO_VALUES,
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
    solver : str, optional
        A cvxpy solver name; default CLARABEL with SCS as the fallback when
        CLARABEL errs or is inaccurate (never when it reports infeasible).
    solver_options : mapping, optional
        Keyword arguments of every ``Problem.solve`` (e.g. ``{"max_iters": 2}``).
    validate : bool
        Also simulate (:func:`validate_region` with its defaults) and store the
        figures in ``validation``.
    seed : int
        Seed of the random points of the checks.

    Returns
    -------
    AttractionResult
        ``certified: False`` with the reason in ``solver_status`` when the
        linearization is not stable, a solve is infeasible or inaccurate at
        every level, or a re-check fails.

    Raises
    ------
    ValueError
        Bad ``method``, a symbol without value, q0(0) != 0, or ``sos`` /
        ``linear`` asked for a map that is not polynomial / linear.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    tol = tolerances or DEFAULT_TOLERANCES
    exprs, eta = _prepare(q0, eta, values)
    kind, poly_degree = _kind(exprs, eta)
    chosen = _choose_method(method, kind)
    E = _linearization(exprs, eta)
    f = _compile(exprs, eta)
    radius = _spectral_radius(E)
    if radius >= 1.0 - tol.stability:
        return _refusal(chosen, f"linearization at 0 not stable (spectral radius {radius:.6g} >= 1): "
                                "no quadratic Lyapunov certificate exists")
    solve = _SolveOptions(solver, dict(solver_options or {}))
    if chosen == "linear":
        result = _certify_linear(E, tol)
    elif chosen == "sos":
        result = _certify_sos(exprs, eta, E, f, max(degree, 2 * poly_degree - 2), tol, solve, seed)
    else:
        result = _certify_sector(exprs, eta, E, tol, solve)
    if result.certified and not result.unbounded:
        result = _with_dense_check(result, f, tol, seed)
    if result.certified and validate:
        simulation = validate_region(result, f, seed=seed)
        result = replace(result, validation={**result.validation, **simulation})
    return result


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


def attraction_of_zero_dynamics(zero: ZeroDynamics, values: Mapping, **options) -> AttractionResult:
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
        ``certified: False``, method ``"none"`` when q0 was not computed.
    """
    if zero.q0 is None:
        return _refusal("none", "zero-dynamics map q0 not available (it is computed only for "
                                "small polynomial models): no region")
    return certify_map(zero.q0, zero.eta_symbols, values, **options)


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
        starts = _uniform_in_ellipsoid(P, result.level, samples, rng)
    inside_ok = _converges(q0_numeric, starts, steps)
    points = _box_points(box, grid, rng)
    converged = _converges(q0_numeric, points, steps)
    certified = np.ones(len(points), bool) if result.unbounded else _in_set(P, result.level, points)
    return {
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


# --------------------------------------------------------------------------------------
# simulation and dense checks
# --------------------------------------------------------------------------------------


def _inverse_sqrt(P: np.ndarray) -> np.ndarray:
    """P^(-1/2), shape (n, n)."""
    eig, vec = np.linalg.eigh(P)
    return (vec / np.sqrt(eig)) @ vec.T


def _uniform_in_ellipsoid(P, level, count, rng) -> np.ndarray:
    """Uniform points in {x' P x <= level}, shape (count, n)."""
    n = P.shape[0]
    directions = rng.standard_normal((count, n))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = rng.uniform(size=(count, 1)) ** (1.0 / n)
    return np.sqrt(level) * (radii * directions) @ _inverse_sqrt(P)


def _in_set(P, level, points) -> np.ndarray:
    return np.einsum("ni,ij,nj->n", points, P, points) <= level


def _box_points(box, grid, rng) -> np.ndarray:
    """Grid over the box (m <= 3) or grid**3 uniform points, shape (N, m)."""
    m = box.shape[0]
    if m > 3:
        return rng.uniform(box[:, 0], box[:, 1], size=(grid**3, m))
    axes = [np.linspace(lo, hi, grid) for lo, hi in box]
    return np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)


def _converges(f, X, steps) -> np.ndarray:
    """Whether each row of X reaches |eta| < 1e-6 within ``steps`` iterations, shape (N,)."""
    X = np.array(X, dtype=float)
    active = np.ones(len(X), bool)
    with np.errstate(all="ignore"):
        for _ in range(steps):
            index = np.flatnonzero(active)
            if index.size == 0:
                break
            Y = f(X[index])
            bad = ~np.all(np.isfinite(Y), axis=1) | (np.linalg.norm(Y, axis=1) > _DIVERGED)
            X[index] = np.where(bad[:, None], np.nan, Y)
            active[index[bad]] = False
    norms = np.linalg.norm(X, axis=1)
    return np.isfinite(norms) & (norms < _CONVERGED)


def _sphere_points(n, count, rng) -> np.ndarray:
    """Unit vectors: +-1 (n = 1), equally spaced angles (n = 2), random (n >= 3)."""
    if n == 1:
        return np.array([[1.0], [-1.0]])
    if n == 2:
        angles = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
        return np.stack([np.cos(angles), np.sin(angles)], axis=1)
    points = rng.standard_normal((count, n))
    return points / np.linalg.norm(points, axis=1, keepdims=True)


def _decrease(f, P, X) -> np.ndarray:
    """W(q0(X)) - W(X), shape (N,)."""
    Y = f(X)
    return np.einsum("ni,ij,nj->n", Y, P, Y) - np.einsum("ni,ij,nj->n", X, P, X)


def _dense_margins(f, P, level, tol, seed) -> dict:
    """Sampled W(q0) - W on the boundary W = c and on interior shells (relative margins)."""
    rng = np.random.default_rng(seed)
    n = P.shape[0]
    root = _inverse_sqrt(P)
    boundary = np.sqrt(level) * _sphere_points(n, tol.boundary_points, rng) @ root
    with np.errstate(all="ignore"):
        on_boundary = _decrease(f, P, boundary)
        fractions = np.linspace(0.0, 1.0, tol.interior_shells + 1)[1:]
        ratios = []
        for fraction in fractions:
            shell = np.sqrt(fraction * level) * _sphere_points(n, tol.shell_points, rng) @ root
            ratios.append(np.max(_decrease(f, P, shell)) / (fraction * level))
    worst_boundary = float(np.max(on_boundary)) if np.all(np.isfinite(on_boundary)) else math.inf
    worst_ratio = float(np.max(ratios)) if np.all(np.isfinite(ratios)) else math.inf
    return {
        "boundary_points": len(boundary),
        "boundary_margin": -worst_boundary / level,
        "interior_margin": -worst_ratio,
    }


def _with_dense_check(result: AttractionResult, f, tol, seed) -> AttractionResult:
    """Add the dense sampled check; a failure withdraws the region."""
    P = np.array(result.P, dtype=float)
    dense = _dense_margins(f, P, result.level, tol, seed)
    recheck = {**result.validation["recheck"], **dense}
    if dense["boundary_margin"] <= 0 or dense["interior_margin"] <= 0:
        return _refusal(result.method, f"re-check failed: W(q0) - W >= 0 at a sampled point of the "
                                       f"set (margins {dense})", _smallest_margin(recheck))
    return replace(result, margin=_smallest_margin(recheck), validation={"recheck": recheck})


# --------------------------------------------------------------------------------------
# linear maps
# --------------------------------------------------------------------------------------


def _certify_linear(E: np.ndarray, tol: AttractionTolerances) -> AttractionResult:
    """Unbounded region of a stable linear map, P from E'PE - P = -I (re-checked)."""
    P = _lyapunov(E)
    eig_P = np.linalg.eigvalsh(P)
    decrease = np.linalg.eigvalsh(P - E.T @ P @ E)
    recheck = {"P_margin": float(eig_P.min() / eig_P.max()), "decrease_margin": float(decrease.min())}
    if min(recheck.values()) <= tol.psd_margin:
        return _refusal("linear", f"re-check failed: {recheck}", _smallest_margin(recheck))
    n = E.shape[0]
    return AttractionResult(
        certified=True, unbounded=True, P=_rows(P), level=None, semi_axes=(math.inf,) * n,
        extent=(math.inf,) * n, ball_radius=math.inf, method="linear",
        solver_status="exact (discrete Lyapunov equation)", margin=_smallest_margin(recheck),
        validation={"recheck": recheck},
    )


# --------------------------------------------------------------------------------------
# solving
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _SolveOptions:
    """Which solver(s) and options."""

    solver: str | None
    options: dict


@dataclass(frozen=True)
class _Outcome:
    """``kind`` is "optimal", "infeasible" or "failed"; ``status`` is readable."""

    kind: str
    status: str


def _solve(problem, how: _SolveOptions) -> _Outcome:
    """Solve with CLARABEL, falling back to SCS unless CLARABEL proved infeasibility.

    Only cvxpy's ``optimal`` counts as a solution; ``optimal_inaccurate`` and
    every other status is a failure (reported, never used).  Solver warnings
    are recorded in the status of a failure rather than raised: the status is
    what is checked.
    """
    import cvxpy as cp

    names = (how.solver,) if how.solver else ("CLARABEL", "SCS")
    notes = []
    for name in names:
        options = dict(_SCS_DEFAULTS) if name == "SCS" else {}
        options.update(how.options)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                problem.solve(solver=name, **options)
            except cp.error.SolverError as exc:
                notes.append(f"{name}: solver error ({exc})")
                continue
        if problem.status == cp.OPTIMAL:
            return _Outcome("optimal", f"optimal ({name})")
        if problem.status == cp.INFEASIBLE:
            return _Outcome("infeasible", f"infeasible ({name})")
        extra = f"; warning: {caught[0].message}" if caught else ""
        notes.append(f"{problem.status} ({name}){extra}")
    return _Outcome("failed", "; ".join(notes))


# --------------------------------------------------------------------------------------
# polynomials (dicts exponent tuple -> float) and the SOS operators
# --------------------------------------------------------------------------------------


def _monomials(n: int, low: int, high: int) -> tuple:
    """Exponent tuples of all monomials in n variables of degree low..high."""
    out = []
    for degree in range(low, high + 1):
        for combo in combinations_with_replacement(range(n), degree):
            exponent = [0] * n
            for i in combo:
                exponent[i] += 1
            out.append(tuple(exponent))
    return tuple(out)


def _add_exp(a: tuple, b: tuple) -> tuple:
    return tuple(x + y for x, y in zip(a, b))


def _unit(n: int, i: int) -> tuple:
    return tuple(1 if k == i else 0 for k in range(n))


def _poly_mul(a: dict, b: dict) -> dict:
    out: dict = {}
    for ea, ca in a.items():
        for eb, cb in b.items():
            e = _add_exp(ea, eb)
            out[e] = out.get(e, 0.0) + ca * cb
    return out


def _poly_add(*terms) -> dict:
    """Sum of ``(scale, poly)`` pairs."""
    out: dict = {}
    for scale, poly in terms:
        for e, c in poly.items():
            out[e] = out.get(e, 0.0) + scale * c
    return out


def _gram_poly(basis: tuple, G: np.ndarray) -> dict:
    """z' G z for the monomial vector z = basis."""
    out: dict = {}
    for i, bi in enumerate(basis):
        for j, bj in enumerate(basis):
            e = _add_exp(bi, bj)
            out[e] = out.get(e, 0.0) + G[i, j]
    return out


def _quadratic_poly(P: np.ndarray) -> dict:
    """eta' P eta."""
    n = P.shape[0]
    return _gram_poly(tuple(_unit(n, i) for i in range(n)), P)


@dataclass(frozen=True)
class _SosData:
    """The fixed part of the SOS programs of one (scaled) polynomial map.

    Attributes
    ----------
    n : int
    q : tuple of dict
        The map's components as polynomials (float coefficients).
    gram_basis, mult_basis : tuple of exponent tuples
        z (degree 1..d_z) and z_s (degree 1..d_s/2).
    index : dict
        Monomial (degree 2..2 d_z) -> row.
    A_gram : scipy.sparse matrix, shape (M, K^2)
        Coefficients of z' G z from vec(G) (column-major).
    A_mult : scipy.sparse matrix, shape (M, Ks^2)
        Coefficients of s = z_s' S z_s from vec(S).
    dW : ndarray, shape (M, n^2)
        Coefficients of W(q0) - W from vec(P).
    norm2 : ndarray, shape (M,)
        Coefficients of |eta|^2.
    """

    n: int
    q: tuple
    gram_basis: tuple
    mult_basis: tuple
    index: dict
    A_gram: object
    A_mult: object
    dW: np.ndarray
    norm2: np.ndarray

    def vector(self, poly: dict) -> np.ndarray:
        """Coefficient vector over ``index``, shape (M,) (every monomial must be indexed)."""
        out = np.zeros(len(self.index))
        for e, c in poly.items():
            out[self.index[e]] += c
        return out

    def pair_operator(self, basis: tuple, factor: dict) -> scipy.sparse.csr_matrix:
        """Matrix, shape (M, len(basis)^2): vec(X) -> coefficients of factor * z_b' X z_b."""
        K = len(basis)
        rows, cols, vals = [], [], []
        for i, bi in enumerate(basis):
            for j, bj in enumerate(basis):
                base = _add_exp(bi, bj)
                for e, c in factor.items():
                    rows.append(self.index[_add_exp(base, e)])
                    cols.append(i + j * K)
                    vals.append(c)
        return scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(len(self.index), K * K))


def _sos_data(exprs, eta, degree: int) -> _SosData:
    """Build the operators of the SOS programs for a polynomial map.

    Parameters
    ----------
    exprs : tuple of sympy.Expr
        Polynomial components in ``eta``.
    eta : tuple of sympy.Symbol
    degree : int
        Degree of the multiplier s (rounded up to even).

    Returns
    -------
    _SosData
    """
    n = len(eta)
    polys = [sympy.Poly(q, *eta) for q in exprs]
    d = max(p.total_degree() for p in polys)
    half_s = max(1, (degree + 1) // 2)
    d_z = max(d, half_s + 1)
    q = tuple({e: float(c) for e, c in p.terms() if c != 0} for p in polys)
    gram_basis = _monomials(n, 1, d_z)
    mult_basis = _monomials(n, 1, half_s)
    index = {e: k for k, e in enumerate(_monomials(n, 2, 2 * d_z))}
    one = {tuple([0] * n): 1.0}
    data = _SosData(n, q, gram_basis, mult_basis, index, None, None, np.zeros(0), np.zeros(0))
    dW = np.zeros((len(index), n * n))
    for i in range(n):
        for j in range(n):
            square = {_add_exp(_unit(n, i), _unit(n, j)): 1.0}
            dW[:, i + j * n] = data.vector(_poly_add((1.0, _poly_mul(q[i], q[j])), (-1.0, square)))
    norm2 = data.vector(_quadratic_poly(np.eye(n)))
    return replace(data, A_gram=data.pair_operator(gram_basis, one),
                   A_mult=data.pair_operator(mult_basis, one), dW=dW, norm2=norm2)


@dataclass(frozen=True)
class _SosCertificate:
    """W = eta' P eta, level c, multiplier Gram S and Gram G (scaled coordinates)."""

    P: np.ndarray
    level: float
    S: np.ndarray
    G: np.ndarray
    eps: float
    status: str


def _psd_part(X: np.ndarray) -> np.ndarray:
    """Projection of sym(X) on the PSD cone."""
    eig, vec = np.linalg.eigh(0.5 * (X + X.T))
    return (vec * np.clip(eig, 0.0, None)) @ vec.T


def _spread(data: _SosData, residual: dict) -> np.ndarray:
    """Symmetric R, shape (K, K), with z' R z = residual (one basis pair per monomial)."""
    basis = data.gram_basis
    pairs: dict = {}
    for i, bi in enumerate(basis):
        for j in range(i, len(basis)):
            pairs.setdefault(_add_exp(bi, basis[j]), (i, j))
            if i == j:
                pairs[_add_exp(bi, bi)] = (i, i)
    R = np.zeros((len(basis), len(basis)))
    for e, r in residual.items():
        i, j = pairs[e]
        R[i, j] += r / 2
        R[j, i] += r / 2
    return R


def _recheck_sos(data: _SosData, cert: _SosCertificate, tol: AttractionTolerances) -> dict:
    """Numpy re-check of an SOS certificate (independent polynomial arithmetic).

    Returns
    -------
    dict
        ``P_margin`` (lambda_min / lambda_max of P), ``gram_margin``
        ((lambda_min(G) - ||R||_2) / max(1, ||G||_2)), ``residual_norm``,
        ``multiplier_min_eig`` (before the PSD projection), ``passed``.
    """
    P = 0.5 * (cert.P + cert.P.T)
    eig_P = np.linalg.eigvalsh(P)
    S = _psd_part(cert.S)
    s = _gram_poly(data.mult_basis, S)
    W = _quadratic_poly(P)
    qPq = _poly_add(*((P[i, j], _poly_mul(data.q[i], data.q[j])) for i in range(data.n) for j in range(data.n)))
    target = _poly_add((-1.0, qPq), (1.0, W), (-cert.eps, _quadratic_poly(np.eye(data.n))),
                       (-cert.level, s), (1.0, _poly_mul(s, W)))
    G = 0.5 * (cert.G + cert.G.T)
    residual = _poly_add((1.0, target), (-1.0, _gram_poly(data.gram_basis, G)))
    R = _spread(data, residual)
    norm_R = float(np.linalg.norm(R, 2))
    scale = max(1.0, float(np.linalg.norm(G, 2)))
    gram_margin = (float(np.linalg.eigvalsh(G).min()) - norm_R) / scale
    p_margin = float(eig_P.min() / eig_P.max())
    return {
        "P_margin": p_margin,
        "gram_margin": gram_margin,
        "residual_norm": norm_R,
        "multiplier_min_eig": float(np.linalg.eigvalsh(0.5 * (cert.S + cert.S.T)).min()),
        "passed": bool(p_margin > tol.psd_margin and gram_margin > tol.psd_margin),
    }


# --------------------------------------------------------------------------------------
# the SOS method
# --------------------------------------------------------------------------------------


def _level_problem(data: _SosData, P: np.ndarray, tol: AttractionTolerances):
    """The feasibility problem in (S, G) for fixed P, parametric in the level c."""
    import cvxpy as cp

    K, Ks = len(data.gram_basis), len(data.mult_basis)
    G = cp.Variable((K, K), symmetric=True)
    S = cp.Variable((Ks, Ks), symmetric=True)
    level = cp.Parameter(nonneg=True, value=1.0)
    b0 = -(data.dW @ P.ravel(order="F")) - tol.decrease * data.norm2
    times_W = data.pair_operator(data.mult_basis, _quadratic_poly(P))
    vS = cp.vec(S, order="F")
    constraints = [
        data.A_gram @ cp.vec(G, order="F") == b0 - level * (data.A_mult @ vS) + times_W @ vS,
        G >> tol.gram_floor * np.eye(K),
        S >> 0,
    ]
    return cp.Problem(cp.Minimize(0), constraints), level, G, S


def _try_level(program, data, P, c, tol, how) -> tuple:
    """(certificate, recheck) at level c, or (None, reason)."""
    problem, level, G, S = program
    level.value = c
    outcome = _solve(problem, how)
    if outcome.kind != "optimal":
        return None, f"{outcome.status} at level {c:.6g}"
    cert = _SosCertificate(P, c, np.array(S.value), np.array(G.value), tol.decrease, outcome.status)
    check = _recheck_sos(data, cert, tol)
    if not check["passed"]:
        return None, f"{outcome.status} but re-check failed at level {c:.6g}: {check}"
    return cert, check


def _largest_level(data, P, start, tol, how) -> tuple:
    """Bisection (geometric) on c with P fixed.

    Returns
    -------
    (certificate, recheck) or (None, reason)
        The certificate at the largest certified level found.
    """
    program = _level_problem(data, P, tol)
    low_cap, high_cap = tol.level_range
    c = float(np.clip(start, low_cap, high_cap))
    best, note = _try_level(program, data, P, c, tol, how)
    lo = hi = None
    if best is not None:
        lo, best = c, (best, note)
        while c * 2 <= high_cap:
            c *= 2
            cert, check = _try_level(program, data, P, c, tol, how)
            if cert is None:
                hi = c
                break
            lo, best = c, (cert, check)
    else:
        hi, reason = c, note
        while c / 4 >= low_cap:
            c /= 4
            cert, check = _try_level(program, data, P, c, tol, how)
            if cert is not None:
                lo, best = c, (cert, check)
                break
            hi, reason = c, check
        if best is None:
            return None, f"no certified level down to {c:.3g} (last: {reason})"
    while hi is not None and hi / lo > 1 + tol.level_rtol:
        mid = math.sqrt(lo * hi)
        cert, check = _try_level(program, data, P, mid, tol, how)
        if cert is None:
            hi = mid
        else:
            lo, best = mid, (cert, check)
    return best


def _reshape(data: _SosData, cert: _SosCertificate, tol, how) -> np.ndarray | None:
    """With the multiplier fixed, the P (level 1) of largest smallest semi-axis.

    The certificate at level c with normalized P is, divided by c, a
    certificate at level 1 for P / c: this P is feasible, and the problem
    (linear in P and G for fixed s) minimizes lambda_max(P) (plus a small
    trace tie-break).  Returns None when the solve fails.
    """
    import cvxpy as cp

    n, K = data.n, len(data.gram_basis)
    c = cert.level
    s = _gram_poly(data.mult_basis, _psd_part(cert.S))
    P = cp.Variable((n, n), symmetric=True)
    G = cp.Variable((K, K), symmetric=True)
    t = cp.Variable()
    vP = cp.vec(P, order="F")
    s_times = data.pair_operator(tuple(_unit(n, i) for i in range(n)), s)
    rhs = -(data.dW @ vP) - (cert.eps / c) * data.norm2 - data.vector(s) + s_times @ vP
    constraints = [
        data.A_gram @ cp.vec(G, order="F") == rhs,
        G >> (tol.gram_floor / c) * np.eye(K),
        P >> (tol.decrease / c) * np.eye(n),
        P << t * np.eye(n),
    ]
    problem = cp.Problem(cp.Minimize(t + _SHAPE_TRACE_WEIGHT * cp.trace(P) / n), constraints)
    outcome = _solve(problem, how)
    if outcome.kind != "optimal" or P.value is None:
        return None
    P_new = 0.5 * (P.value + P.value.T)
    return P_new if np.linalg.eigvalsh(P_new).min() > 0 else None


def _scale_estimate(f, P, n, rng) -> float:
    """Rough radius where W(q0) - W first becomes >= 0 along sampled directions.

    A conditioning device for the SOS programs only (sampling, not a bound).
    """
    directions = _sphere_points(n, 256, rng) @ _inverse_sqrt(P)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for radius in np.geomspace(1e-4, 1e4, 97):
        with np.errstate(all="ignore"):
            decrease = _decrease(f, P, radius * directions)
        if not np.all(np.isfinite(decrease)) or np.max(decrease) >= 0:
            return float(radius)
    return 1e4


def _scaled(exprs, eta, sigma: float) -> tuple:
    """q0 in zeta = eta / sigma: q0(sigma zeta) / sigma."""
    exact = sympy.Rational(repr(sigma))
    return tuple(sympy.expand(q.xreplace({e: exact * e for e in eta}) / exact) for q in exprs)


def _certify_sos(exprs, eta, E, f, degree, tol, how, seed) -> AttractionResult:
    """SOS certificate with alternating level bisection and P reshaping."""
    n = len(eta)
    rng = np.random.default_rng(seed)
    P = _lyapunov(E)
    sigma = _scale_estimate(f, P, n, rng)
    data = _sos_data(_scaled(exprs, eta, sigma), eta, degree)
    best, start, note = None, 1.0, ""
    for _ in range(tol.alternations):
        found = _largest_level(data, P, start, tol, how)
        if found[0] is None:
            note = found[1]
            break
        cert = found
        improved = best is None or cert[0].level > best[0].level * (1 + tol.radius_rtol) ** 2
        if best is None or cert[0].level > best[0].level:
            best = cert
        if not improved:
            break
        P_new = _reshape(data, cert[0], tol, how)
        if P_new is None:
            break
        top = np.linalg.eigvalsh(P_new).max()
        P, start = P_new / top, 1.0 / top
    if best is None:
        return _refusal("sos", f"no SOS certificate: {note}")
    cert, check = best
    recheck = {k: v for k, v in check.items() if k != "passed"}
    recheck["scale"] = sigma
    return _region(cert.P, cert.level * sigma**2, "sos", cert.status, recheck)


# --------------------------------------------------------------------------------------
# interval arithmetic on sympy expressions (vectorized over boxes)
# --------------------------------------------------------------------------------------


def _widen(lo, hi, ulps: int = 1) -> tuple:
    """Outward rounding by ``ulps`` units in the last place; NaN becomes (-inf, inf)."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    bad = np.isnan(lo) | np.isnan(hi)
    lo = lo - ulps * np.abs(np.spacing(lo))
    hi = hi + ulps * np.abs(np.spacing(hi))
    return np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)


def _iv_mul(a, b) -> tuple:
    with np.errstate(invalid="ignore"):
        products = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    undefined = np.isnan(products).any(axis=0)  # 0 * inf: give up on that box
    lo = np.where(undefined, -np.inf, products.min(axis=0))
    hi = np.where(undefined, np.inf, products.max(axis=0))
    return _widen(lo, hi)


def _iv_reciprocal(a) -> tuple:
    straddles = (a[0] <= 0) & (a[1] >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lo, hi = 1.0 / a[1], 1.0 / a[0]
    lo, hi = _widen(lo, hi)
    return np.where(straddles, -np.inf, lo), np.where(straddles, np.inf, hi)


def _iv_integer_power(a, k: int, ulps: int) -> tuple:
    if k == 0:
        return np.ones_like(a[0]), np.ones_like(a[1])
    if k < 0:
        return _iv_reciprocal(_iv_integer_power(a, -k, ulps))
    lo_p, hi_p = np.power(a[0], k), np.power(a[1], k)
    if k % 2:
        return _widen(lo_p, hi_p, ulps)
    straddles = (a[0] <= 0) & (a[1] >= 0)
    lo = np.where(straddles, 0.0, np.minimum(lo_p, hi_p))
    lo, hi = _widen(lo, np.maximum(lo_p, hi_p), ulps)
    return np.maximum(lo, 0.0), hi


def _iv_monotone(fn, a, ulps) -> tuple:
    with np.errstate(all="ignore"):
        return _widen(fn(a[0]), fn(a[1]), ulps)


def _iv_periodic(fn, a, peak: float, trough: float, ulps) -> tuple:
    """sin/cos: the end values, or +-1 when a peak/trough point lies in the interval."""
    period = 2 * np.pi
    slack = 1e-9 * (1 + np.abs(a[1]))
    with np.errstate(all="ignore"):
        lo_v, hi_v = fn(a[0]), fn(a[1])
        has_peak = peak + period * np.ceil((a[0] - peak) / period) <= a[1] + slack
        has_trough = trough + period * np.ceil((a[0] - trough) / period) <= a[1] + slack
    lo, hi = _widen(np.minimum(lo_v, hi_v), np.maximum(lo_v, hi_v), ulps)
    wide = ~np.isfinite(a[0]) | ~np.isfinite(a[1])
    lo = np.where(has_trough | wide, -1.0, np.maximum(lo, -1.0))
    hi = np.where(has_peak | wide, 1.0, np.minimum(hi, 1.0))
    return lo, hi


def _iv_function(expr, a, ulps) -> tuple:
    """Enclosure of a one-argument elementary function."""
    if isinstance(expr, (sympy.exp, sympy.tanh, sympy.atan, sympy.sinh, sympy.asinh)):
        fn = {sympy.exp: np.exp, sympy.tanh: np.tanh, sympy.atan: np.arctan,
              sympy.sinh: np.sinh, sympy.asinh: np.arcsinh}[type(expr)]
        return _iv_monotone(fn, a, ulps)
    if isinstance(expr, sympy.log):
        lo, hi = _iv_monotone(np.log, (np.maximum(a[0], 0.0), a[1]), ulps)
        return np.where(a[0] > 0, lo, -np.inf), hi
    if isinstance(expr, sympy.sin):
        return _iv_periodic(np.sin, a, np.pi / 2, -np.pi / 2, ulps)
    if isinstance(expr, sympy.cos):
        return _iv_periodic(np.cos, a, 0.0, np.pi, ulps)
    if isinstance(expr, sympy.cosh):
        lo_v, hi_v = _iv_monotone(np.cosh, (np.abs(a[0]), np.abs(a[1])), ulps)
        straddles = (a[0] <= 0) & (a[1] >= 0)
        return np.where(straddles, 1.0, np.minimum(lo_v, hi_v)), np.maximum(lo_v, hi_v)
    if isinstance(expr, sympy.Abs):
        straddles = (a[0] <= 0) & (a[1] >= 0)
        lo = np.where(straddles, 0.0, np.minimum(np.abs(a[0]), np.abs(a[1])))
        return lo, np.maximum(np.abs(a[0]), np.abs(a[1]))
    raise ValueError(f"sector method: no interval enclosure for {type(expr).__name__}")


def _iv_pow(expr, env, ulps) -> tuple:
    base = _interval(expr.base, env, ulps)
    exponent = expr.exp
    if exponent.is_Integer:
        return _iv_integer_power(base, int(exponent), ulps)
    if exponent.is_Rational:
        value = float(exponent)
        defined = base[0] > 0 if value < 0 else base[0] >= 0
        with np.errstate(all="ignore"):
            ends = np.power(np.maximum(base[0], 0.0), value), np.power(np.maximum(base[1], 0.0), value)
        lo, hi = _widen(np.minimum(*ends), np.maximum(*ends), ulps)
        return np.where(defined, lo, -np.inf), np.where(defined, hi, np.inf)
    return _interval(sympy.exp(exponent * sympy.log(expr.base)), env, ulps)


def _interval(expr, env: dict, ulps: int) -> tuple:
    """Enclosure (lo, hi) of a sympy expression over boxes, arrays of shape (B,).

    Parameters
    ----------
    expr : sympy.Expr
    env : dict
        Symbol -> (lo, hi) arrays of shape (B,).
    ulps : int
        Outward rounding of elementary functions.
    """
    shape = next(iter(env.values()))[0].shape
    if expr.is_Symbol:
        return env[expr]
    if not expr.free_symbols:
        value = float(expr.evalf(30))
        lo, hi = _widen(np.full(shape, value), np.full(shape, value), 1)
        return (lo, hi) if not expr.is_Integer else (np.full(shape, value), np.full(shape, value))
    if expr.is_Add:
        lo, hi = np.zeros(shape), np.zeros(shape)
        for term in expr.args:
            t_lo, t_hi = _interval(term, env, ulps)
            lo, hi = _widen(lo + t_lo, hi + t_hi)
        return lo, hi
    if expr.is_Mul:
        out = (np.ones(shape), np.ones(shape))
        for factor in expr.args:
            out = _iv_mul(out, _interval(factor, env, ulps))
        return out
    if expr.is_Pow:
        return _iv_pow(expr, env, ulps)
    if isinstance(expr, sympy.Function) and len(expr.args) == 1:
        return _iv_function(expr, _interval(expr.args[0], env, ulps), ulps)
    raise ValueError(f"sector method: no interval enclosure for {expr}")


# --------------------------------------------------------------------------------------
# the sector method
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Hessian:
    """Second derivatives d^2 q_i / d eta_j d eta_k (j <= k) and the sub-box count."""

    eta: tuple
    entries: tuple  # ((i, j, k, expr), ...)
    subdivisions: int


def _hessian(exprs, eta) -> _Hessian:
    n = len(eta)
    entries = []
    for i, q in enumerate(exprs):
        for j in range(n):
            first = sympy.diff(q, eta[j])
            for k in range(j, n):
                second = sympy.diff(first, eta[k])
                if second != 0:
                    entries.append((i, j, k, second))
    subdivisions = max(2, round(256 ** (1.0 / n)))
    return _Hessian(tuple(eta), tuple(entries), subdivisions)


def _hessian_bound(hess: _Hessian, half_widths: np.ndarray, ulps: int) -> float:
    """L with |q0(eta) - E eta| <= (L/2) |eta|^2 on the box prod [-w_i, w_i].

    L = sqrt(sum_i ||H_i||_2^2) with (H_i)_jk the interval bound of
    |d^2 q_i / d eta_j d eta_k| over the box (maximum over sub-boxes).
    """
    n = len(hess.eta)
    m = 1 + max((i for i, _, _, _ in hess.entries), default=0)
    edges = [np.linspace(-w, w, hess.subdivisions + 1) for w in half_widths]
    cells = np.stack([a.ravel() for a in np.meshgrid(*[np.arange(hess.subdivisions)] * n, indexing="ij")], axis=1)
    env = {e: (edges[d][cells[:, d]], edges[d][cells[:, d] + 1]) for d, e in enumerate(hess.eta)}
    bound = np.zeros((m, n, n))
    for i, j, k, expr in hess.entries:
        lo, hi = _interval(expr, env, ulps)
        value = float(np.max(np.maximum(np.abs(lo), np.abs(hi))))
        bound[i, j, k] = bound[i, k, j] = value if math.isfinite(value) else math.inf
    if not np.all(np.isfinite(bound)):
        return math.inf
    return float(np.sqrt(sum(np.linalg.norm(b, 2) ** 2 for b in bound))) * (1 + 1e-12)


def _robust_matrix(E, P, lam, gamma) -> np.ndarray:
    """[[E'PE - P + lam gamma^2 I, E'P], [PE, P - lam I]], shape (2n, 2n)."""
    n = E.shape[0]
    eye = np.eye(n)
    return np.block([[E.T @ P @ E - P + lam * gamma**2 * eye, E.T @ P], [P @ E, P - lam * eye]])


def _robust_lmi(E, gamma, tol, how) -> tuple:
    """The roundest P (P >= I, min cond) with the robust LMI for ||Delta|| <= gamma.

    Returns
    -------
    (P, lam, status, recheck) or (None, None, status, None)
        P normalized to lambda_max(P) = 1 (and lam with it: the LMI is
        homogeneous), re-checked after the normalization.
    """
    import cvxpy as cp

    n = E.shape[0]
    P = cp.Variable((n, n), symmetric=True)
    lam = cp.Variable(nonneg=True)
    kappa = cp.Variable()
    eye = np.eye(n)
    M = cp.bmat([[E.T @ P @ E - P + lam * gamma**2 * eye, E.T @ P], [P @ E, P - lam * eye]])
    constraints = [P >> eye, P << kappa * eye, 0.5 * (M + M.T) << -tol.lmi_floor * np.eye(2 * n)]
    outcome = _solve(cp.Problem(cp.Minimize(kappa), constraints), how)
    if outcome.kind != "optimal" or P.value is None:
        return None, None, outcome.status, None
    scale = float(np.linalg.eigvalsh(0.5 * (P.value + P.value.T)).max())
    P_val = 0.5 * (P.value + P.value.T) / scale  # normalized: lambda_max(P) = 1
    lam_val = float(lam.value) / scale
    matrix = _robust_matrix(E, P_val, lam_val, gamma)
    eig_P = np.linalg.eigvalsh(P_val)
    recheck = {
        "P_margin": float(eig_P.min() / eig_P.max()),
        "lmi_margin": float(-np.linalg.eigvalsh(matrix).max() / max(1.0, np.linalg.norm(matrix, 2))),
    }
    if lam_val < 0 or min(recheck.values()) <= tol.psd_margin:
        return None, None, f"{outcome.status} but re-check failed: {recheck}", None
    return P_val, lam_val, outcome.status, recheck


def _sector_gamma(hess, P, level, tol) -> tuple:
    """gamma(c) = L(box) rho / 2 for the set {eta' P eta <= c} (slightly inflated)."""
    inflate = 1 + 1e-9
    half_widths = np.sqrt(level * np.diag(np.linalg.inv(P))) * inflate
    rho = math.sqrt(level / np.linalg.eigvalsh(P).min()) * inflate
    L = _hessian_bound(hess, half_widths, tol.rounding_ulps)
    return L * rho / 2, L, rho


def _sector_level(hess, P, gamma, tol) -> tuple:
    """Largest c (bisection, geometric) with gamma(c) <= gamma; (c, L, rho) or None."""
    low_cap, high_cap = tol.level_range

    def fits(c):
        value, L, rho = _sector_gamma(hess, P, c, tol)
        return (value * (1 + tol.sector_slack) <= gamma), (c, L, rho)

    ok, info = fits(1.0)
    lo = hi = None
    best = info if ok else None
    c = 1.0
    if ok:
        lo = c
        while c * 4 <= high_cap:
            c *= 4
            ok, info = fits(c)
            if not ok:
                hi = c
                break
            lo, best = c, info
    else:
        hi = c
        while c / 4 >= low_cap:
            c /= 4
            ok, info = fits(c)
            if ok:
                lo, best = c, info
                break
            hi = c
        if best is None:
            return None
    while hi is not None and hi / lo > 1 + tol.level_rtol:
        mid = math.sqrt(lo * hi)
        ok, info = fits(mid)
        if ok:
            lo, best = mid, info
        else:
            hi = mid
    return best


def _largest_gamma(E, tol, how) -> tuple:
    """Bisection on gamma for the robust LMI; (gamma, last status)."""
    lo, hi = 0.0, 1.0 + np.linalg.norm(E, 2)
    status = "no feasible gamma"
    for _ in range(40):
        if hi - lo <= 1e-3 * hi:
            break
        mid = 0.5 * (lo + hi)
        P, _, note, _ = _robust_lmi(E, mid, tol, how)
        if P is None:
            hi = mid
        else:
            lo = mid
        status = note
    return lo, status


def _certify_sector(exprs, eta, E, tol, how) -> AttractionResult:
    """Sector certificate: interval Hessian bound + robust LMI, best ball radius kept."""
    hess = _hessian(exprs, eta)
    gamma_max, status = _largest_gamma(E, tol, how)
    if gamma_max <= 0:
        return _refusal("sector", f"robust LMI infeasible for every gamma > 0: {status}")
    best = None
    for fraction in _SECTOR_FRACTIONS:
        gamma = fraction * gamma_max
        P, lam, note, recheck = _robust_lmi(E, gamma, tol, how)
        if P is None:
            status = note
            continue
        found = _sector_level(hess, P, gamma, tol)
        if found is None:
            status = f"{note}; gamma(c) > {gamma:.4g} at every level tried"
            continue
        level, L, rho = found
        if best is None or level > best[1]:
            gamma_at = L * rho / 2
            recheck = {**recheck, "sector_margin": 1 - gamma_at / gamma, "gamma": gamma,
                       "hessian_bound": L, "rho": rho, "lambda": lam}
            best = (P, level, note, recheck)
    if best is None:
        return _refusal("sector", f"no sector certificate: {status}")
    P, level, note, recheck = best
    return _region(P, level, "sector", note, recheck)
