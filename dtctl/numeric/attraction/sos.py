"""The ``sos`` method: sum-of-squares / S-procedure certificates for polynomial maps.

With z(eta) the monomials of degree 1..d_z, a Gram matrix G >= floor I and a
multiplier s(eta) = z_s' S z_s, S >= 0, the coefficients of
``-(W(q0) - W) - eps |eta|^2 - s (c - W)`` must equal those of ``z' G z``.
On {W <= c}, s >= 0 and c - W >= 0, so W(q0) - W <= -eps |eta|^2.  The level
c is bisected with P fixed (linear in s, G); then, with s fixed, P is
re-chosen to maximize the smallest semi-axis (a convex problem); the two
steps alternate.  Every certificate is re-checked with numpy
(:func:`recheck_sos`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sympy

from dtctl.numeric.attraction.geometry import decrease, inverse_sqrt, sphere_points
from dtctl.numeric.attraction.maps import compile_map, lyapunov_matrix
from dtctl.numeric.attraction.polynomials import (
    SosData,
    gram_poly,
    poly_add,
    poly_mul,
    quadratic_poly,
    sos_data,
    unit_exponent,
)
from dtctl.numeric.attraction.result import (
    AttractionResult,
    AttractionTolerances,
    bounded_region,
    refusal,
)
from dtctl.numeric.attraction.solve import SolveOptions, solve

SHAPE_TRACE_WEIGHT = 1e-2
"""Tie-break of the P step: also shrink the other eigenvalues of P."""

BALANCE_CONDITION = 100.0
"""Above this condition number of the Lyapunov P the map is first balanced (see :func:`certify_sos`)."""

FIRST_ORDER_GRAM_SIZE = 20
"""Gram bases larger than this are solved with SCS first (:class:`SolveOptions`)."""

SCS_ONLY_GRAM_SIZE = 40
"""Gram bases larger than this are solved with SCS alone, at most ``SCS_ONLY_ITERATIONS`` iterations.

A 4-coordinate quartic map (the ch3 tracking loop with a wrong frozen
estimate) has a Gram basis of 69 monomials: one CLARABEL solve takes about
14 s, one SCS solve 0.3 s when feasible.  A level SCS cannot certify within
the cap counts as not certified (conservative: never a false region, since
every certificate is re-checked).
"""

SCS_ONLY_ITERATIONS = 10_000
"""Iteration cap of SCS for the largest SOS programs."""


@dataclass(frozen=True)
class SosCertificate:
    """W = eta' P eta, level c, multiplier Gram S and Gram G (scaled coordinates).

    Attributes
    ----------
    P : ndarray, shape (n, n)
    level : float
    S : ndarray, shape (Ks, Ks)
    G : ndarray, shape (K, K)
    eps : float
        The decrease asked for.
    status : str
        The solver's status.
    """

    P: np.ndarray
    level: float
    S: np.ndarray
    G: np.ndarray
    eps: float
    status: str


def psd_part(X: np.ndarray) -> np.ndarray:
    """Projection of sym(X) on the PSD cone."""
    eig, vec = np.linalg.eigh(0.5 * (X + X.T))
    return (vec * np.clip(eig, 0.0, None)) @ vec.T


def _spread(data: SosData, residual: dict) -> np.ndarray:
    """Symmetric R, shape (K, K), with z' R z = residual (one basis pair per monomial)."""
    basis = data.gram_basis
    pairs: dict = {}
    for i, bi in enumerate(basis):
        for j in range(i, len(basis)):
            pairs.setdefault(tuple(a + b for a, b in zip(bi, basis[j])), (i, j))
            if i == j:
                pairs[tuple(2 * a for a in bi)] = (i, i)
    R = np.zeros((len(basis), len(basis)))
    for e, r in residual.items():
        i, j = pairs[e]
        R[i, j] += r / 2
        R[j, i] += r / 2
    return R


