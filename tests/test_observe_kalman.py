"""The (extended) Kalman filter (dtctl/sim/step/observers.py, the observer models of dtctl.observe) against independent steady-state solutions
(a closed-form scalar Riccati root and python-control's dlqe), the joint EKF identifying a
parameter, and the filtered-regressor RLS against the closed-form bias of plain RLS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dtctl.observe.design import kalman_filter_gain, luenberger_gain
from dtctl.observe.model import build_observer_model
from dtctl.sim.observer import kalman_workspace
from dtctl.sim.step import numpy_backend


def bound_steps(dtype=np.float64, batch=1):
    """The one definition's step functions on numpy (batch-last arrays)."""
    return numpy_backend(None, dtype)

LINEAR_CASE = """\
name: lin2
title: linear second-order case for the observer tests
kind: discrete
states: [x1, x2]
input: u
parameters:
  b: {value: 0.5, unknown: true}
dynamics:
  x1: x2
  x2: -0.3*x1 + 0.9*x2 + b*u
output: x1
tracking:
  poles: [0.2, 0.3]
estimator:
  type: rls
  P0: 10
  R: 1
"""


@pytest.fixture(scope="module")
def linear_analysis(tmp_path_factory):
    from dtctl import analyze, load_case

    path = tmp_path_factory.mktemp("observer") / "lin2.yaml"
    path.write_text(LINEAR_CASE)
    return analyze(load_case(str(path)))


def _iterate_filter(A, C, Q, R, steps):
    """Covariance recursion of the filter steps with constant A, C: the steady predicted P and the gain."""
    n, r = A.shape[0], C.shape[0]
    ops = bound_steps(np.float64, 1)
    P_pred = np.eye(n)[:, :, None].copy()
    x = np.zeros((n, 1))
    x_out, P_post = np.zeros((n, 1)), np.zeros((n, n, 1))
    work = kalman_workspace(n, r, 1)
    predict_work = np.zeros((n, n, 1))
    for _ in range(steps):
        ops.kalman_update(x, P_pred, C[:, :, None], np.zeros((r, 1)), R[:, :, None], x_out, P_post, *work, n, r)
        ops.covariance_predict(A[:, :, None], P_post, Q[:, :, None], P_pred, predict_work, n)
    P = P_pred[:, :, 0]
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    # the gain the update step itself used on the last iteration: K' = S^-1 H P
    K_step = work[2][:, :, 0].T
    return P, K, K_step


def test_scalar_steady_state_gain_closed_form():
    # x(k+1) = a x + w, y = x + v: the predicted variance solves P = a^2 P R/(P + R) + Q,
    # i.e. P^2 + (R - a^2 R - Q) P - Q R = 0; K = P/(P + R)
    a, Q, R = 0.95, 0.01, 0.25
    c = R - a * a * R - Q
    P_closed = (-c + math.sqrt(c * c + 4.0 * Q * R)) / 2.0
    P, K, K_step = _iterate_filter(np.array([[a]]), np.array([[1.0]]), np.array([[Q]]), np.array([[R]]), 400)
    # the Riccati iteration contracts by about (a (1 - K))^2 = 0.49 per step: 400 steps reach rounding
    assert P[0, 0] == pytest.approx(P_closed, rel=1e-12)
    assert K_step[0, 0] == pytest.approx(P_closed / (P_closed + R), rel=1e-12)


