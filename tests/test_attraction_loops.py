"""The autonomous maps of a case (dtctl.numeric.attraction.closed_loop) and their certified regions.

* The tracking-error loop with frozen estimates of ch3-partial (thesis section 3.5): with exact
  estimates its e rows are the companion matrix of z^2 - 1.8 z + 0.81 (poles 0.9, 0.9) and its
  linear part has the tracking poles and the zero-dynamics eigenvalues (0.5, 0.2, eq 3.39) as
  eigenvalues; the map is checked against the simulation engine's own closed loop (plant and
  nominal law with `initial` as the frozen estimates, y_m = 0), which shares no code with it.
* The flexible link's zero dynamics (section 4.6), which the symbolic analysis does not give
  (the model has tanh friction and a state-dependent mass matrix): built as the exact loop on
  e = 0 and checked against a derivation by hand from the case's constants.
"""

from __future__ import annotations

import json
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner
from conftest import CASES, analysis, loaded

from dtctl.analysis import analyze
from dtctl.case.loader import case_from_spec, load_case
from dtctl.case.schema import ReferenceSpec, ScenarioSpec
from dtctl.cli.main import cli
from dtctl.numeric.attraction import (
    LARGE_MAP_TOLERANCES,
    certify_loop,
    tracking_loop,
    zero_dynamics_loop,
)
from dtctl.numeric.attraction.maps import compile_map
from dtctl.sim.output import csv_columns, signal_table
from dtctl.sim.scenario import simulate

pytest.importorskip("cvxpy")


def _pieces(name):
    result = analysis(name)
    return loaded(name).model, result.form, result.internal.eta, result.tracking.alpha


@cache
def ch3_loop(frozen=()):
    return tracking_loop(*_pieces("ch3-partial"), dict(frozen))


@cache
def ch3_certified():
    return certify_loop(ch3_loop())


def _jacobian(loop) -> np.ndarray:
    jac = sp.Matrix(loop.next).jacobian(loop.symbols).xreplace({s: 0 for s in loop.symbols})
    return np.array(jac.evalf(20).tolist(), dtype=float)


def test_exact_ch3_loop_rows_are_the_companion_form_and_the_zero_dynamics():
    loop = ch3_loop()
    assert loop.kind == "tracking" and loop.coordinates == ("e(k)", "e(k+1)", "eta1", "eta2")
    e0, e1, w1, w2 = loop.symbols
    alpha = analysis("ch3-partial").tracking.alpha  # z^2 + a1 z + a2 with roots 0.9, 0.9: (-1.8, 0.81)
    assert sp.expand(loop.next[0] - e1) == 0
    assert sp.expand(loop.next[1] - (-sp.Rational(repr(alpha[0])) * e1 - sp.Rational(repr(alpha[1])) * e0)) == 0
    # on e = 0 the eta rows are eq 3.38 at theta2 = 0.05, theta3 = 0.1, theta4 = 0.15
    on_manifold = {e0: 0, e1: 0}
    assert sp.expand(loop.next[2].xreplace(on_manifold) - (w1 / 2 - w1**2 / 10)) == 0
    assert sp.expand(loop.next[3].xreplace(on_manifold) - (w2 / 5 + w1**2 * (sp.Rational(1, 2) + w1 / 10) / 3)) == 0
    # and the zero-dynamics builder gives the same map as the symbolic analysis' q0
    zero = zero_dynamics_loop(*_pieces("ch3-partial")[:3])
    q0 = [q.xreplace({sp.Symbol(n, real=True): sp.Rational(repr(v)) for n, v in (("theta2", 0.05), ("theta3", 0.1), ("theta4", 0.15))})
          for q in analysis("ch3-partial").zero.q0]
    names = dict(zip(analysis("ch3-partial").zero.eta_symbols, zero.symbols))
    assert all(sp.expand(a - b.xreplace(names)) == 0 for a, b in zip(zero.next, q0, strict=True))


