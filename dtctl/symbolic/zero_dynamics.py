"""Zero dynamics (thesis Definition 3.1): its Jacobian by the implicit function theorem, and q0(eta).

Jacobian route
--------------
Let Phi(x) = (xi(x), eta(x)) with Jacobian J at the equilibrium, and let the
linearizing input with v = 0 solve y(k+g) = Y(x, u) = 0.  On the zero
manifold xi = 0 a small change d(eta) moves the state by dx = N d(eta), with
N the last n - g columns of J^-1; the input follows from dY = Y_x dx + Y_u du
= 0, du = -(Y_x / Y_u) dx; and eta(k+1) = eta(F(x, u)) changes by
(E_x + E_u du/dx) dx.  Hence

    E = (E_x - E_u Y_x / Y_u) N,

all derivatives at the equilibrium.  Nothing is inverted symbolically but the
constant matrix J, so E keeps free design symbols and parameters as symbols.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy
from sympy.polys.matrices import DomainMatrix
from sympy.polys.matrices.exceptions import DMNonInvertibleMatrixError

from dtctl.symbolic import seeded
from dtctl.symbolic.coerce import as_expr, substitute
from dtctl.symbolic.exact import ExactPoint, NotRational
from dtctl.symbolic.model import SymbolicModel
from dtctl.symbolic.normal_form import NormalForm

SOLVE_MAX_STATES = 6
"""q0(eta) is attempted (sympy.solve) only for polynomial models of at most this many states."""

SIMPLIFY_MAX_OPS = 200
"""Largest expression (``sympy.count_ops``) handed to ``sympy.simplify``.

