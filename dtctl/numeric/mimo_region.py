"""The zero dynamics of a mechanical MIMO case at its equilibrium, numerically per design point (issue 17; docs/mimo.md).

The symbolic route (:func:`dtctl.mimo_analysis.analyze_mimo`) builds the
zero-dynamics Jacobian in exact arithmetic: 32 s for the elbow-flexible arm,
unfinished for two flexible links.  This module evaluates it per design
point instead, from the mechanical linearization at the equilibrium
(q, v) = 0, u = 0 of M(q) qdd + F(q, v) = G u (where qdd = 0, so
d(M^-1)/dx does not enter):

    A_c = [[0, I], [-M_e^-1 F_q, -M_e^-1 F_v]],   B_c = [[0], [M_e^-1 G]],   C = dh/dx,

compiled once (``sympy.lambdify`` of M_e, F_q, F_v, G, C over the values),
then per point the Euler model Phi = I + T A_c, Gamma = T B_c, the vector
relative degree g_i (first s with C_i Phi^(s-1) Gamma != 0), the decoupling
matrix D = [C_i Phi^(g_i-1) Gamma], the linearized closed loop
Phi_cl = Phi - Gamma D^-1 [C_i Phi^g_i] and its restriction to the subspace
ker [C_i Phi^s, s < g_i] (where every xi = 0; invariant under Phi_cl), in an
orthonormal basis N (``scipy.linalg.null_space``): J = N' Phi_cl N, whose
eigenvalues are those of the symbolic route's eta-eta block.

Analytic frontier in T (Euler models): on that subspace C x = C A_c x = 0 and
Phi_cl x = (I + T A_zd) x with A_zd the same construction for the continuous
model (T drops out), so the discrete zero dynamics are the Euler
discretization of the continuous ones: z = 1 + T lambda, |z| < 1 exactly when
T < -2 Re(lambda) / |lambda|^2.  :func:`euler_frontier` gives
T* = min over lambda of that bound (0 when some Re(lambda) >= 0): the
zero dynamics are stable exactly for T < T*.  For the arm with modal damping
Dm and modal stiffness K_i the constrained modes obey
M_r e'' + Dm e' + K e = 0 (M_r = M_ee - M_e,theta B with B = diag(beta_i)),
so a single flexible link gives T* = Dm/K whatever beta (docs/mimo.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import sympy

from dtctl.symbolic import dag

__all__ = [
    "MapLinearization",
    "MechanicalLinearization",
    "euler_frontier",
    "invariant_zeros",
    "linearize_mechanics",
    "linearize_model",
    "robust_margin",
    "stability_frontiers",
    "zero_dynamics_radius",
    "zero_dynamics_sweep",
]

DEGREE_TOLERANCE = 1e-9
"""C_i Phi^(s-1) Gamma counts as zero below this times ||C_i|| ||Phi||^(s-1) ||Gamma|| (rounding of the products)."""

MAX_DEGREE = 8
"""Relative degrees searched up to this (a mechanical output has g_i = 2 on the Euler model)."""


class _NamedValues:
    """The values vector by name (``value_symbols``, ``defaults``): shared by the two linearizations."""

    def index(self, name: str) -> int:
        """Position of the value named ``name`` in the values vector."""
        return [s.name for s in self.value_symbols].index(name)

    def values_with(self, **changes) -> np.ndarray:
        """The defaults with some values replaced by name."""
        out = self.defaults.copy()
        for name, value in changes.items():
            out[self.index(name)] = float(value)
        return out


@dataclass(frozen=True)
class MechanicalLinearization(_NamedValues):
    """The compiled linearization of a mechanical MIMO case at its equilibrium.

    Attributes
    ----------
    n, m, nq : int
        States, inputs, positions.
    value_symbols : tuple of sympy.Symbol
        Order of the values vector of every function.
    defaults : ndarray, shape (V,)
        The case's values.
    functions : dict
        ``mass`` (nq, nq), ``force_q``, ``force_v`` (nq, nq), ``input_map`` (nq, m),
        ``output`` (m, n): each a function of the values vector.
    period_symbol : sympy.Symbol or None
        The design symbol of the sampling period (``T``).
    """

    n: int
    m: int
    nq: int
    value_symbols: tuple
    defaults: np.ndarray
    functions: dict
    period_symbol: object

    def continuous(self, values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_c, B_c, C) at the values (module docstring)."""
        v = np.asarray(values, dtype=float)
        M = np.asarray(self.functions["mass"](*v), dtype=float)
        Fq = np.asarray(self.functions["force_q"](*v), dtype=float)
        Fv = np.asarray(self.functions["force_v"](*v), dtype=float)
        G = np.asarray(self.functions["input_map"](*v), dtype=float)
        nq = self.nq
        A = np.zeros((self.n, self.n))
        A[:nq, nq:] = np.eye(nq)
        A[nq:, :nq] = -np.linalg.solve(M, Fq)
        A[nq:, nq:] = -np.linalg.solve(M, Fv)
        Bc = np.zeros((self.n, self.m))
        Bc[nq:] = np.linalg.solve(M, G)
        C = np.asarray(self.functions["output"](*v), dtype=float).reshape(self.m, self.n)
        return A, Bc, C

    def euler(self, values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gamma, C) of the Euler model at the values (T read from them)."""
        A, Bc, C = self.continuous(values)
        T = float(np.asarray(values, dtype=float)[self.value_symbols.index(self.period_symbol)])
        return np.eye(self.n) + T * A, T * Bc, C

    discrete = euler

    def step_matrix(self, values) -> np.ndarray:
        """Delta = Phi - I = T A_c, computed without forming I + T A_c (whose damping entries T a would lose
        log10(1/(T a)) digits to the rounding of 1 + T a)."""
        A, _, _ = self.continuous(values)
        return float(np.asarray(values, dtype=float)[self.value_symbols.index(self.period_symbol)]) * A


@dataclass(frozen=True)
class MapLinearization(_NamedValues):
    """The compiled Jacobians of a discrete map at its equilibrium (any MIMO model; no mechanics needed).

    Attributes
    ----------
    n, m : int
    value_symbols : tuple of sympy.Symbol
    defaults : ndarray, shape (V,)
    functions : dict
        ``phi`` (n, n), ``gamma`` (n, m), ``output`` (m, n) of the values vector.
    """

    n: int
    m: int
    value_symbols: tuple
    defaults: np.ndarray
    functions: dict

    def discrete(self, values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gamma, C) at the values."""
        v = np.asarray(values, dtype=float)
        return tuple(np.asarray(self.functions[name](*v), dtype=float) for name in ("phi", "gamma", "output"))

    def step_matrix(self, values) -> np.ndarray:
        """Delta = Phi - I (a plain map carries no better information)."""
        Phi, _, _ = self.discrete(values)
        return Phi - np.eye(self.n)


