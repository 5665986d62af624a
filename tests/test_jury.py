"""Tests of dtctl.numeric.jury (Jury test, Jury table, characteristic polynomial)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import sympy
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dtctl.numeric.jury import (
    characteristic_polynomial,
    jury_condition_labels,
    jury_conditions,
    jury_labeled_conditions,
    jury_stable,
    jury_table,
    rationalize_floats,
)

# Roots are kept at least GAP away from the unit circle, and at least SEPARATION
# away from each other, so the verdict is well-posed in floating point: the
# coefficients carry rounding errors of ~1e-16 relative, which move a simple
# root by ~1e-16 / |P'(root)| (<= ~1e-16 / SEPARATION^5 ~ 1e-6 for degree 6),
# far less than GAP.  (Clustered multiple roots would move by ~eps^(1/m) ~ 1e-3.)
GAP = 1e-3
SEPARATION = 1e-2


@st.composite
def schur_case(draw):
    """Random real polynomial (degree 1..6) and whether its roots are inside |z| = 1.

    Returns
    -------
    (ndarray (N+1,), bool)
        Coefficients (highest first, random nonzero leading coefficient) and
        the stability of the roots they were built from.
    """
    stable = draw(st.booleans())
    pairs = draw(st.integers(0, 3))
    reals = draw(st.integers(1 if pairs == 0 else 0, 6 - 2 * pairs))
    inside = st.floats(0.0, 1.0 - GAP)
    outside = st.floats(1.0 + GAP, 3.0)
    modulus = inside if stable else st.one_of(inside, outside)
    moduli = [draw(modulus) for _ in range(reals + pairs)]
    if not stable:
        moduli[draw(st.integers(0, reals + pairs - 1))] = draw(outside)
    signs = [draw(st.sampled_from([-1.0, 1.0])) for _ in range(reals)]
    angles = [draw(st.floats(0.0, np.pi)) for _ in range(pairs)]
    roots = [m * s for m, s in zip(moduli[:reals], signs)]
    for m, angle in zip(moduli[reals:], angles):
        roots += [m * np.exp(1j * angle), m * np.exp(-1j * angle)]
    roots = np.array(roots, dtype=complex)
    distances = np.abs(roots[:, None] - roots[None, :]) + np.eye(roots.size) * 10.0
    assume(distances.min() >= SEPARATION)
    leading = draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(0.1, 10.0))
    return leading * np.real(np.poly(roots)), stable


# about 40% of the drawn cases are rejected as ill-posed (coinciding roots): expected
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(schur_case())
def test_jury_stable_agrees_with_numpy_roots(case):
    coeffs, stable_by_construction = case
    stable_by_numpy = bool(np.max(np.abs(np.roots(coeffs))) < 1.0)
    assert stable_by_numpy == stable_by_construction  # the case is well-posed
    assert jury_stable(coeffs) == stable_by_numpy


def test_monic_quadratic_conditions():
    a1, a0 = sympy.symbols("a1 a0")
    conditions = {sympy.expand(c) for c in jury_conditions([1, a1, a0])}
    assert conditions == {1 + a1 + a0, 1 - a1 + a0, 1 - a0, 1 + a0}


def test_first_order_conditions_and_verdict():
    a0 = sympy.Symbol("a0")
    assert jury_conditions([1, a0]) == [1 + a0, 1 - a0]
    # z + a0 has the root -a0: stable iff |a0| < 1; the grid avoids |a0| = 1 exactly.
    for value in np.linspace(-2.0, 2.0, 41):
        if abs(abs(value) - 1.0) > 1e-9:
            assert jury_stable([1.0, value]) == (abs(value) < 1.0)


def test_margin_on_first_order():
    # conditions are 1 + a0 and 1 - a0: all > 0.5 iff |a0| < 0.5
    for value in np.linspace(-0.9, 0.9, 19):
        if abs(abs(value) - 0.5) > 1e-9:
            assert jury_stable([1.0, value], margin=0.5) == (abs(value) < 0.5)


def _lambdified_general_conditions(degree):
    symbols = sympy.symbols(f"c0:{degree}")
    conditions = jury_conditions([1, *symbols])
    return sympy.lambdify(symbols, conditions, "numpy")


@pytest.mark.parametrize("degree", [2, 3, 4])
def test_symbolic_conditions_agree_with_numeric_verdict(degree):
    evaluate = _lambdified_general_conditions(degree)
    rng = np.random.default_rng(20240611 + degree)
    checked_stable = 0
    for _ in range(150):
        # random roots with moduli uniform in [0, 1.6]: roughly half the cases stable
        moduli = rng.uniform(0.0, 1.6, size=degree)
        if not np.all(np.abs(moduli - 1.0) > GAP):
            continue  # keep the verdict well-posed
        pairs = rng.integers(0, degree // 2 + 1)
        angles = rng.uniform(0.1, np.pi - 0.1, size=pairs)
        roots = list(moduli[2 * pairs:] * rng.choice([-1.0, 1.0], size=degree - 2 * pairs))
        for m, angle in zip(moduli[: 2 * pairs : 2], angles):
            roots += [m * np.exp(1j * angle), m * np.exp(-1j * angle)]
        coeffs = np.real(np.poly(roots))
        symbolic_verdict = all(float(v) > 0 for v in evaluate(*coeffs[1:]))
        expected = bool(np.max(np.abs(np.roots(coeffs))) < 1.0)
        assert symbolic_verdict == jury_stable(coeffs) == expected
        checked_stable += expected
    assert checked_stable > 10  # the sample really exercised both verdicts


@pytest.mark.parametrize(
    "coeffs",
    [
        [1.0, -1.2, 0.5, -0.1],  # textbook cubic
        [1.0, -1.2, 0.07, 0.3, -0.08],  # textbook quartic
        [1.0, -2.5, 2.0, -0.5],  # roots 1, 1, 0.5 ... on the circle: unstable
        [2.0, -1.0, 0.5, 3.0],
        [-1.0, 0.3, 0.2],  # negative leading coefficient
    ],
)
def test_textbook_examples_against_numpy_roots(coeffs):
    # a root of modulus exactly 1 is "not strictly inside": numpy's root lies within
    # ~1e-8 of the circle, so compare against 1 - 1e-6 for the boundary case
    moduli = np.abs(np.roots(coeffs))
    expected = bool(np.max(moduli) < 1.0 - 1e-6)
    assert jury_stable(coeffs) == expected


def test_table_rows_are_schur_transforms():
    # Row b holds the ascending coefficients of a_0 P(z) - a_N P*(z), P*(z) = z^N P(1/z),
    # whose z^N coefficient vanishes; checked with numpy polynomial arithmetic.
    rng = np.random.default_rng(7)
    descending = rng.integers(-5, 6, size=6).astype(float)
    descending[0] = 3.0
    rows = jury_table([int(v) for v in descending])
    assert [len(row) for row in rows] == [6, 5, 4, 3]
    current = descending[::-1]  # ascending a_0 .. a_N
    for row in rows:
        assert [float(v) for v in row] == list(current)  # small integers: exact
        transformed = current[0] * current - current[-1] * current[::-1]
        assert transformed[-1] == 0.0
        current = transformed[:-1]


def test_table_of_small_degrees():
    a0, a1, a2 = sympy.symbols("a0 a1 a2")
    assert jury_table([a2, a1, a0]) == [[a0, a1, a2]]
    assert jury_table([a1, a0]) == [[a0, a1]]
    assert jury_table([0, 0, 4]) == [[4]]


def test_degree_zero_and_invalid_polynomials():
    assert jury_conditions([3]) == []
    assert jury_stable([3.0]) is True
    assert jury_conditions([0, 0, 2]) == []
    for bad in ([], [0], [0.0, 0.0]):
        with pytest.raises(ValueError):
            jury_conditions(bad)
        with pytest.raises(ValueError):
            jury_stable(bad)
    with pytest.raises(ValueError):
        jury_stable([1.0, np.nan])


def test_leading_zeros_are_dropped():
    assert jury_stable([0.0, 1.0, 0.5]) is True
    assert jury_stable([0.0, 1.0, 1.5]) is False
    assert jury_conditions([0, 1, sympy.Symbol("a")]) == jury_conditions([1, sympy.Symbol("a")])


def test_negative_leading_number_is_normalized():
    a = sympy.Symbol("a")
    assert jury_conditions([-2, a, -1]) == jury_conditions([2, -a, 1])
    assert jury_stable([-1.0, 0.0, 0.25]) is True  # -(z^2 - 0.25): roots +-0.5


def test_symbolic_leading_coefficient_condition_and_labels():
    k, a1, a0 = sympy.symbols("k a1 a0")
    labeled = jury_labeled_conditions([k, a1, a0])
    assert labeled[0] == ("a_N > 0", k)
    assert [label for label, _ in labeled] == jury_condition_labels(2, leading_condition=True)
    assert {c for _, c in labeled[1:]} == {k + a1 + a0, k - a1 + a0, k - a0, k + a0}


@pytest.mark.parametrize("degree", range(0, 8))
def test_labels_match_conditions(degree):
    coeffs = np.arange(degree + 1, 0, -1).astype(int).tolist()
    assert len(jury_condition_labels(degree)) == len(jury_conditions(coeffs))
    labels = jury_condition_labels(degree)
    if degree >= 3:
        assert labels[4] == "|b_0| > |b_{N-1}|"
    if degree >= 4:
        assert labels[5] == "|c_0| > |c_{N-2}|"
    assert len(set(labels)) == len(labels)
    json.dumps(labels)


def test_characteristic_polynomial_numeric_matches_numpy():
    rng = np.random.default_rng(3)
    for size in (1, 2, 3, 4):
        matrix = rng.normal(size=(size, size))
        ours = np.array([float(c) for c in characteristic_polynomial(matrix)])
        # decimal rationalization of 15-digit floats: agreement to ~1e-12 relative
        assert ours == pytest.approx(np.poly(matrix), rel=1e-12, abs=1e-12)


def test_characteristic_polynomial_symbolic_2x2():
    a, b, c, d = sympy.symbols("a b c d")
    coeffs = characteristic_polynomial(sympy.Matrix([[a, b], [c, d]]))
    assert [sympy.expand(x) for x in coeffs] == [1, -a - d, a * d - b * c]
    with pytest.raises(ValueError):
        characteristic_polynomial(sympy.Matrix([[1, 2, 3], [4, 5, 6]]))


def test_characteristic_polynomial_with_floats_and_rational_entries_is_accurate():
    # Float entries with rational-function structure: sympy's float-domain charpoly is
    # inaccurate (errors ~1e-2 observed); ours must agree with numpy's numeric np.poly
    # at sample points to ~1e-12 relative.
    beta, M = sympy.symbols("beta M")
    m12, m22 = sympy.Float(0.9983) + 2 * M, sympy.Float(1.5035) + 4 * M
    s1 = 1 - beta * m12 / m22
    T = sympy.Float(0.01)
    E = sympy.Matrix([[1, T / s1], [-T * 17.45 / m22, 1 - T * 0.4 / (s1 * m22)]])
    coeffs = characteristic_polynomial(E)
    assert not any(c.has(sympy.Float) for c in coeffs)
    for beta_value, m_value in [(0.3, 0.0), (1.5044, 0.0), (-2.0, 1.7)]:
        numeric = np.array(E.subs({beta: beta_value, M: m_value}).evalf(), dtype=float)
        ours = [float(c.subs({beta: beta_value, M: m_value})) for c in coeffs]
        assert ours == pytest.approx(np.poly(numeric), rel=1e-12, abs=1e-12)


def test_rationalize_floats():
    x = sympy.Symbol("x")
    assert rationalize_floats(sympy.Float("0.9983") * x + 1) == sympy.Rational(9983, 10000) * x + 1
    assert rationalize_floats(3) == 3
