"""Internal coordinates and zero dynamics of a case with several inputs (issue 17).

Internal coordinates
--------------------
n - sum g_i functions eta(x) completing the output coordinates xi to a
coordinate change, given by the case or constructed as
:mod:`dtctl.symbolic.internal` does for one input: linear functions c' x
with c annihilating every input direction dF/du_j (sampled exactly at
rational points, the null space in sympy's polynomial domains - the same
:func:`~dtctl.symbolic.internal.sampled_directions` and
:func:`~dtctl.symbolic.internal.annihilators`, on the columns of every input
stacked side by side), unit vectors first, taken greedily while they raise
the rank of d(xi, eta)/dx at the equilibrium; plain states last.  When the
sampled directions are not exact (transcendental numbers, e.g. the cos(q2)
of an arm's mass matrix) only the unit vectors are candidates (see
:func:`_exact`).

Zero dynamics and their Jacobian
--------------------------------
On xi = 0 the decoupling law makes y(k+g) = 0, i.e. u = -D(x)^-1 A(x).
Linearized at the equilibrium (x_e, u = 0) the closed loop is
x+ = (F_x - F_u D_e^-1 A_x) x, and in the coordinates z = (xi, eta) with
Jacobian P = d(xi, eta)/dx it is block lower-triangular (the xi block
shifts and ends in zeros), so the Jacobian of the zero dynamics is the
eta-eta block of P (F_x - F_u D_e^-1 A_x) P^-1.  Everything is kept
symbolic in the parameters and design symbols (for ``--free``).
"""

from __future__ import annotations

import dataclasses

import sympy
from sympy.polys.matrices import DomainMatrix
from sympy.polys.matrices.exceptions import DMError
from sympy.polys.polyerrors import CoercionFailed, GeneratorsError, PolificationFailed

from dtctl.symbolic import dag
from dtctl.symbolic.internal import (
    InternalCoordinates,
    annihilators,
    complete_coordinates,
    eta_input_free,
    input_independent,
    ordered_candidates,
    sample_points,
    sampled_directions,
)
from dtctl.symbolic.mimo_model import MimoModel
from dtctl.symbolic.model import discretized_map
from dtctl.symbolic.relative_degree import probe_center
from dtctl.tolerances import Tolerances


def input_view(model: MimoModel, j: int) -> MimoModel:
    """The model seen from input j alone: ``input`` = u_j, the mechanics' input map its column j."""
    mechanics = model.mechanics
    if mechanics is not None and mechanics.input_map.cols == model.m:
        mechanics = dataclasses.replace(mechanics, input_map=mechanics.input_map[:, j])
    return dataclasses.replace(model, input=model.inputs[j], mechanics=mechanics)


def _free_of_inputs(expr, model: MimoModel, center: dict, tolerances: Tolerances) -> bool:
    if not dag.free_symbols(sympy.sympify(expr, strict=True)) & set(model.inputs):  # sympy objects built by dtctl; structurally free
        return True
    return all(input_independent(expr, input_view(model, j), center, tolerances) for j in range(model.m))


def mimo_eta_input_free(eta, model: MimoModel, tolerances: Tolerances) -> bool:
    """Whether every eta(x(k+1)) is independent of every input (:func:`~dtctl.symbolic.internal.eta_input_free` for m inputs).

    Parameters
    ----------
    eta : sequence of sympy.Expr
    model : MimoModel
    tolerances : Tolerances

    Returns
    -------
    bool
    """
    return eta_input_free(eta, model, tolerances, lambda expr, center: _free_of_inputs(expr, model, center, tolerances))


def _polynomial_mass(model: MimoModel) -> bool:
    return all(entry.is_polynomial(*model.states) for entry in model.mechanics.mass)