def linearize_model(model):
    """The linearization of a MIMO model at its equilibrium: the mechanical route for an Euler-discretized
    ``mechanics`` plant (no M^-1), the map's Jacobians otherwise.

    Parameters
    ----------
    model : MimoModel

    Returns
    -------
    MechanicalLinearization or MapLinearization
    """
    values = {s: float(model.values[s]) for s in (*model.parameters, *model.constants, *model.design)}
    mech = model.mechanics
    if mech is not None and model.discretization == "euler" and tuple(model.states) == tuple(mech.positions) + tuple(mech.velocities):
        period = model.period if isinstance(model.period, sympy.Symbol) else None
        if period is not None:
            return linearize_mechanics(model.states, mech, model.controlled, values, model.equilibrium, period)
    symbols = tuple(values)
    point = dict(zip(model.states, (sympy.Float(x) for x in model.equilibrium)))
    point.update(model.unforced())
    f = sympy.Matrix(model.f)
    parts = {
        "phi": f.jacobian(list(model.states)).xreplace(point),
        "gamma": f.jacobian(list(model.inputs)).xreplace(point),
        "output": sympy.Matrix(list(model.controlled)).jacobian(list(model.states)).xreplace(point),
    }
    return MapLinearization(
        n=model.n, m=model.m, value_symbols=symbols, defaults=np.array([values[s] for s in symbols]),
        functions={name: sympy.lambdify(symbols, matrix, modules="numpy") for name, matrix in parts.items()},
    )