``simplify`` tries many rewritings (factor, powsimp, trigsimp, ...) and its
cost grows much faster than the expression: on a generated five-state case
with a seventh power in its internal dynamics it took 15 of the analysis's
17 s.  Larger expressions are only put over a common denominator
(``sympy.cancel``, polynomial arithmetic), which is exact and canonical for
the rational functions q0 consists of.
"""


def bounded_simplify(expr, max_ops: int = SIMPLIFY_MAX_OPS):
    """``sympy.simplify`` for small expressions, ``sympy.cancel`` for the rest (both exact).

    Parameters
    ----------
    expr : sympy.Expr
    max_ops : int, optional
        The size (``sympy.count_ops``) above which ``simplify`` is not tried.

    Returns
    -------
    sympy.Expr
    """
    expr = as_expr(expr)
    if sympy.count_ops(expr) <= max_ops:
        return as_expr(seeded.simplify(expr))  # repeatable, bounded; sympy.cancel when out of time
    return as_expr(sympy.cancel(expr))


@dataclass(frozen=True)
class ZeroDynamics:
    """The zero dynamics of a case.

    Attributes
    ----------
    jacobian : sympy.Matrix, shape (n - g, n - g)
        E, in the parameters and design symbols (constants substituted).
    q0 : tuple of sympy.Expr or None
        The nonlinear map eta(k+1) = q0(eta(k)) in the symbols ``eta_symbols``,
        for small polynomial models; None otherwise.
    eta_symbols : tuple of sympy.Symbol
        eta1, eta2, ... used in ``q0``.
    """

    jacobian: sympy.Matrix
    q0: tuple | None
    eta_symbols: tuple


def _at_equilibrium(model: SymbolicModel) -> dict:
    point = {x: sympy.Rational(repr(v)) for x, v in zip(model.states, model.equilibrium)}
    point[model.input] = sympy.Rational(repr(float(getattr(model, "equilibrium_input", 0.0))))
    return point


def constant_values(model: SymbolicModel) -> dict:
    """Exact values of the constants (they are known numbers, never left free)."""
    return {c: sympy.Rational(repr(model.values[c])) for c in model.constants}


def zero_dynamics_jacobian(model: SymbolicModel, form: NormalForm, eta) -> sympy.Matrix:
    """E of the zero dynamics, by the implicit-function-theorem route of the module docstring.

    The derivatives at the equilibrium are computed exactly in the fraction
    field of the parameters and design symbols (:mod:`dtctl.symbolic.exact`),
    never expanding the nested quotients of M(x)^-1; when the model is not a
    rational function there (a transcendental function of a parameter), by
    sympy differentiation and substitution.  Both give the same canonical
    rational functions.

    Parameters
    ----------
    model : SymbolicModel
    form : NormalForm
    eta : sequence of sympy.Expr, length n - g

    Returns
    -------
    sympy.Matrix, shape (n - g, n - g)
    """
    try:
        return _jacobian_exact(model, form, eta)
    except (NotRational, DMNonInvertibleMatrixError, ZeroDivisionError):
        return _jacobian_symbolic(model, form, eta)


def _jacobian_exact(model: SymbolicModel, form: NormalForm, eta) -> sympy.Matrix:
    """E by forward differentiation at the equilibrium in QQ(parameters, design symbols)."""
    g, n = form.g, model.n
    point = _at_equilibrium(model)
    point.update(constant_values(model))
    variables = (*model.states, model.input)
    eta_next = [substitute(e, dict(zip(model.states, model.f))) for e in eta]
    phi = [*form.xi, *eta]
    exprs = [*phi, *eta_next, form.y_ahead]
    free = set().union(*(sympy.sympify(e, strict=True).free_symbols for e in exprs)) - set(point)  # safe: sympy objects
    exact = ExactPoint(point, variables, free)
    field = exact.field
    rows = [exact.gradient(e) for e in exprs]
    jac = DomainMatrix([row[:n] for row in rows[:n]], (n, n), field)
    selector = DomainMatrix.eye(n, field).to_dense()[:, g:]
    tangent = jac.lu_solve(selector)
    e_x = DomainMatrix([row[:n] for row in rows[n : 2 * n - g]], (n - g, n), field)
    e_u = DomainMatrix([[row[n]] for row in rows[n : 2 * n - g]], (n - g, 1), field)
    y_row = rows[-1]
    y_x = DomainMatrix([y_row[:n]], (1, n), field)
    y_u = y_row[n]
    if not y_u:
        raise ZeroDivisionError("dy(k+g)/du vanishes at the equilibrium")
    inverse = field.one / y_u
    jacobian = (e_x - (e_u * y_x) * inverse) * tangent
    return sympy.Matrix(n - g, n - g, lambda i, j: exact.to_sympy(jacobian[i, j].element))


def _jacobian_symbolic(model: SymbolicModel, form: NormalForm, eta) -> sympy.Matrix:
    """E by sympy differentiation, substitution of the equilibrium and ``cancel``."""
    g, n = form.g, model.n
    x = sympy.Matrix(model.states)
    u = model.input
    point = _at_equilibrium(model)
    point.update(constant_values(model))
    phi = sympy.Matrix([*form.xi, *eta])
    jac = phi.jacobian(x).xreplace(point)
    selector = sympy.Matrix.vstack(sympy.zeros(g, n - g), sympy.eye(n - g))
    tangent = jac.LUsolve(selector).applyfunc(sympy.cancel)
    eta_next = sympy.Matrix(list(eta)).xreplace(dict(zip(model.states, model.f)))
    e_x = eta_next.jacobian(x).xreplace(point)
    e_u = sympy.diff(eta_next, u).xreplace(point)
    y_x = sympy.Matrix([form.y_ahead]).jacobian(x).xreplace(point)
    y_u = sympy.diff(form.y_ahead, u).xreplace(point)
    return ((e_x - e_u * y_x / y_u) * tangent).applyfunc(sympy.cancel)


def nonlinear_zero_dynamics(model: SymbolicModel, form: NormalForm, eta):
    """q0(eta) (thesis eq 3.38) for small polynomial models, else None.

    About the equilibrium (x_e, u_e): solves Phi(x) = (xi(x_e), eta(x_e) + eta)
    for x and y(k+g) = y_e for u (the output held at rest, e = 0), then
    substitutes into eta(F(x, u)) - eta(x_e), so that 0 is the fixed point
    of the map whatever the equilibrium (before, a rest point with
    h(x_e) != 0 or eta(x_e) != 0 gave the zero dynamics of y = 0 instead,
    whose fixed point is elsewhere).  Returns None when the model is not
    polynomial, too large, or the solution is not unique.

    Parameters
    ----------
    model : SymbolicModel
    form : NormalForm
    eta : sequence of sympy.Expr, length n - g

    Returns
    -------
    q0 : tuple of sympy.Expr or None
    eta_symbols : tuple of sympy.Symbol
    """
    eta_symbols = tuple(sympy.Symbol(f"eta{i + 1}", real=True) for i in range(len(eta)))
    variables = (*model.states, model.input)
    pieces = (*model.f, model.h, *eta)
    if model.n > SOLVE_MAX_STATES or not all(sympy.sympify(p, strict=True).is_polynomial(*variables) for p in pieces):  # safe: sympy objects
        return None, eta_symbols
    rest = _at_equilibrium(model)
    rest.update(constant_values(model))
    xi_rest = [substitute(x, rest) for x in form.xi]
    eta_rest = [substitute(e, rest) for e in eta]
    equations = [*(x - r for x, r in zip(form.xi, xi_rest)), *(e - r - s for e, r, s in zip(eta, eta_rest, eta_symbols))]
    try:  # repeatable and bounded (dtctl.symbolic.seeded): no q0 when out of time
        solutions = seeded.bounded(lambda eqs: sympy.solve(eqs, list(model.states), dict=True), equations, lambda _: [])
    except (NotImplementedError, ValueError):
        return None, eta_symbols
    if len(solutions) != 1 or len(solutions[0]) != model.n:
        return None, eta_symbols
    state_of_eta = solutions[0]
    y_ahead = substitute(form.y_ahead, state_of_eta) - xi_rest[0]  # y(k+g) = y_e
    u_solutions = (seeded.bounded(lambda y: sympy.solve(y, model.input, dict=True), y_ahead, lambda _: [])
                   if model.input in y_ahead.free_symbols else [])
    if len(u_solutions) != 1:
        return None, eta_symbols
    full = dict(state_of_eta)
    full[model.input] = u_solutions[0][model.input]
    eta_next = [substitute(e, dict(zip(model.states, model.f))) for e in eta]
    q0 = tuple(bounded_simplify(sympy.expand(substitute(e, full) - r)) for e, r in zip(eta_next, eta_rest))
    return q0, eta_symbols


def zero_dynamics(model: SymbolicModel, form: NormalForm, eta) -> ZeroDynamics:
    """Jacobian and (where cheap) the nonlinear map of the zero dynamics.

    Parameters
    ----------
    model : SymbolicModel
    form : NormalForm
    eta : sequence of sympy.Expr, length n - g

    Returns
    -------
    ZeroDynamics
    """
    jacobian = zero_dynamics_jacobian(model, form, eta)
    q0, eta_symbols = nonlinear_zero_dynamics(model, form, eta)
    return ZeroDynamics(jacobian=jacobian, q0=q0, eta_symbols=eta_symbols)
