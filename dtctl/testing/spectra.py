"""Compare eigenvalue sets by matching, never by sorting complex numbers.

``np.sort_complex`` orders by real part, then imaginary part: a conjugate pair
whose real parts agree to rounding sorts either way on another machine (a
different BLAS, a different order of operations), and an elementwise
comparison of the sorted arrays then fails by the size of the imaginary parts.
Matching each eigenvalue to one of the other set by a linear assignment on
the distances (``scipy.optimize.linear_sum_assignment``) is order-free.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def match_spectra(actual, expected) -> tuple[np.ndarray, np.ndarray]:
    """Pair two eigenvalue sets so that the sum of the distances is least.

    Parameters
    ----------
    actual, expected : array_like of complex, shape (m,)

    Returns
    -------
    actual_matched, expected_matched : ndarray of complex, shape (m,)
        The two sets in matched order.

    Raises
    ------
    ValueError
        When the sets do not have the same size.
    """
    a = np.asarray(actual, dtype=complex).ravel()
    e = np.asarray(expected, dtype=complex).ravel()
    if a.shape != e.shape:
        raise ValueError(f"spectra of different sizes: {a.size} and {e.size}")
    rows, cols = linear_sum_assignment(np.abs(a[:, None] - e[None, :]))
    return a[rows], e[cols]


def spectrum_distance(actual, expected) -> float:
    """Largest distance between matched eigenvalues (0 for two empty sets).

    Parameters
    ----------
    actual, expected : array_like of complex, shape (m,)

    Returns
    -------
    float
    """
    a, e = match_spectra(actual, expected)
    return float(np.max(np.abs(a - e))) if a.size else 0.0


def assert_same_spectrum(actual, expected, atol: float = 0.0, rtol: float = 0.0) -> None:
    """Assert that two eigenvalue sets agree as sets, to ``atol + rtol |expected|`` each.

    Parameters
    ----------
    actual, expected : array_like of complex, shape (m,)
    atol, rtol : float

    Raises
    ------
    AssertionError
        Naming the worst matched pair.
    """
    a, e = match_spectra(actual, expected)
    if not a.size:
        return
    gap = np.abs(a - e)
    allowed = atol + rtol * np.abs(e)
    worst = int(np.argmax(gap - allowed))
    if gap[worst] > allowed[worst]:
        raise AssertionError(
            f"spectra differ: {a[worst]} matched to {e[worst]} (distance {gap[worst]:.3g} > {allowed[worst]:.3g}); "
            f"actual {np.round(a, 12).tolist()}, expected {np.round(e, 12).tolist()}"
        )


def as_complex(pairs) -> np.ndarray:
    """``[[re, im], ...]`` (the ``analyze --json`` form) as a complex array.

    Parameters
    ----------
    pairs : sequence of (float, float)

    Returns
    -------
    ndarray of complex
    """
    return np.array([complex(re, im) for re, im in pairs], dtype=complex)