def zero_dynamics_radius(lin, values) -> float:
    """Spectral radius of the zero dynamics at the values (0 without internal dynamics, inf if not finite).

    Parameters
    ----------
    lin : MechanicalLinearization or MapLinearization
    values : ndarray, shape (V,)
        In ``lin.value_symbols`` order.

    Returns
    -------
    float
    """
    J, _, _ = zero_dynamics_matrix(*lin.discrete(values), lin.step_matrix(values))
    if not J.size:
        return 0.0
    if not np.all(np.isfinite(J)):
        return float("inf")
    return float(np.max(np.abs(np.linalg.eigvals(J))))


def linearize_mechanics(states, mechanics, controlled, values: dict, equilibrium, period_symbol=None) -> MechanicalLinearization:
    """Compile the linearization at the equilibrium (symbolic derivatives of F and h once, no M^-1).

    Parameters
    ----------
    states : sequence of sympy.Symbol
        Positions then velocities, as ``mechanics`` lists them.
    mechanics : MechanicsModel
    controlled : sequence of sympy.Expr, length m
    values : dict
        Symbol -> value of every parameter, constant and design symbol.
    equilibrium : sequence of float
        The equilibrium state (its forces must vanish: F(x_e) = 0 at u = 0).
    period_symbol : sympy.Symbol, optional
        The sampling period's symbol (default: the value named ``T``).

    Returns
    -------
    MechanicalLinearization

    Raises
    ------
    ValueError
        When the states are not the positions followed by the velocities.
    """
    q, v = tuple(mechanics.positions), tuple(mechanics.velocities)
    if tuple(states) != q + v:
        raise ValueError("the linearization needs the states ordered as the positions, then the velocities")
    symbols = tuple(values)
    point = dict(zip(states, (sympy.Float(x) for x in equilibrium)))
    forces = list(mechanics.forces)
    memo: dict = {}  # the entries' free symbols, shared (dtctl.symbolic.dag: sympy's jacobian and xreplace, each node once)
    parts = {
        "mass": mechanics.mass.applyfunc(lambda e: dag.xreplace(e, point)),
        "force_q": dag.jacobian(forces, q, memo).applyfunc(lambda e: dag.xreplace(e, point)),
        "force_v": dag.jacobian(forces, v, memo).applyfunc(lambda e: dag.xreplace(e, point)),
        "input_map": mechanics.input_map.xreplace(point),
        "output": dag.jacobian(controlled, states, memo).xreplace(point),
    }
    functions = {name: sympy.lambdify(symbols, matrix, modules="numpy") for name, matrix in parts.items()}
    if period_symbol is None:
        period_symbol = next((s for s in symbols if s.name == "T"), None)
    return MechanicalLinearization(
        n=len(states), m=len(controlled), nq=len(q), value_symbols=symbols,
        defaults=np.array([float(values[s]) for s in symbols]), functions=functions, period_symbol=period_symbol,
    )


def vector_degrees(Phi, Gamma, C, delta=None) -> tuple[int, ...]:
    """g_i: the first s with C_i Phi^(s-1) Gamma != 0 (relative to the sizes of the factors).

    Decided on C_i Delta^(s-1) Gamma (Delta = Phi - I): the first nonzero of the
    two sequences is the same (binomial relation), and its size is measured
    against ||C_i|| ||Delta||^(s-1) ||Gamma||, which stays meaningful as T -> 0.

    Parameters
    ----------
    Phi : ndarray, shape (n, n)
    Gamma : ndarray, shape (n, m)
    C : ndarray, shape (m, n)
    delta : ndarray, shape (n, n), optional
        Phi - I computed accurately (default: the difference).

    Returns
    -------
    tuple of int

    Raises
    ------
    ValueError
        When an output has no relative degree up to :data:`MAX_DEGREE`.
    """
    delta = Phi - np.eye(Phi.shape[0]) if delta is None else delta
    degrees = []
    norm_delta, norm_gamma = np.linalg.norm(delta, 2), np.linalg.norm(Gamma, 2)
    for row in C:
        power = row.copy()
        for s in range(1, MAX_DEGREE + 1):
            scale = np.linalg.norm(row) * norm_delta ** (s - 1) * norm_gamma
            if np.linalg.norm(power @ Gamma) > DEGREE_TOLERANCE * scale:
                degrees.append(s)
                break
            power = power @ delta
        else:
            raise ValueError(f"an output has no relative degree up to {MAX_DEGREE} on the linearization")
    return tuple(degrees)


