"""The Jury stability test of discrete-time polynomials, numeric and symbolic.

A polynomial is given by its coefficients, highest degree first (the order
of :func:`numpy.poly`)::

    coeffs = [a_N, a_{N-1}, ..., a_1, a_0]
    P(z)   = a_N z^N + a_{N-1} z^{N-1} + ... + a_1 z + a_0

Entries may be numbers or sympy expressions.  All roots of ``P`` lie strictly
inside the unit circle ("Schur stable") if and only if, for ``a_N > 0``, every
expression returned by :func:`jury_conditions` is strictly positive.

The Jury table (classical construction, e.g. Kuo, *Digital Control Systems*)
starts with the row ``a_0, a_1, ..., a_N`` and its reverse; the next row is::

    b_k = a_0 a_k - a_N a_{N-k},        k = 0, ..., N-1

then ``c_k = b_0 b_k - b_{N-1} b_{N-1-k}``, and so on, each row one element
shorter than the previous, down to a row of three elements.
"""

from __future__ import annotations

import string
from collections.abc import Sequence

import numpy as np
import sympy

from dtctl.numeric.polynomial import numeric_descending, strip_leading_zeros

_CANCEL_MAX_OPS = 2000  # largest expanded rational condition that is put over one denominator

__all__ = [
    "characteristic_polynomial",
    "jury_condition_labels",
    "jury_conditions",
    "jury_labeled_conditions",
    "jury_stable",
    "jury_table",
    "rationalize_floats",
]


def _next_row(row: list) -> list:
    """One Jury-table step: ``new_k = r_0 r_k - r_n r_{n-k}``, ``k = 0..n-1``.

    Parameters
    ----------
    row : list, length n+1
        A (non-reversed) Jury-table row; numbers or sympy expressions.

    Returns
    -------
    list, length n
        The next row (same arithmetic type as the input entries).
    """
    n = len(row) - 1
    return [row[0] * row[k] - row[n] * row[n - k] for k in range(n)]


def _table_rows(ascending: list, finish) -> list[list]:
    """Build the non-reversed Jury rows from ascending coefficients.

    Parameters
    ----------
    ascending : list, length N+1
        ``[a_0, a_1, ..., a_N]`` (constant term first).
    finish : callable
        Applied to every entry of every row (e.g. ``sympy.expand`` or ``float``).

    Returns
    -------
    list of list
        Rows of lengths N+1, N, ..., 3 (a single row when N <= 2).
    """
    rows = [[finish(value) for value in ascending]]
    while len(rows[-1]) > 3:
        rows.append([finish(value) for value in _next_row(rows[-1])])
    return rows


def jury_table(coeffs: Sequence) -> list[list]:
    """Return the non-reversed rows of the Jury table of ``P``.

    Parameters
    ----------
    coeffs : sequence, length N+1
        Coefficients ``[a_N, ..., a_0]``, highest degree first; numbers or
        sympy expressions.  Exactly-zero leading coefficients are dropped.

    Returns
    -------
    list of list of sympy.Expr
        ``rows[0] = [a_0, a_1, ..., a_N]`` (length N+1), ``rows[1] = [b_0, ...,
        b_{N-1}]`` (length N), ... down to the row of length 3.  For N <= 2 only
        ``rows[0]`` is returned.  Every entry is passed through ``sympy.expand``.

    Raises
    ------
    ValueError
        If the polynomial is empty or identically zero.
    """
    descending = [sympy.sympify(value, strict=True) for value in strip_leading_zeros(coeffs, "Jury test")]
    return _table_rows(descending[::-1], sympy.expand)


def _sign_normalized(descending: list) -> list:
    """Negate all coefficients when the leading one is a negative number.

    Parameters
    ----------
    descending : list of sympy.Expr, length N+1
        Coefficients, highest degree first.

    Returns
    -------
    list of sympy.Expr, length N+1
        ``descending`` or its negation, so that a numeric ``a_N`` is positive.
    """
    leading = descending[0]
    if leading.is_number and leading.is_negative:
        return [-value for value in descending]
    return descending


def _needs_leading_condition(leading: sympy.Expr) -> bool:
    """Return True unless ``a_N`` is a number known to be positive."""
    return not (leading.is_number and leading.is_positive)


def _simplified(condition: sympy.Expr) -> sympy.Expr:
    """Expand a condition; also ``cancel`` it when it is a small rational function.

    Polynomial conditions are only expanded.  A condition with denominators
    (coefficients that are rational functions) is put over a common
    denominator with ``sympy.cancel`` when that is cheap (at most
    ``_CANCEL_MAX_OPS`` operations) and exact (no Floats): the expanded sum of
    fractions would otherwise lose exact cancellations when evaluated in
    floating point (e.g. ``1 - N/D`` with ``N = D`` on a boundary).

    Parameters
    ----------
    condition : sympy.Expr
        One Jury condition.

    Returns
    -------
    sympy.Expr
        The expanded (and possibly cancelled) condition.
    """
    expanded = sympy.expand(condition)
    symbols = expanded.free_symbols
    if not symbols or expanded.is_polynomial(*symbols) or expanded.has(sympy.Float):
        return expanded
    if sympy.count_ops(expanded) > _CANCEL_MAX_OPS:
        return expanded
    return sympy.cancel(expanded)


