"""Small helpers shared by the numeric modules (Jury, Routh-Hurwitz, Lyapunov, estimators)."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import sympy


def is_exact_zero(value) -> bool:
    """Return True when ``value`` is known to be zero (``0``, ``0.0``, sympy zero)."""
    if isinstance(value, float):
        return value == 0.0
    return sympy.sympify(value, strict=True).is_zero is True  # safe: numbers or sympy objects, never user text


def strip_leading_zeros(coeffs: Sequence, test_name: str) -> list:
    """Drop exactly-zero leading coefficients; raise on an empty/zero polynomial.

    Parameters
    ----------
    coeffs : sequence, length N+1
        Coefficients, highest degree first.
    test_name : str
        Named in the error (e.g. ``"Jury test"``).

    Returns
    -------
    list, length M+1 (M <= N)
        The coefficients from the first one that is not exactly zero.

    Raises
    ------
    ValueError
        If ``coeffs`` is empty or every coefficient is exactly zero.
    """
    items = list(coeffs)
    for index, value in enumerate(items):
        if not is_exact_zero(value):
            return items[index:]
    raise ValueError(f"the polynomial is empty or identically zero: it has no {test_name}")


def numeric_descending(coeffs, test_name: str) -> np.ndarray:
    """Finite float coefficients, leading zeros dropped, sign-normalized so a_N > 0.

    Parameters
    ----------
    coeffs : array_like, length N+1
        Highest degree first.
    test_name : str
        Named in the error.

    Returns
    -------
    ndarray, shape (M+1,)

    Raises
    ------
    ValueError
        For a non-finite coefficient or an empty / identically zero polynomial.
    """
    values = np.asarray(coeffs, dtype=float).ravel()
    if not np.all(np.isfinite(values)):
        raise ValueError("coefficients must be finite")
    nonzero = np.flatnonzero(values)
    if nonzero.size == 0:
        raise ValueError(f"the polynomial is empty or identically zero: it has no {test_name}")
    descending = values[nonzero[0]:]
    return -descending if descending[0] < 0 else descending


def readonly_copy(array) -> np.ndarray:
    """A read-only float64 copy of ``array`` (for the arrays held by frozen results)."""
    copy = np.array(array, dtype=float)
    copy.setflags(write=False)
    return copy
