"""The MIMO closed loop of the rigid two-link arm (issue 17): decoupling law, multi-output RLS, PD per joint.

The loop's components are the one definition of ``dtctl.sim.step`` (the
``loop`` helper's package: plant steps, RLS, guards) plus
``dtctl/sim/step/mimo_law.py``; these tests run once both are in the tree.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CASES

pytest.importorskip("dtctl.sim.step.estimators", reason="needs the loop helper's dtctl/sim/step package (merged with h/loop)")

from dtctl.analysis import analyze  # noqa: E402
from dtctl.case.loader import load_case  # noqa: E402
from dtctl.sim.mimo_batch import compile_mimo, reference_table, simulate_mimo  # noqa: E402

STEPS = 400
"""Samples per run (4 s at T = 0.01): enough for the estimate to settle, about 1 CPU-second per run."""


@pytest.fixture(scope="module")
def arm():
    case = load_case(CASES / "arm2-rigid.yaml")
    result = analyze(case)
    compiled = compile_mimo(result)
    alpha = [c.alpha for c in result.tracking.channels]
    return case, result, compiled, alpha


def consistent_start(compiled, references):
    """x0 with y(0) = y_m(0) and y(1) = y_m(1) (Euler model: q(1) = q + T w)."""
    table = reference_table(references, 2, compiled.degrees, compiled.period)
    T = compiled.period
    return np.array([table[0, 0], table[1, 0], (table[0, 1] - table[0, 0]) / T, (table[1, 1] - table[1, 0]) / T])


def test_nominal_law_tracks_both_joints_to_rounding(arm):
    case, _, compiled, alpha = arm
    refs = case.spec.reference
    run = simulate_mimo(compiled, alpha, refs, STEPS, controller="nominal", x0=consistent_start(compiled, refs))
    assert run.stable.all() and not run.held.any()
    # y(k+2) = v exactly on the Euler model with exact parameters: e = 0 but for rounding; |y| <= 0.3 and
    # each step's D^-1 solve (cond 29, normal equations cond 850) loses ~3 digits: 1e-12 is a loose bound
    assert np.max(run.max_error) < 1e-12


def test_nominal_error_obeys_the_tracking_polynomial(arm):
    # from rest (y(1) = 0 != y_m(1)) the error follows e(k+2) + a1 e(k+1) + a2 e(k) = 0 per joint
    case, _, compiled, alpha = arm
    run = simulate_mimo(compiled, alpha, case.spec.reference, 100, controller="nominal")
    e = (run.y - run.ym)[:, :, 0]
    for i in range(2):
        a1, a2 = alpha[i]
        residual = e[2:, i] + a1 * e[1:-1, i] + a2 * e[:-2, i]
        assert np.max(np.abs(residual)) < 1e-13 and np.max(np.abs(e[:, i])) > 1e-3


def test_adaptive_law_converges_in_the_payload_from_a_wrong_start(arm):
    case, result, compiled, alpha = arm
    ML = list(compiled.value_symbols).index(case.model.symbol("ML"))
    truth = compiled.nominal_values.copy()
    truth[ML] = 1.0  # the true payload; the estimate starts at 0.15
    run = simulate_mimo(compiled, alpha, case.spec.reference, STEPS, controller="adaptive", truth=truth, initial=[0.15])
    assert run.stable.all()
    # the regressor is exact on the Euler plant: theta_hat -> ML, limited by the prior P0 = 100 and the excitation
    assert abs(run.theta[-1, 0, 0] - 1.0) < 1e-3 and abs(run.theta[0, 0, 0] - 0.15) < 1e-15
    nominal = simulate_mimo(compiled, alpha, case.spec.reference, STEPS, controller="nominal", truth=truth)
    # certainty equivalence removes the payload's tracking error; the nominal law (ML = 0.3) keeps one
    assert np.max(run.steady_state_error) < 0.1 * np.max(nominal.steady_state_error)


def test_batch_runs_match_single_runs(arm):
    case, _, compiled, alpha = arm
    ML = list(compiled.value_symbols).index(case.model.symbol("ML"))
    truth = np.tile(compiled.nominal_values[:, None], (1, 2))
    truth[ML] = [0.5, 1.5]
    batch = simulate_mimo(compiled, alpha, case.spec.reference, 60, controller="adaptive", truth=truth, initial=[0.15])
    for b in range(2):
        single = simulate_mimo(compiled, alpha, case.spec.reference, 60, controller="adaptive", truth=truth[:, b], initial=[0.15])
        np.testing.assert_array_equal(batch.y[:, :, b], single.y[:, :, 0])


def test_singular_decoupling_matrix_holds_the_input():
    from dtctl.sim.mimo_batch import mimo_backend

    # D = [[1, 2], [2, 4]] (rank 1) in run 0, D = I in run 1: run 0 holds u_prev, run 1 solves u = v - A
    compiled = type("C", (), {"functions": {}})()
    be = mimo_backend(compiled)
    ns = be.decoupling_input.__globals__
    ns["model_xi"] = lambda x, u, xn, cv, out: out.__setitem__(Ellipsis, 0.0)
    ns["model_law"] = lambda x, u, xn, cv, out: out.__setitem__(Ellipsis, np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [2.0, 0.0], [4.0, 1.0]]))
    m, B = 2, 2
    ym = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [2.0, 2.0]])  # y_m(k+2) = (1, 2)
    u_prev = np.array([[7.0, 7.0], [8.0, 8.0]])
    u = np.zeros((m, B))
    held = np.zeros((1, B), dtype=bool)
    with np.errstate(all="ignore"):
        be.decoupling_input(np.zeros((4, B)), ym, np.zeros((1, B)), np.zeros((4, 1)), u_prev, np.array([2, 2]), m,
                            np.zeros((4, B)), np.zeros((6, B)), np.zeros((m, B)), np.zeros((m, m, B)), np.zeros((m, 1, B)), u, held)
    assert held[0].tolist() == [True, False]
    np.testing.assert_allclose(u[:, 0], [7.0, 8.0])
    np.testing.assert_allclose(u[:, 1], [1.0, 2.0], rtol=1e-15)
