"""Small helpers shared by the Jury and Routh-Hurwitz tests."""

from __future__ import annotations

from typing import Sequence

import sympy


def is_exact_zero(value) -> bool:
    """Return True when ``value`` is known to be zero (``0``, ``0.0``, sympy zero)."""
    if isinstance(value, float):
        return value == 0.0
    return sympy.sympify(value).is_zero is True  # safe: numbers or sympy objects, never user text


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
