"""--attraction of cases with several inputs AND zero dynamics (issue 17 item 2; docs/mimo.md).

The nominal loop in (e, eta) (:mod:`dtctl.numeric.attraction.mimo_loop`) is checked against
independent computations:

* a polynomial three-state case whose zero dynamics eta(k+1) = 0.5 eta + 0.4 eta^2 have the
  closed-form basin (-2.5, 1.25) (fixed point 1.25, and its other preimage -2.5): every certified
  set (SOS through ``certify_map``, and the Lyapunov/sector route forced) must lie inside it on
  e = 0, and simulated starts on the inside of its boundary converge;
* the flexible two-link arm at T = 0.5 ms (inside its zero-dynamics frontier Dm/K = 0.674 ms):
  the map's Jacobian equals the MIMO loop matrix of ``dtctl/numeric/mimo_loop.py`` (the
  mechanical linearization, another route) in the same coordinates, its eigenvalues are the
  tracking poles and the zero dynamics' (``mimo_region.zero_dynamics_matrix``), and the map is one
  closed-loop step of ``simulate_mimo`` (the plant under the decoupling law) between the
  coordinate changes, and agrees with the symbolic rows (the law through ``LUsolve``);
* the shipped arm (T = 10 ms, outside the frontier) is refused quickly with the radius (exit 2).
"""

from __future__ import annotations

import dataclasses
import json
import textwrap

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES

from dtctl.case.loader import load_case
from dtctl.cli.main import cli
from dtctl.errors import CaseError
from dtctl.mimo_analysis import analyze_mimo
from dtctl.numeric.attraction.maps import compile_map
from dtctl.numeric.attraction.mimo_certify import certify_mimo_loop
from dtctl.numeric.attraction.mimo_loop import mimo_loop_map
from dtctl.testing import assert_same_spectrum

FLEXIBLE = CASES / "mimo" / "arm2-flexible.yaml"

POLY = """\
name: zd-poly
kind: discrete
states: [x1, x2, x3]
inputs: [u1, u2]
dynamics:
  x1: u1 + 0.3*x3
  x2: u2 + x3*x1
  x3: 0.5*x3 + 0.4*x3**2 + 0.1*x1
output: [x1, x2]
tracking:
  poles: [[0.5], [0.5]]
"""
BASIN = (-2.5, 1.25)  # of eta -> 0.5 eta + 0.4 eta^2: the fixed point 1.25 and its other preimage -2.5


@pytest.fixture(scope="module")
def poly(tmp_path_factory):
    path = tmp_path_factory.mktemp("zd") / "zd-poly.yaml"
    path.write_text(textwrap.dedent(POLY))
    case = load_case(path)
    return case, analyze_mimo(case, zero_dynamics=False)


def _loop(analysis, kind):
    return mimo_loop_map(analysis.model, analysis.degree, analysis.decoupling, analysis.internal.eta, analysis.tracking, kind)


def _section_on_e_zero(result, split):
    """Half-width of the certified ellipsoid along eta1 on e = 0: sqrt(c / P_ee) for the last coordinate."""
    P = np.array(result.P)
    return float(np.sqrt(result.level / P[split, split]))


@pytest.mark.parametrize("method", ["auto", "sector"])
def test_poly_zero_dynamics_region_lies_in_the_closed_form_basin(poly, method):
    _, analysis = poly
    loop = _loop(analysis, "zero-dynamics")
    assert loop.coordinates == ("eta1",)
    np.testing.assert_allclose(loop.jacobian, [[0.5]], atol=1e-15)
    result = certify_mimo_loop(loop, method=method)
    assert result.certified and result.method == ("sos" if method == "auto" else "sector")
    half = result.extent[0]
    assert half < BASIN[1]  # a certified set must converge: no point beyond the fixed point 1.25
    # how conservative: SOS reaches the fixed point to 1e-3 (measured 1.24993); the Lyapunov/sector route
    # (E = 0.5, delta = 1 - 0.25, remainder (L/2) eta^2 with L = 0.8) needs 0.75 - 2 (0.5) (0.4 rho) - (0.4 rho)^2 > 0,
    # i.e. rho < 1.25 as well, found on a radius grid of ratio 10^(1/48) = 1.049: rho > 1.25 / 1.049 = 1.19 (measured 1.2116)
    assert half > (1.2 if method == "auto" else 1.19)
    assert result.validation["inside_diverged"] == 0


