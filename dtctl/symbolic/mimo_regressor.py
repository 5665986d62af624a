"""The regressor form Y(k+1) = Psi(k)' theta of a case with several inputs (issue 17).

As :func:`dtctl.symbolic.regressor.regressor`, with the input direction a
matrix: for a ``mechanics`` plant M (v(k+1) - v(k))/T + F - G u = 0 with
u = (u_1, ..., u_m), one row per generalized coordinate, so that Y is a
vector (the thesis's multi-output RLS, eqs 2.8-2.9).
"""

from __future__ import annotations

import sympy

from dtctl.symbolic.mimo_model import MimoModel
from dtctl.symbolic.regressor import Regressor, _affine_split, _assemble, next_state_symbols
from dtctl.symbolic.relative_degree import probe_center
from dtctl.tolerances import Tolerances


def mimo_regressor(model: MimoModel, tolerances: Tolerances) -> Regressor | None:
    """The regressor of the unknown parameters, or None (none unknown, or not linear in them).

    Parameters
    ----------
    model : MimoModel
    tolerances : Tolerances

    Returns
    -------
    Regressor or None
    """
    theta = list(model.unknown)
    if not theta:
        return None
    center = probe_center(model)
    next_symbols = next_state_symbols(model)
    split = _affine_split(list(model.f), theta, center, tolerances, model)
    if split is not None:
        base, columns = split
        return _assemble([x - b for x, b in zip(next_symbols, base)], columns, next_symbols, "map")
    if model.mechanics is None or model.period is None:
        return None
    mech = model.mechanics
    index = {x: i for i, x in enumerate(model.states)}
    dv = sympy.Matrix([(next_symbols[index[v]] - v) / model.period for v in mech.velocities])
    residual = mech.mass * dv + mech.forces - mech.input_map * sympy.Matrix(model.inputs)
    split = _affine_split(list(residual), theta, center, tolerances, model)
    if split is None:
        return None
    base, columns = split
    return _assemble(base, [[-c for c in column] for column in columns], next_symbols, "mechanics")