def test_exact_ch3_loop_linear_part_has_the_tracking_poles_and_the_zero_dynamics_eigenvalues():
    J = _jacobian(ch3_loop())
    result = analysis("ch3-partial")
    expected = [*result.tracking.poles, *result.zero_verdict.eigenvalues.real]
    # compared through the characteristic polynomial: the double pole 0.9 is defective (a Jordan
    # block), so its computed eigenvalues split by ~sqrt(eps) = 1e-8 while the coefficients stay exact
    np.testing.assert_allclose(np.poly(J), np.poly(expected), atol=1e-12)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(J).real), np.sort(expected), atol=1e-6)


def _regulation_case(frozen: dict, x0: dict):
    """ch3 with one scenario: the nominal law with the frozen values, y_m = 0 (the reference scaled by 0)."""
    case = loaded("ch3-partial")
    zero_reference = ReferenceSpec.model_validate({**case.spec.reference.model_dump(), "scale": 0})
    scenario = ScenarioSpec(controller="nominal", steps=15, x0=x0, initial=frozen, reference=zero_reference)
    variant = case_from_spec(case.spec.model_copy(update={"scenarios": {"regulate": scenario}}))
    return variant, analyze(variant)


@pytest.mark.parametrize("frozen", [(), (("theta1", 0.0105), ("theta4", 0.14))])
def test_ch3_loop_map_is_the_engines_closed_loop(frozen):
    x0 = {"x1": 0.03, "x2": -0.2, "x3": 0.4, "x4": -0.3}
    variant, result = _regulation_case(dict(frozen), x0)
    run = simulate(variant, result, "regulate")
    table = signal_table(run)
    states = table[:, [csv_columns(run).index(f"x{i}") for i in range(1, 5)]]
    # Phi(x) = (y, y(k+1), x4, x2) with the true values, from the analysis' expressions
    model = variant.model
    values = {s: v for s, v in model.values.items()}
    phi = sp.lambdify(model.states, [sp.sympify(e).xreplace(values) for e in (*result.form.xi, *result.internal.eta)])
    z_engine = np.array([phi(*x) for x in states], dtype=float)
    loop = ch3_loop(frozen)
    step = compile_map(loop.next, loop.symbols)
    z = z_engine[:1].copy()
    for k in range(1, len(z_engine)):
        z = step(z)
        # relative to the state scale (~1): rounding of two different evaluation orders
        np.testing.assert_allclose(z[0], z_engine[k], rtol=1e-9, atol=1e-11, err_msg=f"k = {k}")


def test_exact_ch3_tracking_loop_is_certified_inside_the_basin_and_validated():
    result = ch3_certified()
    assert result.certified and result.method == "sos" and result.map_kind == "tracking"
    assert result.coordinates == ("e(k)", "e(k+1)", "eta1", "eta2")
    assert result.frozen == {"theta1": 0.01, "theta2": 0.05, "theta3": 0.1, "theta4": 0.15}
    P = np.array(result.P)
    # on e = 0, eta2 = 0 the loop is eq 3.38's eta1 map, which diverges from eta1 <= -5: the set's
    # chord along the eta1 axis must stay inside (-5, 5) (W is symmetric), and reach past half of it
    chord = np.sqrt(result.level / P[2, 2])
    assert 2.5 <= chord < 5.0
    check = result.validation
    assert check["inside"] == 400 and check["inside_diverged"] == 0 and check["grid_inside_diverged"] == 0
    recheck = check["recheck"]
    assert recheck["gram_margin"] > 0 and recheck["boundary_margin"] > 0 and recheck["interior_margin"] > 0
    # an independent numpy check of the decrease at random interior points of the 4-D ellipsoid
    rng = np.random.default_rng(7)
    directions = rng.standard_normal((4000, 4))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    eig, vec = np.linalg.eigh(P)
    points = np.sqrt(result.level) * (rng.uniform(0.05, 1.0, (4000, 1)) * directions) @ (vec / np.sqrt(eig)) @ vec.T
    images = compile_map(ch3_loop().next, ch3_loop().symbols)(points)
    decrease = np.einsum("ni,ij,nj->n", images, P, images) - np.einsum("ni,ij,nj->n", points, P, points)
    assert np.all(decrease < 0)


