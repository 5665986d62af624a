"""The regressor form Y(k+1) = Psi(k)' theta (thesis eq 2.7, section 3.5, section 4.5).

For a map x(k+1) = f(x, u, theta) affine in the unknown theta,
f = f0 + sum_i theta_i f_i, the observation is Y = x(k+1) - f0(x, u) and the
columns of Psi' are the f_i.  Rows with no unknown parameter carry no
information and are left out.

For a ``mechanics`` plant, whose map is not linear in a payload that enters
the mass matrix, the velocity rows are multiplied through by M (section 4.5):
M (v(k+1) - v(k))/T + F - G u = 0 is affine in theta when M = M1 + theta M2
and F = F11 + theta F12, so Y = M1 dv + F11 - G u and Psi' = -(M2 dv + F12),
with dv = (v(k+1) - v(k))/T.  Shifted back by one sample this is the
thesis's backward difference.  It is exact for both the Euler and the
taylor2 models, whose velocity rows are both v + T dv/dt.

Next-sample values appear as symbols named ``<state>_next``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from dtctl.symbolic import dag
from dtctl.symbolic.coerce import ZERO, substitute
from dtctl.symbolic.exact import ExactPoint, NotRational
from dtctl.symbolic.model import SymbolicModel
from dtctl.symbolic.probe import is_identically_zero
from dtctl.symbolic.relative_degree import probe_center
from dtctl.tolerances import Tolerances


@dataclass(frozen=True)
class Regressor:
    """Y(k+1) = Psi(k)' theta.

    Attributes
    ----------
    observation : sympy.Matrix, shape (r, 1)
        Y(k+1), in the states, the input and the ``<state>_next`` symbols.
    matrix : sympy.Matrix, shape (r, p)
        Psi(k)', one column per unknown parameter (in ``model.unknown`` order).
    next_symbols : tuple of sympy.Symbol, length n
        The symbols standing for x(k+1).
    source : str
        ``"map"`` or ``"mechanics"``.
    """

    observation: sympy.Matrix
    matrix: sympy.Matrix
    next_symbols: tuple
    source: str


def next_state_symbols(model: SymbolicModel) -> tuple:
    """Symbols ``<state>_next`` standing for x(k+1)."""
    return tuple(sympy.Symbol(f"{x.name}_next", real=True) for x in model.states)


def _second_differences_vanish(rows, theta, center, model: SymbolicModel) -> bool:
    """False when some row is certainly not affine in theta; True when it may be.

    The second differences r(a + h) - 2 r(a) + r(a - h) and the mixed
    r(a + h, b + k) - r(a + h, b) - r(a, b + k) + r(a, b) of an affine
    function vanish.  They are evaluated exactly, in rational arithmetic
    (:class:`dtctl.symbolic.exact.ExactPoint`), with the parameters at their
    (rationalized) values and the states and input at small distinct
    rationals - or, where a function there would not be rational (tanh of a
    velocity), the states at the equilibrium and u = 1.  A nonzero value
    proves that the row is not affine, without the symbolic second
    derivative of a large map (for the three-mode flexible link,
    d^2/dM_L^2 of M(x)^-1 took minutes).  Zero, or a row that is not
    rational at either point, decides nothing (True): the symbolic test
    follows.
    """
    base = {s: sympy.Rational(repr(float(v))) for s, v in center.items()}
    variables = (*model.states, model.input)
    spread = {v: sympy.Rational(i + 1, 7 + i) for i, v in enumerate(variables)}
    resting = {x: sympy.Rational(repr(float(v))) for x, v in zip(model.states, model.equilibrium)}
    resting[model.input] = sympy.Integer(1)
    steps = [sympy.Rational(1, 3 + i) for i in range(len(theta))]
    for row in rows:
        symbols = dag.free_symbols(sympy.sympify(row, strict=True))  # a sympy object built by dtctl, never case text
        if not symbols & set(theta):
            continue
        for placement in (spread, resting):
            point = {s: placement.get(s, base.get(s, sympy.Integer(0))) for s in symbols}
            try:
                if _certainly_not_affine(row, theta, point, steps):
                    return False
                break
            except NotRational:
                continue
    return True


def _certainly_not_affine(row, theta, point: dict, steps) -> bool:
    """Whether an exact second difference of ``row`` in theta is nonzero at ``point``."""

    def value(shifts: dict):
        at = dict(point)
        for a, shift in shifts.items():
            at[a] = point.get(a, sympy.Integer(0)) + shift
        return ExactPoint(at, (), ()).value(row)

    for i, a in enumerate(theta):
        if value({a: steps[i]}) - 2 * value({}) + value({a: -steps[i]}):
            return True
        for j in range(i + 1, len(theta)):
            b = theta[j]
            if value({a: steps[i], b: steps[j]}) - value({a: steps[i]}) - value({b: steps[j]}) + value({}):
                return True
    return False


def _affine_split(rows, theta, center, tolerances: Tolerances, model: SymbolicModel):
    """(f0, [f_i]) when every row is affine in theta, else None."""
    if not _second_differences_vanish(rows, theta, center, model):
        return None
    memo: dict = {}  # free symbols per node (dtctl.symbolic.dag)
    firsts = {a: [dag.diff(row, a, memo) for row in rows] for a in theta}  # = sympy.diff(row, a)
    for r, row in enumerate(rows):
        for i, a in enumerate(theta):
            for b in theta[i:]:
                if dag.diff(firsts[a][r], b, memo) == 0:  # structurally zero: the second derivative vanishes
                    continue
                if not is_identically_zero(sympy.diff(row, a, b), center, tolerances):
                    return None
    zero = {a: ZERO for a in theta}
    base = [sympy.expand(substitute(row, zero)) for row in rows]
    columns = [[sympy.expand(firsts[a][r]) for r in range(len(rows))] for a in theta]
    return base, columns


def regressor(model: SymbolicModel, tolerances: Tolerances) -> Regressor | None:
    """The regressor form of the case's unknown parameters, or None.

    For several inputs (a :class:`~dtctl.symbolic.mimo_model.MimoModel`) the
    mechanical residual is M dv + F - G u with G a matrix and u the vector of
    inputs, one row per generalized coordinate, so Y is a vector (the
    multi-output RLS of eqs 2.8-2.9); one input is the case m = 1 (G a column).

    Parameters
    ----------
    model : SymbolicModel
        Or a MimoModel.
    tolerances : Tolerances

    Returns
    -------
    Regressor or None
        None when no parameter is unknown or the model is not linear in them.
    """
    theta = list(model.unknown)
    if not theta:
        return None
    center = probe_center(model)
    next_symbols = next_state_symbols(model)
    split = _affine_split(list(model.f), theta, center, tolerances, model)
    if split is not None:
        base, columns = split
        observation = [x_next - b for x_next, b in zip(next_symbols, base)]
        return _assemble(observation, columns, next_symbols, "map")
    if model.mechanics is None or model.period is None:
        return None
    mech = model.mechanics
    index = {x: i for i, x in enumerate(model.states)}
    dv = sympy.Matrix([(next_symbols[index[v]] - v) / model.period for v in mech.velocities])
    residual = mech.mass * dv + mech.forces - mech.input_map * _input_vector(model)
    split = _affine_split(list(residual), theta, center, tolerances, model)
    if split is None:
        return None
    base, columns = split
    return _assemble(base, [[-c for c in column] for column in columns], next_symbols, "mechanics")


def _input_vector(model: SymbolicModel):
    """u: the column of inputs of a model with several (``inputs``), the one input symbol otherwise."""
    inputs = getattr(model, "inputs", ())
    return sympy.Matrix(list(inputs)) if inputs else model.input


def nonlinear_unknown(model: SymbolicModel, tolerances: Tolerances) -> tuple | None:
    """The first (parameter, state) whose equation is not affine in that unknown parameter, or None.

    The equations are the case's own (dx/dt for a continuous case, x(k+1)
    for a discrete one), so that the message names what the user wrote.

    Parameters
    ----------
    model : SymbolicModel
    tolerances : Tolerances

    Returns
    -------
    (sympy.Symbol, sympy.Symbol) or None
    """
    center = probe_center(model)
    rows = model.continuous_rhs if model.continuous_rhs is not None else model.f
    for state, row in zip(model.states, rows):
        for a in model.unknown:
            if a not in sympy.sympify(row, strict=True).free_symbols:  # safe: a sympy object built by dtctl
                continue
            if not is_identically_zero(sympy.diff(row, a, a), center, tolerances):
                return a, state
    for state, row in zip(model.states, model.f):  # the discretization can multiply parameters (T^2/2 m)
        for a in model.unknown:
            if a in sympy.sympify(row, strict=True).free_symbols and not is_identically_zero(sympy.diff(row, a, a), center, tolerances):  # safe: sympy object
                return a, state
    return None


def regressor_refusal(model: SymbolicModel, tolerances: Tolerances) -> str | None:
    """Why the unknown parameters have no regressor form, with what to do instead (None when they have one).

    Parameters
    ----------
    model : SymbolicModel
    tolerances : Tolerances

    Returns
    -------
    str or None
    """
    if not model.unknown:
        return None
    found = nonlinear_unknown(model, tolerances)
    continuous = model.continuous_rhs is not None
    if found is None:
        names = ", ".join(a.name for a in model.unknown)
        return (f"the unknown parameters ({names}) do not enter the model linearly (no regressor Y = Psi' theta): "
                "adaptive control is not available; write them so that each enters linearly")
    a, state = found
    where = f"d{state.name}/dt" if continuous else f"{state.name}(k+1)"
    advice = (
        f"write the plant with 'mechanics' (M(x) qdd + F(x) = G u is linear in a mass or payload such as {a.name}), "
        if model.mechanics is None else ""
    )
    return (
        f"the unknown parameter {a.name} enters the equation of {where} ('dynamics.{state.name}') non-linearly, "
        f"so there is no regressor Y = Psi' theta and adaptive control is not available: {advice}"
        f"or reparametrize so that the unknown enters linearly (e.g. p = 1/{a.name} as the parameter, "
        f"writing u*p instead of u/{a.name}), or set unknown: false"
    )


def _assemble(observation, columns, next_symbols, source) -> Regressor:
    informative = [r for r in range(len(observation)) if any(column[r] != 0 for column in columns)]
    obs = sympy.Matrix([sympy.factor_terms(observation[r]) for r in informative])
    mat = sympy.Matrix([[sympy.factor_terms(column[r]) for column in columns] for r in informative])
    return Regressor(observation=obs, matrix=mat, next_symbols=next_symbols, source=source)
