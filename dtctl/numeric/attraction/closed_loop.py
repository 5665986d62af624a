"""The autonomous maps of a case to certify, built once with sympy from the analysis.

Two maps, both in the normal-form coordinates z = (xi, eta) = Phi_theta(x) of
the true plant (xi = (y(k), ..., y(k+g-1)), eta the case's internal
coordinates), shifted to the equilibrium (x_e, u_e): z = Phi(x) - Phi(x_e),
with the reference held at rest, y_m = y_e = h(x_e) (so that the tracking
errors are the shifted xi; for the thesis's cases x_e = 0, y_e = 0 and the
shift is nothing):

``tracking`` (the tracking-error loop with frozen estimates)
    The certainty-equivalence law of eqs 2.14/3.6/4.40 with the estimates
    frozen at theta_hat (default: the true values, i.e. the nominal loop),

        u(x) = (v_hat(x) - A(x; theta_hat)) / B(x; theta_hat),
        v_hat(x) = -sum_i alpha_i y_hat(k+g-i),  y_hat = xi(x; theta_hat),

    applied to the true plant x(k+1) = f(x, u(x); theta).  Since y_m = 0 the
    tracking errors e(k+i) = y(k+i) are the xi coordinates, so the loop is the
    autonomous map z(k+1) = Phi(f(Phi^-1(z), u(Phi^-1(z)))), with rows

        e(k+i)(k+1) = xi_{i+1}(x)             for i < g - 1 (relative degree),
        e(k+g-1)(k+1) = y(k+g) = A(x) + B(x) u(x),
        eta(k+1) = eta(f(x, u(x))).

    With exact estimates the e rows are the companion matrix of the tracking
    polynomial and the loop's linear part is block triangular: its
    eigenvalues are the tracking poles and the zero-dynamics eigenvalues.
``zero-dynamics``
    The same loop with exact estimates restricted to e = 0 (an invariant
    manifold: y(k+g) = v = 0 there): eta(k+1) = q0(eta(k)).  It is built this
    way when the symbolic analysis did not give q0 (non-polynomial models such
    as the flexible link).

Phi is inverted symbolically (``sympy.solve``, a unique solution required),
after the parameter, constant and design values have been substituted as
exact rationals; when it cannot be, the map is refused with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import sympy

from dtctl.numeric.attraction.certify import certify_map
from dtctl.numeric.attraction.maps import exact
from dtctl.numeric.attraction.result import AttractionResult, refusal
from dtctl.symbolic import seeded

MAX_INVERTED_STATES = 6
"""Phi is inverted with ``sympy.solve`` only up to this many states (nonlinear systems)."""

SIMPLIFY_OPS_LIMIT = 4000
"""Rows with more operations than this are not passed to ``sympy.cancel``."""

MAX_MAP_STATES = 4
"""The exact map is built (and certified) only for cases with at most this many states.