def test_ekf_on_a_linear_case_matches_dlqe(linear_analysis):
    model = build_observer_model(linear_analysis, ["x1"], kind="map")
    values = np.array([[float(v) for v in linear_analysis.model.values.values()]])
    x_next, Jx, Jt = model.predict(np.array([[0.3, -0.2]]), np.array([0.7]), values, np.array([1.0]))
    A = np.array([[0.0, 1.0], [-0.3, 0.9]])
    np.testing.assert_allclose(Jx[0], A, atol=1e-15)  # sympy Jacobian of a linear map: exact
    np.testing.assert_allclose(Jt[0], [[0.0], [0.7]], atol=1e-15)
    np.testing.assert_allclose(x_next[0], A @ [0.3, -0.2] + [0.0, 0.5 * 0.7], atol=1e-15)
    C = model.measurement_matrix()
    Q = np.array([[1e-3, 2e-4], [2e-4, 4e-3]])
    R = np.array([[0.05]])
    P, K, K_step = _iterate_filter(Jx[0], C, Q, R, 300)
    K_dlqe, P_dlqe, L_dlqe = kalman_filter_gain(Jx[0], C, Q, R)
    # both solve the same DARE; scipy's solver is backward stable: 1e-9 relative is ample
    np.testing.assert_allclose(P, P_dlqe, rtol=1e-9)
    np.testing.assert_allclose(K_step, K_dlqe, rtol=1e-9)
    # python-control's gain is the predictor gain A K of x(k+1|k) = A x(k|k-1) + L (y - C x(k|k-1))
    np.testing.assert_allclose(Jx[0] @ K_step, L_dlqe, rtol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kalman_filter_gain_is_python_controls_dlqe_bit_for_bit(seed):
    # kalman_filter_gain makes the calls dlqe makes without slycot (scipy's DARE on the dual pair, one solve),
    # so that a simulate need not import python-control: the same P and L, to the last bit; K as before
    import control

    rng = np.random.default_rng(seed)
    n, r = 4, 2
    A = 0.9 * np.linalg.qr(rng.standard_normal((n, n)))[0]  # stable, well conditioned
    C = rng.standard_normal((r, n))
    W = rng.standard_normal((n, n))
    Q, R = 1e-3 * (W @ W.T + np.eye(n)), np.diag([1e-2, 3e-2])
    L_control, P_control, _ = control.dlqe(A, np.eye(n), C, Q, R)
    K, P, L = kalman_filter_gain(A, C, Q, R)
    np.testing.assert_array_equal(P, np.asarray(P_control))
    np.testing.assert_array_equal(L, np.asarray(L_control))
    np.testing.assert_array_equal(K, P @ C.T @ np.linalg.inv(C @ P @ C.T + R))


def test_luenberger_gain_places_the_error_poles():
    from scipy.optimize import linear_sum_assignment

    A = np.array([[0.0, 1.0], [-0.3, 0.9]])
    C = np.array([[1.0, 0.0]])
    poles = [0.1, 0.25]
    K = luenberger_gain(A, C, poles=poles)
    eigenvalues = np.linalg.eigvals(A - K @ C @ A)
    cost = np.abs(eigenvalues[:, None] - np.asarray(poles)[None, :])
    rows, cols = linear_sum_assignment(cost)
    assert np.max(cost[rows, cols]) < 1e-10  # a 2x2 placement: exact to rounding


def test_joint_ekf_identifies_the_input_gain(linear_analysis):
    # x(k+1) = A x + (0, b u) + w, y = x1 + v; the augmented state (x1, x2, b) from y alone
    model = build_observer_model(linear_analysis, ["x1"], kind="map")
    runs, steps, b_true = 4, 1500, 0.5
    rng = np.random.default_rng(11)
    q, rv = 1e-4, 4e-4
    n, na, r = 2, 3, 1
    values = np.tile([b_true], (runs, 1))
    x = np.zeros((runs, n))
    z = np.zeros((na, runs))
    z[2] = 0.1  # b-hat(0): 80 % low
    P = np.zeros((na, na, runs))
    P[0, 0], P[1, 1], P[2, 2] = 1e-2, 1e-2, 1.0
    Q = np.zeros((na, na, runs))
    Q[1, 1] = q
    H = np.zeros((r, na, runs))
    H[0, 0] = 1.0
    R = np.full((r, r, runs), rv)
    ops = bound_steps(np.float64, runs)
    work = kalman_workspace(na, r, runs)
    predict_work = np.zeros((na, na, runs))
    z_post, P_post = np.zeros_like(z), np.zeros_like(P)
    for k in range(steps):
        y = x[:, 0] + math.sqrt(rv) * rng.standard_normal(runs)
        ops.kalman_update(z, P, H, (y - z[0])[None, :], R, z_post, P_post, *work, na, r)
        u = np.full(runs, math.sin(0.3 * k) + 0.5 * math.sin(0.05 * k))
        x, _, _ = model.predict(x, u, values, np.ones(runs))
        x[:, 1] += math.sqrt(q) * rng.standard_normal(runs)
        est_values = z_post[2][:, None]
        x_hat, Jx, Jt = model.predict(z_post[:n].T.copy(), u, est_values, np.ones(runs))
        J = np.zeros((runs, na, na))
        J[:, :n, :n], J[:, :n, n:], J[:, 2, 2] = Jx, Jt, 1.0
        z = z_post.copy()
        z[:n] = x_hat.T
        ops.covariance_predict(np.ascontiguousarray(np.moveaxis(J, 0, -1)), P_post, Q, P, predict_work, na)
    b_hat, sigma = z_post[2], np.sqrt(P_post[2, 2])
    # the filter's own variance is the Cramer-Rao-like scale of the error: 4 sigma is a 1e-4 event
    assert np.all(np.abs(b_hat - b_true) < 4.0 * sigma)
    assert np.all(np.abs(b_hat - b_true) < 0.02 * b_true)


def _noise_gain(pole, taps=4000):
    """sum_i (h * [1, -2, 1])_i^2 for h the impulse response of two sections (1 - a)/(1 - a z^-1)."""
    impulse = np.zeros(taps)
    impulse[0] = 1.0
    first = second = 0.0
    h = np.empty(taps)
    for i in range(taps):
        first = pole * first + (1 - pole) * impulse[i]
        second = pole * second + (1 - pole) * first
        h[i] = second
    return float(np.sum(np.convolve(h, [1.0, -2.0, 1.0])[:taps] ** 2))


def test_filtered_regressor_removes_the_bias_plain_rls_has():
    # m (v(k+1) - v(k))/T = u(k) with the position measured in white noise of std sigma: the
    # regressor psi = second difference of the measured positions / T^2 = u/m + e, with
    # var(e) = 6 sigma^2/T^4, and Y = u.  Plain least squares tends to
    # sum(u psi)/sum(psi^2) = m S/(S + N) (S = mean u^2/m^2, N = var e); filtering Y and psi by the same L leaves Y_f = m psi_f,signal
    # and shrinks N to sigma^2/T^4 sum (L * [1 -2 1])^2.
    m, T, sigma, steps = 2.0, 0.01, 2e-5, 20000
    rng = np.random.default_rng(7)
    t = T * np.arange(steps + 2)
    u = np.sin(2 * math.pi * 0.5 * t) + 0.5 * np.sin(2 * math.pi * 0.13 * t)
    v = np.concatenate([[0.0], np.cumsum(T * u / m)])
    position = np.concatenate([[0.0], np.cumsum(T * v)])[: steps + 2]
    measured = position + sigma * rng.standard_normal(steps + 2)
    psi = (measured[2:] - 2 * measured[1:-1] + measured[:-2]) / T**2
    Y = u[:steps]
    pole = math.exp(-5.0 * T)  # 5 rad/s corner
    ops = bound_steps(np.float64, 1)
    estimates = {}
    for kind in ("plain", "filtered"):
        theta = np.array([[1.0]])
        P = np.array([[[100.0]]])
        first, second = np.zeros((2, 1)), np.zeros((2, 1))
        work = np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 2, 1))
        Y_f, psi_f = np.zeros(steps), np.zeros(steps)
        for k in range(steps):
            Yk, psik = np.array([[Y[k]]]), np.array([[psi[k]]])
            if kind == "filtered":  # the engine's filtered-rls: the low-pass, then the one rls_update
                ops.regressor_lowpass(Yk, psik, first, second, pole, 1, 1)
            Y_f[k], psi_f[k] = Yk[0, 0], psik[0, 0]
            ops.rls_update(theta, P, psik, Yk, np.ones((1, 1)), 1, 1, *work, np.array([True]))
        estimates[kind] = float(theta[0, 0])
        if kind == "plain":
            S = np.mean((u[:steps] / m) ** 2)
            N = 6 * sigma**2 / T**4
        else:
            signal = Y_f / m  # the filtered regressor's noise-free part (Y_f = m psi_f,signal)
            S = np.mean(signal[2000:] ** 2)
            N = sigma**2 / T**4 * _noise_gain(pole)
        limit = m * S / (S + N)
        # 20000 samples: the sample correlations of noise and signal are O(1/sqrt(N_eff)); 3 % covers
        # the filtered case's fewer independent samples (corner 5 rad/s, 0.05 per sample)
        assert estimates[kind] == pytest.approx(limit, rel=0.03), kind
    assert estimates["plain"] < 0.7 * m  # plain RLS: biased by more than 30 %
    assert abs(estimates["filtered"] - m) < 0.02 * m  # filtered: within 2 %


