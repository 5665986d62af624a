"""Internal coordinates eta: given by the case, or constructed (thesis section 3.3, Appendix A, eq 4.13).

Construction
------------
Appendix A asks for n - g functions eta(x) whose own relative degree is at
least 2, i.e. eta(x(k+1)) does not depend on u(k).  dtctl looks for them
among *linear* functions c(theta)' x with coefficients that may depend on
the parameters but not on the state:

1. the input direction G(x, u) = dF/du is sampled at a few exact rational
   state (and input) points, keeping the parameters symbolic;
2. the vectors c with c' G = 0 at every sample (the null space, computed in
   sympy's polynomial domains: see :func:`annihilators`) are the
   candidates; each is checked to annihilate G identically (probe);
3. candidates are taken greedily - unit vectors (plain states, from the last
   state to the first) first, then the other null-space vectors - whenever
   they raise the rank of the
   Jacobian of x -> (xi, eta) at the equilibrium;
4. if the rank is still short of n, plain states that do depend on u are
   added (the eta dynamics then depend on u, which is reported).

For the flexible link this finds eta = (x3, x4 - c1 x2) with c1 = -m12/m22,
the coordinates of thesis eq 4.13.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy
from sympy.polys.matrices import DomainMatrix
from sympy.polys.matrices.exceptions import DMNonInvertibleMatrixError, DMNotAField
from sympy.polys.polyerrors import CoercionFailed, GeneratorsError, PolificationFailed

from dtctl.symbolic import dag
from dtctl.symbolic.exact import ExactPoint, NotRational
from dtctl.symbolic.model import SymbolicModel, discretized_map
from dtctl.symbolic.probe import is_identically_zero, probe_points
from dtctl.symbolic.relative_degree import equilibrium_values, probe_center
from dtctl.tolerances import Tolerances

_SAMPLE_POINTS = ((3, 7), (-5, 11), (2, 13), (-7, 17))
"""Exact rational sample coordinates (numerator, denominator) used to sample dF/du."""


@dataclass(frozen=True)
class InternalCoordinates:
    """The eta coordinates and how they were obtained.

    Attributes
    ----------
    eta : tuple of sympy.Expr, length n - g
    constructed : bool
        True when dtctl built them (the case gave no ``internal``).
    input_free : bool
        Whether eta(x(k+1)) is independent of u(k).
    rank : int
        Rank of the Jacobian of x -> (xi, eta) at the equilibrium.
    """

    eta: tuple
    constructed: bool
    input_free: bool
    rank: int


def jacobian_rank(exprs, model: SymbolicModel, tolerances: Tolerances) -> int:
    """Numerical rank of d(exprs)/dx at the equilibrium (parameters at their values).

    Parameters
    ----------
    exprs : sequence of sympy.Expr
    model : SymbolicModel
    tolerances : Tolerances
        ``rank``: singular values below ``rank`` times the largest are zero.

    Returns
    -------
    int
    """
    if not exprs:
        return 0
    jac = sympy.Matrix(list(exprs)).jacobian(sympy.Matrix(model.states))
    point = {s: sympy.Float(v, 30) for s, v in equilibrium_values(model).items()}
    try:
        numeric = np.array(jac.xreplace(point).evalf(30).tolist(), dtype=float)
    except (TypeError, ValueError):
        return 0
    if not np.all(np.isfinite(numeric)):
        return 0
    singular = np.linalg.svd(numeric, compute_uv=False)
    return int(np.sum(singular > tolerances.rank * max(1.0, singular[0])))


def eta_input_free(eta, model: SymbolicModel, tolerances: Tolerances, independent=None) -> bool:
    """Whether every eta(x(k+1)) is independent of u(k) (of every input, for several).

    Parameters
    ----------
    eta : sequence of sympy.Expr
    model : SymbolicModel
    tolerances : Tolerances
    independent : callable, optional
        ``independent(expr, center)``: whether ``expr`` is free of the input(s);
        default :func:`input_independent` of the one input (several inputs:
        :mod:`dtctl.symbolic.mimo_internal` passes its own).

    Returns
    -------
    bool
    """
    substitution = dict(zip(model.states, model.f))
    center = probe_center(model)
    test = independent or (lambda expr, c: input_independent(expr, model, c, tolerances))
    return all(test(sympy.sympify(e, strict=True).xreplace(substitution), center) for e in eta)  # safe: sympy objects


def input_independent(expr, model: SymbolicModel, center: dict, tolerances: Tolerances) -> bool:
    """Whether d(expr)/du vanishes identically: :func:`is_identically_zero` of it, with an exact shortcut.

    At random probe points around ``center`` (as the probes take them), the
    derivative is first computed exactly by forward differentiation in
    rational arithmetic (:class:`dtctl.symbolic.exact.ExactPoint`), without
    the symbolic derivative of a large map and without walking its tree once
    per probe.  Exactly 0 at every point decides "independent" (the 30-digit
    probes would read values below 1e-25 there); a value above
    ``tolerances.zero`` somewhere decides "dependent" (they would read it
    too).  Anything else - a smaller nonzero value, or an expression that is
    not rational at the points - goes to the probes of the symbolic
    derivative, as before.

    Parameters
    ----------
    expr : sympy.Expr
        In the states, the input and the parameters.
    model : SymbolicModel
    center : dict
        Symbol -> typical value, from :func:`probe_center`.
    tolerances : Tolerances

    Returns
    -------
    bool
    """
    u = model.input
    free = dag.free_symbols(expr)
    if u not in free:
        return True
    points = probe_points(free, center, tolerances.probe_points)
    values = []
    try:
        for point in points:
            exact = ExactPoint({s: sympy.Rational(v) for s, v in point.items()}, (u,), ())
            values.append(exact.gradient(expr)[0])
    except NotRational:
        values = None
    if values is not None:
        if all(not v for v in values):
            return True
        if any(abs(float(v)) > tolerances.zero for v in values):
            return False
    return is_identically_zero(dag.diff(expr, u), center, tolerances)


def internal_coordinates(model: SymbolicModel, xi, tolerances: Tolerances) -> InternalCoordinates:
    """The eta coordinates: the case's, or constructed as described in the module docstring.

    Parameters
    ----------
    model : SymbolicModel
    xi : sequence of sympy.Expr, length g
    tolerances : Tolerances

    Returns
    -------
    InternalCoordinates
    """
    return complete_coordinates(model, xi, tolerances, lambda: _candidates(model, tolerances), lambda eta: eta_input_free(eta, model, tolerances))


def complete_coordinates(model: SymbolicModel, xi, tolerances: Tolerances, candidates, input_free) -> InternalCoordinates:
    """The case's eta, or candidates then plain states taken greedily while they raise the rank of d(xi, eta)/dx.

    Shared by one input (:func:`internal_coordinates`) and several
    (:func:`dtctl.symbolic.mimo_internal.mimo_internal_coordinates`), which
    differ only in their candidates and in what "input-free" means.

    Parameters
    ----------
    model : SymbolicModel
    xi : sequence of sympy.Expr
    tolerances : Tolerances
    candidates : callable
        ``candidates()``: the ordered candidate functions (called only when eta is constructed).
    input_free : callable
        ``input_free(eta)``: whether every eta(x(k+1)) is free of the input(s).

    Returns
    -------
    InternalCoordinates
    """
    if model.internal is not None:
        eta = tuple(model.internal)
        return InternalCoordinates(eta=eta, constructed=False, input_free=input_free(eta), rank=jacobian_rank((*xi, *eta), model, tolerances))
    needed = model.n - len(xi)
    chosen: list = []
    rank = jacobian_rank(xi, model, tolerances)
    for candidate in [*candidates(), *model.states]:  # plain states last, even if their dynamics see u
        if len(chosen) == needed:
            break
        trial = jacobian_rank((*xi, *chosen, candidate), model, tolerances)
        if trial > rank:
            chosen.append(candidate)
            rank = trial
    eta = tuple(chosen)
    return InternalCoordinates(eta=eta, constructed=True, input_free=input_free(eta), rank=rank)


def sampled_directions(model: SymbolicModel, points) -> sympy.Matrix:
    """The input direction dF/du at each point, exact: one column per point, each up to a nonzero factor.

    The null space of the samples is all that is asked of them, and it does
    not change when a column is multiplied by a nonzero number, so a column
    may carry any nonzero scale.  Three routes, fastest first:

    1. a discretized mechanical plant (M(x) q'' + F(x) = G u): dF/du is the
       discretization's derivative in the accelerations times M(x)^-1 G, and
       M(x_s) w = d G is solved fraction-free in the polynomial ring of the
       parameters (``DomainMatrix.solve_den``; the scale is the determinant
       d), never forming the nested quotients of M^-1;
    2. otherwise each entry of dF/du is evaluated exactly in the
       fraction field of the parameters (:class:`dtctl.symbolic.exact.ExactPoint`);
    3. where that is not a rational function (e.g. a transcendental function
       of a parameter), the plain substitution ``direction.xreplace(point)``.

    Parameters
    ----------
    model : SymbolicModel
    points : sequence of dict
        Symbol -> exact rational, for the states and the input.

    Returns
    -------
    sympy.Matrix, shape (n, len(points))
    """
    mechanical = _mechanics_directions(model, points)
    if mechanical is not None:
        return mechanical
    direction = sympy.diff(model.f, model.input)
    columns = []
    try:
        for point in points:
            exact = ExactPoint(point, (), direction.free_symbols - set(point))
            columns.append([exact.to_sympy(exact.value(entry)) for entry in direction])
    except NotRational:
        return sympy.Matrix.hstack(*(direction.xreplace(point) for point in points))
    return sympy.Matrix(columns).T


def _mechanics_directions(model: SymbolicModel, points) -> sympy.Matrix | None:
    """Route 1 of :func:`sampled_directions`; None when it does not apply."""
    mechanics = model.mechanics
    if mechanics is None or model.continuous_rhs is None or model.discretization is None:
        return None
    if model.input in mechanics.input_map.free_symbols or model.input in mechanics.mass.free_symbols:
        return None
    states = list(model.states)
    if set(states) != set(mechanics.positions) | set(mechanics.velocities):
        return None
    # the positions' rates are the velocities (states); only the accelerations see u
    rates = {v: sympy.Dummy(f"rate_{v.name}") for v in mechanics.velocities}
    derivative = dict(zip(mechanics.positions, mechanics.velocities))
    template_rates = [derivative[x] if x in derivative else rates[x] for x in states]
    template = discretized_map(model.discretization, states, sympy.Matrix(template_rates), model.period)
    d_template = template.jacobian(sympy.Matrix([rates[v] for v in mechanics.velocities]))
    columns = []
    for point in points:
        mass = mechanics.mass.xreplace(point)
        gain = mechanics.input_map.xreplace(point)
        try:
            system = DomainMatrix.from_Matrix(sympy.Matrix.hstack(mass, gain))
        except (CoercionFailed, GeneratorsError, PolificationFailed):
            return None
        if system.domain.is_EX or not system.domain.is_Exact:
            return None
        size = mass.rows
        try:
            numerators, scale = system[:, :size].solve_den(system[:, size:])
        except (DMNonInvertibleMatrixError, DMNotAField, NotImplementedError, AttributeError):  # AttributeError: sympy < 1.13
            return None
        if not scale:
            return None
        columns.append(d_template.xreplace(point) * numerators.to_Matrix())
    return sympy.Matrix.hstack(*columns).applyfunc(sympy.expand)


def annihilators(columns: sympy.Matrix) -> list:
    """A basis of the vectors c with c' columns = 0 (the left null space).

    The null space is computed in sympy's polynomial domains (``DomainMatrix``:
    fraction-free over the polynomial ring of the symbols when the entries
    are polynomials, else over their fraction field): exact arithmetic with no
    ``simplify`` at the pivots, which is what made ``Matrix.nullspace`` take
    minutes for the multi-mode flexible link.  Every route reads the basis off
    the reduced row echelon form, which is unique: a vector has a 1 (or, here,
    some nonzero scale) at its free column, which is its last nonzero entry,
    and the pivot columns' values before it.  The caller divides every vector
    by its last nonzero entry, so the candidates do not depend on the route.
    Entries the polynomial domains cannot hold exactly (the expression domain
    ``EX``, floats) fall back to ``Matrix.nullspace``.

    Parameters
    ----------
    columns : sympy.Matrix, shape (n, p)
        p samples of the input direction dF/du.

    Returns
    -------
    list of sympy.Matrix, each shape (n, 1)
    """
    try:
        domain_matrix = DomainMatrix.from_Matrix(columns.T)
    except (CoercionFailed, GeneratorsError, PolificationFailed):
        return columns.T.nullspace()
    if domain_matrix.domain.is_EX or not domain_matrix.domain.is_Exact:
        return columns.T.nullspace()
    try:  # fraction-free over a polynomial ring (no gcd at every step)
        rows = domain_matrix.nullspace().to_Matrix()
    except (DMNotAField, NotImplementedError):
        rows = domain_matrix.to_field().nullspace().to_Matrix()
    return [rows[i, :].T for i in range(rows.rows)]


def sample_points(variables) -> list[dict]:
    """The exact rational points at which the input directions are sampled (one per offset of :data:`_SAMPLE_POINTS`).

    Parameters
    ----------
    variables : sequence of sympy.Symbol
        The states, then the input(s).

    Returns
    -------
    list of dict
    """
    points = []
    for offset in range(len(_SAMPLE_POINTS)):
        point = {}
        for i, var in enumerate(variables):
            num, den = _SAMPLE_POINTS[(i + offset) % len(_SAMPLE_POINTS)]
            point[var] = sympy.Rational(num * (i + 1), den)
        points.append(point)
    return points


def ordered_candidates(model: SymbolicModel, basis, independent) -> list:
    """Candidate coordinates c' x from annihilating vectors, unit vectors (plain states, last first) before the others.

    Parameters
    ----------
    model : SymbolicModel
    basis : list of sympy.Matrix
        Vectors c with c' dF/du = 0 at the samples (:func:`annihilators`).
    independent : callable
        ``independent(expr)``: whether ``expr`` is free of the input(s) (a
        vector whose c' F still depends on them is dropped).

    Returns
    -------
    list of sympy.Expr
    """
    states = sympy.Matrix(model.states)
    units, others = [], []
    for vector in basis:
        vector = vector.applyfunc(sympy.cancel)
        nonzero = [i for i, c in enumerate(vector) if c != 0]
        pivot = vector[nonzero[-1]]
        vector = (vector / pivot).applyfunc(sympy.cancel)
        if not independent((vector.T * model.f)[0]):
            continue
        expr = sympy.expand((vector.T * states)[0])
        (units if len(nonzero) == 1 else others).append(expr)
    # Unit vectors that sympy's basis mixed with others: plain states whose rows of dF/du vanish.
    for i, x in enumerate(model.states):
        if x not in units and independent(model.f[i]):
            units.append(x)
    # last states first: the states farthest from the input come last in the usual
    # orderings (q before the modes); this reproduces the thesis's choices (eq 3.35, eq 4.13)
    return [x for x in reversed(model.states) if x in units] + others


def _candidates(model: SymbolicModel, tolerances: Tolerances) -> list:
    """Linear functions c' x annihilating the input direction, unit vectors first."""
    basis = annihilators(sampled_directions(model, sample_points((*model.states, model.input))))
    center = probe_center(model)
    return ordered_candidates(model, basis, lambda expr: input_independent(expr, model, center, tolerances))