def zero_dynamics_matrix(Phi, Gamma, C, delta=None) -> tuple[np.ndarray, tuple[int, ...], np.ndarray]:
    """(J, degrees, D): the zero dynamics' Jacobian of the linearized decoupling loop (module docstring).

    Parameters
    ----------
    Phi : ndarray, shape (n, n)
    Gamma : ndarray, shape (n, m)
    C : ndarray, shape (m, n)
    delta : ndarray, shape (n, n), optional
        Phi - I computed accurately (``step_matrix`` of a linearization; default: the difference).

    Returns
    -------
    J : ndarray, shape (n - sum g, n - sum g)
        In an orthonormal basis of the subspace xi = 0.
    degrees : tuple of int
    D : ndarray, shape (m, m)
        The decoupling matrix of the linearization.
    """
    J, degrees, D, _ = zero_dynamics_with_basis(Phi, Gamma, C, delta)
    return J, degrees, D


def zero_dynamics_with_basis(Phi, Gamma, C, delta=None):
    """:func:`zero_dynamics_matrix` and its basis N (columns, orthonormal), computed with Delta = Phi - I.

    The rows C_i Delta^s (s < g_i, each scaled to norm 1) span the rows C_i Phi^s
    (triangular binomial relation), and on their null space C_i Phi^g_i x =
    C_i Delta^g_i x, so J = I + N'(Delta N - Gamma D^-1 C Delta^g N): every term
    is of the size of the step T, none is a difference of O(1/T) quantities,
    and the radius stays accurate as T -> 0 (where [C; C Phi] is nearly singular).

    Parameters
    ----------
    Phi, Gamma, C, delta
        As for :func:`zero_dynamics_matrix`.

    Returns
    -------
    J, degrees, D
        As :func:`zero_dynamics_matrix`.
    N : ndarray, shape (n, n - sum g)
        The orthonormal basis J is written in (x = N z on the subspace xi = 0).
    """
    n = Phi.shape[0]
    delta = Phi - np.eye(n) if delta is None else delta
    degrees = vector_degrees(Phi, Gamma, C, delta)
    xi_rows, ahead, D = [], [], []
    for row, g in zip(C, degrees):
        power = row.copy()
        for _ in range(g):
            size = np.linalg.norm(power)
            xi_rows.append(power / size if size > 0 else power)
            power = power @ delta
        ahead.append(power)
        D.append(row @ np.linalg.matrix_power(Phi, g - 1) @ Gamma)
    D = np.array(D)
    basis = scipy.linalg.null_space(np.array(xi_rows))
    step = basis.T @ (delta @ basis - Gamma @ np.linalg.solve(D, np.array(ahead) @ basis))
    return np.eye(basis.shape[1]) + step, degrees, D, basis


def continuous_zero_dynamics(A, Bc, C) -> np.ndarray:
    """A_zd of the continuous model (the same construction with time derivatives; T-free).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    Bc : ndarray, shape (n, m)
    C : ndarray, shape (m, n)

    Returns
    -------
    ndarray, shape (n - sum g, n - sum g)
    """
    J, _, _ = zero_dynamics_matrix(A, Bc, C)
    return J


def euler_frontier(lin: MechanicalLinearization, values) -> float:
    """T*: the zero dynamics of the Euler model are stable exactly for T < T* (module docstring; 0 if never, inf if always).

    Parameters
    ----------
    lin : MechanicalLinearization
    values : ndarray, shape (V,)
        T among them is not used.

    Returns
    -------
    float
    """
    A, Bc, C = lin.continuous(values)
    lam = np.linalg.eigvals(continuous_zero_dynamics(A, Bc, C))
    if lam.size == 0:
        return float("inf")
    if np.any(lam.real >= 0):
        return 0.0
    return float(np.min(-2.0 * lam.real / np.abs(lam) ** 2))


