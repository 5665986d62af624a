"""The certified region of the MIMO loop map of :mod:`dtctl.numeric.attraction.mimo_loop` (issue 17; docs/mimo.md).

Small maps go to :func:`dtctl.numeric.attraction.certify_map` unchanged
(``sos`` for polynomial maps); larger ones (the flexible arm: a row of 1946
operations with M(q)^-1 and D(x)^-1 inside) to :func:`lyapunov_sector`: the
``sector`` idea with P from Lyapunov equations (:func:`scaling`) and the
Hessian bound evaluated on a ladder of balls in one pass
(:class:`LadderHessian`), then the dense sampled decrease check and the
simulated validation (:func:`simulate_inside`) on the map's one-definition
step.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import sympy

from dtctl.numeric.attraction.maps import spectral_radius
from dtctl.numeric.attraction.mimo_loop import MimoLoopMap, loop_hessian
from dtctl.numeric.attraction.result import (
    DEFAULT_TOLERANCES,
    LARGE_MAP_TOLERANCES,
    AttractionResult,
    bounded_region,
    refusal,
)

__all__ = ["LadderHessian", "SYMBOLIC_CERTIFY_OPS", "certify_mimo_loop", "lyapunov_sector", "scaling", "simulate_inside"]

SYMBOLIC_CERTIFY_OPS = 400
"""Maps whose rows count at most this many operations go to ``certify_map`` as they are (its
``auto`` method: ``sos`` for polynomial maps); above, the sector method on the ladder."""

LADDER_SUBDIVISIONS = 1
"""Sub-boxes per coordinate of each ball's box in :class:`LadderHessian` (the balls are small: the
Hessians hardly vary over them, and the cost is the traversal of the expressions)."""

REFINE_POINTS = 25
"""Radii between the last two half-decades of the coarse scan (rho to 10^(1/48) = 5 %)."""

MIMO_LEVEL_RANGE = (1e-30, 1e12)
"""Range of rho^2 tried by :func:`lyapunov_sector` (the regions of lightly damped loops are small)."""

VALIDATION_SAMPLES = 64
"""Starts on the inside of the boundary in the simulated validation of a large map (:func:`simulate_inside`)."""

VALIDATION_STEPS = 2000
"""Steps of that validation (about 3 s for the flexible arm's maps)."""

OUTSIDE_FACTORS = (10.0, 100.0, 1000.0, 1e4, 1e5, 1e6)
"""Scalings of the boundary (outside the set) also simulated, to show how conservative the set is."""


class LadderHessian:
    """Rigorous Hessian bounds of the map in scaled coordinates w, for a ladder of balls at once.

    The certificate works in w = S z (:func:`scaling`: there the linearization is a contraction).
    The map's second derivatives are known in variables v = N w (``hess``: v = z with N = S^-1,
    or v = x - x_e with N = M S^-1 when x - x_e = M z); G(w) = S F(w) with F the rows as
    functions of v.  The cube |w_l| <= rho lies in the v-box |v_a| <= rho sum_l |N_al|; the entry
    bounds H_k of the v-Hessians there (outward-rounded intervals; every rho of the ladder in
    one pass over the expressions, whose traversal is the cost: about 3 s for the flexible
    arm's loop whatever the number of boxes) bound the w-Hessian by the triangle inequality,

        |d^2 G_i / dw_j dw_l| <= sum_k |S_ik| (|N|' H_k |N|)_jl,   L = sqrt(sum_i ||.||_2^2).

    Parameters
    ----------
    hess : Hessian
        :func:`dtctl.numeric.attraction.sector.hessian` of the rows in v (its ``subdivisions``
        per coordinate and box are used as given).
    S : ndarray, shape (d, d)
    N : ndarray, shape (len(v), d)
    """

    def __init__(self, hess, S, N):
        self.hess = hess
        self.S = np.abs(np.asarray(S, dtype=float))
        self.N = np.abs(np.asarray(N, dtype=float))
        self.evaluations = 0

    def bounds(self, rhos, ulps: int) -> np.ndarray:
        """L over the cube |w_l| <= rho for each rho (inf where an enclosure is unbounded)."""
        from dtctl.numeric.attraction.sector import hessian_entry_bounds

        rhos = np.asarray(rhos, dtype=float)
        boxes = np.outer(rhos, self.N.sum(axis=1)) * (1 + 1e-12)
        found = hessian_entry_bounds(self.hess, boxes, ulps)
        self.evaluations += 1
        d = self.S.shape[0]
        out = np.full(len(rhos), math.inf)
        for b in range(len(rhos)):
            H = np.zeros((d, self.N.shape[0], self.N.shape[0]))
            H[: found.shape[1]] = found[b]
            if np.all(np.isfinite(H)):
                Hw = np.einsum("ik,aj,kab,bl->ijl", self.S, self.N, H, self.N)
                out[b] = float(np.sqrt(sum(np.linalg.norm(h, 2) ** 2 for h in Hw))) * (1 + 1e-12)
        return out


def scaling(E: np.ndarray, split: int = 0) -> np.ndarray:
    """S such that in w = S z the linearization S E S^-1 is a contraction: W = |w|^2 = z' S'S z.

    Without ``split``: S = P0^(1/2), P0 from E'P0E - P0 = -I (scipy).  With the cascade
    E = [[A, 0], [C, Z]] of the tracking loop (the first ``split`` coordinates e, the rest eta):
    X from the Sylvester equation X A - Z X = C (scipy) makes eta - X e obey eta'(k+1) = Z eta'
    (exactly, linearly), and S = diag(P_A^(1/2), P_Z^(1/2)) [[I, 0], [-X, I]] with each block's
    own Lyapunov solution; when A and Z share an eigenvalue (no X; its residual is checked) the
    single Lyapunov equation of E.  One Lyapunov equation for the whole E would weight the slow zero
    dynamics against the coupling C (entries of 700 for the flexible arm: P0 of condition 1e11,
    whose decrease 1/lambda_max(P0) = 3e-12 is below the rounding of S E S^-1).

    Parameters
    ----------
    E : ndarray, shape (d, d)
    split : int

    Returns
    -------
    ndarray, shape (d, d)
    """
    import scipy.linalg

    def root(block):
        P0 = scipy.linalg.solve_discrete_lyapunov(block.T, np.eye(block.shape[0]))
        values, vectors = np.linalg.eigh(0.5 * (P0 + P0.T))
        return (vectors * np.sqrt(values)) @ vectors.T

    d = E.shape[0]
    if not 0 < split < d:
        return root(E)
    A, C, Z = E[:split, :split], E[split:, :split], E[split:, split:]
    with np.errstate(all="ignore"):
        X = scipy.linalg.solve_sylvester(-Z, A, C)
    residual = np.abs(X @ A - Z @ X - C).max() if np.all(np.isfinite(X)) else math.inf
    if not residual <= SYLVESTER_RTOL * max(np.abs(C).max(), 1e-300):
        return root(E)  # A and Z share an eigenvalue (no X): one Lyapunov equation for the whole E
    shear = np.eye(d)
    shear[split:, :split] = -X
    return scipy.linalg.block_diag(root(A), root(Z)) @ shear


def certify_mimo_loop(loop: MimoLoopMap, *, method: str = "auto", validate: bool = True, seed: int = 0, solver: str | None = None) -> AttractionResult:
    """Certified region {z' P z <= c} of a MIMO loop map (module docstring).

    Parameters
    ----------
    loop : MimoLoopMap
    method : {"auto", "sector"}
        ``auto``: :func:`dtctl.numeric.attraction.certify_map` for rows of at most
        ``SYMBOLIC_CERTIFY_OPS`` operations, else :func:`lyapunov_sector`; ``sector``: always
        :func:`lyapunov_sector` (and :func:`simulate_inside`).
    validate : bool
        Simulate from inside the set (on ``loop.evaluate``) and over a box around it.
    seed : int
    solver : str, optional
        A cvxpy solver (default as :func:`dtctl.numeric.attraction.certify_map`).

    Returns
    -------
    AttractionResult
        Tagged with ``map_kind`` and ``coordinates``; ``certified: False`` with the reason
        when the linearization is not stable or no certificate is found.
    """
    from dtctl.numeric.attraction.certify import certify_map
    from dtctl.numeric.attraction.validate import with_dense_check

    tags = {"map_kind": loop.kind, "coordinates": loop.coordinates, "frozen": {} if loop.kind == "tracking" else None}
    ops = sum(sympy.count_ops(r) for r in loop.rows)
    if method not in ("auto", "sector"):
        raise ValueError(f"method must be auto or sector, got {method!r}")
    if method == "auto" and ops <= SYMBOLIC_CERTIFY_OPS:
        result = certify_map(loop.rows, loop.symbols, validate=validate, seed=seed, solver=solver)
        return replace(result, **tags)
    tol = DEFAULT_TOLERANCES if len(loop.symbols) <= 2 else LARGE_MAP_TOLERANCES
    E = loop.jacobian
    radius = spectral_radius(E)
    if radius >= 1.0 - tol.stability:
        return replace(refusal("sector", f"linearization at 0 not stable (spectral radius {radius:.6g} >= 1): "
                                         "no quadratic Lyapunov certificate exists"), **tags)
    result = lyapunov_sector(loop, replace(tol, level_range=MIMO_LEVEL_RANGE))
    if result.certified:
        result = with_dense_check(result, loop.evaluate, tol, seed)
    if result.certified and validate:
        result = replace(result, validation={**result.validation, **simulate_inside(result, loop.evaluate, seed=seed)})
    return replace(result, **tags)


def simulate_inside(result: AttractionResult, evaluate, *, samples: int = VALIDATION_SAMPLES, steps: int = VALIDATION_STEPS,
                    outside=OUTSIDE_FACTORS, seed: int = 0) -> dict:
    """Simulated validation of a certified set on the loop's one-definition step (several starts inside, some outside).

    ``samples`` starts on the inside of the boundary (W = 0.99 c, random directions) are iterated
    ``steps`` times: W must decrease at every step (the certified property; a start whose W
    ever rises, or that leaves the set, is counted in ``inside_diverged``: any is a bug).
    Convergence to 0 itself is not awaited: the flexible arm's zero dynamics lose 6e-6 of their
    size a step (radius 0.999994), a time constant of 1.7e5 steps; ``inside_W_ratio`` is the largest
    W(k = steps) / W(0), to compare with the linear rate.  Starts on the boundary scaled by
    ``outside`` (outside the set) show how conservative it is: ``outside_decreasing`` is, per factor,
    the fraction whose W decreased at every step.

    Parameters
    ----------
    result : AttractionResult
        Certified and bounded.
    evaluate : callable
        The map, (N, d) -> (N, d).
    samples, steps : int
    outside : sequence of float
    seed : int

    Returns
    -------
    dict
        ``inside``, ``inside_diverged``, ``inside_W_ratio``, ``steps``, ``outside_decreasing``
        (factor -> fraction), ``basin_ratio`` (None: no grid).
    """
    from dtctl.numeric.attraction.geometry import inverse_sqrt, sphere_points

    P = np.array(result.P, dtype=float)
    rng = np.random.default_rng(seed)
    boundary = np.sqrt(0.99 * result.level) * sphere_points(P.shape[0], samples, rng) @ inverse_sqrt(P)

    def run(Z):
        W0 = np.einsum("ij,jk,ik->i", Z, P, Z)
        W, decreasing = W0, np.ones(len(Z), bool)
        with np.errstate(all="ignore"):
            for _ in range(steps):
                Z = evaluate(Z)
                W_next = np.einsum("ij,jk,ik->i", Z, P, Z)
                decreasing &= (W_next < W) | (W_next == 0)  # 0: reached the origin (underflow of fast loops)
                W = W_next
        return decreasing, W / W0

    factors = (1.0, *outside)
    decreasing, ratio = run(np.vstack([factor * boundary for factor in factors]))  # one batch: the cost is per step
    decreasing, ratio = decreasing.reshape(len(factors), -1), ratio.reshape(len(factors), -1)
    return {"inside": int(len(boundary)), "inside_diverged": int(np.count_nonzero(~decreasing[0])),
            "inside_W_ratio": float(np.max(ratio[0])), "steps": int(steps), "basin_ratio": None,
            "outside_decreasing": {f"{factor:g}": float(np.mean(row)) for factor, row in zip(outside, decreasing[1:])}}


SYLVESTER_RTOL = 1e-9
"""Residual of X A - Z X = C, relative to max |C|, below which :func:`scaling` uses the cascade form
(solve_sylvester returns a huge X, not an error, when A and Z share an eigenvalue)."""

LINEARIZATION_ERROR = 1e-13
"""Relative error allowed for S E S^-1 as computed (rounding of E's evalf and of the products, ~1e-16)."""


def lyapunov_sector(loop: MimoLoopMap, tol) -> AttractionResult:
    """The ball {|w| <= rho} in w = S z (:func:`scaling`) with a rigorous decrease of W = |w|^2 = z' S'S z.

    In w the linearization E_w = S E S^-1 is a contraction: |E_w w|^2 - |w|^2 <= -delta |w|^2
    with delta = lambda_min(I - E_w' E_w).  With the remainder |G(w) - E_w w| <= (L/2) |w|^2 (L
    from :class:`LadderHessian` over the cube |w_l| <= rho, which contains the ball and every
    segment from 0 in it),

        |G(w)|^2 - |w|^2 <= -|w|^2 (delta - 2 ||E_w|| a - a^2),   a = L rho / 2 (+ the rounding of E_w),

    negative on 0 < |w| <= rho when the bracket is positive (it decreases with rho); rho is the
    largest such radius of a half-decade scan refined 24-fold (two passes of interval arithmetic).
    This is the ``sector`` method with P fixed by Lyapunov equations instead of the robust LMI:
    for loops whose linearization is near the unit circle (the flexible arm's zero dynamics,
    radius 0.999994 at T = 0.5 ms) the LMI's multiplier grows like 1/delta and its re-check
    margin falls like delta^2 (1e-10), under ``psd_margin``; with P fixed the S-procedure is
    not needed and nothing is ill-conditioned.

    Parameters
    ----------
    loop : MimoLoopMap
        The linearization ``jacobian`` has spectral radius < 1.
    tol : AttractionTolerances
        ``rounding_ulps``, ``level_range`` (on rho^2), ``sector_slack``.

    Returns
    -------
    AttractionResult
        Method ``sector``, P = S'S / lambda_max(S'S); a refusal when no rho in the range works.
    """
    E = loop.jacobian
    d = E.shape[0]
    S = scaling(E, loop.split)
    S_inv = np.linalg.inv(S)
    E_w = S @ E @ S_inv
    norm = float(np.linalg.norm(E_w, 2))
    delta = float(np.min(np.linalg.eigvalsh(np.eye(d) - E_w.T @ E_w)))
    if not delta > 0:
        return refusal("sector", f"the scaled linearization is not a contraction (delta = {delta:.3g})")
    hess = loop_hessian(loop, LADDER_SUBDIVISIONS)
    N = loop.state_matrix @ S_inv if loop.derivatives[0] == "states" else S_inv
    ladder = LadderHessian(hess, S, N)

    def brackets(rhos):
        L = ladder.bounds(rhos, tol.rounding_ulps)
        a = L * rhos / 2 + LINEARIZATION_ERROR * norm
        return delta - (2 * norm * a + a * a) * (1 + tol.sector_slack), L

    low_cap, high_cap = (math.sqrt(v) for v in tol.level_range)
    coarse = np.geomspace(high_cap, low_cap, int(round(2 * math.log10(high_cap / low_cap))) + 1)  # half decades
    feasible = brackets(coarse)[0] > 0
    if not feasible[-1]:
        return refusal("sector", f"no ball |w| <= rho with a certified decrease for rho in [{low_cap:.3g}, {high_cap:.3g}] "
                                 f"(delta = {delta:.3g})")
    first = int(np.argmax(feasible))  # the bracket decreases with rho: the feasible radii are the smallest
    if first == 0:
        rho = float(coarse[0])
    else:
        fine = np.geomspace(coarse[first - 1], coarse[first], REFINE_POINTS)
        rho = float(fine[int(np.argmax(brackets(fine)[0] > 0))])
    margin, L = (float(v[0]) for v in brackets(np.array([rho])))
    P0 = S.T @ S
    top = float(np.max(np.linalg.eigvalsh(P0)))
    recheck = {"sector_margin": margin / delta, "delta": delta, "E_w_norm": norm, "hessian_bound": L, "rho": rho,
               "scaling_condition": float(np.linalg.cond(S)), "P_margin": float(np.min(np.linalg.eigvalsh(P0)) / top),
               "hessian_passes": ladder.evaluations}
    return bounded_region(P0 / top, rho * rho / top, "sector", "P from Lyapunov equations (scipy), remainder from interval Hessians", recheck)