Above, the refusal names this limit.  Measured (issue 13): on the two-mode
flexible link (n = 6) at a minimum-phase design (T = 0.0005) the exact
zero-dynamics map and its certificate did not finish in 300 s; on the
three-mode one (n = 8) building the map alone spent more than 130 s in
``sympy.cancel``.  Every shipped case with n <= 4 finishes.
"""

MAP_KINDS = ("zero-dynamics", "tracking")
"""The maps ``dtctl analyze --attraction-map`` accepts."""


@dataclass(frozen=True)
class LoopMap:
    """An autonomous map of a case, values substituted (exact rationals).

    Attributes
    ----------
    kind : str
        ``"zero-dynamics"`` or ``"tracking"``.
    coordinates : tuple of str
        Names of the coordinates: ``e(k)``, ..., ``e(k+g-1)``, then ``eta1``, ...
        (the zero dynamics has the eta ones only).
    symbols : tuple of sympy.Symbol
        The coordinates as (dummy) symbols of ``next``.
    next : tuple of sympy.Expr or None
        z(k+1) as expressions in ``symbols``; None when the map could not be built.
    frozen : dict or None
        Unknown parameter name -> frozen estimate (``tracking`` only).
    reason : str
        Why ``next`` is None ("" when it is built).
    """

    kind: str
    coordinates: tuple
    symbols: tuple
    next: tuple | None
    frozen: dict | None
    reason: str = ""


class _Refused(Exception):
    """The map cannot be built (the message says why)."""


def _values(model, overrides: Mapping | None = None) -> dict:
    """Symbol -> exact value of every parameter, constant and design symbol (``overrides`` by name)."""
    overrides = dict(overrides or {})
    return {s: exact(overrides.get(s.name, v)) for s, v in model.values.items()}


def check_frozen(model, frozen: Mapping | None) -> dict:
    """Validate frozen estimates: names of unknown parameters, finite values.

    Parameters
    ----------
    model : SymbolicModel
    frozen : mapping of str to float, optional

    Returns
    -------
    dict
        Every unknown parameter's name -> its frozen estimate (the true
        value where ``frozen`` does not name it).

    Raises
    ------
    ValueError
        For a name that is not an unknown parameter or a non-finite value.
    """
    unknown = [s.name for s in model.unknown]
    given = dict(frozen or {})
    wrong = [name for name in given if name not in unknown]
    if wrong:
        raise ValueError(f"--frozen {wrong[0]}: not an unknown parameter of this case; the unknown ones are "
                         f"{unknown or 'none'}")
    out = {}
    for s in model.unknown:
        value = float(given.get(s.name, model.values[s]))
        if not math.isfinite(value):
            raise ValueError(f"--frozen {s.name}: the estimate must be a finite number, got {value!r}")
        out[s.name] = value
    return out


def _coordinate_symbols(g: int, m: int) -> tuple[tuple, tuple]:
    labels = tuple("e(k)" if i == 0 else f"e(k+{i})" for i in range(g)) + tuple(f"eta{j + 1}" for j in range(m))
    symbols = tuple(sympy.Dummy(f"e{i}") for i in range(g)) + tuple(sympy.Dummy(f"eta{j + 1}") for j in range(m))
    return labels, symbols


def _inverse(model, phi, z) -> dict:
    """States as expressions of z with Phi(x) = z (unique solution), or _Refused."""
    states = list(model.states)
    equations = [p - s for p, s in zip(phi, z)]
    if all(sympy.Poly(e, *states).total_degree() <= 1 for e in equations if e.is_polynomial(*states)) and all(
        e.is_polynomial(*states) for e in equations
    ):
        matrix, rhs = sympy.linear_eq_to_matrix(equations, states)
        if matrix.rank() < len(states):
            raise _Refused("the coordinate change x -> (xi, eta) is singular (rank deficient)")
        return dict(zip(states, matrix.LUsolve(rhs)))
    if model.n > MAX_INVERTED_STATES:
        raise _Refused(f"the coordinate change x -> (xi, eta) is nonlinear and n = {model.n} > "
                       f"{MAX_INVERTED_STATES}: not inverted symbolically")
    def out_of_time(_):
        raise _Refused(f"the coordinate change x -> (xi, eta) could not be inverted symbolically within "
                       f"{seeded.ATTEMPTS} attempts of {seeded.ATTEMPT_SECONDS:g} s")

    try:  # repeatable and bounded (dtctl.symbolic.seeded)
        solutions = seeded.bounded(lambda eqs: sympy.solve(eqs, states, dict=True), equations, out_of_time)
    except (NotImplementedError, ValueError) as exc:
        raise _Refused(f"the coordinate change x -> (xi, eta) could not be inverted symbolically ({exc})") from None
    if len(solutions) != 1 or len(solutions[0]) != model.n:
        raise _Refused(f"the coordinate change x -> (xi, eta) has {len(solutions)} symbolic inverses, not one")
    return solutions[0]


def _tidy(expr):
    """A shorter equal form: cancel (then expand) rational rows of moderate size."""
    if sympy.count_ops(expr) > SIMPLIFY_OPS_LIMIT:
        return expr
    free = sorted(expr.free_symbols, key=lambda s: s.name)
    if expr.is_rational_function(*free):
        cancelled = sympy.cancel(expr)
        return sympy.expand(cancelled) if cancelled.is_polynomial(*free) else cancelled
    return sympy.cancel(expr)


def _depends_on(expr, symbol) -> bool:
    """Whether ``expr`` really depends on ``symbol`` (its derivative is not identically 0)."""
    if symbol not in expr.free_symbols:
        return False
    return _tidy(sympy.diff(expr, symbol)) != 0


def linear_radius(model, jacobian, poles=()) -> float:
    """Spectral radius of the loop's linearization from the analysis (cheap; no map is built).

    With exact estimates the loop's linear part is block triangular (module
    docstring): its eigenvalues are the tracking poles and those of the
    zero-dynamics Jacobian ``E``.

    Parameters
    ----------
    model : SymbolicModel
    jacobian : sympy.Matrix, shape (m, m)
        ``E`` in the parameters and design symbols (analysis ``zero.jacobian``).
    poles : sequence of float
        The tracking poles (empty for the zero dynamics).

    Returns
    -------
    float
    """
    import numpy as np

    values = {s: sympy.Float(v, 30) for s, v in model.values.items()}
    radius = 0.0
    if jacobian is not None and jacobian.shape[0] > 0:
        numeric = np.array(sympy.Matrix(jacobian).xreplace(values).evalf(30).tolist(), dtype=float)
        radius = float(np.max(np.abs(np.linalg.eigvals(numeric))))
    return max([radius, *(abs(float(p)) for p in poles)])


def _precheck(model, kind: str, frozen: dict, jacobian, poles) -> None:
    """Refuse before any symbolic construction: the cheap linear verdict, then the size limit."""
    exact_estimates = all(frozen[s.name] == float(model.values[s]) for s in model.unknown)
    if jacobian is not None and (kind == "zero-dynamics" or exact_estimates):
        radius = linear_radius(model, jacobian, poles if kind == "tracking" else ())
        if not radius < 1.0:
            raise _Refused(f"linearization at 0 not stable (spectral radius {radius:.6g} >= 1, from the analysis): "
                           "no quadratic Lyapunov certificate exists")
    if model.n > MAX_MAP_STATES:
        raise _Refused(f"n = {model.n} states > MAX_MAP_STATES = {MAX_MAP_STATES}: the exact {kind} map is not built "
                       "(size limit of dtctl.numeric.attraction.closed_loop)")


def _build(model, form, eta, alpha, frozen: dict, kind: str, jacobian=None, poles=()) -> LoopMap:
    """The loop map of the module docstring (``kind`` selects the rows kept)."""
    g = form.g
    m = len(eta)
    labels, z = _coordinate_symbols(g, m)
    keep = slice(g, g + m) if kind == "zero-dynamics" else slice(0, g + m)
    shown = {"labels": labels[keep], "symbols": z[keep], "frozen": frozen if kind == "tracking" else None}
    try:
        _precheck(model, kind, frozen, jacobian, poles)
        if not form.affine:
            raise _Refused("y(k+g) is not affine in u: the law is a numerical inversion, not a symbolic map")
        if kind == "zero-dynamics" and m == 0:
            raise _Refused("no internal dynamics (g = n): the zero dynamics is empty")
        truth = _values(model)
        estimate = _values(model, frozen)
        x, u = model.states, model.input
        rest = {s: exact(v) for s, v in zip(x, model.equilibrium)}
        xi_true = [sympy.sympify(e, strict=True).xreplace(truth) for e in form.xi]
        eta_true = [sympy.sympify(e, strict=True).xreplace(truth) for e in eta]
        # the rest values of the coordinates: the reference y_e and the shift of eta
        y_rest = xi_true[0].xreplace(rest)
        eta_rest = [e.xreplace(rest) for e in eta_true]
        xi_hat = [sympy.sympify(e, strict=True).xreplace(estimate) for e in form.xi]
        v_hat = y_rest + sum(sympy.Rational(repr(float(a))) * (y_rest - xi_hat[g - i]) for i, a in enumerate(alpha, start=1))
        law = (v_hat - form.A.xreplace(estimate)) / form.B.xreplace(estimate)
        step = dict(zip(x, (fi.xreplace(truth) for fi in model.f)))
        rows = [r - y_rest for r in (*xi_true[1:], form.y_ahead.xreplace(truth))]
        for e, r in zip(eta_true, eta_rest):
            row = e.xreplace(step)
            rows.append((row.xreplace({u: 0}) if not _depends_on(row, u) else row) - r)
        rows = [r.xreplace({u: law}) for r in rows]
        inverse = _inverse(model, [*(e - y_rest for e in xi_true), *(e - r for e, r in zip(eta_true, eta_rest))], z)
        if kind == "zero-dynamics":
            on_manifold = {s: sympy.Integer(0) for s in z[:g]}
            inverse = {k: v.xreplace(on_manifold) for k, v in inverse.items()}
            rows = rows[g:]
        loop = tuple(_tidy(r.xreplace(inverse)) for r in rows)
    except _Refused as exc:
        return LoopMap(kind, shown["labels"], shown["symbols"], None, shown["frozen"], str(exc))
    return LoopMap(kind, shown["labels"], shown["symbols"], loop, shown["frozen"])


def tracking_loop(model, form, eta, alpha, frozen: Mapping | None = None, *, jacobian=None, poles=()) -> LoopMap:
    """The tracking-error loop with frozen estimates, y_m = 0 (module docstring).

    Parameters
    ----------
    model : SymbolicModel
    form : NormalForm
    eta : sequence of sympy.Expr, length n - g
        The internal coordinates (may be empty when g = n).
    alpha : sequence of float, length g
        The tracking polynomial z^g + alpha_1 z^(g-1) + ... + alpha_g.
    frozen : mapping of str to float, optional
        Estimates of unknown parameters (the others: their true values).
    jacobian : sympy.Matrix, optional
        The analysis' zero-dynamics Jacobian ``E``: with exact estimates, an
        unstable linearization (``E`` or a pole) is refused before the map is
        built.
    poles : sequence of float, optional
        The tracking poles (with ``jacobian``).

    Returns
    -------
    LoopMap
        ``next`` None, with the reason, when it cannot be built (also above
        ``MAX_MAP_STATES`` states).

    Raises
    ------
    ValueError
        For a frozen name that is not an unknown parameter.
    """
    return _build(model, form, tuple(eta), tuple(alpha), check_frozen(model, frozen), "tracking", jacobian, tuple(poles))


def zero_dynamics_loop(model, form, eta, *, jacobian=None) -> LoopMap:
    """The zero dynamics eta(k+1) = q0(eta(k)), as the exact loop restricted to e = 0.

    Parameters
    ----------
    model : SymbolicModel
    form : NormalForm
    eta : sequence of sympy.Expr, length n - g
    jacobian : sympy.Matrix, optional
        The analysis' zero-dynamics Jacobian ``E``: when its spectral radius
        is not below 1 the map is refused before it is built.

    Returns
    -------
    LoopMap
        ``next`` None, with the reason, when it cannot be built (also above
        ``MAX_MAP_STATES`` states).
    """
    return _build(model, form, tuple(eta), (0.0,) * form.g, check_frozen(model, None), "zero-dynamics", jacobian)


def certify_loop(loop: LoopMap, **options) -> AttractionResult:
    """Certified region of attraction of a loop map.

    Parameters
    ----------
    loop : LoopMap
    **options
        Keyword arguments of :func:`dtctl.numeric.attraction.certify_map`.

    Returns
    -------
    AttractionResult
        Tagged with ``map_kind``, ``coordinates`` and ``frozen``; a refusal
        (method ``"none"``) when the map could not be built or the origin is
        not its fixed point.
    """
    tags = {"map_kind": loop.kind, "coordinates": loop.coordinates, "frozen": loop.frozen}
    if loop.next is None:
        return replace(refusal("none", f"no {loop.kind} map: {loop.reason}"), **tags)
    try:
        result = certify_map(loop.next, loop.symbols, **options)
    except ValueError as exc:
        return replace(refusal("none", f"{loop.kind} map not certified: {exc}"), **tags)
    return replace(result, **tags)
