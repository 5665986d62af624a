"""Matrix P0 and R for the multi-output RLS of the MIMO loop (issue 17; docs/mimo.md).

RLS from theta0 with covariance P0 and output weight R (eqs 2.8-2.9) is, in exact arithmetic, the
regularized weighted least-squares solution

    theta = (P0^-1 + sum_k Psi_k R^-1 Psi_k')^-1 (P0^-1 theta0 + sum_k Psi_k R^-1 Y_k),

recomputed here from the recorded run with the case's regressor (an independent computation: one
linear solve instead of 300 recursive updates).  The rigid arm has p = 1 (the payload) and r = 2
(one row per joint).
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES, analysis, loaded

from dtctl.cli.main import cli
from dtctl.sim.mimo_batch import compile_mimo, simulate_mimo

STEPS = 300


@pytest.fixture(scope="module")
def arm():
    case, result = loaded("arm2-rigid"), analysis("arm2-rigid")
    compiled = compile_mimo(result)
    truth = compiled.nominal_values.copy()
    truth[compiled.unknown_index[0]] = 1.0
    alpha = [channel.alpha for channel in result.tracking.channels]

    def run(**kw):
        return simulate_mimo(compiled, alpha, case.spec.reference, STEPS, controller="adaptive", truth=truth, initial=[0.15], **kw)

    return compiled, run


def batch_solution(compiled, run, P0, R):
    """The regularized weighted least-squares estimate from the run's recorded transitions."""
    p = compiled.unknown_index.size
    information = np.linalg.inv(np.atleast_2d(P0))
    moment = information @ np.array([0.15])
    Rinv = np.linalg.inv(R)
    for k in range(STEPS):
        cv = compiled.nominal_values.copy()
        cv[compiled.unknown_index] = run.theta[k, :, 0]
        args = (*run.x[k, :, 0], *run.u[k, :, 0], *run.x[k + 1, :, 0], *cv)
        psi_t = compiled.functions["regressor"](*args).reshape(-1, p)  # Psi' (r x p), row-major
        Y = compiled.functions["observation"](*args).reshape(-1)
        information = information + psi_t.T @ Rinv @ psi_t
        moment = moment + psi_t.T @ Rinv @ Y
    return np.linalg.solve(information, moment)


def test_identity_matrices_are_the_numbers(arm):
    compiled, run = arm
    a = run(P0=100.0, R=1.0)
    b = run(P0=[[100.0]], R=[[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(a.theta, b.theta)  # the same arrays enter the same operations
    np.testing.assert_array_equal(a.u, b.u)


def test_weighted_rls_is_the_regularized_weighted_least_squares_solution(arm):
    compiled, run = arm
    R = np.array([[1.0, 0.0], [0.0, 4.0]])
    P0 = np.array([[0.01]])  # a small prior covariance: the prior pulls the estimate measurably
    weighted, plain = run(P0=P0, R=R), run(P0=P0, R=np.eye(2))
    for result, weight in ((weighted, R), (plain, np.eye(2))):
        expected = batch_solution(compiled, result, P0, weight)
        # offsets from the truth of ~1e-5 (the prior's pull); the recursion and the one solve agree to
        # rounding of an information sum of ~1e6 (300 steps, |Psi|^2 up to 1e4): 1e-9 of the offset's scale
        assert result.theta[-1, 0, 0] == pytest.approx(expected[0], abs=1e-10)
    offsets = [abs(result.theta[-1, 0, 0] - 1.0) for result in (weighted, plain)]
    assert offsets[0] > 1e-8 and abs(offsets[0] - offsets[1]) > 1e-3 * offsets[1]  # R changes the answer


@pytest.mark.parametrize(
    ("edit", "key"),
    [(("  R: 1\n", "  R: [[1.0, 2.0], [2.0, 1.0]]\n"), "estimator.R"), (("  P0: 100\n", "  P0: [[1.0, 0.0], [0.0, 1.0]]\n"), "estimator.P0")],
)
def test_bad_matrices_are_refused_with_their_key(tmp_path, edit, key):
    # R is not positive definite (eigenvalues 3, -1); P0 is 2 x 2 for p = 1
    text = (CASES / "arm2-rigid.yaml").read_text()
    assert edit[0] in text
    text = text.replace(*edit, 1)
    path = tmp_path / "arm.yaml"
    path.write_text(text)
    result = CliRunner().invoke(cli, ["simulate", str(path), "--scenario", "adaptive", "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and key in result.output and "Traceback" not in result.output, result.output
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
