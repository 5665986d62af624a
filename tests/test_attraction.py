"""Certified region of attraction of eta(k+1) = q0(eta(k)) (dtctl.numeric.attraction).

The zero dynamics of thesis section 3.5 (eq 3.38, theta2 = 0.05, theta3 = 0.1,
theta4 = 0.15) has the exact basin -5 < eta1 < 10 (eta1 = -5 is a fixed point,
10 its other preimage; eta2 is a stable linear system driven by eta1), so any
certified set must lie in that strip; a symmetric quadratic W cannot reach past
|eta1| = 5.  The maps are written here with sympy and numpy independently of
dtctl's own analysis, which is compared against afterwards.
"""

from __future__ import annotations

import json
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
import sympy as sp
from conftest import analysis, loaded
from hypothesis import given, settings
from hypothesis import strategies as st

from dtctl.numeric.attraction import (
    DEFAULT_TOLERANCES,
    AttractionResult,
    attraction_of_zero_dynamics,
    certify_map,
    numeric_map,
    validate_region,
)
from dtctl.numeric.attraction.interval import interval
from dtctl.numeric.attraction.polynomials import sos_data
from dtctl.numeric.attraction.solve import SolveOptions
from dtctl.numeric.attraction.sos import largest_level, recheck_sos
from dtctl.symbolic.zero_dynamics import ZeroDynamics

pytest.importorskip("cvxpy")  # the module imports it lazily; every solve needs it

E1, E2 = sp.symbols("eta1 eta2")
X = sp.Symbol("x")
THETA2, THETA3, THETA4 = sp.symbols("theta2 theta3 theta4")
CH3_VALUES = {THETA2: 0.05, THETA3: 0.1, THETA4: 0.15}
KEYS = {"certified", "unbounded", "P", "level", "semi_axes", "extent", "ball_radius", "method",
        "solver_status", "margin", "validation", "map", "coordinates", "frozen"}


def ch3_map():
    """Thesis eq 3.38, symbolic in theta2..theta4."""
    half = sp.Rational(1, 2)
    return (half * E1 - THETA3 * E1**2,
            sp.Rational(1, 5) * E2 + THETA2 * E1**2 * (half + THETA3 * E1) / THETA4)


def ch3_numpy(Z: np.ndarray) -> np.ndarray:
    """Eq 3.38 at the case values, in plain numpy, shape (N, 2) -> (N, 2)."""
    e1, e2 = Z[:, 0], Z[:, 1]
    return np.stack([0.5 * e1 - 0.1 * e1**2, 0.2 * e2 + 0.05 * e1**2 * (0.5 + 0.1 * e1) / 0.15], axis=1)


@cache
def ch3_result() -> AttractionResult:
    return certify_map(ch3_map(), (E1, E2), CH3_VALUES)


@cache
def scalar_result() -> AttractionResult:
    return certify_map([sp.Rational(1, 2) * X + X**2], [X])


def test_ch3_region_inside_the_exact_basin_and_large():
    result = ch3_result()
    assert result.certified and not result.unbounded and result.method == "sos"
    assert result.solver_status.startswith("optimal")
    extent1 = result.extent[0]
    assert 2.5 <= extent1 < 5.0  # at least half of the distance to the fixed point -5
    assert result.ball_radius <= min(result.extent)
    # the set's extreme points along eta1 stay strictly inside (-5, 10)
    P = np.array(result.P)
    direction = np.linalg.solve(P, [1.0, 0.0])
    extreme = np.sqrt(result.level / direction[0]) * direction
    assert -5 < -extreme[0] and extreme[0] < 10
    np.testing.assert_allclose(np.einsum("i,ij,j", extreme, P, extreme), result.level)
    assert result.margin > 0
    check = result.validation
    assert check["inside"] == 400 and check["inside_diverged"] == 0 and check["grid_inside_diverged"] == 0
    assert 0 < check["basin_ratio"] < 1
    recheck = check["recheck"]
    assert recheck["gram_margin"] > 0 and recheck["P_margin"] > 0 and recheck["boundary_margin"] > 0


def test_ch3_decrease_on_random_interior_points():
    result = ch3_result()
    P, c = np.array(result.P), result.level
    rng = np.random.default_rng(12345)
    directions = rng.standard_normal((5000, 2))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = np.sqrt(rng.uniform(1e-6, 1.0, size=(5000, 1)))  # uniform in W, away from 0
    eig, vec = np.linalg.eigh(P)
    points = np.sqrt(c) * (radii * directions) @ (vec / np.sqrt(eig)) @ vec.T
    W = np.einsum("ni,ij,nj->n", points, P, points)
    assert np.all(W <= c * (1 + 1e-12)) and np.all(W > 0)
    images = ch3_numpy(points)
    decrease = np.einsum("ni,ij,nj->n", images, P, images) - W
    assert np.all(decrease < 0)


