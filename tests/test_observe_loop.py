"""The observer-based loop through the engine (RunSpec.observer) on the emulated test-bed
(cases/flexlink-testbed.yaml): today's filter runs reproduced, and the joint EKF's M_L estimate
within 5 % of 0.55 kg (thesis Figures 6.9-6.11, where plain RLS on the filtered velocities lands on
-0.39 kg: docs/testbed.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dtctl.observe.options import OPTIONS
from dtctl.observe.spec import EstimatorOptions, ObserverOptions


@pytest.fixture(scope="module")
def testbed():
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model

    case = load_case("cases/flexlink-testbed.yaml")
    analysis = analyze(case)
    return case, analysis, compile_model(analysis)


def _spec(testbed, initial, steps, seed=1):
    from dtctl.sim.scenario import build_run

    case, analysis, compiled = testbed
    spec = build_run(case, analysis, compiled, "fig6.9", batch=len(initial))
    spec = replace(spec, steps=steps, theta0=np.array(initial, dtype=float)[:, None])
    return replace(spec, testbed=replace(spec.testbed, seed=seed))


def test_filter_observer_reproduces_the_engine(testbed):
    from dtctl.observe.spec import ObserverSetup
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import reference_function

    case, _analysis, compiled = testbed
    spec = _spec(testbed, (0.1,), 200)
    reference = reference_function(case, spec)
    engine = run_batch(spec, compiled, reference)
    setup = ObserverSetup(ObserverOptions(type="filter"), EstimatorOptions(type="rls"))
    ours = run_batch(replace(spec, observer=setup), compiled, reference)
    # observer: filter with plain RLS is today's loop: the same calls in the same order, bit for bit
    np.testing.assert_array_equal(ours.trajectories.theta, engine.trajectories.theta)
    np.testing.assert_array_equal(ours.trajectories.u, engine.trajectories.u)
    assert ours.trajectories.x_hat is not None and engine.trajectories.x_hat is None
    assert ours.trajectories.theta[-1, 0, 0] == pytest.approx(-0.39, abs=0.01)  # docs/testbed.md: -0.3908


def test_joint_ekf_estimates_the_payload_within_five_percent_for_every_seed_and_start(testbed):
    # Acceptance of issue 15: thesis Figures 6.9-6.11 (M_L-hat(0) = 0.1, 1.0, 1.5) on the emulated
    # board (noise, quantization, float32) for 4 noise seeds, 700 samples each, through the engine.
    # Cost: 4 batches of 3 runs, about 12 CPU s (the acceptance is about the end of the full run).
    from dtctl.observe.setup import run_observer_scenario

    case, analysis, compiled = testbed
    observer, estimator = OPTIONS["joint-ekf"]
    runs = run_observer_scenario(case, analysis, compiled, "fig6.9", observer, estimator, initial=(0.1, 1.0, 1.5), seeds=(1, 2, 3, 7))
    final = np.array([run.trajectories.theta[-1, :, 0] for run in runs])
    assert all(np.all(run.stable) for run in runs)
    # within 5 % of 0.55 kg (plain RLS on the filtered velocities: -0.39 kg, docs/testbed.md)
    np.testing.assert_allclose(final, 0.55, rtol=0.05)
    # tracking no worse than the printed filter's run (fig6.9-printed-filter, docs/observers.md:
    # max |e| 0.127 rad, steady 1.3e-3 rad)
    assert max(float(np.max(run.max_error)) for run in runs) < 0.127
    assert max(float(np.max(run.steady_state_error)) for run in runs) < 1.3e-3


def test_joint_ekf_from_positions_only_on_the_chapter4_simulation():
    # cases/flexlink.yaml, Figure 4.5 (ZOH plant, M_L = 0.5, M_L-hat(0) = 0.1): the controller sees
    # the hub angle and the mode only (no velocities), noise-free; the joint EKF recovers both
    # velocities and M_L, and the loop tracks as with every state measured
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.observe.setup import observer_setup
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    case = load_case("cases/flexlink.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    spec = replace(build_run(case, analysis, compiled, "fig4.5"), steps=120)
    reference = reference_function(case, spec)
    exact = run_batch(spec, compiled, reference)
    observer = ObserverOptions(type="joint-ekf", measured=("x1", "x3"), model="zoh", Q=(1e-14, 1e-9, 1e-14, 1e-9), R=(1e-12, 1e-12), P0=1e-10, parameter_P0=1.0)
    setup = observer_setup(analysis, compiled, observer, EstimatorOptions(type="none"), substeps=spec.substeps)
    run = run_batch(replace(spec, observer=setup), compiled, reference)
    tr = run.trajectories
    # the observer's model is the plant (same RK4): the estimate converges to the truth, 0.5 kg,
    # closer than RLS on the Euler regressor with exact states (0.4979 at 600 samples)
    assert tr.theta[-1, 0, 0] == pytest.approx(0.5, rel=1e-3)
    assert np.max(np.abs(tr.x_hat - tr.x)[20:]) < 1e-4
    assert run.max_error[0] <= 1.05 * exact.max_error[0]


def _link_observer(testbed):
    """The link behind the ZOH, measured in x1 and x3: (spec, model, true values, period, the dlqe gain at rest)."""
    from dtctl.observe.design import kalman_filter_gain
    from dtctl.observe.model import build_observer_model
    from dtctl.observe.options import MEASUREMENT_COVARIANCE, PROCESS_COVARIANCE
    from dtctl.sim.observer import covariance_matrix

    analysis = testbed[1]
    spec = _spec(testbed, (0.55,), 10)
    model = build_observer_model(analysis, ["x1", "x3"], "zoh", substeps=spec.testbed.substeps)
    values = spec.plant_values[0]
    T = float(spec.period[0])
    A = model.predict(np.zeros((1, 4)), np.zeros(1), values[None, :], np.array([T]))[1][0]
    K, _, _ = kalman_filter_gain(A, model.measurement_matrix(), covariance_matrix(PROCESS_COVARIANCE, 4), covariance_matrix(MEASUREMENT_COVARIANCE, 2))
    return spec, model, values, T, K


def test_observer_loop_at_rest_on_the_link(testbed):
    # the link behind the ZOH with the dlqe gain at rest: with the controller's M_L true the
    # linearized (x, x_hat) loop separates into the exact-state loop and the observer error
    from dtctl.observe.analysis import observer_loop

    compiled = testbed[2]
    spec, model, values, T, K = _link_observer(testbed)
    exact = observer_loop(compiled, model, spec.alpha, K, values, values, np.zeros(4), T)
    # central differences with h ~ 1e-6 on an O(1) map: eigenvalues to ~1e-9 (dtctl.numeric.loop's bound)
    assert exact.separation_mismatch < 1e-7
    assert exact.radius == pytest.approx(max(exact.plain_radius, exact.observer_radius), abs=1e-8)
    assert exact.observer_radius < 1.0 and exact.radius < 1.0
    wrong = values.copy()
    wrong[compiled.unknown_index] = 1.5
    coupled = observer_loop(compiled, model, spec.alpha, K, values, wrong, np.zeros(4), T)
    assert coupled.separation_mismatch > 1e-3  # a wrong M_L in the law couples the blocks
    assert coupled.radius < 1.0


def _one_point_jacobian(compiled, model, alpha, K, plant_values, controller_values, x_rest, T):
    """The (x, x_hat) loop's Jacobian as observer_loop computed it until session 13: one perturbed point per call."""
    from dtctl.sim.controllers import LinearizingLaw

    n = compiled.n
    law = LinearizingLaw(compiled, np.asarray(alpha, dtype=float))
    plant_row, ctrl_row, period = plant_values[None, :], controller_values[None, :], np.array([T])
    y_m = np.full((1, compiled.g + 1), float(compiled.output(x_rest[None, :], plant_row)[0]))
    C = model.measurement_matrix()

    def full(z):
        x, xh = z[:n], z[n:]
        u, _ = law.input(xh[None, :], y_m, ctrl_row, np.zeros(1))
        x_next = model.predict(x[None, :], u, plant_row, period)[0][0]
        pred = model.predict(xh[None, :], u, ctrl_row, period)[0][0]
        return np.concatenate([x_next, pred + K @ (C @ x_next - C @ pred)])

    z0 = np.concatenate([x_rest, x_rest])
    J = np.empty((2 * n, 2 * n))
    for j in range(2 * n):
        h = 1e-6 * (1.0 + abs(z0[j]))
        e = np.zeros(2 * n)
        e[j] = h
        J[:, j] = (full(z0 + e) - full(z0 - e)) / (2.0 * h)
    return J


