"""Internal coordinates eta: given by the case, or constructed (thesis section 3.3, Appendix A, eq 4.13).

Construction
------------
Appendix A asks for n - g functions eta(x) whose own relative degree is at
least 2, i.e. eta(x(k+1)) does not depend on u(k).  dtctl looks for them
among *linear* functions c(theta)' x with coefficients that may depend on
the parameters but not on the state:

1. the input direction G(x, u) = dF/du is sampled at a few exact rational
   state (and input) points, keeping the parameters symbolic;
2. the vectors c with c' G = 0 at every sample (sympy ``nullspace``) are the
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

from dtctl.symbolic.model import SymbolicModel
from dtctl.symbolic.probe import is_identically_zero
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


def eta_input_free(eta, model: SymbolicModel, tolerances: Tolerances) -> bool:
    """Whether every eta(x(k+1)) is independent of u(k).

    Parameters
    ----------
    eta : sequence of sympy.Expr
    model : SymbolicModel
    tolerances : Tolerances

    Returns
    -------
    bool
    """
    substitution = dict(zip(model.states, model.f))
    center = probe_center(model)
    return all(
        is_identically_zero(sympy.diff(e.xreplace(substitution), model.input), center, tolerances) for e in eta
    )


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
    if model.internal is not None:
        eta = tuple(model.internal)
        return InternalCoordinates(
            eta=eta,
            constructed=False,
            input_free=eta_input_free(eta, model, tolerances),
            rank=jacobian_rank((*xi, *eta), model, tolerances),
        )
    needed = model.n - len(xi)
    chosen: list = []
    rank = jacobian_rank(xi, model, tolerances)
    for candidate in _candidates(model, tolerances):
        if len(chosen) == needed:
            break
        trial = jacobian_rank((*xi, *chosen, candidate), model, tolerances)
        if trial > rank:
            chosen.append(candidate)
            rank = trial
    for x in model.states:  # fallback: plain states, even if their dynamics see u
        if len(chosen) == needed:
            break
        trial = jacobian_rank((*xi, *chosen, x), model, tolerances)
        if trial > rank:
            chosen.append(x)
            rank = trial
    eta = tuple(chosen)
    return InternalCoordinates(
        eta=eta, constructed=True, input_free=eta_input_free(eta, model, tolerances), rank=rank
    )


def _candidates(model: SymbolicModel, tolerances: Tolerances) -> list:
    """Linear functions c' x annihilating the input direction, unit vectors first."""
    direction = sympy.diff(model.f, model.input)
    samples = []
    variables = (*model.states, model.input)
    for offset in range(len(_SAMPLE_POINTS)):
        point = {}
        for i, var in enumerate(variables):
            num, den = _SAMPLE_POINTS[(i + offset) % len(_SAMPLE_POINTS)]
            point[var] = sympy.Rational(num * (i + 1), den)
        samples.append(direction.xreplace(point))
    stacked = sympy.Matrix.hstack(*samples)
    basis = stacked.T.nullspace()
    center = probe_center(model)
    states = sympy.Matrix(model.states)
    units, others = [], []
    for vector in basis:
        vector = vector.applyfunc(sympy.cancel)
        nonzero = [i for i, c in enumerate(vector) if c != 0]
        pivot = vector[nonzero[-1]]
        vector = (vector / pivot).applyfunc(sympy.cancel)
        if not is_identically_zero((vector.T * direction)[0], center, tolerances):
            continue
        expr = sympy.expand((vector.T * states)[0])
        (units if len(nonzero) == 1 else others).append(expr)
    # Unit vectors that sympy's basis mixed with others: plain states whose rows of dF/du vanish.
    for i, x in enumerate(model.states):
        if x not in units and is_identically_zero(direction[i], center, tolerances):
            units.append(x)
    # last states first: the states farthest from the input come last in the usual
    # orderings (q before the modes); this reproduces the thesis's choices (eq 3.35, eq 4.13)
    ordered = [x for x in reversed(model.states) if x in units] + others
    return ordered