def _exact(columns: sympy.Matrix) -> bool:
    """Whether the sampled directions lie in an exact polynomial domain (not sympy's slow ``EX``).

    Transcendental numbers at the sample points (cos(3/7) in the mass matrix of
    an arm) put them in ``EX``, where the null space takes many minutes
    (measured: more than 10 minutes for the three-coordinate flexible arm);
    dtctl then keeps the unit-vector candidates (plain states) only.
    """
    try:
        domain = DomainMatrix.from_Matrix(columns.T).domain
    except (CoercionFailed, GeneratorsError, PolificationFailed):
        return False
    return bool(domain.is_Exact and not domain.is_EX)


def _candidates(model: MimoModel, tolerances: Tolerances) -> list:
    inputs = set(model.inputs)
    if model.mechanics is not None and model.mechanics.mass.free_symbols & set(model.states) and not _polynomial_mass(model):
        # transcendental mass matrix (an arm's cos(q2)): the sampled null space would sit in sympy's
        # slow EX domain; candidates are the states whose rows do not contain an input at all
        return [x for x, row in zip(reversed(model.states), reversed(list(model.f))) if not dag.free_symbols(row) & inputs]
    points = sample_points((*model.states, *model.inputs))
    columns = sympy.Matrix.hstack(*(sampled_directions(input_view(model, j), points) for j in range(model.m)))
    basis = annihilators(columns) if _exact(columns) else []
    center = probe_center(model)
    return ordered_candidates(model, basis, lambda expr: _free_of_inputs(expr, model, center, tolerances))


def mimo_internal_coordinates(model: MimoModel, xi, tolerances: Tolerances) -> InternalCoordinates:
    """The eta coordinates: the case's, or constructed (module docstring; the greedy completion of one input).

    Parameters
    ----------
    model : MimoModel
    xi : sequence of sympy.Expr, length sum g_i
    tolerances : Tolerances

    Returns
    -------
    InternalCoordinates
    """
    return complete_coordinates(model, xi, tolerances, lambda: _candidates(model, tolerances), lambda eta: mimo_eta_input_free(eta, model, tolerances))


def _at_equilibrium(model: MimoModel) -> dict:
    """States at the equilibrium, inputs 0 and the constants at their exact values (parameters and design stay symbols)."""
    from dtctl.symbolic.zero_dynamics import constant_values

    point = {x: sympy.Rational(repr(float(v))) for x, v in zip(model.states, model.equilibrium)}
    point.update(model.unforced())
    point.update(constant_values(model))
    return point


def linearization(model: MimoModel):
    """Phi = dF/dx and Gamma = dF/du at the equilibrium, symbolic in the parameters and design symbols.

    For a discretized mechanical plant the accelerations a = M^-1 (G u - F)
    are linearized without differentiating M^-1: at the equilibrium G u - F = 0
    (u = 0, x_e a fixed point), so da/dx = -M_e^-1 F_x and da/du = M_e^-1 G_e;
    the discretization's template then carries them to Phi and Gamma.  Other
    models: the Jacobians of the map, at the equilibrium.

    Parameters
    ----------
    model : MimoModel

    Returns
    -------
    Phi : sympy.Matrix, shape (n, n)
    Gamma : sympy.Matrix, shape (n, m)
    """
    point = _at_equilibrium(model)
    states = sympy.Matrix(model.states)
    inputs = sympy.Matrix(model.inputs)
    mech = model.mechanics
    if mech is None or model.discretization is None or mech.input_map.cols != model.m:
        return model.f.jacobian(states).xreplace(point), model.f.jacobian(inputs).xreplace(point)
    mass = mech.mass.xreplace(point)
    forces_x = mech.forces.jacobian(states).xreplace(point)
    gain = mech.input_map.xreplace(point)
    acc_x = -mass.LUsolve(forces_x)
    acc_u = mass.LUsolve(gain)
    template, rate_vector, zero_rates = _rate_template(model)
    d_rates = template.jacobian(rate_vector)
    Phi = (template.jacobian(states) + d_rates * acc_x).xreplace(zero_rates).xreplace(point)
    Gamma = (d_rates * acc_u).xreplace(zero_rates).xreplace(point)
    return Phi, Gamma