def test_ch3_zero_dynamics_from_the_case_agree():
    zero = analysis("ch3-partial").zero
    values = loaded("ch3-partial").model.values
    names = {s.name: s for s in (E1, E2, THETA2, THETA3, THETA4)}
    theirs = [q.xreplace({s: names[s.name] for s in q.free_symbols}) for q in zero.q0]
    assert all(sp.expand(a - b) == 0 for a, b in zip(theirs, ch3_map(), strict=True))
    result = attraction_of_zero_dynamics(zero, values)
    mine = ch3_result()
    assert result.certified and result.method == mine.method
    np.testing.assert_allclose(result.P, mine.P, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(result.level, mine.level, rtol=1e-6)
    np.testing.assert_allclose(result.extent, mine.extent, rtol=1e-6)


def test_zero_dynamics_without_map_is_refused():
    zero = ZeroDynamics(jacobian=sp.Matrix([[sp.Rational(1, 2)]]), q0=None, eta_symbols=(E1,))
    result = attraction_of_zero_dynamics(zero, {})
    assert not result.certified and result.method == "none"
    assert "not available" in result.solver_status and result.level is None


def test_scalar_quadratic_map_reaches_the_symmetric_bound():
    result = scalar_result()  # basin (-1, 0.5); symmetric quadratic W: |x| < 0.5
    assert result.certified and result.method == "sos"
    assert 0.45 <= result.extent[0] < 0.5
    assert result.semi_axes == pytest.approx(result.extent) and result.ball_radius == pytest.approx(result.extent[0])
    assert result.validation["inside_diverged"] == 0


def test_validate_region_with_a_given_box():
    result = scalar_result()
    f = numeric_map([sp.Rational(1, 2) * X + X**2], [X])
    report = validate_region(result, f, box=np.array([[-1.2, 0.7]]), samples=200, grid=191, steps=300)
    assert report["inside"] == 200 and report["inside_diverged"] == 0
    # certified length ~1.0 (|x| < 0.5) over the basin length 1.5 inside the box
    assert report["basin_ratio"] == pytest.approx(1.0 / 1.5, abs=0.02)
    assert report["box"] == [[-1.2, 0.7]]


def test_linear_stable_map_is_unbounded():
    q = [sp.Rational(1, 2) * E1 + sp.Rational(1, 10) * E2, sp.Rational(1, 5) * E2]
    result = certify_map(q, (E1, E2))
    data = result.to_dict()
    assert data["certified"] and data["unbounded"] and data["level"] is None and data["method"] == "linear"
    P = np.array(data["P"])
    E = np.array([[0.5, 0.1], [0.0, 0.2]])
    assert np.linalg.eigvalsh(P).min() > 0 and np.linalg.eigvalsh(P - E.T @ P @ E).min() > 0
    assert result.validation["inside_diverged"] == 0


def test_unstable_linearization_is_not_certified():
    result = certify_map([sp.Rational(3, 2) * X + X**2], [X])
    assert not result.certified and result.level is None and result.P == ()
    assert "not stable" in result.solver_status and "1.5" in result.solver_status


def test_inaccurate_solver_status_is_not_a_region():
    result = certify_map([sp.Rational(1, 2) * X + X**2], [X], solver="SCS", solver_options={"max_iters": 2})
    assert not result.certified and result.level is None and result.validation is None
    assert "inaccurate" in result.solver_status or "user_limit" in result.solver_status


def test_sector_method_on_a_non_polynomial_map():
    q = [sp.Rational(1, 2) * sp.sin(X) + sp.Rational(3, 10) * X**2]
    result = certify_map(q, [X])
    assert result.certified and result.method == "sector"
    recheck = result.validation["recheck"]
    assert recheck["lmi_margin"] > 0 and recheck["sector_margin"] > 0 and recheck["boundary_margin"] > 0
    assert result.validation["inside_diverged"] == 0
    # symmetric quadratic bound: |0.5 sin(x) + 0.3 x^2| < |x| holds for |x| < ~3.2 only
    assert 0.5 < result.extent[0] < 3.2


def test_sector_method_in_two_dimensions_with_tanh():
    q = [sp.Rational(1, 2) * E1 + sp.Rational(1, 10) * sp.tanh(5 * E2),
         sp.Rational(3, 10) * E2 - sp.Rational(1, 5) * sp.tanh(E1) ** 2]
    result = certify_map(q, (E1, E2))
    assert result.certified and result.method == "sector"
    assert result.validation["inside_diverged"] == 0 and result.margin > 0


def test_sector_on_ch3_is_inside_the_basin():
    result = certify_map(ch3_map(), (E1, E2), CH3_VALUES, method="sector", validate=False)
    assert result.certified and result.method == "sector"
    assert 0 < result.extent[0] < 5 and result.extent[0] <= ch3_result().extent[0]


def test_tampered_sos_certificate_fails_the_recheck():
    tol = DEFAULT_TOLERANCES
    data = sos_data((sp.Rational(1, 2) * X + X**2,), (X,), 2)
    cert, check = largest_level(data, np.eye(1), 0.25, tol, SolveOptions(None, {}))
    assert check["passed"] and check["gram_margin"] > 0
    for bad in (replace(cert, level=cert.level * 1.2), replace(cert, G=cert.G * 0.5)):
        assert not recheck_sos(data, bad, tol)["passed"]


def test_to_dict_is_plain_json():
    for result in (ch3_result(), certify_map([sp.Rational(1, 2) * X], [X]),
                   certify_map([2 * X + X**2], [X])):
        data = result.to_dict()
        assert set(data) == KEYS
        json.dumps(data, allow_nan=False)


def test_bad_input():
    with pytest.raises(ValueError, match="theta3"):
        certify_map(ch3_map(), (E1, E2), {THETA2: 0.05, THETA4: 0.15})
    with pytest.raises(ValueError, match="fixed point"):
        certify_map([X + 1], [X])
    with pytest.raises(ValueError, match="polynomial"):
        certify_map([sp.sin(X) / 2], [X], method="sos")
    with pytest.raises(ValueError, match="method"):
        certify_map([X / 2], [X], method="lmi")
    with pytest.raises(ValueError, match="certified"):
        validate_region(certify_map([2 * X], [X]), lambda z: 2 * z)


@settings(max_examples=6, deadline=None, derandomize=True)
@given(a=st.floats(-0.8, 0.8), b=st.floats(0.2, 3.0), sign=st.sampled_from([-1, 1]))
def test_scalar_quadratic_maps_certified_close_to_the_exact_symmetric_bound(a, b, sign):
    # x+ = a x + b x^2: W = x^2 decreases iff |a + b x| < 1, symmetric bound (1 - |a|) / b
    a = round(a, 3)
    bound = (1 - abs(a)) / b
    result = certify_map([sp.Rational(repr(a)) * X + sign * sp.Rational(repr(b)) * X**2], [X], validate=False)
    assert result.certified
    assert 0.9 * bound <= result.extent[0] < bound


@settings(max_examples=30, deadline=None, derandomize=True)
@given(lo=st.floats(-4, 4), width=st.floats(0, 3))
def test_interval_enclosures_contain_sampled_values(lo, width):
    hi = lo + width
    env = {X: (np.array([lo]), np.array([hi]))}
    points = np.linspace(lo, hi, 201)
    for expr in (sp.sin(3 * X) * sp.exp(-X**2), sp.tanh(5 * X) ** 2, 1 / (2 + sp.cos(X)),
                 sp.sqrt(1 + X**2), X**3 - X, sp.cosh(X) - sp.Rational(1, 3) * X**4):
        e_lo, e_hi = interval(expr, env, 4)
        values = sp.lambdify(X, expr, "numpy")(points)
        assert e_lo[0] <= values.min() and values.max() <= e_hi[0], expr


def test_a_crashing_solver_is_a_failed_solve_not_a_crash(monkeypatch):
    # Clarabel can raise a Rust panic (pyo3's PanicException derives from BaseException, not
    # Exception); it must be reported like any other failed solve, never as a region or a crash.
    import cvxpy as cp

    from dtctl.numeric.attraction.solve import SolveOptions, solve

    class Panic(BaseException):
        pass

    x = cp.Variable()
    problem = cp.Problem(cp.Minimize(x), [x >= 1])

    def panicking(*args, **kwargs):
        raise Panic("index out of bounds")

    monkeypatch.setattr(problem, "solve", panicking)
    outcome = solve(problem, SolveOptions(solver=None, options={}))
    assert outcome.kind == "failed"
    assert "crashed" in outcome.status and "index out of bounds" in outcome.status