@pytest.mark.parametrize("estimate", [0.55, 1.5])  # the true M_L (separated blocks), a wrong one (coupled)
def test_the_batched_jacobian_is_the_one_point_central_differences(testbed, estimate):
    # observer_loop evaluates all its points (the loop's 4n perturbed, the exact-state loop's 2n, the rest
    # point) in one call of the law and one of the model; the step functions are
    # element-wise over the batch, so each row is the one-point call's arithmetic. Where numpy's
    # vector loops round a transcendental function differently by the array's length, one ulp of an
    # O(1) state (2.2e-16) divided by 2h (2e-6) is 1.1e-10 in an entry: hence atol 1e-9.
    from dtctl.observe.analysis import observer_loop

    compiled = testbed[2]
    spec, model, values, T, K = _link_observer(testbed)
    law_values = values.copy()
    law_values[compiled.unknown_index] = estimate
    x_rest = np.zeros(4)
    loop = observer_loop(compiled, model, spec.alpha, K, values, law_values, x_rest, T)
    reference = _one_point_jacobian(compiled, model, spec.alpha, K, values, law_values, x_rest, T)
    assert np.abs(reference).max() > 0.5  # a Jacobian with entries of order one (the loop's A blocks)
    np.testing.assert_allclose(loop.jacobian, reference, rtol=0, atol=1e-9)