def _value_at(descending: list, point: int) -> sympy.Expr:
    """Return ``P(point)`` expanded, for coefficients highest degree first."""
    degree = len(descending) - 1
    return sympy.expand(sum(value * point ** (degree - i) for i, value in enumerate(descending)))


def jury_conditions(coeffs: Sequence) -> list[sympy.Expr]:
    """Return the Jury conditions: expressions that must all be > 0.

    All roots of ``P`` lie strictly inside the unit circle if and only if every
    returned expression is strictly positive, *provided* ``a_N > 0``.  If
    ``a_N`` is a negative number the coefficients are negated first (same
    roots).  If ``a_N`` is not a positive number (e.g. a symbol) the
    condition ``a_N`` itself is listed first; it is implied by
    ``a_N - a_0 > 0`` and ``a_N + a_0 > 0`` but stated explicitly.  With a
    symbolic ``a_N`` that may be negative the conditions are sufficient but
    not necessary.

    Order (``N >= 2``)::

        [a_N,]  P(1),  (-1)^N P(-1),  a_N - a_0,  a_N + a_0,
        b_0^2 - b_{N-1}^2,  c_0^2 - c_{N-2}^2,  ...   (one per later table row)

    For ``N = 1`` the list is ``[a_N,] P(1), -P(-1)`` (the two ``a_N -+ a_0``
    conditions coincide with these).  For ``N = 0`` (a nonzero constant) the
    list is empty: there are no roots, the polynomial is vacuously stable.
    :func:`jury_condition_labels` names the entries in the same order.

    Parameters
    ----------
    coeffs : sequence, length N+1
        Coefficients ``[a_N, ..., a_0]``, highest degree first; numbers or
        sympy expressions.  Exactly-zero leading coefficients are dropped.

    Returns
    -------
    list of sympy.Expr
        The conditions, each ``sympy.expand``-ed (they are polynomials in the
        coefficients); conditions with denominators are also put over one
        denominator with ``sympy.cancel`` when that is cheap and exact (see
        ``_simplified``).

    Raises
    ------
    ValueError
        If the polynomial is empty or identically zero.
    """
    descending = _sign_normalized([sympy.sympify(v, strict=True) for v in strip_leading_zeros(coeffs, "Jury test")])
    degree = len(descending) - 1
    if degree == 0:
        return []
    leading, constant = descending[0], descending[-1]
    conditions = [descending[0]] if _needs_leading_condition(leading) else []
    conditions.append(_value_at(descending, 1))
    conditions.append((-1) ** degree * _value_at(descending, -1))
    if degree > 1:
        conditions += [leading - constant, leading + constant]
        rows = _table_rows(descending[::-1], sympy.expand)
        conditions += [row[0] ** 2 - row[-1] ** 2 for row in rows[1:]]
    return [_simplified(condition) for condition in conditions]


def _row_letter(row_index: int) -> str:
    """Letter of Jury row ``row_index`` (1 -> 'b', 2 -> 'c', ...; 'r26' past 'z')."""
    letters = string.ascii_lowercase
    return letters[row_index] if row_index < len(letters) else f"r{row_index}"


def jury_condition_labels(N: int, leading_condition: bool = False) -> list[str]:
    """Name the conditions of :func:`jury_conditions` for degree ``N``, in order.

    Parameters
    ----------
    N : int
        Degree of the polynomial (``N >= 0``).
    leading_condition : bool, optional
        True when the condition ``a_N > 0`` is present (``a_N`` not a positive
        number); it is then the first label.

    Returns
    -------
    list of str
        For example, for ``N = 4``: ``["P(1) > 0", "(-1)^N P(-1) > 0",
        "a_N - a_0 > 0", "a_N + a_0 > 0", "|b_0| > |b_{N-1}|",
        "|c_0| > |c_{N-2}|"]``.  Empty for ``N = 0``.

    Raises
    ------
    ValueError
        If ``N`` is negative.
    """
    if N < 0:
        raise ValueError(f"degree must be >= 0, got {N}")
    if N == 0:
        return []
    labels = ["a_N > 0"] if leading_condition else []
    labels += ["P(1) > 0", "(-1)^N P(-1) > 0"]
    if N == 1:
        return labels
    labels += ["a_N - a_0 > 0", "a_N + a_0 > 0"]
    for k in range(1, N - 1):
        letter = _row_letter(k)
        labels.append(f"|{letter}_0| > |{letter}_{{N-{k}}}|")
    return labels


