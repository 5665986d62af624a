"""The closed loop of a case with several inputs in (e, eta), and its certified region (issue 17; docs/mimo.md).

The MIMO counterpart of :mod:`dtctl.numeric.attraction.closed_loop`, for the
nominal decoupling law (estimates at the true values) with the reference at
rest, y_m = y_e = h(x_e).  Coordinates, shifted to the equilibrium (x_e, u_e):

    z = (e, eta) = Phi(x) - Phi(x_e),  e = (y_1(k), ..., y_1(k+g_1-1), ..., y_m(k+g_m-1)) - y_e,

with eta the analysis' internal coordinates.  Under u(x) = D(x)^-1 (v(x) - A(x)),
v_i = y_e,i - sum_s alpha_i,s e_i,(g_i-s), every y_i(k+g_i) = v_i wherever D(x)
is nonsingular, so the map z(k+1) = F(z) has the rows

    e(k+1) = A_t e                                  (A_t the block-diagonal companion matrix),
    eta(k+1) = eta(f(x, u(x))) - eta(x_e),  x = Phi^-1(z + Phi(x_e)).

``zero-dynamics`` is its restriction to the invariant manifold e = 0.

Two forms of the same map, built independently:

* ``evaluate`` (numeric): one step of the one definition of the loop
  (:func:`dtctl.sim.step.mimo_law.decoupling_input` and
  :func:`dtctl.sim.step.plants.discrete_step` bound to numpy over the case by
  :func:`dtctl.sim.mimo_batch.mimo_backend`), between the coordinate changes;
* ``rows`` (sympy, values substituted as exact rationals): the law written
  with ``Matrix.LUsolve`` of the symbolic decoupling matrix, for the
  linearization ``jacobian`` and the certificate's rigorous bound.

Certificate (:func:`certify_mimo_loop`): small maps go to
:func:`dtctl.numeric.attraction.certify_map` unchanged (``sos`` for
polynomial maps); larger ones (the flexible arm: a row of 1946 operations
with M(q)^-1 and D(x)^-1 inside) to the ``sector`` method with the Hessian
bound evaluated on a ladder of balls in one pass (:class:`LadderHessian`), the
dense sampled decrease check and
the simulated validation on ``evaluate``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import numpy as np
import sympy

from dtctl.numeric.attraction.closed_loop import _inverse, _Refused
from dtctl.numeric.attraction.maps import exact, spectral_radius
from dtctl.numeric.attraction.result import (
    DEFAULT_TOLERANCES,
    LARGE_MAP_TOLERANCES,
    AttractionResult,
    bounded_region,
    refusal,
)
from dtctl.numeric.compile import lambdify_rows

__all__ = ["LadderHessian", "MimoLoopMap", "SYMBOLIC_CERTIFY_OPS", "certify_mimo_loop", "mimo_loop_map", "scaling"]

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


@dataclass(frozen=True)
class MimoLoopMap:
    """The nominal MIMO loop in (e, eta) (module docstring).

    Attributes
    ----------
    kind : str
        ``"tracking"`` (e and eta) or ``"zero-dynamics"`` (eta on e = 0).
    coordinates : tuple of str
        ``y1(k+0)``, ..., ``eta1``, ...
    symbols : tuple of sympy.Dummy
        The coordinates in ``rows``.
    rows : tuple of sympy.Expr
        z(k+1) in ``symbols``, exact values substituted.
    evaluate : callable
        ``F(Z)``, Z of shape (N, d) -> (N, d): one step of the loop's one definition.
    to_state : callable
        Z (N, d) -> the plant states X (N, n).
    from_state : callable
        X (N, n) -> Z (N, d) (the full (e, eta) for ``tracking``).
    jacobian : ndarray, shape (d, d)
        dF/dz at 0, from ``rows``.
    split : int
        The first ``split`` coordinates are e (0 for ``zero-dynamics``).
    state_rows : tuple of sympy.Expr
        The rows as functions of the plant states (0 for the linear e rows).
    states : tuple of sympy.Symbol
    state_matrix : ndarray, shape (n, d), or None
        M with x - x_e = M z when the coordinate change is linear (None otherwise).
    derivatives : (str, tuple)
        ``("states", d state_rows / dx)`` or ``("coordinates", d rows / dz)``: the first
        derivatives behind ``jacobian``, reused by :func:`loop_hessian`.
    """

    kind: str
    coordinates: tuple
    symbols: tuple
    rows: tuple
    evaluate: Callable = field(repr=False)
    to_state: Callable = field(repr=False)
    from_state: Callable = field(repr=False)
    jacobian: np.ndarray = field(repr=False)
    split: int = 0
    state_rows: tuple = ()
    states: tuple = ()
    state_matrix: np.ndarray | None = field(default=None, repr=False)
    derivatives: tuple = field(default=("coordinates", ()), repr=False)

    @property
    def radius(self) -> float:
        """Spectral radius of ``jacobian``."""
        return spectral_radius(self.jacobian)


def mimo_loop_map(model, degree, decoupling, eta, tracking, kind: str = "tracking") -> MimoLoopMap:
    """Build the nominal loop map of a MIMO case (module docstring).

    Parameters
    ----------
    model : MimoModel
    degree : VectorRelativeDegree
    decoupling : Decoupling
        Affine in the inputs (``A`` and ``matrix``).
    eta : sequence of sympy.Expr
        Internal coordinates, length n - sum g (may be empty for ``tracking``).
    tracking : StackedTracking
        ``A`` (stacked companion matrix) and ``channels[i].alpha``.
    kind : {"tracking", "zero-dynamics"}

    Returns
    -------
    MimoLoopMap

    Raises
    ------
    ValueError
        When the coordinate change cannot be inverted (the reason), or ``kind`` is unknown.
    """
    if kind not in ("tracking", "zero-dynamics"):
        raise ValueError(f"kind must be tracking or zero-dynamics, got {kind!r}")
    truth = {s: exact(v) for s, v in model.values.items()}
    x, inputs = tuple(model.states), tuple(model.inputs)
    rest = {s: exact(v) for s, v in zip(x, model.equilibrium)}
    xi = [sympy.sympify(e).xreplace(truth) for e in degree.flat_xi]
    etas = [sympy.sympify(e).xreplace(truth) for e in eta]
    phi = [*xi, *etas]
    phi_rest = [e.xreplace(rest) for e in phi]
    total, d_eta = len(xi), len(etas)
    labels = tuple(f"y{i + 1}(k+{s})" for i, g in enumerate(degree.degrees) for s in range(g)) + tuple(f"eta{j + 1}" for j in range(d_eta))
    z = tuple(sympy.Dummy(f"z{i}") for i in range(total + d_eta))
    try:
        inverse = _inverse(model, [p - r for p, r in zip(phi, phi_rest)], z)
    except _Refused as exc:
        raise ValueError(str(exc)) from None
    law = _symbolic_law(model, degree, decoupling, xi, tracking, truth, rest)
    step = {s: fi.xreplace(truth) for s, fi in zip(x, model.f)}
    eta_rows_x = [e.xreplace(step).xreplace(dict(zip(inputs, law))) - r for e, r in zip(etas, phi_rest[total:])]
    eta_rows = [r.xreplace(inverse) for r in eta_rows_x]
    A_t = sympy.Matrix(tracking.A.shape[0], tracking.A.shape[1], lambda i, j: exact(float(tracking.A[i, j])))
    e_rows = list(A_t * sympy.Matrix(z[:total])) if total else []
    if kind == "zero-dynamics":
        on_manifold = {s: sympy.Integer(0) for s in z[:total]}
        rows = tuple(r.xreplace(on_manifold) for r in eta_rows)
        symbols, labels = z[total:], labels[total:]
    else:
        rows, symbols = tuple(e_rows + eta_rows), z
    evaluate, to_state, from_state = _numeric_loop(model, degree, decoupling, tracking, phi, phi_rest, inverse, z, total, kind)
    state_matrix = None
    inverse_rows = [sympy.expand(inverse[s] - rest[s]) for s in x]
    if all(r.is_polynomial(*z) and sympy.Poly(r, *z).total_degree() <= 1 for r in inverse_rows):
        M = sympy.Matrix(inverse_rows).jacobian(list(z))
        state_matrix = np.array(M.evalf().tolist(), dtype=float)[:, (total if kind == "zero-dynamics" else 0):]
    split = 0 if kind == "zero-dynamics" else total
    state_rows = (sympy.Integer(0),) * split + tuple(eta_rows_x)
    if state_matrix is not None and kind == "tracking":
        # first derivatives in x once (fewer operations than in z): the Jacobian J_z = (dR/dx at x_e) M, the
        # e rows exactly A; the certificate's Hessian differentiates them once more
        first = _first_derivatives(state_rows, x)
        at_rest = np.array([[float(sympy.sympify(f).xreplace(rest).evalf()) for f in row] for row in first])
        jacobian = at_rest @ state_matrix
        jacobian[:split, :split] = np.asarray(tracking.A, dtype=float)  # the e rows' state_rows are 0: only A
        derivatives = ("states", first)
    else:
        first = _first_derivatives(rows, symbols)
        zero = {s: sympy.Integer(0) for s in symbols}
        jacobian = np.array([[float(sympy.sympify(f).xreplace(zero).evalf()) for f in row] for row in first])
        derivatives = ("coordinates", first)
    return MimoLoopMap(kind, labels, tuple(symbols), rows, evaluate, to_state, from_state, jacobian, split,
                       state_rows, x, state_matrix, derivatives)


def _first_derivatives(rows, variables) -> tuple:
    """d row_i / d v_j, as a tuple of tuples of sympy expressions."""
    return tuple(tuple(sympy.diff(r, v) if v in r.free_symbols else sympy.Integer(0) for v in variables) for r in rows)


def loop_hessian(loop: MimoLoopMap, subdivisions: int):
    """:class:`dtctl.numeric.attraction.sector.Hessian` of the loop from its stored first derivatives.

    In the plant states when the map is the tracking loop with a linear coordinate change
    (``derivatives[0] == "states"``), else in the coordinates.
    """
    from dtctl.numeric.attraction.sector import Hessian

    where, first = loop.derivatives
    variables = loop.states if where == "states" else loop.symbols
    entries = []
    for i, row in enumerate(first):
        for j, d1 in enumerate(row):
            for k in range(j, len(variables)):
                if variables[k] in getattr(d1, "free_symbols", ()):
                    second = sympy.diff(d1, variables[k])
                    if second != 0:
                        entries.append((i, j, k, second))
    return Hessian(tuple(variables), tuple(entries), subdivisions)


def _symbolic_law(model, degree, decoupling, xi, tracking, truth, rest) -> list:
    """u(x) = D(x)^-1 (v(x) - A(x)) with the true values, y_m = y_e (``Matrix.LUsolve``)."""
    D = sympy.Matrix(decoupling.matrix).xreplace(truth)
    A = sympy.Matrix(list(decoupling.A)).xreplace(truth)
    v, at = [], 0
    for i, g in enumerate(degree.degrees):
        y_rest = xi[at].xreplace(rest)
        alpha = tracking.channels[i].alpha
        v.append(y_rest - sum((exact(float(a)) * (xi[at + g - s] - y_rest) for s, a in enumerate(alpha, start=1)), sympy.Integer(0)))
        at += g
    return list(D.LUsolve(sympy.Matrix(v) - A))


def _numeric_loop(model, degree, decoupling, tracking, phi, phi_rest, inverse, z, total, kind):
    """(evaluate, to_state, from_state) on the one definition of the loop (module docstring)."""
    from dtctl.sim.mimo_batch import compile_mimo, mimo_backend

    compiled = compile_mimo(SimpleNamespace(model=model, decoupling=decoupling, degree=degree, regressor=None))
    be = mimo_backend(compiled)
    n, m = model.n, model.m
    degrees = compiled.degrees
    x = tuple(model.states)
    x_of_z = lambdify_rows(z, [inverse[s] for s in x])
    z_of_x = lambdify_rows(x, [p - r for p, r in zip(phi, phi_rest)])
    alpha = np.concatenate([np.asarray(c.alpha, dtype=float) for c in tracking.channels]).reshape(-1, 1)
    y_rest = [float(phi_rest[sum(degree.degrees[:i])]) for i in range(m)]
    ym = np.concatenate([np.full(g + 1, y) for g, y in zip(degree.degrees, y_rest)]).reshape(-1, 1)

    def full(Z):
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        return np.hstack([np.zeros((Z.shape[0], total)), Z]) if kind == "zero-dynamics" else Z

    def to_state(Z):
        return x_of_z(*full(Z).T)

    def from_state(X):
        return z_of_x(*np.atleast_2d(np.asarray(X, dtype=float)).T)

    def evaluate(Z):
        X = to_state(Z).T  # batch-last (n, N)
        B = X.shape[1]
        cv = np.repeat(compiled.nominal_values.reshape(-1, 1), B, axis=1)
        u, xn = np.zeros((m, B)), np.zeros((n, B))
        work = (np.zeros((int(degrees.sum()), B)), np.zeros((m + m * m, B)), np.zeros((m, B)), np.zeros((m, m, B)), np.zeros((m, 1, B)))
        with np.errstate(all="ignore"):
            be.decoupling_input(X, ym, cv, alpha, np.zeros((m, B)), degrees, m, *work, u, np.zeros((1, B), dtype=bool))
            be.discrete_step(X, u, cv, xn)
        out = from_state(xn.T)
        return out[:, total:] if kind == "zero-dynamics" else out

    return evaluate, to_state, from_state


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
