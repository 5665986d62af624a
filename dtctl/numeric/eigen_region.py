"""Stability intervals from the eigenvalues of the numeric zero-dynamics Jacobian.

The symbolic path (:func:`dtctl.analysis.analyze` with ``free=...``) builds the
characteristic polynomial of the zero-dynamics Jacobian ``E`` and its Jury
conditions in the free design symbols, then scans and refines the interval
where they all hold over the parameters' bounds box.  For an ``E`` of order
``d`` the Jury conditions are determinants of Schur-Cohn matrices whose
coefficients are rational functions of the free symbols: their size grows
combinatorially with ``d`` (for the order-4 zero dynamics of the two-mode
flexible link: 81 s with one free symbol, more than 25 minutes with two).

This module answers the same question numerically: the margin of a value
``s`` of a free symbol is ``1 - max rho(E(s, p))`` over the same box points
``p`` (``rho`` the spectral radius, from ``numpy.linalg.eigvals`` on the
lambdified ``E``).  Every Jury condition is ``> 0`` exactly when every root of
``det(zI - E)`` lies inside the unit circle, i.e. when ``rho < 1``, so the two
margins have the same sign everywhere and the same zeros; the scan and its
refinement (:func:`dtctl.numeric.region.stability_interval`, brentq on the
margin) are shared, so both paths return the same interval up to the
refinement tolerance (tested to 1e-9 on the cases where both run).

Size criterion (:func:`needs_numeric_path`): the symbolic Jury conditions
are built only for zero dynamics of order ``<= SYMBOLIC_MAX_ORDER`` (3); above,
the numeric path is used and the analysis reports no Jury conditions, only
the intervals and the method.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy

from dtctl.numeric.region import Interval, box_points, stability_interval

__all__ = [
    "SYMBOLIC_MAX_ORDER",
    "EigenvalueMargin",
    "eigenvalue_margin",
    "eigenvalue_regions",
    "eigenvalue_stable_map",
    "needs_numeric_path",
]

SYMBOLIC_MAX_ORDER = 3  # largest zero-dynamics order whose Jury conditions are built symbolically


def needs_numeric_path(jacobian: sympy.Matrix) -> tuple[bool, str]:
    """Whether the Jury conditions of ``jacobian`` are too large to build symbolically.

    Parameters
    ----------
    jacobian : sympy.Matrix, shape (d, d)
        The zero-dynamics Jacobian ``E`` in the free symbols and parameters.

    Returns
    -------
    (bool, str)
        True when ``d > SYMBOLIC_MAX_ORDER``, and the reason in words.
    """
    order = int(jacobian.shape[0])
    if order > SYMBOLIC_MAX_ORDER:
        return True, (
            f"zero dynamics of order {order} > {SYMBOLIC_MAX_ORDER}: Jury conditions not built symbolically; "
            "intervals from the eigenvalues of the numeric zero-dynamics Jacobian"
        )
    return False, f"zero dynamics of order {order} <= {SYMBOLIC_MAX_ORDER}: symbolic Jury conditions"


@dataclass(frozen=True)
class EigenvalueMargin:
    """``1 - spectral radius`` of ``E`` as a numpy function of the free symbols.

    Attributes
    ----------
    symbols : tuple of sympy.Symbol
        The free symbols, in the order of the arguments of :meth:`margin`.
    boxed : tuple of sympy.Symbol
        The bounded parameters, ranging over ``box``.
    box : ndarray, shape (P, q)
        Points of the bounded parameters' box (corners included).
    order : int
        Order ``d`` of ``E``.
    """

    symbols: tuple
    boxed: tuple
    box: np.ndarray
    order: int
    _function: object

    def matrices(self, *values: np.ndarray) -> np.ndarray:
        """``E`` at every combination of the (broadcast) free values and box points.

        Parameters
        ----------
        *values : ndarray
            One array per free symbol, broadcastable to a common shape ``S``.

        Returns
        -------
        ndarray, shape S + (P, d, d)
        """
        arrays = np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in values])
        shape = arrays[0].shape
        columns = [self.box[:, j] for j in range(self.box.shape[1])]
        grid = [a[..., None] for a in arrays]
        with np.errstate(all="ignore"):
            rows = self._function(*grid, *columns)
        full = shape + (self.box.shape[0],)
        stacked = np.empty(full + (self.order, self.order))
        for i, row in enumerate(rows):
            for j, entry in enumerate(row):
                stacked[..., i, j] = np.broadcast_to(np.asarray(entry, dtype=float), full)
        return stacked

    def margin(self, *values: np.ndarray) -> np.ndarray:
        """Worst ``1 - rho(E)`` over the box at each value (``-inf`` where not finite).

        Parameters
        ----------
        *values : ndarray
            One array per free symbol, broadcastable to a common shape ``S``.

        Returns
        -------
        ndarray, shape S
        """
        stacked = self.matrices(*values)
        finite = np.all(np.isfinite(stacked), axis=(-2, -1))
        safe = np.where(finite[..., None, None], stacked, 0.0)
        radius = np.max(np.abs(np.linalg.eigvals(safe)), axis=-1)
        margin = np.where(finite, 1.0 - radius, -np.inf)
        return np.min(margin, axis=-1)


def eigenvalue_margin(model, jacobian: sympy.Matrix, symbols: Sequence, fixed_design: Mapping, per_axis: int) -> EigenvalueMargin:
    """Compile ``E`` as a numpy function of ``symbols`` and the bounded parameters.

    Unbounded parameters, constants and ``fixed_design`` are substituted by
    their values (as :func:`dtctl.analysis` does for the Jury conditions).

    Parameters
    ----------
    model : SymbolicModel
    jacobian : sympy.Matrix, shape (d, d)
    symbols : sequence of sympy.Symbol
        The free symbols, first arguments.
    fixed_design : mapping
        Symbol -> value for the free symbols held at their defaults.
    per_axis : int
        Grid points per bounded parameter.

    Returns
    -------
    EigenvalueMargin
    """
    boxed = tuple(p for p in model.parameters if p in model.bounds)
    fixed = {p: model.values[p] for p in model.parameters if p not in model.bounds}
    fixed.update({s: model.values[s] for s in model.design if s not in symbols})
    fixed.update({c: model.values[c] for c in model.constants})
    fixed.update(fixed_design)
    substitution = {k: sympy.Float(v, 17) for k, v in fixed.items()}
    matrix = sympy.Matrix(jacobian).xreplace(substitution)
    rows = [list(matrix.row(i)) for i in range(matrix.shape[0])]
    function = sympy.lambdify((*symbols, *boxed), rows, modules="numpy", cse=True)  # safe: sympy objects
    box = box_points([model.bounds[p] for p in boxed], per_axis=per_axis)
    return EigenvalueMargin(tuple(symbols), boxed, box, int(matrix.shape[0]), function)


def eigenvalue_regions(model, jacobian: sympy.Matrix, free: Sequence, per_axis: int) -> dict[str, Interval]:
    """Stability interval of each free symbol, the others at their defaults, robust over the box.

    Parameters
    ----------
    model : SymbolicModel
    jacobian : sympy.Matrix, shape (d, d)
    free : sequence of sympy.Symbol
    per_axis : int
        Grid points per bounded parameter (the symbolic path's ``BOX_POINTS_PER_AXIS``).

    Returns
    -------
    dict
        Symbol name -> :class:`~dtctl.numeric.region.Interval`.
    """
    regions = {}
    for symbol in free:
        others = {s: model.values[s] for s in free if s != symbol}
        compiled = eigenvalue_margin(model, jacobian, (symbol,), others, per_axis)
        regions[symbol.name] = stability_interval(compiled.margin, model.values[symbol])
    return regions


def eigenvalue_stable_map(model, jacobian: sympy.Matrix, free: Sequence, x_symbol, x_grid, y_symbol, y_grid, per_axis: int) -> np.ndarray:
    """Where ``rho(E) < 1`` on a grid of two free symbols, robust over the box.

    Parameters
    ----------
    model : SymbolicModel
    jacobian : sympy.Matrix
    free : sequence of sympy.Symbol
        All free symbols (those other than the two axes sit at their defaults).
    x_symbol, y_symbol : sympy.Symbol
    x_grid : ndarray, shape (X,)
    y_grid : ndarray, shape (Y,)
    per_axis : int

    Returns
    -------
    ndarray of bool, shape (Y, X)
    """
    others = {s: model.values[s] for s in free if s not in (x_symbol, y_symbol)}
    compiled = eigenvalue_margin(model, jacobian, (x_symbol, y_symbol), others, per_axis)
    X, Y = np.meshgrid(np.asarray(x_grid, dtype=float), np.asarray(y_grid, dtype=float))
    return compiled.margin(X, Y) > 0
