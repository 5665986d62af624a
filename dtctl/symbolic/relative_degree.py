"""Relative degree by composition (thesis Definition 2.1) and the output coordinates xi."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy

from dtctl.errors import AnalysisError
from dtctl.symbolic.coerce import ZERO, as_expr, substitute
from dtctl.symbolic.model import SymbolicModel, discretized_map
from dtctl.symbolic.probe import evaluate, is_identically_zero, probe_points
from dtctl.tolerances import Tolerances


@dataclass(frozen=True)
class RelativeDegree:
    """The result of composing the output with the unforced map.

    Attributes
    ----------
    g : int or None
        The relative degree at the equilibrium, or None where it is not defined there.
    xi : tuple of sympy.Expr, length g (or the steps made when g is None)
        y(k), ..., y(k+g-1) as functions of the state: h, h o f_o, ..., h o f_o^(g-1).
    y_ahead : sympy.Expr
        y(k+g) = h o f_o^(g-1) o F(x, u), the first output the input reaches.
    reason : str
        Why g is None (empty otherwise).
    """

    g: int | None
    xi: tuple
    y_ahead: sympy.Expr | None
    reason: str = ""


def probe_center(model: SymbolicModel) -> dict:
    """Typical values of every symbol: the equilibrium, parameter values, design defaults."""
    center = dict(model.values)
    center.update(model.equilibrium_point())
    return center


def equilibrium_values(model: SymbolicModel) -> dict:
    """Symbol -> value at the equilibrium with every parameter and design symbol at its value."""
    point = dict(model.values)
    point.update(model.equilibrium_point())
    return point


def compose(expr: sympy.Expr, model: SymbolicModel, unforced: bool) -> sympy.Expr:
    """``expr(x(k+1))``: substitute the map F(x, u) (or f_o(x) = F(x, 0)) for the state.

    For a discretized continuous model and a polynomial ``expr``, the
    derivatives dx/dt enter as placeholders first and the result is expanded
    before they are substituted back: terms such as T^2/2 L - (T/2) T L of the
    taylor2 model (eq 4.22) then cancel exactly instead of surviving as a
    large expression that is zero.

    Parameters
    ----------
    expr : sympy.Expr
        A function of the state.
    model : SymbolicModel
    unforced : bool
        Compose with f_o(x) = F(x, 0) instead of F(x, u).

    Returns
    -------
    sympy.Expr
    """
    rhs = model.continuous_rhs
    if rhs is not None and model.discretization is not None and expr.is_polynomial(*model.states):
        # kinematic rates (dq/dt = v, a state) stay as they are: taylor2 recognizes them
        placeholders = [r if r in model.states else sympy.Dummy(f"rate_{x.name}") for x, r in zip(model.states, rhs)]
        template = discretized_map(model.discretization, model.states, sympy.Matrix(placeholders), model.period)
        composed = sympy.expand(expr.xreplace(dict(zip(model.states, template))))
        rates = rhs.xreplace({model.input: ZERO}) if unforced else rhs
        return substitute(composed, {p: r for p, r in zip(placeholders, rates) if p not in model.states})
    f = model.f.xreplace({model.input: ZERO}) if unforced else model.f
    return substitute(expr, dict(zip(model.states, f)))


def _probe_scale(derivative, center: dict, tolerances: Tolerances) -> float:
    """The size of dy(k+i)/du near the equilibrium (at most 1): "vanishes at rest" is relative to it.

    An Euler model's y(k+g) carries T^g: with T = 0.1 and g = 8, dy/du is
    ~1e-9 everywhere, and an absolute threshold called it zero at rest
    (found by the generated families).  A derivative that truly vanishes at
    the equilibrium (b(x) = x1) is zero there to 30 digits whatever the scale.
    """
    points = probe_points(derivative.free_symbols, center, tolerances.probe_points)
    sizes = [abs(evaluate(derivative, point)) for point in points]
    finite = [v for v in sizes if np.isfinite(v)]
    return min(1.0, max(finite)) if finite and max(finite) > 0 else 1.0


def relative_degree(model: SymbolicModel, tolerances: Tolerances) -> RelativeDegree:
    """Relative degree of ``model`` by Definition 2.1 of the thesis.

    Compose h with f_o until the input appears: dy(k+i)/du must vanish
    identically for i < g and be nonzero at the equilibrium for i = g.

    Parameters
    ----------
    model : SymbolicModel
    tolerances : Tolerances

    Returns
    -------
    RelativeDegree
        With ``g = None`` and a reason when y(k+g) depends on u only away
        from the equilibrium.

    Raises
    ------
    AnalysisError
        When the input has not appeared after n compositions (the output is
        not reached by the input).
    """
    center = probe_center(model)
    at_equilibrium = equilibrium_values(model)
    u = model.input
    if u in model.h.free_symbols:
        raise AnalysisError("the output depends on the input directly (y = h(x, u)): relative degree 0 is not supported")
    phi = as_expr(model.h)
    xi = []
    for step in range(1, model.n + 1):
        xi.append(phi)
        y_next = compose(phi, model, unforced=False)
        derivative = sympy.diff(y_next, u) if u in y_next.free_symbols else sympy.Integer(0)
        if is_identically_zero(derivative, center, tolerances):
            phi = substitute(y_next, {u: ZERO})
            continue
        value = evaluate(derivative, at_equilibrium)
        if not np.isfinite(value.real):
            return RelativeDegree(None, tuple(xi), y_next, f"dy(k+{step})/du is not defined at the equilibrium")
        if abs(value) <= tolerances.zero * _probe_scale(derivative, center, tolerances):
            return RelativeDegree(
                None,
                tuple(xi),
                y_next,
                f"y(k+{step}) depends on u, but dy(k+{step})/du vanishes at the equilibrium: "
                "the input reaches the output only away from it",
            )
        return RelativeDegree(step, tuple(xi), y_next)
    raise AnalysisError(
        f"the input does not appear in y(k+1), ..., y(k+{model.n}) (n = {model.n} compositions): "
        "the output is not reached by the input, so no relative degree exists"
    )
