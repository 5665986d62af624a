"""The symbolic model of a case: sympy objects built once from the case file."""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy


@dataclass(frozen=True)
class MechanicsModel:
    """A mechanical plant M(x) qdd + F(x) = G u (thesis eqs 4.1-4.3, 4.33).

    Attributes
    ----------
    positions, velocities : tuple of sympy.Symbol, length m
        The generalized coordinates q and their derivatives, in the same order.
    mass : sympy.Matrix, shape (m, m)
        The inertia matrix M(x).
    forces : sympy.Matrix, shape (m, 1)
        F(x): everything except the input (Coriolis, friction, damping, stiffness).
    input_map : sympy.Matrix, shape (m, 1)
        G, the input direction.
    """

    positions: tuple
    velocities: tuple
    mass: sympy.Matrix
    forces: sympy.Matrix
    input_map: sympy.Matrix


@dataclass(frozen=True)
class SymbolicModel:
    """A plant in discrete time, as sympy objects.

    Attributes
    ----------
    name : str
        The case name.
    states : tuple of sympy.Symbol, length n
    input : sympy.Symbol
    parameters : tuple of sympy.Symbol
        Physical parameters (``unknown`` ones are in ``unknown`` too).
    unknown : tuple of sympy.Symbol
        The parameters to estimate, in case-file order (the order of theta).
    constants : tuple of sympy.Symbol
    design : tuple of sympy.Symbol
        Designer's symbols (e.g. T, beta1), with defaults in ``values``.
    values : dict
        Symbol -> float: parameter values, constants, design defaults.
    bounds : dict
        Symbol -> (lower, upper) for the parameters that have bounds.
    f : sympy.Matrix, shape (n, 1)
        The discrete map x(k+1) = f(x(k), u(k)).
    h : sympy.Expr
        The controlled output y = h(x).
    outputs : dict
        Name -> sympy.Expr of the extra named signals.
    internal : tuple of sympy.Expr or None
        The case's eta coordinates, or None to construct them.
    equilibrium : tuple of float, length n
        The equilibrium state.
    continuous_rhs : sympy.Matrix or None, shape (n, 1)
        dx/dt = F(x, u) for a continuous case (for the ZOH plant), else None.
    period : sympy.Expr or None
        The sampling period of a continuous case (a number or a design symbol).
    discretization : str or None
        ``"euler"`` or ``"taylor2"`` for a continuous case.
    mechanics : MechanicsModel or None
        The mechanical form, when the case gives one.
    equilibrium_input : float
        The input at rest u_eq (``equilibrium: {u: ...}``; default 0).
    """

    name: str
    states: tuple
    input: sympy.Symbol
    parameters: tuple
    unknown: tuple
    constants: tuple
    design: tuple
    values: dict
    bounds: dict
    f: sympy.Matrix
    h: sympy.Expr
    outputs: dict = field(default_factory=dict)
    internal: tuple | None = None
    equilibrium: tuple = ()
    continuous_rhs: sympy.Matrix | None = None
    period: sympy.Expr | None = None
    discretization: str | None = None
    mechanics: MechanicsModel | None = None
    equilibrium_input: float = 0.0

    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.states)

    def symbol(self, name: str) -> sympy.Symbol:
        """The declared symbol called ``name`` (state, input, parameter, constant or design)."""
        for sym in (*self.states, self.input, *self.parameters, *self.constants, *self.design):
            if sym.name == name:
                return sym
        raise KeyError(name)

    def numeric_values(self, keep=()) -> dict:
        """Symbol -> float for every valued symbol except those in ``keep``."""
        keep = set(keep)
        return {sym: value for sym, value in self.values.items() if sym not in keep}

    def equilibrium_point(self) -> dict:
        """Symbol -> equilibrium value for the states and the input (u_eq, default 0)."""
        point = dict(zip(self.states, self.equilibrium))
        point[self.input] = float(self.equilibrium_input)
        return point


def euler_map(states, rhs, period) -> sympy.Matrix:
    """Forward-difference discretization x(k+1) = x + T F(x, u) (thesis eq 4.5, Sigma1).

    Parameters
    ----------
    states : sequence of sympy.Symbol, length n
    rhs : sympy.Matrix, shape (n, 1)
        The time derivatives.
    period : sympy.Expr
        The sampling period T.

    Returns
    -------
    sympy.Matrix, shape (n, 1)
    """
    return sympy.Matrix([x + period * dx for x, dx in zip(states, rhs)])


def taylor2_map(states, rhs, period) -> sympy.Matrix:
    """The discretization of thesis eq 4.8 (Sigma2).

    A state whose derivative is exactly another state (a position q with
    dq/dt = v) is advanced by the Taylor series truncated after the second
    term, q + T v + T^2/2 dv/dt; every other state by forward difference.
    For a mechanical plant this is eq 4.8: X1 + T X2 + T^2/2 L, X2 + T L.

    Parameters
    ----------
    states : sequence of sympy.Symbol, length n
    rhs : sympy.Matrix, shape (n, 1)
    period : sympy.Expr

    Returns
    -------
    sympy.Matrix, shape (n, 1)
    """
    index = {x: i for i, x in enumerate(states)}
    rows = []
    for x, dx in zip(states, rhs):
        if dx in index:
            rows.append(x + period * dx + period**2 / 2 * rhs[index[dx]])
        else:
            rows.append(x + period * dx)
    return sympy.Matrix(rows)


def discretized_map(method: str, states, rhs, period) -> sympy.Matrix:
    """The discrete map of ``method`` for dx/dt = ``rhs``.

    Parameters
    ----------
    method : {"euler", "taylor2"}
    states : sequence of sympy.Symbol, length n
    rhs : sympy.Matrix, shape (n, 1)
    period : sympy.Expr

    Returns
    -------
    sympy.Matrix, shape (n, 1)
    """
    return {"euler": euler_map, "taylor2": taylor2_map}[method](states, rhs, period)


def mechanics_rhs(states, mechanics: MechanicsModel, input_symbol) -> sympy.Matrix:
    """Time derivatives of a mechanical plant (thesis eq 4.2).

    dq/dt = v and dv/dt = M^-1 (G u - F), ordered as ``states``.

    Parameters
    ----------
    states : sequence of sympy.Symbol, length n = 2m
    mechanics : MechanicsModel
    input_symbol : sympy.Symbol

    Returns
    -------
    sympy.Matrix, shape (n, 1)
    """
    mass = mechanics.mass
    if mass.shape[0] <= 3:
        accelerations = mass.adjugate() * (mechanics.input_map * input_symbol - mechanics.forces) / mass.det()
    else:
        accelerations = mass.LUsolve(mechanics.input_map * input_symbol - mechanics.forces)
    derivative = {}
    for q, v, a in zip(mechanics.positions, mechanics.velocities, accelerations):
        derivative[q] = v
        derivative[v] = a
    return sympy.Matrix([derivative[x] for x in states])