@pytest.mark.parametrize("method", ["auto", "sector"])
def test_poly_tracking_loop_certified_and_simulated_inside(poly, method):
    _, analysis = poly
    loop = _loop(analysis, "tracking")
    assert loop.coordinates == ("y1(k+0)", "y2(k+0)", "eta1")
    assert_same_spectrum(np.linalg.eigvals(loop.jacobian), [0.5, 0.5, 0.5], atol=1e-12)  # two poles 0.5, zero dynamics 0.5
    result = certify_mimo_loop(loop, method=method)
    assert result.certified
    assert _section_on_e_zero(result, 2) < BASIN[1]
    # starts on the inside of the boundary (W = 0.999 c) in random directions converge under the loop
    P, c = np.array(result.P), result.level
    rng = np.random.default_rng(3)
    directions = rng.normal(size=(40, 3))
    starts = directions / np.sqrt(np.einsum("ij,jk,ik->i", directions, P, directions))[:, None] * np.sqrt(0.999 * c)
    Z = starts.copy()
    W_prev = np.einsum("ij,jk,ik->i", Z, P, Z)
    for _ in range(200):
        Z = loop.evaluate(Z)
        W = np.einsum("ij,jk,ik->i", Z, P, Z)
        assert np.all(W < W_prev)  # the certified decrease, on the one-definition step
        W_prev = W
    assert np.max(np.abs(Z)) < 1e-12  # rate 0.5 (plus the transient of the coupling): 200 steps are ample


def test_poly_map_is_one_closed_loop_step(poly):
    from dtctl.sim.mimo_batch import compile_mimo, simulate_mimo

    _, analysis = poly
    loop = _loop(analysis, "tracking")
    rng = np.random.default_rng(1)
    Z = rng.uniform(-0.5, 0.5, (8, 3))
    run = simulate_mimo(compile_mimo(analysis), [c.alpha for c in analysis.tracking.channels], [lambda k: np.zeros(len(k))] * 2, 1,
                        controller="nominal", x0=loop.to_state(Z).T)
    after = loop.from_state(run.x[1].T)
    np.testing.assert_allclose(loop.evaluate(Z), after, rtol=0, atol=1e-15)
    # the closed form: e(k+1) = 0.5 e, eta(k+1) = 0.5 eta + 0.4 eta^2 + 0.1 e1 (x1 = e1, x3 = eta)
    expected = np.column_stack([0.5 * Z[:, 0], 0.5 * Z[:, 1], 0.5 * Z[:, 2] + 0.4 * Z[:, 2] ** 2 + 0.1 * Z[:, 0]])
    np.testing.assert_allclose(after, expected, rtol=0, atol=1e-15)


@pytest.fixture(scope="module")
def arm():
    case = load_case(FLEXIBLE)
    T = case.model.symbol("T")
    inside = dataclasses.replace(case, model=dataclasses.replace(case.model, values={**case.model.values, T: 0.0005}))
    analysis = analyze_mimo(inside, zero_dynamics=False)
    return analysis, _loop(analysis, "tracking")


