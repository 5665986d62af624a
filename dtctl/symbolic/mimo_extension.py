"""Dynamic extension of a MIMO model whose decoupling matrix is singular at the equilibrium (issue 17).

When D(x_e) is singular no static law u = D^-1 (v - A) exists.  The
classical remedy (dynamic extension, e.g. Descusse and Moog) delays some
inputs: u_j(k) becomes a new state z_j, driven by the new input,
z_j(k+1) = u_j(k).  The outputs that u_j reached first are pushed one step
further, where the other inputs may have appeared; the extended model is a
plain discrete map of dimension n + (number of delays).

dtctl tries every sequence of up to ``MAX_DELAYS`` single-input delays, in
order (u_1 first, shortest sequences first), and keeps the first whose
decoupling matrix is nonsingular at the equilibrium; it says which inputs it
delayed.  When none works, the case is refused.
"""

from __future__ import annotations

import dataclasses
import itertools

import sympy

from dtctl.errors import AnalysisError
from dtctl.symbolic.mimo import decoupling, vector_relative_degree
from dtctl.symbolic.mimo_model import MimoModel
from dtctl.tolerances import Tolerances

MAX_DELAYS = 2
"""Longest sequence of input delays tried."""


def delay_input(model: MimoModel, j: int, tag: int) -> MimoModel:
    """The model with input j delayed by one sample: new state z, z(k+1) = u_j, u_j -> z in the map.

    Parameters
    ----------
    model : MimoModel
    j : int
        Index of the input.
    tag : int
        Number used in the new state's name ``z<tag>_<input>``.

    Returns
    -------
    MimoModel
        A discrete map (no continuous right-hand side, no mechanics).
    """
    u = model.inputs[j]
    z = sympy.Symbol(f"z{tag}_{u.name}", real=True)
    f = sympy.Matrix([*model.f.xreplace({u: z}), u])
    return dataclasses.replace(
        model,
        states=(*model.states, z),
        f=f,
        equilibrium=(*model.equilibrium, 0.0),
        internal=None,
        continuous_rhs=None,
        period=model.period,
        discretization=None,
        mechanics=None,
    )


@dataclasses.dataclass(frozen=True)
class Extension:
    """The outcome of :func:`dynamic_extension`.

    Attributes
    ----------
    model : MimoModel
        The extended model.
    delayed : tuple of str
        The inputs delayed, in order.
    message : str
        What was done, in words.
    """

    model: MimoModel
    delayed: tuple
    message: str


def dynamic_extension(model: MimoModel, tolerances: Tolerances, rank: int) -> Extension:
    """Find input delays that make the decoupling matrix nonsingular at the equilibrium.

    Parameters
    ----------
    model : MimoModel
        Its decoupling matrix has rank ``rank`` < m at the equilibrium.
    tolerances : Tolerances
    rank : int

    Returns
    -------
    Extension

    Raises
    ------
    AnalysisError
        When no sequence of up to ``MAX_DELAYS`` delays helps (the case is refused).
    """
    m = model.m
    for length in range(1, MAX_DELAYS + 1):
        for sequence in itertools.product(range(m), repeat=length):
            extended = model
            for tag, j in enumerate(sequence, start=1):
                extended = delay_input(extended, j, tag)
            try:
                degree = vector_relative_degree(extended, tolerances)
            except AnalysisError:
                continue
            if not degree.defined or degree.total > extended.n:
                continue
            if decoupling(extended, degree, tolerances).nonsingular:
                names = tuple(model.inputs[j].name for j in sequence)
                message = (
                    f"the decoupling matrix is singular at the equilibrium (rank {rank} < m = {m}): "
                    f"dynamic extension applied, input(s) {', '.join(names)} delayed by one sample each "
                    f"(new states {', '.join(s.name for s in extended.states[model.n:])}); "
                    f"the extended model has n = {extended.n} and relative degrees {list(degree.degrees)}"
                )
                return Extension(extended, names, message)
    raise AnalysisError(
        f"the decoupling matrix D(x) = dy_i(k+g_i)/du_j is singular at the equilibrium (rank {rank} < m = {m}): "
        "no static decoupling law u = D^-1 (v - A) exists there, and no dynamic extension of up to "
        f"{MAX_DELAYS} input delays makes it nonsingular (the outputs may not be independent); "
        "choose other outputs or another equilibrium"
    )