def test_observer_loop_separates_into_tracking_and_observer_poles(linear_analysis):
    # g = n = 2: with exact states the loop's poles are the tracking poles 0.2, 0.3 (the roots of
    # z^2 + alpha_1 z + alpha_2); the observer error's are the placed 0.1, 0.25.  Linearized at
    # rest the (x, e) loop is block triangular: the four together, to the differences' accuracy.
    from scipy.optimize import linear_sum_assignment

    from dtctl.numeric.compile import compile_model
    from dtctl.observe.analysis import observer_loop

    compiled = compile_model(linear_analysis)
    model = build_observer_model(linear_analysis, ["x1"], kind="map")
    A = np.array([[0.0, 1.0], [-0.3, 0.9]])
    K = luenberger_gain(A, model.measurement_matrix(), poles=[0.1, 0.25])
    values = compiled.nominal_values
    result = observer_loop(compiled, model, linear_analysis.tracking.alpha, K, values, values, np.zeros(2), 1.0)
    expected = np.array([0.2, 0.3, 0.1, 0.25])
    eigenvalues = np.linalg.eigvals(result.jacobian)
    cost = np.abs(eigenvalues[:, None] - expected[None, :])
    rows, cols = linear_sum_assignment(cost)
    # central differences of a linear map: exact up to rounding / h ~ 1e-10
    assert np.max(cost[rows, cols]) < 1e-7
    assert result.radius == pytest.approx(0.3, abs=1e-7)
    assert result.separation_mismatch < 1e-7