def invariant_zeros(Phi, Gamma, C) -> np.ndarray:
    """The finite invariant zeros of (Phi, Gamma, C): generalized eigenvalues of the Rosenbrock pencil (a second method).

    [[Phi, Gamma], [C, 0]] v = z [[I, 0], [0, 0]] v; the infinite eigenvalues
    (sum g_i + m of them for a square system with D nonsingular) are dropped.

    Parameters
    ----------
    Phi : ndarray, shape (n, n)
    Gamma : ndarray, shape (n, m)
    C : ndarray, shape (m, n)

    Returns
    -------
    ndarray of complex
    """
    n, m = Gamma.shape
    left = np.block([[Phi, Gamma], [C, np.zeros((m, m))]])
    right = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((m, n)), np.zeros((m, m))]])
    alpha, beta = scipy.linalg.eig(left, right, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > 1e-12 * np.abs(alpha).max()
    return alpha[finite] / beta[finite]


def zero_dynamics_sweep(lin: MechanicalLinearization, axes: dict, base=None) -> np.ndarray:
    """Spectral radius of the discrete zero dynamics on a grid of design points.

    Parameters
    ----------
    lin : MechanicalLinearization
    axes : dict
        Value name -> 1-D grid (e.g. ``{"beta1": ..., "beta2": ..., "T": ...}``).
    base : ndarray, shape (V,), optional
        The other values (default: the case's).

    Returns
    -------
    ndarray
        Shape ``tuple(len(grid) for grid in axes.values())``.
    """
    base = lin.defaults if base is None else np.asarray(base, dtype=float)
    names = list(axes)
    grids = [np.asarray(axes[name], dtype=float) for name in names]
    out = np.empty(tuple(len(g) for g in grids))
    index = [lin.index(name) for name in names]
    for position in np.ndindex(out.shape):
        values = base.copy()
        for axis, (i, grid) in enumerate(zip(index, grids)):
            values[i] = grid[position[axis]]
        out[position] = zero_dynamics_radius(lin, values)
    return out


def zero_dynamics_in_coordinates(lin, eta_jacobian: np.ndarray, values) -> np.ndarray:
    """The zero dynamics' Jacobian in the case's internal coordinates eta (the symbolic route's eta-eta block).

    On ker L (basis N) eta = E x = (E N) z, so the block is (E N) J (E N)^-1.

    Parameters
    ----------
    lin : MechanicalLinearization or MapLinearization
    eta_jacobian : ndarray, shape (n - sum g, n)
        d eta/dx at the equilibrium (E).
    values : ndarray, shape (V,)

    Returns
    -------
    ndarray, shape (n - sum g, n - sum g)
    """
    J, _, _, basis = zero_dynamics_with_basis(*lin.discrete(values), lin.step_matrix(values))
    EN = np.asarray(eta_jacobian, dtype=float) @ basis
    return EN @ J @ np.linalg.inv(EN)


def stability_regions(lin, free_names, bounded: dict, per_axis: int) -> dict:
    """Stability interval of each free design symbol (the others at their values), robust over the parameters' box.

    The numeric counterpart of :func:`dtctl.numeric.eigen_region.eigenvalue_regions`:
    the margin of a value s is 1 - max rho(J(s, p)) over the grid points p of
    the bounded parameters' box, refined by
    :func:`dtctl.numeric.region.stability_interval`.

    Parameters
    ----------
    lin : MechanicalLinearization or MapLinearization
    free_names : sequence of str
    bounded : dict
        Parameter name -> (lower, upper).
    per_axis : int
        Grid points per bounded parameter.

    Returns
    -------
    dict
        Name -> :class:`dtctl.numeric.region.Interval`.
    """
    from dtctl.numeric.region import stability_interval

    regions = {}
    for name in free_names:
        margin = robust_margin(lin, name, bounded, per_axis)
        regions[name] = stability_interval(margin, float(lin.defaults[lin.index(name)]))
    return regions


def robust_margin(lin, name: str, bounded: dict, per_axis: int):
    """``margin(s) = 1 - max rho(J)`` over the bounded parameters' box, the symbol ``name`` set to each s (the others at their values).

    Parameters
    ----------
    lin : MechanicalLinearization or MapLinearization
    name : str
    bounded : dict
        Parameter name -> (lower, upper).
    per_axis : int
        Grid points per bounded parameter (:func:`dtctl.numeric.region.box_points`).

    Returns
    -------
    callable
        ``margin(s: ndarray (S,)) -> ndarray (S,)``; -inf where the linearization has no
        relative degree or a singular D.
    """
    from dtctl.numeric.region import box_points

    names = list(bounded)
    box = box_points([bounded[n] for n in names], per_axis) if names else np.zeros((1, 0))
    columns = [lin.index(n) for n in names]
    at = lin.index(name)

    def margin(s):
        out = np.empty(len(s))
        for k, value in enumerate(np.asarray(s, dtype=float)):
            worst = 0.0
            for point in box:
                values = lin.defaults.copy()
                values[columns] = point
                values[at] = value
                with np.errstate(all="ignore"):
                    try:
                        worst = max(worst, zero_dynamics_radius(lin, values))
                    except (np.linalg.LinAlgError, ValueError):
                        worst = float("inf")
            out[k] = 1.0 - worst
        return out

    return margin


FRONTIER_TOLERANCE = 1e-13
"""Relative width (times max(|s|, 1e-3 x the scan scale)) at which the bisection of a frontier stops."""


def stability_frontiers(lin, name: str, bounded: dict, per_axis: int, *, decades: int = 6, points_per_decade: int = 40) -> list[dict]:
    """Every stable/unstable crossing of the zero dynamics along the design symbol ``name``, bisected.

    The scan is that of :func:`dtctl.numeric.region.stability_interval` (the
    default +- scale r, r on a log grid of ``decades`` decades each side, plus 0
    and the default; scale |default|); every pair of neighbouring scan points
    with different verdicts (``margin > 0``, robust over the box) is bisected
    on the verdict until it is :data:`FRONTIER_TOLERANCE` wide.  Unlike the
    interval, the frontiers are found whether or not the default is stable
    (the shipped flexible arms' T = 10 ms is not), and all of them, not only
    those around the default.  A scan point with a radius of exactly 1 is
    itself the crossing; so is a scan point without a linearization (T = 0,
    where Gamma = 0 and no relative degree exists) when the bisection ends
    within 1e-9 x scale of it (``undefined`` True): near it the radius is
    1 - O(T) and only rounding tips the verdict.  Crossings closer than the
    scan spacing can be missed.

    Parameters
    ----------
    lin : MechanicalLinearization or MapLinearization
    name : str
    bounded : dict
        Parameter name -> (lower, upper) (the verdict holds over the box).
    per_axis : int
    decades, points_per_decade : int

    Returns
    -------
    list of dict
        ``{"value", "lower", "upper", "stable_below", "bisection_steps", "undefined"}`` in
        increasing order; ``value`` is the middle of the final bracket [lower, upper].
    """
    margin = robust_margin(lin, name, bounded, per_axis)
    default = float(lin.defaults[lin.index(name)])
    scale = abs(default) if default != 0 else 1.0
    r = scale * np.logspace(-decades, decades, 2 * decades * points_per_decade + 1)
    scan = np.unique(np.concatenate([default - r, default + r, [0.0, default]]))
    margins = margin(scan)
    stable = margins > 0  # NaN and -inf count as unstable
    floor = 1e-3 * scale
    out = []
    for i in np.flatnonzero(stable[1:] != stable[:-1]):
        lower, upper, below = float(scan[i]), float(scan[i + 1]), bool(stable[i])
        marginal = [float(scan[j]) for j in (i, i + 1) if margins[j] == 0]
        if marginal:  # radius exactly 1 on a scan point: that point is the crossing
            out.append({"value": marginal[0], "lower": marginal[0], "upper": marginal[0], "stable_below": below, "bisection_steps": 0, "undefined": False})
            continue
        steps = 0
        while upper - lower > FRONTIER_TOLERANCE * max(abs(lower), abs(upper), floor) and steps < 200:
            middle = 0.5 * (lower + upper)
            if middle in (lower, upper):
                break
            if bool(margin(np.array([middle]))[0] > 0) == below:
                lower = middle
            else:
                upper = middle
            steps += 1
        value = 0.5 * (lower + upper)
        undefined = [float(scan[j]) for j in (i, i + 1) if not np.isfinite(margins[j]) and abs(value - scan[j]) <= 1e-9 * scale]
        if undefined:  # the verdict flips within rounding of a point without a linearization (T = 0: Gamma = 0)
            value = lower = upper = undefined[0]
        out.append({"value": value, "lower": lower, "upper": upper, "stable_below": below, "bisection_steps": steps, "undefined": bool(undefined)})
    return out

