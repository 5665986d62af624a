"""Vector relative degree and the decoupling matrix of a case with several inputs (issue 17).

For outputs y_1 .. y_m and inputs u_1 .. u_m the relative degree g_i of
output i is found by composition as in thesis Definition 2.1, output by
output: y_i(k+s) = h_i o f_o^(s-1) o F(x, u) does not depend on any input for
s < g_i and depends on some input at the equilibrium for s = g_i.  The
decoupling matrix is

    D(x)_ij = d y_i(k+g_i) / d u_j,

and, when every y_i(k+g_i) is affine in u, y(k+g) = A(x) + D(x) u.  A
nonsingular D at the equilibrium allows the static decoupling law
u = D(x)^-1 (v - A(x)); a singular one does not (see
:mod:`dtctl.symbolic.mimo_extension`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy

from dtctl.errors import AnalysisError
from dtctl.symbolic import dag
from dtctl.symbolic.mimo_model import MimoModel
from dtctl.symbolic.model import discretized_map
from dtctl.symbolic.normal_form import tidy
from dtctl.symbolic.probe import evaluate, is_identically_zero
from dtctl.symbolic.relative_degree import equilibrium_values, probe_center
from dtctl.tolerances import Tolerances


@dataclass(frozen=True)
class VectorRelativeDegree:
    """The relative degree of each output.

    Attributes
    ----------
    degrees : tuple of int or None, length m
        g_i, or None where output i's relative degree is not defined at the equilibrium.
    xi : tuple of tuple of sympy.Expr
        Per output: y_i(k), ..., y_i(k+g_i-1) as functions of the state.
    y_ahead : tuple of sympy.Expr or None
        Per output: y_i(k+g_i), the first value an input reaches.
    reason : str
        Why some degree is None (empty otherwise).
    """

    degrees: tuple
    xi: tuple
    y_ahead: tuple
    reason: str = ""

    @property
    def defined(self) -> bool:
        """Whether every g_i is defined."""
        return all(g is not None for g in self.degrees)

    @property
    def total(self) -> int:
        """sum g_i (the dimension of the output coordinates)."""
        return sum(self.degrees)

    @property
    def flat_xi(self) -> tuple:
        """All output coordinates, output by output."""
        return tuple(e for row in self.xi for e in row)


@dataclass(frozen=True)
class Decoupling:
    """y(k+g) = A(x) + D(x) u and D at the equilibrium.

    Attributes
    ----------
    matrix : sympy.Matrix, shape (m, m)
        D(x) = d y_i(k+g_i)/d u_j (at u = 0 when not affine).
    A : sympy.Matrix or None, shape (m, 1)
        y(k+g) at u = 0 when affine, else None.
    affine : bool
        Whether every y_i(k+g_i) is affine in u.
    at_equilibrium : ndarray, shape (m, m)
        D at the equilibrium, parameters and design symbols at their values.
    singular_values : ndarray, shape (m,)
    rank : int
        Numerical rank (singular values above ``tolerances.rank`` times the largest;
        relative, since D scales with T^g).
    condition : float
        sigma_max / sigma_min (inf when singular).
    """

    matrix: sympy.Matrix
    A: sympy.Matrix | None
    affine: bool
    at_equilibrium: np.ndarray
    singular_values: np.ndarray
    rank: int
    condition: float

    @property
    def nonsingular(self) -> bool:
        """Whether D has full rank at the equilibrium (static decoupling possible)."""
        return self.rank == self.matrix.rows


def mimo_compose(expr: sympy.Expr, model: MimoModel, unforced: bool) -> sympy.Expr:
    """``expr(x(k+1))`` with every input (``unforced``: with every input 0).

    The same placeholder expansion as :func:`dtctl.symbolic.relative_degree.compose`
    for a discretized continuous model and a polynomial ``expr``.

    Parameters
    ----------
    expr : sympy.Expr
    model : MimoModel
    unforced : bool

    Returns
    -------
    sympy.Expr
    """
    zero = model.unforced()
    rhs = model.continuous_rhs
    if rhs is not None and model.discretization is not None and expr.is_polynomial(*model.states):
        placeholders = [r if r in model.states else sympy.Dummy(f"rate_{x.name}") for x, r in zip(model.states, rhs)]
        template = discretized_map(model.discretization, model.states, sympy.Matrix(placeholders), model.period)
        composed = sympy.expand(expr.xreplace(dict(zip(model.states, template))))
        rates = rhs.xreplace(zero) if unforced else rhs
        return composed.xreplace({p: r for p, r in zip(placeholders, rates) if p not in model.states})
    f = model.f.xreplace(zero) if unforced else model.f
    return expr.xreplace(dict(zip(model.states, f)))


def vector_relative_degree(model: MimoModel, tolerances: Tolerances) -> VectorRelativeDegree:
    """The relative degree of every output by composition (Definition 2.1, per output).

    Parameters
    ----------
    model : MimoModel
    tolerances : Tolerances

    Returns
    -------
    VectorRelativeDegree

    Raises
    ------
    AnalysisError
        When an output depends on an input directly, or no input reaches it
        within n compositions.
    """
    center = probe_center(model)
    at_equilibrium = equilibrium_values(model)
    zero = model.unforced()
    memo: dict = {}  # free symbols per distinct node, shared by the compositions (dtctl.symbolic.dag)
    degrees, xis, aheads, reasons = [], [], [], []
    for i, h in enumerate(model.controlled):
        if h.free_symbols & set(model.inputs):
            raise AnalysisError(f"output {i + 1} depends on an input directly (y = h(x, u)): relative degree 0 is not supported")
        phi = h
        xi = []
        for step in range(1, model.n + 1):
            xi.append(phi)
            y_next = mimo_compose(phi, model, unforced=False)
            present = [u for u in model.inputs if u in dag.free_symbols(y_next, memo)]
            derivatives = [dag.diff(y_next, u, memo) for u in present]
            if all(is_identically_zero(d, center, tolerances) for d in derivatives):
                phi = dag.xreplace(y_next, zero)
                continue
            values = [evaluate(d, at_equilibrium) for d in derivatives]
            if not all(np.isfinite(v.real) for v in values):
                degrees.append(None)
                reasons.append(f"dy{i + 1}(k+{step})/du is not defined at the equilibrium")
            elif max(abs(v) for v in values) <= tolerances.zero:
                degrees.append(None)
                reasons.append(
                    f"y{i + 1}(k+{step}) depends on the inputs, but its derivatives in them vanish at the equilibrium: "
                    "the inputs reach output " + str(i + 1) + " only away from it"
                )
            else:
                degrees.append(step)
            xis.append(tuple(xi))
            aheads.append(y_next)
            break
        else:
            raise AnalysisError(
                f"no input appears in y{i + 1}(k+1), ..., y{i + 1}(k+{model.n}) (n = {model.n} compositions): "
                f"output {i + 1} is not reached by the inputs, so no relative degree exists"
            )
    return VectorRelativeDegree(tuple(degrees), tuple(xis), tuple(aheads), "; ".join(reasons))


def decoupling(model: MimoModel, degree: VectorRelativeDegree, tolerances: Tolerances) -> Decoupling:
    """The decoupling matrix D(x), y(k+g) = A(x) + D(x) u, and the rank of D at the equilibrium.

    Parameters
    ----------
    model : MimoModel
    degree : VectorRelativeDegree
        With every g_i defined.
    tolerances : Tolerances

    Returns
    -------
    Decoupling
    """
    zero = model.unforced()
    center = probe_center(model)
    memo: dict = {}
    rows, second_free = [], True
    for y in degree.y_ahead:
        row = []
        for j, u in enumerate(model.inputs):
            first = dag.diff(y, u, memo)
            if second_free:
                for w in model.inputs[j:]:
                    if not is_identically_zero(dag.diff(first, w, memo), center, tolerances):
                        second_free = False
                        break
            row.append(first)
        rows.append(row)
    affine = second_free
    matrix = sympy.Matrix([[tidy(dag.xreplace(entry, zero)) for entry in row] for row in rows])
    A = sympy.Matrix([tidy(dag.xreplace(y, zero)) for y in degree.y_ahead]) if affine else None
    point = equilibrium_values(model)
    numeric = np.array([[evaluate(entry, point).real for entry in row] for row in matrix.tolist()], dtype=float)
    if not np.all(np.isfinite(numeric)):
        raise AnalysisError("the decoupling matrix D(x) is not defined at the equilibrium")
    singular = np.linalg.svd(numeric, compute_uv=False)
    rank = int(np.sum(singular > tolerances.rank * singular[0])) if singular.size and singular[0] > 0 else 0
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0 and rank == len(singular) else float("inf")
    return Decoupling(matrix, A, affine, numeric, singular, rank, condition)