def recheck_sos(data: SosData, cert: SosCertificate, tol: AttractionTolerances) -> dict:
    """Numpy re-check of an SOS certificate (independent polynomial arithmetic).

    The multiplier's Gram matrix is projected on the PSD cone (so s is exactly
    SOS), the target polynomial is recomputed from P, c, s, and the
    coefficient residual r = target - z'Gz is spread into a symmetric R with
    z'Rz = r; the target equals z'(G + R)z, which is PSD when
    lambda_min(G) - ||R||_2 > 0 (Weyl).

    Parameters
    ----------
    data : SosData
    cert : SosCertificate
    tol : AttractionTolerances

    Returns
    -------
    dict
        ``P_margin`` (lambda_min / lambda_max of P), ``gram_margin``
        ((lambda_min(G) - ||R||_2) / max(1, ||G||_2)), ``residual_norm``,
        ``multiplier_min_eig`` (before the PSD projection), ``passed``.
    """
    P = 0.5 * (cert.P + cert.P.T)
    eig_P = np.linalg.eigvalsh(P)
    S = psd_part(cert.S)
    s = gram_poly(data.mult_basis, S)
    W = quadratic_poly(P)
    qPq = poly_add(*((P[i, j], poly_mul(data.q[i], data.q[j])) for i in range(data.n) for j in range(data.n)))
    target = poly_add((-1.0, qPq), (1.0, W), (-cert.eps, quadratic_poly(np.eye(data.n))),
                      (-cert.level, s), (1.0, poly_mul(s, W)))
    G = 0.5 * (cert.G + cert.G.T)
    residual = poly_add((1.0, target), (-1.0, gram_poly(data.gram_basis, G)))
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


def _level_problem(data: SosData, P: np.ndarray, tol: AttractionTolerances):
    """The feasibility problem in (S, G) for fixed P, parametric in the level c."""
    import cvxpy as cp

    K, Ks = len(data.gram_basis), len(data.mult_basis)
    G = cp.Variable((K, K), symmetric=True)
    S = cp.Variable((Ks, Ks), symmetric=True)
    level = cp.Parameter(nonneg=True, value=1.0)
    b0 = -(data.dW @ P.ravel(order="F")) - tol.decrease * data.norm2
    times_W = data.pair_operator(data.mult_basis, quadratic_poly(P))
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
    outcome = solve(problem, how)
    if outcome.kind != "optimal":
        return None, f"{outcome.status} at level {c:.6g}"
    cert = SosCertificate(P, c, np.array(S.value), np.array(G.value), tol.decrease, outcome.status)
    check = recheck_sos(data, cert, tol)
    if not check["passed"]:
        return None, f"{outcome.status} but re-check failed at level {c:.6g}: {check}"
    return cert, check