def mimo_zero_dynamics_jacobian(model: MimoModel, degrees, eta) -> sympy.Matrix:
    """The Jacobian of the zero dynamics at the equilibrium (module docstring), symbolic in parameters and design.

    Everything comes from the linearization Phi, Gamma (:func:`linearization`)
    and the output rows C_i = dh_i/dx at the equilibrium (x_e is a fixed point,
    so the chain rule gives d y_i(k+s)/dx = C_i Phi^s and D_e = [C_i Phi^(g_i-1) Gamma]).

    Parameters
    ----------
    model : MimoModel
    degrees : sequence of int
        g_1 .. g_m.
    eta : sequence of sympy.Expr, length n - sum g_i

    Returns
    -------
    sympy.Matrix, shape (n - sum g_i, n - sum g_i)
    """
    point = _at_equilibrium(model)
    states = sympy.Matrix(model.states)
    C = sympy.Matrix([list(sympy.Matrix([h]).jacobian(states).xreplace(point)) for h in model.controlled])
    E = sympy.Matrix(list(eta)).jacobian(states).xreplace(point)
    # exact arithmetic over the fraction field of the remaining symbols (parameters, design):
    # sympy's DomainMatrix, no expression swell and no simplify
    exact = _exact_linearization(model, point)
    if exact is not None:  # the mechanical linearization solved in the field (no cancel of M_e^-1 F_x)
        mats = [*exact, DomainMatrix.from_Matrix(C.applyfunc(sympy.cancel)), DomainMatrix.from_Matrix(E.applyfunc(sympy.cancel))]
        domain = _unified(mats)
    if exact is None or not _rational_domain(domain):
        Phi, Gamma = linearization(model)
        mats = [DomainMatrix.from_Matrix(M.applyfunc(sympy.cancel)) for M in (Phi, Gamma, C, E)]
        domain = _unified(mats)
        if domain.is_EX or not domain.is_Exact:
            return _zero_block_symbolic(model, degrees, Phi, Gamma, C, E)
    field = domain.get_field()
    Phi_d, Gamma_d, C_d, E_d = (M.convert_to(field) for M in mats)
    n, size = model.n, len(eta)
    xi_rows, a_rows, d_rows = [], [], []
    for i, g in enumerate(degrees):
        row = C_d[i : i + 1, :]
        for _ in range(g):
            xi_rows.append(row)
            last = row
            row = row * Phi_d
        a_rows.append(row)
        d_rows.append(last * Gamma_d)
    Ax = a_rows[0].vstack(*a_rows[1:])
    De = d_rows[0].vstack(*d_rows[1:])
    closed = Phi_d - Gamma_d * De.lu_solve(Ax)
    P = xi_rows[0].vstack(*xi_rows[1:], E_d)
    selector = DomainMatrix.from_Matrix(sympy.Matrix.vstack(sympy.zeros(n - size, size), sympy.eye(size))).convert_to(field)
    right = P.lu_solve(selector)
    block = E_d * closed * right
    return block.to_Matrix().applyfunc(sympy.factor)


def _rate_template(model: MimoModel):
    """(the discretization's map with the velocities' rates as symbols, those symbols as a column, them -> 0).

    The template of :func:`linearization` and :func:`_exact_linearization`: x(k+1) as a
    function of x and of the rates of the velocities (a dummy per velocity), so that
    d x(k+1) / d rates carries the linearized accelerations to Phi and Gamma.
    """
    mech = model.mechanics
    rates = {v: sympy.Dummy(f"rate_{v.name}") for v in mech.velocities}
    derivative = dict(zip(mech.positions, mech.velocities))
    template_rates = [derivative[x] if x in derivative else rates[x] for x in model.states]
    template = discretized_map(model.discretization, model.states, sympy.Matrix(template_rates), model.period)
    return template, sympy.Matrix([rates[v] for v in mech.velocities]), {r: 0 for r in rates.values()}


