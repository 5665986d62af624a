"""The closed-loop engine: plants, guards, metrics, and the simulate CLI (first part of the simulate issue)."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES, analysis, loaded

from dtctl.cli.main import cli
from dtctl.numeric.compile import compile_model
from dtctl.sim.engine import run_batch
from dtctl.sim.scenario import build_run, reference_function, simulate


def _compiled(name):
    return compile_model(analysis(name))


def test_compiled_map_equals_sympy_map():
    # lambdify(cse) of the flexible link against a direct sympy evaluation at a random state
    case = loaded("flexlink")
    compiled = _compiled("flexlink")
    model = case.model
    rng = np.random.default_rng(1)
    x = rng.uniform(-0.5, 0.5, size=(3, 4))
    u = rng.uniform(-5, 5, size=3)
    values = np.tile(compiled.nominal_values, (3, 1))
    mine = compiled.map(x, u, values)
    for b in range(3):
        point = {**dict(zip(model.states, x[b])), model.input: u[b], **model.values}
        exact = np.array([float(e.evalf(subs=point)) for e in model.f])
        np.testing.assert_allclose(mine[b], exact, rtol=1e-12, atol=1e-14)


def test_nominal_law_with_exact_parameters_has_zero_steady_state_error():
    # eq 3.4: with theta known, e(k+2) + a1 e(k+1) + a2 e(k) = 0, so e -> 0 (poles 0.9: 0.9^540 ~ 1e-25)
    for name in ("ch3-partial", "ch2-full"):
        result = simulate(loaded(name), analysis(name), "nominal")
        data = result.run_dict()
        assert data["stable"]
        assert data["steady_state_error"] < 1e-9


def test_ch3_adaptive_converges_and_nominal_120_diverges():
    case, result = loaded("ch3-partial"), analysis("ch3-partial")
    adaptive = simulate(case, result, "adaptive-120").run_dict()
    assert adaptive["stable"] and adaptive["steady_state_error"] < 1e-3 and adaptive["estimation_error"] < 1e-2
    nominal = simulate(case, result, "nominal-120").run_dict()
    assert not nominal["stable"] and nominal["unstable_at"] is not None
    assert nominal["max_error"] is None  # an unstable run reports no magnitudes


def test_estimation_error_tends_to_zero_with_the_horizon():
    # longer horizon, smaller final estimation error (ch3 adaptive, +30 %)
    case, result = loaded("ch3-partial"), analysis("ch3-partial")
    compiled = _compiled("ch3-partial")
    errors = []
    for steps in (150, 600, 2400, 9600):
        spec = replace(build_run(case, result, compiled, "adaptive-30"), steps=steps, record=False)
        errors.append(float(run_batch(spec, compiled, reference_function(case, spec)).estimation_error[0]))
    assert errors[0] > errors[1] > errors[2] > errors[3]
    assert errors[3] < 0.4 * errors[2]  # roughly 1/k: 5.9e-4 at 2400 steps, 1.5e-4 at 9600


def test_batch_runs_equal_single_runs_and_divergence_is_per_run():
    case, result = loaded("ch3-partial"), analysis("ch3-partial")
    compiled = _compiled("ch3-partial")
    spec = build_run(case, result, compiled, "nominal", batch=3, record=False)
    truth = spec.plant_values.copy()
    truth[1, compiled.unknown_index] *= 2.2  # run 1 diverges (nominal law at +120 %)
    truth[2, compiled.unknown_index] *= 1.1
    spec = replace(spec, plant_values=truth)
    batch = run_batch(spec, compiled, reference_function(case, spec))
    assert list(batch.stable) == [True, False, True]
    for b in (0, 2):
        single = replace(spec, x0=spec.x0[b:b + 1], plant_values=truth[b:b + 1], controller_values=spec.controller_values[b:b + 1],
                         theta0=spec.theta0[b:b + 1], period=spec.period[b:b + 1])
        alone = run_batch(single, compiled, reference_function(case, single))
        np.testing.assert_allclose(batch.max_error[b], alone.max_error[0], rtol=1e-13)


def test_zoh_rk4_agrees_with_solve_ivp_and_converges_at_fourth_order():
    """RK4 against DOP853 (rtol 1e-11) on the flexible link, 100 samples of T = 0.01, closed loop.

    The friction 4.77 tanh(50 x2) makes the hub fast: d(Fri)/dx2 = 238.5 N m s over an
    effective inertia ~0.53 kg m^2 gives an eigenvalue near -450 1/s, so with 10 substeps
    (h = 1e-3, h|lambda| ~ 0.45) RK4's relative error is ~1e-5: we assert 5e-5 of the state
    scale, and that 40 substeps cut the error by more than 50 (4th order: 4^4 = 256).
    """
    case, result = loaded("flexlink"), analysis("flexlink")
    compiled = _compiled("flexlink")
    spec = replace(build_run(case, result, compiled, "fig4.5"), steps=100)
    ref = run_batch(replace(spec, plant="zoh-reference"), compiled, reference_function(case, spec)).trajectories.x
    coarse = run_batch(spec, compiled, reference_function(case, spec)).trajectories.x
    fine = run_batch(replace(spec, substeps=40), compiled, reference_function(case, spec)).trajectories.x
    scale = np.max(np.abs(ref), axis=(0, 1))
    coarse_error = np.max(np.abs(coarse - ref), axis=(0, 1)) / scale
    fine_error = np.max(np.abs(fine - ref), axis=(0, 1)) / scale
    assert np.all(coarse_error < 5e-5), coarse_error
    assert np.all(fine_error < coarse_error / 50), (coarse_error, fine_error)


def test_zero_dynamics_verdict_follows_the_jury_bound():
    # T above D2/k2 = 0.0229 makes the zero dynamics unstable whatever a finite run shows
    case, result = loaded("flexlink"), analysis("flexlink")
    compiled = _compiled("flexlink")
    spec = build_run(case, result, compiled, "fig4.4", batch=2, record=False)
    values = spec.plant_values.copy()
    T = compiled.value_symbols.index(case.model.symbol("T"))
    values[:, T] = [0.02, 0.025]
    radius = compiled.zero_dynamics_radius(values)
    assert radius[0] < 1.0 < radius[1]


def test_flexlink_adaptive_estimate_converges_to_the_payload():
    case, result = loaded("flexlink"), analysis("flexlink")
    for name in ("fig4.4", "fig4.5"):
        data = simulate(case, result, name).run_dict()
        assert data["stable"] and data["zero_dynamics_stable"]
        assert data["estimation_error"] < 0.01  # M_L-hat -> 0.5 from 0.1


def test_simulate_cli_writes_documented_csv_and_json(tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["simulate", str(CASES / "ch3-partial.yaml"), "--scenario", "adaptive", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    run = data["scenarios"]["adaptive"]
    assert set(run) >= {"controller", "plant", "stable", "steps", "unstable_at", "zero_dynamics_stable", "max_error",
                        "steady_state_error", "max_input", "estimation_error", "outputs"}
    with open(out / "ch3-partial-adaptive.csv") as stream:
        rows = list(csv.reader(stream))
    assert rows[0][:10] == ["k", "t", "y", "y_m", "e", "u", "x1", "x2", "x3", "x4"]
    assert rows[0][10:] == ["theta_hat_theta1", "theta_hat_theta2", "theta_hat_theta3", "theta_hat_theta4", "eta1", "eta2"]
    assert len(rows) == 1 + 601
    saved = json.loads((out / "ch3-partial-adaptive.json").read_text())
    assert saved["max_error"] == pytest.approx(run["max_error"])
    assert not list(out.glob(".*.tmp"))  # no half-written file left behind


def test_simulate_unknown_scenario_is_a_usage_error(tmp_path):
    result = CliRunner().invoke(cli, ["simulate", str(CASES / "ch3-partial.yaml"), "--scenario", "nope", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "no scenario named 'nope'" in result.stderr


def test_rls_lyapunov_function_does_not_increase_along_a_run():
    """Eq 2.12 along a closed-loop run: V = theta_tilde' P^-1 theta_tilde is non-increasing.

    The recorded states and inputs of the ch3 adaptive run (+30 %) are fed again through the
    regressor and the RLS update, and the recomputed estimates must equal the run's; V is
    then checked step by step (relative slack 1e-9 for rounding).
    """
    from dtctl.sim.estimators import rls_init, rls_lyapunov, rls_update

    case, result = loaded("ch3-partial"), analysis("ch3-partial")
    compiled = _compiled("ch3-partial")
    run = simulate(case, result, "adaptive-30", compiled=compiled)
    tr, spec = run.batch.trajectories, run.spec
    theta_true = spec.plant_values[:, compiled.unknown_index]
    state = rls_init(spec.theta0, spec.P0, 1)
    previous = float(rls_lyapunov(state, theta_true)[0])
    for k in range(spec.steps):
        obs, psi_t = compiled.regressor(tr.x[k], tr.u[k], tr.x[k + 1], spec.controller_values)
        state = rls_update(state, psi_t, obs, spec.R)
        np.testing.assert_allclose(state.theta, tr.theta[k + 1], rtol=1e-12, atol=1e-15)
        value = float(rls_lyapunov(state, theta_true)[0])
        assert value <= previous * (1 + 1e-9) + 1e-300, (k, value, previous)
        previous = value