def largest_level(data: SosData, P: np.ndarray, start: float, tol: AttractionTolerances, how: SolveOptions) -> tuple:
    """Bisection (geometric) on c with P fixed.

    Parameters
    ----------
    data : SosData
    P : ndarray, shape (n, n)
    start : float
        The first level tried.
    tol : AttractionTolerances
    how : SolveOptions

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


def _reshape(data: SosData, cert: SosCertificate, tol, how) -> np.ndarray | None:
    """With the multiplier fixed, the P (level 1) of largest smallest semi-axis.

    The certificate at level c with normalized P is, divided by c, a
    certificate at level 1 for P / c: this P is feasible, and the problem
    (linear in P and G for fixed s) minimizes lambda_max(P) (plus a small
    trace tie-break).  Returns None when the solve fails.
    """
    import cvxpy as cp

    n, K = data.n, len(data.gram_basis)
    c = cert.level
    s = gram_poly(data.mult_basis, psd_part(cert.S))
    P = cp.Variable((n, n), symmetric=True)
    G = cp.Variable((K, K), symmetric=True)
    t = cp.Variable()
    vP = cp.vec(P, order="F")
    s_times = data.pair_operator(tuple(unit_exponent(n, i) for i in range(n)), s)
    rhs = -(data.dW @ vP) - (cert.eps / c) * data.norm2 - data.vector(s) + s_times @ vP
    constraints = [
        data.A_gram @ cp.vec(G, order="F") == rhs,
        G >> (tol.gram_floor / c) * np.eye(K),
        P >> (tol.decrease / c) * np.eye(n),
        P << t * np.eye(n),
    ]
    problem = cp.Problem(cp.Minimize(t + SHAPE_TRACE_WEIGHT * cp.trace(P) / n), constraints)
    outcome = solve(problem, how)
    if outcome.kind != "optimal" or P.value is None:
        return None
    P_new = 0.5 * (P.value + P.value.T)
    return P_new if np.linalg.eigvalsh(P_new).min() > 0 else None


def _scale_estimate(f, P, n, rng) -> float:
    """Rough radius where W(q0) - W first becomes >= 0 along sampled directions.

    A conditioning device for the SOS programs only (sampling, not a bound).
    """
    directions = sphere_points(n, 256, rng) @ inverse_sqrt(P)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for radius in np.geomspace(1e-4, 1e4, 97):
        with np.errstate(all="ignore"):
            change = decrease(f, P, radius * directions)
        if not np.all(np.isfinite(change)) or np.max(change) >= 0:
            return float(radius)
    return 1e4


def _scaled(exprs, eta, sigma: float) -> tuple:
    """q0 in zeta = eta / sigma: q0(sigma zeta) / sigma."""
    exact = sympy.Rational(repr(sigma))
    return tuple(sympy.expand(q.xreplace({e: exact * e for e in eta}) / exact) for q in exprs)


def _balance(exprs, eta, E):
    """Conjugate the map by an exact rational matrix that makes its Lyapunov P round.

    With L a rational approximation of P^(-1/2) (P from E'PE - P = -I) and
    R = L^-1 computed exactly, w = R eta gives the exactly conjugate map
    q_w(w) = R q0(L w); a certificate {w' P_w w <= c} is {eta' R' P_w R eta
    <= c}.  Returns (exprs, R as floats), or (exprs, None) when P is already
    well conditioned.
    """
    n = len(eta)
    P = lyapunov_matrix(E)
    if np.linalg.cond(P) <= BALANCE_CONDITION:
        return exprs, None
    root = inverse_sqrt(P)
    L = sympy.Matrix(n, n, lambda i, j: sympy.Rational(repr(float(root[i, j]))))
    R = L.inv()
    image = sympy.Matrix([q.xreplace(dict(zip(eta, L * sympy.Matrix(eta)))) for q in exprs])
    balanced = tuple(sympy.expand(v) for v in R * image)
    return balanced, np.array(R.evalf(20).tolist(), dtype=float)


def certify_sos(exprs, eta, E, f, degree, tol: AttractionTolerances, how: SolveOptions, seed: int) -> AttractionResult:
    """SOS certificate with alternating level bisection and P reshaping.

    The problem is solved in balanced coordinates (an exact rational
    conjugation making the Lyapunov P of E round, when it is badly
    conditioned) scaled by sigma (a rough, sampled estimate of the region's
    size).  Both are conditioning devices only: the certificate is mapped
    back exactly, and re-checked in the original coordinates afterwards.

    Parameters
    ----------
    exprs : tuple of sympy.Expr
        The polynomial map (values substituted).
    eta : tuple of sympy.Symbol
    E : ndarray, shape (m, m)
        Its linearization at 0.
    f : callable
        The compiled map.
    degree : int
        Degree of the S-procedure multiplier.
    tol : AttractionTolerances
    how : SolveOptions
    seed : int

    Returns
    -------
    AttractionResult
    """
    n = len(eta)
    rng = np.random.default_rng(seed)
    exprs, R = _balance(exprs, eta, E)
    if R is not None:
        E = np.array(sympy.Matrix(exprs).jacobian(eta).xreplace({e: 0 for e in eta}).evalf(20).tolist(), dtype=float)
        f = compile_map(exprs, eta)
    P = lyapunov_matrix(E)
    sigma = _scale_estimate(f, P, n, rng)
    data = sos_data(_scaled(exprs, eta, sigma), eta, degree)
    if how.solver is None and len(data.gram_basis) > SCS_ONLY_GRAM_SIZE:
        how = SolveOptions("SCS", {"max_iters": SCS_ONLY_ITERATIONS, **how.options})
    elif how.solver is None and len(data.gram_basis) > FIRST_ORDER_GRAM_SIZE:
        how = SolveOptions(None, how.options, first_order_first=True)
    best, start, note = None, 1.0, ""
    for _ in range(tol.alternations):
        found = largest_level(data, P, start, tol, how)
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
        return refusal("sos", f"no SOS certificate: {note}")
    cert, check = best
    recheck = {k: v for k, v in check.items() if k != "passed"}
    recheck["scale"] = sigma
    P_eta = 0.5 * (cert.P + cert.P.T)
    if R is not None:
        P_eta = R.T @ P_eta @ R
        recheck["balanced"] = True
    top = float(np.linalg.eigvalsh(P_eta).max())
    return bounded_region(P_eta / top, cert.level * sigma**2 / top, "sos", cert.status, recheck)
