"""Tests of dtctl.numeric.routh (Routh array, Hurwitz conditions and verdict)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dtctl.numeric.routh import hurwitz_conditions, hurwitz_stable, routh_array

# Real parts are kept at least GAP away from the imaginary axis and roots at least
# SEPARATION apart, so the verdict is well-posed under coefficient rounding
# (~1e-16 relative): a simple root moves by ~1e-16 / |P'(root)|, at most ~1e-5 here
# (|P'| >= SEPARATION^5), far below GAP.
GAP = 1e-3
SEPARATION = 1e-2


@st.composite
def hurwitz_case(draw):
    """Random real polynomial (degree 1..6) and whether all roots have Re < 0.

    Returns
    -------
    (ndarray (N+1,), bool)
        Coefficients (highest first, random nonzero leading coefficient) and
        the stability of the roots they were built from.
    """
    stable = draw(st.booleans())
    pairs = draw(st.integers(0, 3))
    reals = draw(st.integers(1 if pairs == 0 else 0, 6 - 2 * pairs))
    left = st.floats(-3.0, -GAP)
    right = st.floats(GAP, 3.0)
    real_part = left if stable else st.one_of(left, right)
    real_parts = [draw(real_part) for _ in range(reals + pairs)]
    if not stable:
        real_parts[draw(st.integers(0, reals + pairs - 1))] = draw(right)
    imaginary_parts = [draw(st.floats(0.0, 3.0)) for _ in range(pairs)]
    roots = list(real_parts[:reals])
    for re, im in zip(real_parts[reals:], imaginary_parts):
        roots += [complex(re, im), complex(re, -im)]
    roots = np.array(roots, dtype=complex)
    distances = np.abs(roots[:, None] - roots[None, :]) + np.eye(roots.size) * 10.0
    assume(distances.min() >= SEPARATION)
    leading = draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(0.1, 10.0))
    return leading * np.real(np.poly(roots)), stable


# about 40% of the drawn cases are rejected as ill-posed (coinciding roots): expected
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(hurwitz_case())
def test_hurwitz_stable_agrees_with_numpy_roots(case):
    coeffs, stable_by_construction = case
    stable_by_numpy = bool(np.max(np.roots(coeffs).real) < 0.0)
    assert stable_by_numpy == stable_by_construction  # the case is well-posed
    assert hurwitz_stable(coeffs) == stable_by_numpy


def test_general_monic_cubic():
    a, b, c = sympy.symbols("a b c")
    conditions = hurwitz_conditions([1, a, b, c])
    expected = [a, (a * b - c) / a, c]
    assert len(conditions) == 3
    assert all(sympy.simplify(got - want) == 0 for got, want in zip(conditions, expected))


def test_general_quadratic_with_symbolic_leading_coefficient():
    k, a, b = sympy.symbols("k a b")
    assert hurwitz_conditions([k, a, b]) == [k, a, b]
    assert hurwitz_conditions([-1, -a, -b]) == [a, b]


@pytest.mark.parametrize("degree", [3, 4, 5])
def test_symbolic_conditions_agree_with_numeric_verdict(degree):
    symbols = sympy.symbols(f"c0:{degree}")
    evaluate = sympy.lambdify(symbols, hurwitz_conditions([1, *symbols]), "numpy")
    rng = np.random.default_rng(1234 + degree)
    stable_count = 0
    for _ in range(150):
        real_parts = rng.uniform(-2.0, 0.8, size=degree)
        if np.any(np.abs(real_parts) < GAP):
            continue  # keep the verdict well-posed
        pairs = rng.integers(0, degree // 2 + 1)
        roots = list(real_parts[2 * pairs:])
        for re in real_parts[: 2 * pairs : 2]:
            im = rng.uniform(0.1, 2.0)
            roots += [complex(re, im), complex(re, -im)]
        coeffs = np.real(np.poly(roots))
        symbolic_verdict = all(float(v) > 0 for v in evaluate(*coeffs[1:]))
        expected = bool(np.max(np.roots(coeffs).real) < 0.0)
        assert symbolic_verdict == hurwitz_stable(coeffs) == expected
        stable_count += expected
    assert stable_count > 10  # both verdicts were exercised


def _sign_changes(values):
    signs = np.sign(np.array(values, dtype=float))
    return int(np.sum(signs[1:] != signs[:-1]))


@pytest.mark.parametrize(
    "coeffs",
    [
        [1, 2, 3, 4, 5],  # textbook: two roots in the right half plane
        [1, 6, 11, 6],  # (s+1)(s+2)(s+3)
        [2, 1, 3, 5, 1],
        [1, 3, 3, 1, 0.5],
        [1, -0.5, 2],
    ],
)
def test_sign_changes_count_right_half_plane_roots(coeffs):
    # Routh's theorem (no zero in the first column): sign changes = roots with Re > 0
    first_column = [row[0] for row in routh_array(coeffs)]
    assert len(first_column) == len(coeffs)
    right_half = int(np.sum(np.roots(coeffs).real > 0))
    assert _sign_changes(first_column) == right_half
    assert hurwitz_stable(coeffs) == (right_half == 0)


def test_zero_in_first_column_stops_the_array():
    # s^3 + s^2 + s + 1 = (s + 1)(s^2 + 1): roots +-i on the axis, not strictly Hurwitz
    rows = routh_array([1, 1, 1, 1])
    assert len(rows) == 3 and rows[-1][0] == 0
    assert hurwitz_conditions([1, 1, 1, 1])[-1] == 0
    assert hurwitz_stable([1.0, 1.0, 1.0, 1.0]) is False
    assert np.max(np.roots([1, 1, 1, 1]).real) > -1e-9  # independent: a root on the axis
    assert hurwitz_stable([1.0, 0.0, 4.0]) is False  # s^2 + 4


def test_row_shapes_and_entries():
    # s^4 + 2 s^3 + 3 s^2 + 4 s + 5: rows [1,3,5], [2,4], [1,5], [-6], [5] (hand computed)
    rows = routh_array([1, 2, 3, 4, 5])
    assert rows == [[1, 3, 5], [2, 4], [1, 5], [-6], [5]]
    assert [len(row) for row in routh_array([1, 2, 3, 4, 5, 7])] == [3, 3, 2, 2, 1, 1]


def test_degree_zero_one_and_invalid():
    assert hurwitz_conditions([4]) == []
    assert hurwitz_stable([4.0]) is True
    assert routh_array([4]) == [[4]]
    assert hurwitz_stable([2.0, 3.0]) is True  # root -1.5
    assert hurwitz_stable([2.0, -3.0]) is False  # root 1.5
    assert hurwitz_stable([-2.0, -3.0]) is True  # sign normalization
    assert hurwitz_stable([0.0, 1.0, 1.0]) is True  # leading zero dropped
    for bad in ([], [0], [0.0, 0.0]):
        with pytest.raises(ValueError):
            hurwitz_conditions(bad)
        with pytest.raises(ValueError):
            hurwitz_stable(bad)


def test_margin():
    # s^2 + a s + b: first column after a_N is [a, b]
    assert hurwitz_stable([1.0, 0.7, 0.4], margin=0.3) is True
    assert hurwitz_stable([1.0, 0.7, 0.2], margin=0.3) is False


def test_symbolic_floats_are_cancelled_exactly():
    # (a b - c)/a with decimal coefficients must cancel exactly (no Float-domain gcd)
    a = sympy.Symbol("a")
    conditions = hurwitz_conditions([1, a, sympy.Float("0.3"), sympy.Float("0.1")])
    assert sympy.simplify(conditions[1] - (sympy.Rational(3, 10) * a - sympy.Rational(1, 10)) / a) == 0
