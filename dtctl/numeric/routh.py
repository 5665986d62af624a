"""The Routh–Hurwitz stability test of continuous-time polynomials.

Coefficients are given highest degree first, as in :mod:`dtctl.numeric.jury`::

    coeffs = [a_N, a_{N-1}, ..., a_0],   P(s) = a_N s^N + ... + a_0

All roots of ``P`` have strictly negative real part ("Hurwitz") if and only
if, for ``a_N > 0``, every entry of the first column of the Routh array is
strictly positive.

The Routh array has N+1 rows.  Row 0 is ``a_N, a_{N-2}, ...``, row 1 is
``a_{N-1}, a_{N-3}, ...``, and for ``i >= 2``::

    r[i][j] = (r[i-1][0] r[i-2][j+1] - r[i-2][0] r[i-1][j+1]) / r[i-1][0]

(missing entries count as 0).  Row ``i`` has ``(N - i) // 2 + 1`` entries.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import sympy

from dtctl.numeric.jury import rationalize_floats
from dtctl.numeric.polynomial import (
    is_exact_zero,
    numeric_descending,
    strip_leading_zeros,
)

__all__ = ["hurwitz_conditions", "hurwitz_stable", "routh_array"]


def _entry(row: list, index: int, zero):
    """Return ``row[index]``, or ``zero`` past the end of the row."""
    return row[index] if index < len(row) else zero


def _row_length(degree: int, index: int) -> int:
    """Number of entries of Routh row ``index`` for a degree-``degree`` polynomial."""
    return (degree - index) // 2 + 1


def _build_rows(descending: list, divide, zero) -> list[list]:
    """Build the Routh rows, stopping after a first-column entry equal to zero.

    Parameters
    ----------
    descending : list, length N+1
        Coefficients, highest degree first (floats or sympy expressions).
    divide : callable
        ``divide(numerator, denominator)`` (float division, or symbolic
        division followed by ``sympy.cancel``).
    zero
        The zero of the arithmetic (``0.0`` or ``sympy.S.Zero``).

    Returns
    -------
    list of list
        N+1 rows, or fewer when a first-column entry is exactly zero (that row
        is the last one returned).
    """
    degree = len(descending) - 1
    rows = [list(descending[0::2])]
    if degree >= 1:
        rows.append(list(descending[1::2]))
    for index in range(2, degree + 1):
        above, pivot_row = rows[-2], rows[-1]
        pivot = pivot_row[0]
        if is_exact_zero(pivot):
            return rows
        rows.append([
            divide(pivot * _entry(above, j + 1, zero) - above[0] * _entry(pivot_row, j + 1, zero), pivot)
            for j in range(_row_length(degree, index))
        ])
    return rows


def _symbolic_divide(numerator, denominator) -> sympy.Expr:
    """Symbolic ``numerator / denominator`` passed through ``sympy.cancel``."""
    return sympy.cancel(numerator / denominator)


def routh_array(coeffs: Sequence) -> list[list]:
    """Return the Routh array of ``P``.

    When a first-column entry is exactly zero (for numeric input, or a
    symbolic entry that cancels to 0), the construction stops there: the
    polynomial is then not strictly Hurwitz (it has a root with
    non-negative real part), and the array ends with the row whose first
    entry is 0.  Symbolic divisions are done exactly and passed through
    ``sympy.cancel``.  Float input is converted to ``sympy.Float`` (rounding
    may turn an exact zero into a tiny number).  When the coefficients contain
    symbols, Floats are replaced by exact rationals first
    (:func:`dtctl.numeric.jury.rationalize_floats`), because ``sympy.cancel``
    over floating-point domains is inaccurate.

    Parameters
    ----------
    coeffs : sequence, length N+1
        Coefficients ``[a_N, ..., a_0]``, highest degree first; numbers or
        sympy expressions.  Exactly-zero leading coefficients are dropped.

    Returns
    -------
    list of list of sympy.Expr
        Up to N+1 rows; row ``i`` has ``(N - i) // 2 + 1`` entries.

    Raises
    ------
    ValueError
        If the polynomial is empty or identically zero.
    """
    descending = [sympy.sympify(value, strict=True) for value in strip_leading_zeros(coeffs, "Routh array")]
    if any(value.free_symbols for value in descending):
        descending = [rationalize_floats(value) for value in descending]
    return _build_rows(descending, _symbolic_divide, sympy.S.Zero)


def hurwitz_conditions(coeffs: Sequence) -> list[sympy.Expr]:
    """Return the Routh–Hurwitz conditions: expressions that must all be > 0.

    The conditions are the first-column entries of the Routh array.  They are
    necessary and sufficient under the assumption ``a_N > 0``: if ``a_N`` is a
    negative number the coefficients are negated first (same roots); if
    ``a_N`` is a positive number it is omitted (trivially true); otherwise
    (symbolic ``a_N``) it is kept as the first condition.  If the array stops
    early on an exactly-zero first-column entry, that 0 is the last condition
    (so the conditions fail).  A nonzero constant (``N = 0``) has no roots:
    the list is empty.

    Parameters
    ----------
    coeffs : sequence, length N+1
        Coefficients ``[a_N, ..., a_0]``, highest degree first.

    Returns
    -------
    list of sympy.Expr
        For ``s^3 + a s^2 + b s + c``: ``[a, (a*b - c)/a, c]``.

    Raises
    ------
    ValueError
        If the polynomial is empty or identically zero.
    """
    descending = [sympy.sympify(value, strict=True) for value in strip_leading_zeros(coeffs, "Routh array")]
    leading = descending[0]
    if leading.is_number and leading.is_negative:
        descending = [-value for value in descending]
    if len(descending) == 1:
        return []
    column = [row[0] for row in routh_array(descending)]
    if column[0].is_number and column[0].is_positive:
        column = column[1:]
    return column


def hurwitz_stable(coeffs: Sequence[float], margin: float = 0.0) -> bool:
    """Numeric Routh–Hurwitz verdict: do all roots have negative real part?

    The coefficients are sign-normalized first (multiplied by -1 if
    ``a_N < 0``).  The array is computed in floating point; the verdict is
    False as soon as a first-column entry is exactly zero, otherwise True when
    every first-column entry after ``a_N`` is ``> margin``.

    Parameters
    ----------
    coeffs : sequence of float, length N+1
        Coefficients ``[a_N, ..., a_0]``, highest degree first.  Exactly-zero
        leading coefficients are dropped.
    margin : float, optional
        Threshold each first-column entry must exceed (default 0.0).

    Returns
    -------
    bool
        The verdict; True for a nonzero constant (no roots).

    Raises
    ------
    ValueError
        If the polynomial is empty or identically zero, or a coefficient is
        not finite.
    """
    descending = numeric_descending(coeffs, "Routh array")
    degree = descending.size - 1
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        rows = _build_rows([float(v) for v in descending], lambda num, den: num / den, 0.0)
    column = [row[0] for row in rows[1:]]
    if len(rows) < degree + 1 or any(value == 0 for value in column):
        return False
    return all(value > margin for value in column)
