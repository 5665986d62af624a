"""The ``sector`` method: a rigorous bound on the remainder q0(eta) - E eta and a robust LMI.

By Taylor's formula with integral remainder, |r(eta)| <= (L / 2) |eta|^2
where L = sqrt(sum_i ||H_i||_2^2) and H_i bounds entrywise the absolute
second derivatives of q0_i over the box containing Omega, obtained by
outward-rounded interval arithmetic on the symbolic second derivatives (over
sub-boxes, :mod:`dtctl.numeric.attraction.interval`).  On Omega,
|eta| <= rho = sqrt(c / lambda_min(P)), so r(eta) = Delta eta with
||Delta|| <= gamma(c) = L rho / 2, and the decrease follows from the robust
LMI (S-procedure, lossless for one constraint)

    [[E'PE - P + lambda gamma^2 I, E'P], [PE, P - lambda I]] < 0,

i.e. (E + Delta)' P (E + Delta) - P < 0 for all ||Delta|| <= gamma.  P is
chosen as round as possible (minimum condition number) for several gamma
below the largest feasible one, and the largest level is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sympy

from dtctl.numeric.attraction.interval import interval
from dtctl.numeric.attraction.result import (
    AttractionResult,
    AttractionTolerances,
    bounded_region,
    refusal,
)
from dtctl.numeric.attraction.solve import SolveOptions, solve

SECTOR_FRACTIONS = (0.2, 0.35, 0.5, 0.65, 0.8, 0.9, 1.0)
"""Candidate gamma / gamma_max."""

SUB_BOXES = 256
"""About this many sub-boxes (a power of the dimension) for the interval bounds."""


@dataclass(frozen=True)
class Hessian:
    """Second derivatives d^2 q_i / d eta_j d eta_k (j <= k) and the sub-box count.

    Attributes
    ----------
    eta : tuple of sympy.Symbol
    entries : tuple of (int, int, int, sympy.Expr)
        The non-zero second derivatives.
    subdivisions : int
        Sub-intervals per coordinate.
    """

    eta: tuple
    entries: tuple
    subdivisions: int


def hessian(exprs, eta) -> Hessian:
    """The symbolic second derivatives of a map.

    Parameters
    ----------
    exprs : sequence of sympy.Expr, length m
    eta : sequence of sympy.Symbol, length m

    Returns
    -------
    Hessian
    """
    n = len(eta)
    entries = []
    for i, q in enumerate(exprs):
        for j in range(n):
            first = sympy.diff(q, eta[j])
            for k in range(j, n):
                second = sympy.diff(first, eta[k])
                if second != 0:
                    entries.append((i, j, k, second))
    subdivisions = max(2, round(SUB_BOXES ** (1.0 / n)))
    return Hessian(tuple(eta), tuple(entries), subdivisions)


def hessian_bound(hess: Hessian, half_widths: np.ndarray, ulps: int) -> float:
    """L with |q0(eta) - E eta| <= (L/2) |eta|^2 on the box prod [-w_i, w_i].

    L = sqrt(sum_i ||H_i||_2^2) with (H_i)_jk the interval bound of
    |d^2 q_i / d eta_j d eta_k| over the box (maximum over sub-boxes,
    :func:`hessian_entry_bounds`).

    Parameters
    ----------
    hess : Hessian
    half_widths : ndarray, shape (m,)
    ulps : int

    Returns
    -------
    float
        inf when an enclosure is unbounded.
    """
    bound = hessian_entry_bounds(hess, half_widths, ulps)
    if not np.all(np.isfinite(bound)):
        return math.inf
    return float(np.sqrt(sum(np.linalg.norm(b, 2) ** 2 for b in bound))) * (1 + 1e-12)


def hessian_entry_bounds(hess: Hessian, half_widths: np.ndarray, ulps: int) -> np.ndarray:
    """H with H[i, j, k] >= |d^2 q_i / d eta_j d eta_k| on the box prod [-w_i, w_i] (outward-rounded intervals).

    Parameters
    ----------
    hess : Hessian
    half_widths : ndarray, shape (m,) or (K, m)
        One box, or K boxes enclosed in one pass over the expressions (their sub-boxes side by side).
    ulps : int

    Returns
    -------
    ndarray, shape (r, m, m) or (K, r, m, m)
        r = 1 + the last row with a non-zero second derivative; inf where an enclosure is unbounded.
    """
    n = len(hess.eta)
    m = 1 + max((i for i, _, _, _ in hess.entries), default=0)
    boxes = np.atleast_2d(np.asarray(half_widths, dtype=float))
    cells = np.stack([a.ravel() for a in np.meshgrid(*[np.arange(hess.subdivisions)] * n, indexing="ij")], axis=1)
    lows, highs = [], []
    for widths in boxes:
        edges = [np.linspace(-w, w, hess.subdivisions + 1) for w in widths]
        lows.append(np.stack([edges[d][cells[:, d]] for d in range(n)]))
        highs.append(np.stack([edges[d][cells[:, d] + 1] for d in range(n)]))
    low, high = np.concatenate(lows, axis=1), np.concatenate(highs, axis=1)
    env = {e: (low[d], high[d]) for d, e in enumerate(hess.eta)}
    bound = np.zeros((len(boxes), m, n, n))
    memo: dict = {}
    for i, j, k, expr in hess.entries:
        lo, hi = interval(expr, env, ulps, memo)
        per_box = np.max(np.maximum(np.abs(lo), np.abs(hi)).reshape(len(boxes), len(cells)), axis=1)
        per_box = np.where(np.isfinite(per_box), per_box, np.inf)
        bound[:, i, j, k] = bound[:, i, k, j] = per_box
    return bound if np.ndim(half_widths) == 2 else bound[0]


def robust_matrix(E, P, lam, gamma) -> np.ndarray:
    """[[E'PE - P + lam gamma^2 I, E'P], [PE, P - lam I]], shape (2n, 2n).

    Parameters
    ----------
    E, P : ndarray, shape (n, n)
    lam, gamma : float

    Returns
    -------
    ndarray, shape (2n, 2n)
    """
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
    outcome = solve(cp.Problem(cp.Minimize(kappa), constraints), how)
    if outcome.kind != "optimal" or P.value is None:
        return None, None, outcome.status, None
    scale = float(np.linalg.eigvalsh(0.5 * (P.value + P.value.T)).max())
    P_val = 0.5 * (P.value + P.value.T) / scale  # normalized: lambda_max(P) = 1
    lam_val = float(lam.value) / scale
    matrix = robust_matrix(E, P_val, lam_val, gamma)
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
    L = hessian_bound(hess, half_widths, tol.rounding_ulps)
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


def certify_sector(exprs, eta, E, tol: AttractionTolerances, how: SolveOptions) -> AttractionResult:
    """Sector certificate: interval Hessian bound + robust LMI, the largest level kept.

    Parameters
    ----------
    exprs : tuple of sympy.Expr
        The map (values substituted).
    eta : tuple of sympy.Symbol
    E : ndarray, shape (m, m)
        Its linearization at 0.
    tol : AttractionTolerances
    how : SolveOptions

    Returns
    -------
    AttractionResult
    """
    hess = hessian(exprs, eta)
    gamma_max, status = _largest_gamma(E, tol, how)
    if gamma_max <= 0:
        return refusal("sector", f"robust LMI infeasible for every gamma > 0: {status}")
    best = None
    for fraction in SECTOR_FRACTIONS:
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
        return refusal("sector", f"no sector certificate: {status}")
    P, level, note, recheck = best
    return bounded_region(P, level, "sector", note, recheck)
