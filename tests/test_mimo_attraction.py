"""--attraction and --mu of a case with several inputs (issue 17 item 3; docs/mimo.md).

The rigid two-link arm (``cases/arm2-rigid.yaml``, sum g = n = 4): its nominal decoupling loop
with y_m = 0 makes the stacked error e = (y1(k), y1(k+1), y2(k), y2(k+1)) obey e(k+1) = A e
exactly (A block-diagonal companion, poles 0.8, 0.8 per joint), so the certified region is the
whole space with W = e'Pe, A'PA - P = -I.  Checked independently: P against scipy's
solve_discrete_lyapunov, and simulated trajectories of the nonlinear arm under the decoupling law
(numpy engine) started in a box: e(k+1) = A e along them, W decreasing by exactly |e(k)|^2 per
step (the Lyapunov identity), and convergence.  The other maps are refused naming what is missing.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from click.testing import CliRunner
from conftest import CASES

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.cli.main import cli
from dtctl.errors import CaseError
from dtctl.numeric.lyapunov import steady_state_bound

RIGID = CASES / "arm2-rigid.yaml"


@pytest.fixture(scope="module")
def rigid():
    case = load_case(RIGID)
    return case, analyze(case, attraction=True, attraction_map="tracking", mu=2.0)


def test_nominal_tracking_loop_is_certified_on_the_whole_space(rigid):
    _, result = rigid
    region = result.to_dict()["attraction"]
    assert region["certified"] and region["unbounded"] and region["method"] == "linear" and region["map"] == "tracking"
    assert region["coordinates"] == ["y1(k+0)", "y1(k+1)", "y2(k+0)", "y2(k+1)"]
    A = result.tracking.A
    P = np.array(region["P"])
    reference = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(4))  # A'PA - P = -I, an independent solve
    # the certificate's P is normalized to lambda_max = 1: equal up to that scale, to rounding (1e-12 relative)
    np.testing.assert_allclose(P, reference / np.max(np.linalg.eigvalsh(reference)), rtol=1e-10, atol=1e-12)
    assert region["validation"]["inside_diverged"] == 0


def test_simulated_arm_follows_the_certified_linear_error_map(rigid):
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_batch import compile_mimo, simulate_mimo

    case, result = rigid
    A = result.tracking.A
    P = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(4))
    analysis = analyze_mimo(case, zero_dynamics=False)
    compiled = compile_mimo(analysis)
    rng = np.random.default_rng(7)
    B = 16
    x0 = np.vstack([rng.uniform(-0.8, 0.8, (2, B)), rng.uniform(-5.0, 5.0, (2, B))])  # q1, q2 [rad], w1, w2 [rad/s]
    zero = [lambda k: np.zeros(len(k))] * 2
    run = simulate_mimo(compiled, [c.alpha for c in analysis.tracking.channels], zero, 120, controller="nominal", x0=x0)
    assert run.stable.all() and not run.held.any()
    y = run.y  # (K + 1, 2, B)
    e = np.stack([y[:-1, 0], y[1:, 0], y[:-1, 1], y[1:, 1]], axis=1)  # e(k), k = 0 .. K - 1: (K, 4, B)
    scale = np.max(np.abs(e), axis=1, keepdims=True)  # rounding of the law: 1e-12 of the state's size
    predicted = np.einsum("ij,kjb->kib", A, e[:-1])
    np.testing.assert_allclose(predicted / scale[:-1], e[1:] / scale[:-1], atol=1e-9)
    W = np.einsum("kib,ij,kjb->kb", e, P, e)
    decrease = W[1:] - W[:-1]
    steps = slice(0, 40)  # while |e| is above rounding (the poles 0.8 shrink it 1e-4-fold in 40 steps)
    np.testing.assert_allclose(decrease[steps], -np.sum(e[:-1] ** 2, axis=1)[steps], rtol=1e-6, atol=1e-12)
    assert np.all(np.abs(y[-1]) < 1e-8 * np.abs(y[0]).max())


def test_mu_bound_of_the_stacked_error(rigid):
    _, result = rigid
    steady = result.to_dict()["lyapunov"]["steady_state"]
    A, stacked = result.tracking.A, result.tracking
    # ||A^k|| <= alpha1 alpha2^k, the property eq 2.40 uses (checked on the powers, not on how they were derived)
    power = np.eye(4)
    for k in range(200):
        assert np.linalg.norm(power, 2) <= stacked.alpha1 * stacked.alpha2**k * (1 + 1e-12)
        power = A @ power
    lambda_norm = np.linalg.norm(stacked.Lambda, 2)
    beta = stacked.alpha1 / (np.sqrt(stacked.c2) * (1 - stacked.alpha2)) * np.sqrt(2.0 * 1.0 / lambda_norm)  # eq 2.40, Q = I
    assert steady["beta"] == pytest.approx(beta, rel=1e-12)
    assert steady["bound"] == pytest.approx(np.sqrt((beta**2 - 1) / (2.0 * lambda_norm)), rel=1e-12)
    # two identical channels: the stacked Lambda is block-diagonal with the channel's, so ||Lambda||, K^2 and c
    # are the channel's and beta differs only through alpha1, alpha2 (the stacked ones are derived on the 4-D error)
    channel = steady_state_bound(stacked.channels[0], 2.0)
    assert lambda_norm == pytest.approx(np.linalg.norm(stacked.channels[0].Lambda, 2), rel=1e-12)
    assert stacked.c2 == pytest.approx(stacked.channels[0].c2, rel=1e-12)
    assert steady["beta"] == pytest.approx(channel.beta, rel=1e-6)


@pytest.mark.parametrize(("options", "message"), [
    ({"attraction": True}, "no zero dynamics"),
    ({"attraction": True, "attraction_map": "tracking", "frozen": {"ML": 1.0}}, "--frozen"),
])
def test_what_is_not_available_is_refused_by_name(rigid, options, message):
    case, _ = rigid
    with pytest.raises(CaseError, match=message):
        analyze(case, **options)


def test_cli_attraction_and_mu_of_the_rigid_arm():
    runner = CliRunner()
    result = runner.invoke(cli, ["analyze", str(RIGID), "--attraction", "--attraction-map", "tracking", "--mu", "2", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["attraction"]["unbounded"] and data["lyapunov"]["steady_state"]["mu"] == 2.0
    refused = runner.invoke(cli, ["analyze", str(RIGID), "--attraction"])
    assert refused.exit_code == 2 and "--attraction" in refused.output and "Traceback" not in refused.output