def test_ekf_trajectory_matches_python_control_estimator(linear_analysis):
    # python-control's create_estimator_iosystem is the discrete Kalman predictor
    # x(k+1|k) = A x(k|k-1) + B u + A P C'(C P C' + R)^-1 (y - C x(k|k-1)) with its time-varying P:
    # the EKF here (filter form, then the model's prediction) gives the same x(k+1|k) sequence
    import control

    model = build_observer_model(linear_analysis, ["x1"], kind="map")
    A = np.array([[0.0, 1.0], [-0.3, 0.9]])
    Bu = np.array([[0.0], [0.5]])
    C = model.measurement_matrix()
    Q = np.array([[1e-3, 0.0], [0.0, 4e-3]])
    R = np.array([[0.05]])
    P0 = np.diag([0.5, 0.2])
    steps = 40
    rng = np.random.default_rng(21)
    y = rng.normal(size=steps)
    u = np.sin(0.4 * np.arange(steps))
    # the plant with its two process-noise inputs w after u: x(k+1) = A x + B u + w
    plant = control.ss(A, np.hstack([Bu, np.eye(2)]), C, 0, dt=1)
    estimator = control.create_estimator_iosystem(plant, Q, R, P0=P0, control_indices=[0], disturbance_indices=[1, 2])
    x0 = np.array([0.2, -0.1])
    response = control.input_output_response(estimator, np.arange(steps), np.vstack([y, u]), np.concatenate([x0, P0.ravel()]))
    reference = np.asarray(response.outputs)  # (2, steps): x(k|k-1)
    ops = bound_steps(np.float64, 1)
    values = np.array([[float(v) for v in linear_analysis.model.values.values()]])
    x_pred, P_pred = x0[:, None].copy(), P0[:, :, None].copy()
    x_post, P_post = np.zeros((2, 1)), np.zeros((2, 2, 1))
    work = kalman_workspace(2, 1, 1)
    predict_work = np.zeros((2, 2, 1))
    ours = np.empty((2, steps))
    for k in range(steps):
        ours[:, k] = x_pred[:, 0]
        ops.kalman_update(x_pred, P_pred, C[:, :, None], np.array([[y[k] - x_pred[0, 0]]]), R[:, :, None], x_post, P_post, *work, 2, 1)
        x_next, Jx, _ = model.predict(x_post.T.copy(), np.array([u[k]]), values, np.ones(1))
        x_pred = x_next.T.copy()
        ops.covariance_predict(Jx[0][:, :, None], P_post, Q[:, :, None], P_pred, predict_work, 2)
    # two algebraically equal recursions (Joseph form vs A P A' - A P C' S^-1 C P A'): rounding only
    np.testing.assert_allclose(ours, reference, rtol=1e-10, atol=1e-12)


