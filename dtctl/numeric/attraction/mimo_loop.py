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

The certificate of such a map: :mod:`dtctl.numeric.attraction.mimo_certify`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import sympy

from dtctl.numeric.attraction.closed_loop import _inverse, _Refused
from dtctl.numeric.attraction.maps import exact, spectral_radius
from dtctl.numeric.compile import lambdify_rows

__all__ = ["MimoLoopMap", "loop_hessian", "mimo_loop_map"]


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
    xi = [sympy.sympify(e, strict=True).xreplace(truth) for e in degree.flat_xi]
    etas = [sympy.sympify(e, strict=True).xreplace(truth) for e in eta]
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
        at_rest = np.array([[float(sympy.sympify(f, strict=True).xreplace(rest).evalf()) for f in row] for row in first])
        jacobian = at_rest @ state_matrix
        jacobian[:split, :split] = np.asarray(tracking.A, dtype=float)  # the e rows' state_rows are 0: only A
        derivatives = ("states", first)
    else:
        first = _first_derivatives(rows, symbols)
        zero = {s: sympy.Integer(0) for s in symbols}
        jacobian = np.array([[float(sympy.sympify(f, strict=True).xreplace(zero).evalf()) for f in row] for row in first])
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