def _unified(mats):
    """The domain of every DomainMatrix in ``mats`` unified."""
    domain = mats[0].domain
    for M in mats[1:]:
        domain = domain.unify(M.domain)
    return domain


def _rational_domain(domain) -> bool:
    """Whether ``domain`` is ZZ, QQ, or polynomials / rational functions over them (no EX, no algebraic numbers)."""
    if domain.is_ZZ or domain.is_QQ:
        return True
    if domain.is_PolynomialRing or domain.is_FractionField:
        return domain.domain.is_ZZ or domain.domain.is_QQ
    return False


def _exact_linearization(model: MimoModel, point: dict):
    """(Phi, Gamma) of :func:`linearization` as DomainMatrices over one rational domain, or None.

    The same matrices, but M_e^-1 F_x and M_e^-1 G_e solved by
    ``DomainMatrix.lu_solve`` in the fraction field of the parameters and
    design symbols, instead of sympy's ``LUsolve`` followed by ``cancel`` of
    every entry: ``cancel`` expands the nested quotients of the symbolic
    solve (11 s of the elbow-flexible arm's 14 s analysis), the field keeps
    every entry reduced. Exact arithmetic both ways, so the entries are the
    same rational functions (``tests/test_mimo_zero_speed.py`` compares
    them). None where the mechanical route of :func:`linearization` does not
    apply or an entry at the equilibrium is not a rational function over
    QQ (e.g. cos of a non-zero angle): the caller takes the sympy route.
    """
    states = sympy.Matrix(model.states)
    mech = model.mechanics
    if mech is None or model.discretization is None or mech.input_map.cols != model.m:
        return None
    template, rate_vector, zero_rates = _rate_template(model)
    # acc_x, acc_u hold no rate, so substituting zero rates before the product is the same as after it
    parts = (
        mech.mass.xreplace(point),
        mech.forces.jacobian(states).xreplace(point),
        mech.input_map.xreplace(point),
        template.jacobian(states).xreplace(zero_rates).xreplace(point),
        template.jacobian(rate_vector).xreplace(zero_rates).xreplace(point),
    )
    try:
        mats = [DomainMatrix.from_Matrix(M) for M in parts]
    except (ValueError, TypeError, ArithmeticError, CoercionFailed, GeneratorsError, PolificationFailed):
        return None
    domain = _unified(mats)
    if not _rational_domain(domain):
        return None
    field = domain.get_field()
    mass, forces_x, gain, template_x, d_rates = (M.convert_to(field) for M in mats)
    try:
        acc_x = -mass.lu_solve(forces_x)
        acc_u = mass.lu_solve(gain)
    except (DMError, ValueError, ZeroDivisionError, ArithmeticError):  # singular in the field: let the sympy route report it
        return None
    return template_x + d_rates * acc_x, d_rates * acc_u


def _zero_block_symbolic(model, degrees, Phi, Gamma, C, E) -> sympy.Matrix:
    """The same block with sympy matrices (entries outside the polynomial domains)."""
    xi_rows, a_rows, d_rows = [], [], []
    for i, g in enumerate(degrees):
        row = C[i, :]
        for _ in range(g):
            xi_rows.append(row)
            last = row
            row = (row * Phi).applyfunc(sympy.cancel)
        a_rows.append(row)
        d_rows.append(last * Gamma)
    Ax = sympy.Matrix.vstack(*a_rows)
    De = sympy.Matrix.vstack(*d_rows)
    closed = (Phi - Gamma * De.LUsolve(Ax)).applyfunc(sympy.cancel)
    P = sympy.Matrix.vstack(*xi_rows, E)
    n, size = model.n, E.rows
    right = P.LUsolve(sympy.Matrix.vstack(sympy.zeros(n - size, size), sympy.eye(size)))
    return (E * closed * right).applyfunc(sympy.cancel)
