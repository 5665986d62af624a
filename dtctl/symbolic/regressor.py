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


def _affine_split(rows, theta, center, tolerances: Tolerances):
    """(f0, [f_i]) when every row is affine in theta, else None."""
    for row in rows:
        for i, a in enumerate(theta):
            for b in theta[i:]:
                if not is_identically_zero(sympy.diff(row, a, b), center, tolerances):
                    return None
    zero = {a: 0 for a in theta}
    base = [sympy.expand(row.xreplace(zero)) for row in rows]
    columns = [[sympy.expand(sympy.diff(row, a)) for row in rows] for a in theta]
    return base, columns


def regressor(model: SymbolicModel, tolerances: Tolerances) -> Regressor | None:
    """The regressor form of the case's unknown parameters, or None.

    Parameters
    ----------
    model : SymbolicModel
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
    split = _affine_split(list(model.f), theta, center, tolerances)
    if split is not None:
        base, columns = split
        observation = [x_next - b for x_next, b in zip(next_symbols, base)]
        return _assemble(observation, columns, next_symbols, "map")
    if model.mechanics is None or model.period is None:
        return None
    mech = model.mechanics
    index = {x: i for i, x in enumerate(model.states)}
    dv = sympy.Matrix([(next_symbols[index[v]] - v) / model.period for v in mech.velocities])
    residual = mech.mass * dv + mech.forces - mech.input_map * model.input
    split = _affine_split(list(residual), theta, center, tolerances)
    if split is None:
        return None
    base, columns = split
    return _assemble(base, [[-c for c in column] for column in columns], next_symbols, "mechanics")


def _assemble(observation, columns, next_symbols, source) -> Regressor:
    informative = [r for r in range(len(observation)) if any(column[r] != 0 for column in columns)]
    obs = sympy.Matrix([sympy.factor_terms(observation[r]) for r in informative])
    mat = sympy.Matrix([[sympy.factor_terms(column[r]) for column in columns] for r in informative])
    return Regressor(observation=obs, matrix=mat, next_symbols=next_symbols, source=source)