def jury_labeled_conditions(coeffs: Sequence) -> list[tuple[str, sympy.Expr]]:
    """Return ``(label, condition)`` pairs of :func:`jury_conditions`.

    Parameters
    ----------
    coeffs : sequence, length N+1
        Coefficients ``[a_N, ..., a_0]``, highest degree first.

    Returns
    -------
    list of (str, sympy.Expr)
        Each condition with its label from :func:`jury_condition_labels`.
    """
    descending = _sign_normalized([sympy.sympify(v, strict=True) for v in strip_leading_zeros(coeffs, "Jury test")])
    degree = len(descending) - 1
    leading = degree > 0 and _needs_leading_condition(descending[0])
    labels = jury_condition_labels(degree, leading_condition=leading)
    return list(zip(labels, jury_conditions(descending), strict=True))


def _numeric_conditions(descending: np.ndarray) -> list[float]:
    """Float values of the Jury conditions for ``a_N > 0`` (no ``a_N`` entry).

    Parameters
    ----------
    descending : ndarray, shape (N+1,)
        Finite float coefficients, highest degree first, ``a_N > 0``, N >= 1.

    Returns
    -------
    list of float
        Same order as :func:`jury_conditions` (without the ``a_N`` entry).
        ``r_0^2 - r_last^2`` is computed as ``(r_0 - r_last)(r_0 + r_last)``.
    """
    degree = descending.size - 1
    leading, constant = float(descending[0]), float(descending[-1])
    values = [float(np.polyval(descending, 1.0)), float((-1) ** degree * np.polyval(descending, -1.0))]
    if degree == 1:
        return values
    values += [leading - constant, leading + constant]
    rows = _table_rows([float(v) for v in descending[::-1]], float)
    values += [(row[0] - row[-1]) * (row[0] + row[-1]) for row in rows[1:]]
    return values


def jury_stable(coeffs: Sequence[float], margin: float = 0.0) -> bool:
    """Numeric Jury verdict: are all roots strictly inside the unit circle?

    The coefficients are first sign-normalized: if ``a_N < 0`` all of them are
    multiplied by -1 (same roots), so that the Jury conditions, which assume
    ``a_N > 0``, apply.  The verdict is True when every condition of
    :func:`jury_conditions` (evaluated in floating point on the normalized
    coefficients) is ``> margin``.  With ``margin = 0`` this is the exact
    criterion up to rounding; a positive ``margin`` demands a stability
    reserve measured in the (unnormalized, polynomial) condition values.

    Table entries grow like ``|a|^(2^k)`` in row ``k``; intended for modest
    degrees (roughly N <= 12); overflow yields False.

    Parameters
    ----------
    coeffs : sequence of float, length N+1
        Coefficients ``[a_N, ..., a_0]``, highest degree first.  Exactly-zero
        leading coefficients are dropped.
    margin : float, optional
        Threshold each condition must exceed (default 0.0).

    Returns
    -------
    bool
        True if every condition exceeds ``margin``; True for a nonzero constant.

    Raises
    ------
    ValueError
        If the polynomial is empty or identically zero, or a coefficient is
        not finite.
    """
    descending = numeric_descending(coeffs, "Jury test")
    if descending.size == 1:
        return True
    with np.errstate(over="ignore", invalid="ignore"):
        conditions = _numeric_conditions(descending)
    return all(value > margin for value in conditions)


def rationalize_floats(expr) -> sympy.Expr:
    """Replace every ``sympy.Float`` in ``expr`` by the rational of its decimal form.

    Parameters
    ----------
    expr : number or sympy.Expr
        Expression possibly containing floating-point numbers.

    Returns
    -------
    sympy.Expr
        The same expression with, e.g., ``0.9983`` replaced by ``9983/10000``
        (``sympy.nsimplify(..., rational=True)`` on each Float).
    """
    expr = sympy.sympify(expr, strict=True)
    floats = expr.atoms(sympy.Float)
    return expr.xreplace({value: sympy.nsimplify(value, rational=True) for value in floats})


def characteristic_polynomial(matrix) -> list[sympy.Expr]:
    """Coefficients of ``det(z I - E)``, highest degree first (monic).

    Parameters
    ----------
    matrix : array_like or sympy.Matrix, shape (n, n)
        Square matrix ``E``; entries numbers, sympy expressions or rational
        functions of symbols.

    Returns
    -------
    list of sympy.Expr, length n+1
        ``[1, c_{n-1}, ..., c_0]``, each passed through ``sympy.cancel``.

    Notes
    -----
    Floating-point entries are first replaced by the exact rationals of their
    decimal representation (:func:`rationalize_floats`): sympy's polynomial
    algorithms (``charpoly``, ``cancel``) over floating-point domains lose
    accuracy badly (errors of order 1e-2 were observed on a 2x2 matrix with
    rational-function entries).  The returned coefficients therefore contain
    rationals, not Floats.

    Raises
    ------
    ValueError
        If the matrix is not square or is empty.
    """
    square = sympy.Matrix(matrix)
    if square.rows != square.cols or square.rows == 0:
        raise ValueError(f"a non-empty square matrix is required, got shape {square.shape}")
    square = square.applyfunc(rationalize_floats)
    variable = sympy.Dummy("z")
    return [sympy.cancel(value) for value in square.charpoly(variable).all_coeffs()]