ENGINE_CASE = LINEAR_CASE + """\
reference:
  type: sines
  terms:
    - {amplitude: 0.1, period: 12}
observer:
  type: ekf
  measured: [x1]
  model: map
  Q: [[1.0e-3, 0.0], [0.0, 4.0e-3]]
  R: 0.05
  P0: [0.5, 0.2]
  estimation: {type: none}
scenarios:
  wrong-gain: {controller: nominal, steps: 40, initial: {b: 0.4}, x0: {x1: 0.2, x2: -0.1}}
"""


def test_engine_ekf_matches_python_control_estimator(tmp_path):
    # The whole path: the case file's observer block -> RunSpec.observer -> the engine's observer slot.
    # The law believes b = 0.4 (the plant's is 0.5), so the observer's model (the law's values) is
    # wrong and its innovation is not zero.  python-control's create_estimator_iosystem, the discrete
    # Kalman predictor x(k+1|k) = A x(k|k-1) + B u + A P C'(C P C' + R)^-1 (y - C x(k|k-1)) with its
    # time-varying P, fed the engine's y = x1 and u, gives x(k+1|k) = A x(k|k) + B u(k) of the
    # engine's filtered estimates.
    import control

    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    path = tmp_path / "lin2-observer.yaml"
    path.write_text(ENGINE_CASE)
    case = load_case(str(path))
    analysis = analyze(case)
    compiled = compile_model(analysis)
    spec = build_run(case, analysis, compiled, "wrong-gain")
    assert spec.observer is not None and spec.observer.observer.type == "ekf"
    result = run_batch(spec, compiled, reference_function(case, spec))
    tr = result.trajectories
    y, u, x_hat = tr.x[:, 0, 0], tr.u[:-1, 0], tr.x_hat[:, 0, :]
    steps = len(u)
    A = np.array([[0.0, 1.0], [-0.3, 0.9]])
    Bu = np.array([[0.0], [0.4]])  # the observer's model: the law's b
    C = np.array([[1.0, 0.0]])
    Q, R, P0 = np.array([[1e-3, 0.0], [0.0, 4e-3]]), np.array([[0.05]]), np.diag([0.5, 0.2])
    plant = control.ss(A, np.hstack([Bu, np.eye(2)]), C, 0, dt=1)
    estimator = control.create_estimator_iosystem(plant, Q, R, P0=P0, control_indices=[0], disturbance_indices=[1, 2])
    x0 = np.array([0.2, -0.1])
    response = control.input_output_response(estimator, np.arange(steps), np.vstack([y[:steps], u]), np.concatenate([x0, P0.ravel()]))
    predicted = np.asarray(response.outputs)  # (2, steps): x(k|k-1)
    ours = (A @ x_hat[: steps - 1].T + Bu @ u[None, : steps - 1])  # x(k+1|k) from the engine's x(k|k)
    innovation = np.abs(y[:steps] - predicted[0])
    assert np.max(innovation) > 1e-3  # the wrong b makes the filter work
    # two algebraically equal recursions (Joseph form vs A P A' - A P C' S^-1 C P A') on O(1)
    # numbers for 40 steps: rounding only
    np.testing.assert_allclose(ours, predicted[:, 1:], rtol=1e-9, atol=1e-11)
