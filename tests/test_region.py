"""Tests of dtctl.numeric.region (box grids and stability intervals)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import sympy

from dtctl.numeric.jury import characteristic_polynomial, jury_conditions
from dtctl.numeric.region import Interval, box_points, stability_interval

# Flexible-link data (thesis ch. 4)
K2, D2 = 17.45, 0.4
ML_BOX = [(0.0, 2.0)]


def m12(load):
    return 0.9983 + 2 * load


def m22(load):
    return 1.5035 + 4 * load


# ---------------------------------------------------------------- box_points


def test_box_points_contains_corners_and_has_grid_shape():
    bounds = [(0.0, 2.0), (-1.0, 1.0), (3.0, 4.0)]
    points = box_points(bounds, per_axis=5)
    assert points.shape == (125, 3)
    rows = {tuple(p) for p in points.tolist()}
    for corner in itertools.product(*bounds):
        assert tuple(float(c) for c in corner) in rows
    assert np.all(points >= np.array([b[0] for b in bounds]))
    assert np.all(points <= np.array([b[1] for b in bounds]))
    assert len(rows) == 125  # no duplicates


def test_box_points_default_and_degenerate_axes():
    assert box_points([(0.0, 1.0)]).shape == (17, 1)
    assert box_points([]).shape == (1, 0)
    points = box_points([(1.0, 1.0), (0.0, 1.0)], per_axis=3)
    assert points.tolist() == [[1.0, 0.0], [1.0, 0.5], [1.0, 1.0]]


@pytest.mark.parametrize("bounds, per_axis", [([(1.0, 0.0)], 5), ([(0.0, np.inf)], 5), ([(0.0, 1.0)], 1)])
def test_box_points_rejects_bad_input(bounds, per_axis):
    with pytest.raises(ValueError):
        box_points(bounds, per_axis=per_axis)


# ---------------------------------------------------------------- simple margins


def test_two_sided_linear_margin():
    result = stability_interval(lambda s: np.minimum(s, 0.0229 - s), 0.01)
    assert result.contains_default
    # linear margins: brentq converges to tol = 1e-12
    assert result.lower == pytest.approx(0.0, abs=1e-12)
    assert result.upper == pytest.approx(0.0229, abs=1e-12)


def test_unbounded_above():
    result = stability_interval(lambda s: s - 0.5, 2.0)
    assert result.upper is None
    assert result.lower == pytest.approx(0.5, abs=1e-12)
    assert "unbounded" in result.method


def test_unbounded_on_both_sides():
    result = stability_interval(lambda s: np.ones_like(s), -3.0)
    assert (result.lower, result.upper, result.contains_default) == (None, None, True)


def test_rational_margin_with_a_pole():
    # 1/(s-1): negative below 1, infinite at 1, positive above: the boundary is the pole
    result = stability_interval(lambda s: 1.0 / (s - 1.0), 2.0)
    assert result.lower == pytest.approx(1.0, abs=1e-11)
    assert result.upper is None


def test_margin_that_is_nan_outside_uses_bisection():
    # 1/sqrt(s-1) is nan below 1: no sign change, the boolean verdict is bisected
    result = stability_interval(lambda s: 1.0 / np.sqrt(s - 1.0), 3.0)
    assert result.lower == pytest.approx(1.0, abs=1e-11)
    assert "bisection" in result.method


def test_unstable_default():
    result = stability_interval(lambda s: s - 1.0, 0.5)
    assert result == Interval(lower=None, upper=None, contains_default=False, method=result.method)
    assert not result.contains_default


def test_default_zero_uses_unit_scale():
    result = stability_interval(lambda s: 0.25 - s**2, 0.0)
    assert result.lower == pytest.approx(-0.5, abs=1e-12)
    assert result.upper == pytest.approx(0.5, abs=1e-12)


def test_to_dict_is_json():
    result = stability_interval(lambda s: s - 0.5, 2.0)
    data = result.to_dict()
    assert set(data) == {"lower", "upper", "contains_default", "method"}
    assert data["upper"] is None
    assert json.loads(json.dumps(data)) == data


def test_invalid_arguments():
    with pytest.raises(ValueError):
        stability_interval(lambda s: s, np.nan)
    with pytest.raises(ValueError):
        stability_interval(lambda s: s, 1.0, scale=-1.0)


# ---------------------------------------------------------------- flexible link


def _flexlink_margin(free: str, fixed_value: float):
    """Margin over M_L in [0, 2] built from the Jury conditions of char(E)."""
    beta1, T, load = sympy.symbols("beta1 T M_L")
    m12_s = sympy.Float(0.9983) + 2 * load
    m22_s = sympy.Float(1.5035) + 4 * load
    s1 = 1 - beta1 * m12_s / m22_s
    E = sympy.Matrix([[1, T / s1], [-T * sympy.Float(K2) / m22_s, 1 - T * sympy.Float(D2) / (s1 * m22_s)]])
    conditions = jury_conditions(characteristic_polynomial(E))
    assert len(conditions) == 4  # monic quadratic: P(1), P(-1), 1 - a0, 1 + a0
    evaluate = sympy.lambdify((beta1, T, load), conditions, "numpy")
    loads = box_points(ML_BOX)[:, 0]

    def margin(s):
        grid = (s[:, None], fixed_value) if free == "beta1" else (fixed_value, s[:, None])
        values = [np.broadcast_to(v, (s.size, loads.size)) for v in evaluate(*grid, loads[None, :])]
        return np.min(np.min(np.stack(values), axis=0), axis=1)

    return margin


def _beta1_upper_closed_form(load, T):
    # thesis eq 4.48
    return m22(load) / m12(load) - T * D2 / (2 * m12(load)) + T**2 * K2 / (4 * m12(load))


def test_flexlink_beta1_upper_bound():
    T = 0.01
    fine = np.linspace(0.0, 2.0, 20001)
    assert np.argmin(_beta1_upper_closed_form(fine, T)) == 0  # M_L = 0 is the minimizer
    expected = _beta1_upper_closed_form(0.0, T)
    result = stability_interval(_flexlink_margin("beta1", T), 0.5)
    assert result.contains_default
    assert result.lower is None  # s1 > 0 grows without bound as beta1 -> -inf
    # the binding condition P(-1) is linear in beta1 near the boundary: brentq to 1e-12
    assert result.upper == pytest.approx(expected, abs=1e-9)


def test_flexlink_T_interval():
    result = stability_interval(_flexlink_margin("T", 1.0), 0.01)
    assert result.contains_default
    assert result.lower == pytest.approx(0.0, abs=1e-9)
    assert result.upper == pytest.approx(D2 / K2, abs=1e-9)
    assert D2 / K2 == pytest.approx(0.022922636, abs=1e-9)
