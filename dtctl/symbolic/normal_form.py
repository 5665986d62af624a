"""The normal form y(k+g) = A(x) + B(x) u, or S(x, u) when not affine (thesis eqs 2.3, 3.31)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from dtctl.symbolic import dag, seeded
from dtctl.symbolic.coerce import ZERO, as_expr, substitute
from dtctl.symbolic.model import SymbolicModel
from dtctl.symbolic.probe import is_identically_zero
from dtctl.symbolic.relative_degree import RelativeDegree, probe_center
from dtctl.tolerances import Tolerances

SIMPLIFY_OPS_LIMIT = 400
"""Expressions with more operations than this are not passed to sympy.simplify (too slow)."""


@dataclass(frozen=True)
class NormalForm:
    """The input-output part of the normal form.

    Attributes
    ----------
    g : int
        The relative degree.
    xi : tuple of sympy.Expr, length g
        y(k), ..., y(k+g-1) in the states.
    y_ahead : sympy.Expr
        y(k+g) = h o f_o^(g-1) o F(x, u).
    affine : bool
        Whether y(k+g) is affine in u.
    A, B : sympy.Expr or None
        y(k+g) = A(x) + B(x) u when affine, else None.
    S : sympy.Expr
        S(x, u) = y(k+g) - h o f_o^g(x) (eq 2.3): inverted for u at run time
        when the law is not affine.
    """

    g: int
    xi: tuple
    y_ahead: sympy.Expr
    affine: bool
    A: sympy.Expr | None
    B: sympy.Expr | None
    S: sympy.Expr


def tidy(expr: sympy.Expr) -> sympy.Expr:
    """A shorter equal form: ``factor`` for small rational functions, the expression itself otherwise.

    ``sympy.simplify`` is avoided: on transcendental terms (the friction's
    tanh) it runs trigonometric simplification for minutes.
    """
    expr = as_expr(expr)
    if expr.is_rational_function(*dag.free_symbols(expr)) and sympy.count_ops(expr) <= SIMPLIFY_OPS_LIMIT:  # = is_rational_function()
        return seeded.factor(expr)  # repeatable and bounded: sympy draws Wang's evaluation points at random
    return expr


def normal_form(model: SymbolicModel, degree: RelativeDegree, tolerances: Tolerances) -> NormalForm:
    """Split y(k+g) into A(x) + B(x) u when it is affine in u.

    Parameters
    ----------
    model : SymbolicModel
    degree : RelativeDegree
        With ``degree.g`` not None.
    tolerances : Tolerances

    Returns
    -------
    NormalForm
    """
    u = model.input
    y_ahead = degree.y_ahead
    unforced = substitute(y_ahead, {u: ZERO})
    first = sympy.diff(y_ahead, u)
    second = sympy.diff(first, u)
    affine = is_identically_zero(second, probe_center(model), tolerances)
    A = B = None
    if affine:
        A = tidy(unforced)
        B = tidy(substitute(first, {u: ZERO}))
    return NormalForm(
        g=degree.g,
        xi=tuple(degree.xi),
        y_ahead=y_ahead,
        affine=affine,
        A=A,
        B=B,
        S=y_ahead - unforced,
    )