def test_a_wrong_frozen_estimate_shrinks_the_certified_region():
    # theta1_hat = 0.013 (+30 %): the loop stays locally stable (radius 0.924) but y(k+2) keeps
    # (1 - theta1/theta1_hat) A(x), quartic in eta1: the map has degree 4 (Gram basis of 69 monomials).
    # Both certificates with the same coarse effort (one alternation, 10 % on c): the comparison is fair.
    coarse = replace(LARGE_MAP_TOLERANCES, alternations=1, level_rtol=0.1)
    frozen = (("theta1", 0.013),)
    loop = ch3_loop(frozen)
    assert [sp.Poly(e, *loop.symbols).total_degree() for e in loop.next] == [1, 4, 2, 3]
    assert np.max(np.abs(np.linalg.eigvals(_jacobian(loop)))) == pytest.approx(0.924, abs=1e-3)
    exact = certify_loop(ch3_loop(), tolerances=coarse, validate=False)
    wrong = certify_loop(loop, tolerances=coarse)
    assert exact.certified and wrong.certified and wrong.frozen["theta1"] == 0.013
    assert wrong.validation["inside_diverged"] == 0 and wrong.validation["grid_inside_diverged"] == 0
    # smaller along every coordinate; along eta1 by more than a factor 5
    assert all(w < e for w, e in zip(wrong.extent, exact.extent))
    assert wrong.extent[2] < exact.extent[2] / 5


SCALAR_CASE = """
name: scalar
kind: discrete
states: [x]
input: u
parameters:
  theta: {value: 1.0, unknown: true}
dynamics:
  x: x + theta*u
output: x
tracking:
  poles: [0.5]
"""


@pytest.fixture
def scalar_case(tmp_path):
    path = tmp_path / "scalar.yaml"
    path.write_text(SCALAR_CASE)
    return path


def test_an_unstable_frozen_loop_is_refused(scalar_case):
    # x+ = x + theta u, y = x, pole 0.5: u = (v - x)/theta_hat with v = 0.5 e, so
    # e+ = e + (theta/theta_hat)(0.5 e - e); theta_hat = theta/5 gives e+ = -1.5 e: refused, never a region
    case = load_case(scalar_case)
    result = analyze(case)
    loop = tracking_loop(case.model, result.form, (), result.tracking.alpha, {"theta": 0.2})
    e0 = loop.symbols[0]
    assert sp.expand(loop.next[0] - (-sp.Rational(3, 2) * e0)) == 0
    refused = certify_loop(loop)
    assert not refused.certified and refused.level is None and "not stable" in refused.solver_status
    # theta_hat = 0.8 theta: e+ = 0.375 e, a stable linear map: the whole space
    assert certify_loop(tracking_loop(case.model, result.form, (), result.tracking.alpha, {"theta": 0.8})).unbounded


def test_an_estimate_the_law_does_not_use_leaves_the_loop_unchanged():
    # theta2 enters only x2(k+1), not y(k+2) = A + B u: the law never uses its estimate
    other, exact = ch3_loop((("theta2", 0.065),)), ch3_loop()
    rename = dict(zip(other.symbols, exact.symbols))
    assert all(sp.expand(a.xreplace(rename) - b) == 0 for a, b in zip(other.next, exact.next, strict=True))


def test_frozen_names_are_checked():
    with pytest.raises(ValueError, match="not an unknown parameter"):
        tracking_loop(*_pieces("ch3-partial"), {"theta9": 1.0})
    with pytest.raises(ValueError, match="finite"):
        tracking_loop(*_pieces("ch3-partial"), {"theta1": float("nan")})


def test_full_linearization_has_no_zero_dynamics_but_a_tracking_loop():
    model, form, _, alpha = loaded("ch2-full").model, analysis("ch2-full").form, (), analysis("ch2-full").tracking.alpha
    assert zero_dynamics_loop(model, form, ()).next is None
    loop = tracking_loop(model, form, (), alpha)
    J = _jacobian(loop)  # g = n = 3: the loop is the companion matrix of the poles -0.1, -0.15, -0.33
    np.testing.assert_allclose(np.poly(J), np.poly([-0.1, -0.15, -0.33]), atol=1e-12)
    result = certify_loop(loop)
    assert result.certified and result.unbounded and result.method == "linear"


# ------------------------------------------------------------------------- the flexible link


@cache
def flexlink_zero():
    return zero_dynamics_loop(*_pieces("flexlink")[:3])