def test_the_case_file_scenarios_build_their_observers(testbed):
    # cases/flexlink-testbed.yaml: the case-level block (type filter, plain RLS) leaves every old
    # scenario without an observer (so they run as before, fig6.4 on the kernel); the issue-15
    # endings get theirs, merged key by key over the case's covariances
    from dtctl.sim.backend import kernel_supports
    from dtctl.sim.scenario import build_run

    case, analysis, compiled = testbed
    old = [name for name in case.spec.scenarios if not name.endswith(("-ekf", "-joint", "-luenberger", "-filtered-rls"))]
    assert all(build_run(case, analysis, compiled, name).observer is None for name in old)
    assert kernel_supports(build_run(case, analysis, compiled, "fig6.4"))
    expected = {"-ekf": ("ekf", "filtered-rls"), "-joint": ("joint-ekf", "none"), "-luenberger": ("luenberger", "filtered-rls"), "-filtered-rls": ("filter", "filtered-rls")}
    names = [f + e for f in ("fig6.9", "fig6.10", "fig6.11") for e in expected if f == "fig6.9" or e in ("-joint", "-filtered-rls")]
    assert set(names) == {n for n in case.spec.scenarios if n.startswith(("fig6.9-", "fig6.10-", "fig6.11-")) and n != "fig6.9-printed-filter"}
    for name in names:
        kind, estimation = expected[name[name.index("-"):]]
        setup = build_run(case, analysis, compiled, name).observer
        assert (setup.observer.type, setup.estimation.type) == (kind, estimation)
        assert setup.observer.R == (3.29e-10, 5.21e-7) and setup.estimation.bandwidth == 5.0
        assert (setup.model is None) == (kind == "filter")
    assert build_run(case, analysis, compiled, "fig6.12-joint").observer.observer.type == "joint-ekf"
    # the observer loop at rest of fig6.9-luenberger (the dlqe gain, the law's M_L-hat(0) = 0.1):
    # docs/observers.md's row for the controller's M_L = 0.1 (radius 0.999621, observer 0.967,
    # blocks coupled by the wrong M_L); finite differences: eigenvalues to ~1e-9
    from dtctl.observe.analysis import scenario_observer_loop

    loop = scenario_observer_loop(build_run(case, analysis, compiled, "fig6.9-luenberger"), compiled)
    assert loop["radius"] == pytest.approx(0.999621, abs=2e-6) and loop["plain_radius"] == pytest.approx(0.999646, abs=2e-6)
    assert loop["observer_radius"] == pytest.approx(0.967, abs=1e-3) and loop["separation_mismatch"] > 1e-2
    assert scenario_observer_loop(build_run(case, analysis, compiled, "fig6.9-joint"), compiled) is None
