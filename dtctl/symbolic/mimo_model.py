"""The symbolic model of a case with several inputs and outputs (issue 17; docs/mimo.md)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy

from dtctl.symbolic.model import MechanicsModel, SymbolicModel


@dataclass(frozen=True)
class MimoModel(SymbolicModel):
    """A :class:`SymbolicModel` with m inputs and m controlled outputs.

    The inherited ``input`` and ``h`` are the first input and output, so that
    code written for one input still finds a symbol and an expression there;
    every MIMO computation reads ``inputs`` and ``controlled``.

    Attributes
    ----------
    inputs : tuple of sympy.Symbol, length m
        u_1, ..., u_m in case-file order.
    controlled : tuple of sympy.Expr, length m
        y_1 = h_1(x), ..., y_m = h_m(x).
    """

    inputs: tuple = ()
    controlled: tuple = ()

    @property
    def m(self) -> int:
        """Number of inputs (= number of controlled outputs)."""
        return len(self.inputs)

    def symbol(self, name: str) -> sympy.Symbol:
        """The declared symbol called ``name`` (state, input, parameter, constant or design)."""
        for sym in (*self.states, *self.inputs, *self.parameters, *self.constants, *self.design):
            if sym.name == name:
                return sym
        raise KeyError(name)

    def equilibrium_point(self) -> dict:
        """Symbol -> equilibrium value for the states and every input (0)."""
        point = dict(zip(self.states, self.equilibrium))
        point.update({u: 0.0 for u in self.inputs})
        return point

    def unforced(self) -> dict:
        """The substitution u_j -> 0 for every input."""
        return {u: sympy.Integer(0) for u in self.inputs}


def mimo_mechanics_rhs(states, mechanics: MechanicsModel, inputs) -> sympy.Matrix:
    """Time derivatives of M(x) qdd + F(x) = G u with G an (m_q x m) matrix (thesis eq 4.2 per joint).

    Parameters
    ----------
    states : sequence of sympy.Symbol, length n = 2 m_q
    mechanics : MechanicsModel
        ``input_map`` of shape (m_q, m).
    inputs : sequence of sympy.Symbol, length m

    Returns
    -------
    sympy.Matrix, shape (n, 1)
    """
    mass = mechanics.mass
    drive = mechanics.input_map * sympy.Matrix(list(inputs)) - mechanics.forces
    if mass.shape[0] <= 3:
        accelerations = mass.adjugate() * drive / mass.det()
    else:
        accelerations = mass.LUsolve(drive)
    derivative = {}
    for q, v, a in zip(mechanics.positions, mechanics.velocities, accelerations):
        derivative[q] = v
        derivative[v] = a
    return sympy.Matrix([derivative[x] for x in states])