def test_flexlink_zero_dynamics_by_hand():
    # section 4.6 with y = x1 + beta1 x3 = 0 and y(k+1) = 0 (Euler): x2 = -beta1 x4; eta = (x3, x4 + c x2)
    # with c = m12/m22, so x4 = eta2/(1 - c beta1); [c 1] M^-1 = [0, 1/m22] removes u and the friction:
    #   eta1' = eta1 + T x4,  eta2' = eta2 - (T/m22) (D2 x4 + k2 x3 - (phi1L^2 ML + rhoA) x2^2 x3)
    ML, T, beta1 = 0.5, sp.Rational(1, 100), 1
    m12, m22 = sp.Rational("0.9983") + 2 * sp.Rational(ML), sp.Rational("1.5035") + 4 * sp.Rational(ML)
    c = m12 / m22
    rho = 4 * sp.Rational(ML) + sp.Rational(repr(1.1833333333333333))
    loop = flexlink_zero()
    w1, w2 = loop.symbols
    x3, x4 = w1, w2 / (1 - c * beta1)
    x2 = -beta1 * x4
    expected = (w1 + T * x4, w2 - T / m22 * (sp.Rational("0.4") * x4 + sp.Rational("17.45") * x3 - rho * x2**2 * x3))
    assert loop.reason == "" and all(sp.expand(a - b) == 0 for a, b in zip(loop.next, expected, strict=True))
    assert not any(e.has(sp.tanh) for e in loop.next)  # the friction acts on the hub only: not here
    # its linearization is the analysis' E (implicit-function route), eigenvalues 0.99867 +- 0.03402j
    np.testing.assert_allclose(_jacobian(loop), analysis("flexlink").zero_verdict.jacobian, rtol=1e-12, atol=1e-14)


def test_flexlink_zero_dynamics_region_is_certified_and_every_inside_start_converges():
    result = analyze(loaded("flexlink"), attraction=True).attraction
    verdict = analysis("flexlink").zero_verdict
    assert verdict.minimum_phase and verdict.spectral_radius == pytest.approx(0.99925, abs=1e-5)
    assert result.certified and result.method == "sos" and result.map_kind == "zero-dynamics"
    assert result.coordinates == ("eta1", "eta2")
    check = result.validation
    # radius 0.99925: the validation runs long enough for the slowest mode to decay to 1e-6
    assert check["steps"] > 20_000 and check["inside"] == 400 and check["inside_diverged"] == 0
    assert check["grid_inside_diverged"] == 0
    # the centrifugal term cancels the stiffness k2 x3 when (phi1L^2 ML + rhoA) x4^2 = k2, i.e. |x4| = 2.34
    # (beta1 = 1: x2 = -x4), which is |eta2| = 2.34 (1 - c) = 1.005: the certified set stays well inside
    assert 0.1 < result.extent[1] < 1.005 and 0.1 < result.extent[0]


def test_cli_tracking_map_and_usage_errors(scalar_case):
    runner = CliRunner()
    done = runner.invoke(cli, ["analyze", str(scalar_case), "--attraction", "--attraction-map", "tracking", "--frozen", "theta=0.2", "--json"])
    assert done.exit_code == 0, done.output
    att = json.loads(done.stdout)["attraction"]
    assert att["map"] == "tracking" and not att["certified"] and att["frozen"] == {"theta": 0.2}
    assert att["coordinates"] == ["e(k)"] and "not stable" in att["solver_status"]
    done = runner.invoke(cli, ["analyze", str(CASES / "ch2-full.yaml"), "--attraction", "--attraction-map", "tracking"])
    assert done.exit_code == 0 and "tracking-error loop" in done.stdout and "whole space" in done.stdout, done.output
    for bad, message in ((["--frozen", "theta1=0.1"], "add --attraction"),
                         (["--attraction", "--attraction-map", "tracking", "--frozen", "theta1"], "NAME=VALUE"),
                         (["--attraction", "--attraction-map", "tracking", "--frozen", "x1=0.1"], "not an unknown parameter"),
                         (["--attraction", "--frozen", "theta1=0.1"], "--attraction-map tracking")):
        done = runner.invoke(cli, ["analyze", str(CASES / "ch3-partial.yaml"), *bad])
        assert done.exit_code == 2 and message in done.output, (bad, done.output)