def test_arm_loop_jacobian_is_the_mimo_loop_matrix(arm):
    from dtctl.numeric.mimo_loop import loop_matrix
    from dtctl.numeric.mimo_region import linearize_model, zero_dynamics_matrix

    analysis, loop = arm
    lin = linearize_model(analysis.model)
    values = lin.defaults
    K = loop_matrix(lin, values, values, "nominal", alpha=[c.alpha for c in analysis.tracking.channels])  # in x, another route
    M = loop.state_matrix  # x - x_e = M z (the coordinate change is linear for this arm)
    expected = np.linalg.solve(M, K @ M)
    # entries up to 7e2 (the zero dynamics driven by e); both are rounding of the same derivatives: 1e-9 of the scale
    np.testing.assert_allclose(loop.jacobian, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    J, _, _ = zero_dynamics_matrix(*lin.discrete(values), lin.step_matrix(values))
    # the tracking poles 0.8 are double per channel (defective companion blocks: their computed eigenvalues
    # move by sqrt(eps) ~ 1e-8), the zero-dynamics pair 0.99998 +- 0.0058j is simple
    assert_same_spectrum(np.linalg.eigvals(loop.jacobian), [0.8] * 4 + list(np.linalg.eigvals(J)), atol=1e-6)
    assert_same_spectrum(np.linalg.eigvals(loop.jacobian[4:, 4:]), np.linalg.eigvals(J), atol=1e-9)
    assert 0.99999 < loop.radius < 1.0


def test_arm_map_is_one_closed_loop_step(arm):
    from dtctl.sim.mimo_batch import compile_mimo, simulate_mimo

    analysis, loop = arm
    rng = np.random.default_rng(5)
    Z = rng.uniform(-1e-3, 1e-3, (12, 6))
    X0 = loop.to_state(Z)
    run = simulate_mimo(compile_mimo(analysis), [c.alpha for c in analysis.tracking.channels], [lambda k: np.zeros(len(k))] * 2, 1,
                        controller="nominal", x0=X0.T)
    assert not run.held.any()
    after = loop.from_state(run.x[1].T)
    step = loop.evaluate(Z)
    scale = np.abs(after).max()
    np.testing.assert_allclose(step, after, rtol=0, atol=1e-12 * scale)
    # e(k+1) = A e exactly (y(k+2) = v): the companion rows, to the rounding of the law (u ~ 1/T^2)
    np.testing.assert_allclose(after[:, :4], Z[:, :4] @ analysis.tracking.A.T, rtol=0, atol=1e-9 * scale)
    # the symbolic rows (the law by LUsolve of D(x), not the step's L D L' solve) give the same step
    rows = compile_map(loop.rows, loop.symbols)
    np.testing.assert_allclose(rows(Z), after, rtol=0, atol=1e-9 * scale)


def test_shipped_arm_is_refused_quickly_with_the_radius():
    case = load_case(FLEXIBLE)  # T = 10 ms > Dm/K = 0.674 ms: the zero dynamics are unstable
    with pytest.raises(CaseError, match=r"spectral radius 1\.\d+ >= 1"):
        analyze_mimo(case, attraction=True, attraction_map="tracking")
    result = CliRunner().invoke(cli, ["analyze", str(FLEXIBLE), "--attraction"])
    assert result.exit_code == 2 and "spectral radius" in result.output and "Traceback" not in result.output


def test_cli_json_of_the_poly_case(poly, tmp_path):
    path = tmp_path / "zd-poly.yaml"
    path.write_text(textwrap.dedent(POLY))
    result = CliRunner().invoke(cli, ["analyze", str(path), "--attraction", "--attraction-map", "tracking", "--json"])
    assert result.exit_code == 0, result.output
    region = json.loads(result.stdout)["attraction"]
    assert region["certified"] and region["map"] == "tracking" and region["coordinates"] == ["y1(k+0)", "y2(k+0)", "eta1"]
    assert {"level", "P", "semi_axes", "extent", "ball_radius", "validation"} <= set(region)
    text = CliRunner().invoke(cli, ["analyze", str(path), "--attraction"])
    assert text.exit_code == 0 and "Certified region of attraction of the zero dynamics" in text.output


def test_arm_zero_dynamics_certificate_holds_on_the_simulated_map(arm):
    from dtctl.numeric.attraction.mimo_certify import scaling

    analysis, _ = arm
    loop = _loop(analysis, "zero-dynamics")
    result = certify_mimo_loop(loop)
    assert result.certified and result.method == "sector" and result.coordinates == ("eta1", "eta2")
    recheck, validation = result.validation["recheck"], result.validation
    # W decreased at every one of the steps from every start on the inside of the boundary (any other is a bug);
    # slowly: the zero dynamics lose 6e-6 of their size a step (radius 0.999994)
    assert validation["inside_diverged"] == 0 and 0.9 < validation["inside_W_ratio"] < 1.0
    P, c = np.array(result.P), result.level
    # independently of the interval arithmetic: the remainder of the one-definition step in w = S z obeys the
    # bound the certificate used, |G(w) - E_w w| <= (L/2) |w|^2 on the sphere |w| = rho (random directions)
    S = scaling(loop.jacobian)
    np.testing.assert_allclose(S.T @ S / np.max(np.linalg.eigvalsh(S.T @ S)), P, rtol=0, atol=1e-12)
    rho, L = recheck["rho"], recheck["hessian_bound"]
    rng = np.random.default_rng(11)
    directions = rng.normal(size=(200, 2))
    W_dirs = rho * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    Z = W_dirs @ np.linalg.inv(S).T
    remainder = (loop.evaluate(Z) - Z @ loop.jacobian.T) @ S.T
    assert np.max(np.linalg.norm(remainder, axis=1)) <= L / 2 * rho**2
    # and W decreases at random points of the set (not the certificate's own sample), in the original coordinates
    inside = Z * rng.uniform(0.05, 1.0, (200, 1))
    assert np.all(np.einsum("ij,jk,ik->i", inside, P, inside) <= c * (1 + 1e-9))
    after = loop.evaluate(inside)
    assert np.all(np.einsum("ij,jk,ik->i", after, P, after) < np.einsum("ij,jk,ik->i", inside, P, inside))


def test_arm_tracking_scaling_decouples_the_cascade(arm):
    # the tracking loop's E = [[A, 0], [C, Z]] with C up to 7e2 and Z's radius 0.999994: one Lyapunov equation
    # has condition ~1e11 and a decrease 1/lambda_max below rounding; the cascade form S = diag(P_A^1/2, P_Z^1/2)
    # [[I, 0], [-X, I]] (X A - Z X = C) must give a contraction whose coupling block vanishes
    import scipy.linalg

    from dtctl.numeric.attraction.mimo_certify import scaling

    _, loop = arm
    E, split = loop.jacobian, loop.split
    S = scaling(E, split)
    E_w = S @ E @ np.linalg.inv(S)
    assert np.abs(E_w[split:, :split]).max() < 1e-9 * np.abs(E).max()  # decoupled to rounding
    delta = np.min(np.linalg.eigvalsh(np.eye(6) - E_w.T @ E_w))
    # I - E_w'E_w = diag(P_A^-1, P_Z^-1): delta is 1/lambda_max of the zero dynamics' own Lyapunov solution
    P_Z = scipy.linalg.solve_discrete_lyapunov(E[split:, split:].T, np.eye(6 - split))
    assert delta == pytest.approx(1 / np.max(np.linalg.eigvalsh(P_Z)), rel=1e-6)
    assert np.linalg.norm(E_w, 2) < 1.0
