"""Thesis Table 4.1: the one-mode adaptive design (T = 0.005, beta1 = 1, ZOH) on plants with 1, 2, 3 modes.

The controller case is the builder's m = 1 case (cases/flexlink-m1.yaml); the plants
are the builder's m = 1, 2, 3 models, so every plant shares the controller's constants and
normalization and differs only by the modes the design ignores (docs/table4.1.md).

Independent checks: the linearized loop on the controller's own Euler model must have the
tracking poles and the zero dynamics as eigenvalues (Definition 3.1, eq 2.18); the exact ZOH
against scipy's cont2discrete; the linearized law against finite differences of the engine's
law; the linearized ZOH loop of cases/flexlink.yaml against the figures of docs/reproduction.md
(computed there by finite differences of one RK4 period, a different method); the zero-dynamics
bounds against the invariant zeros of the Rosenbrock pencil (test_flexlink_builder.py).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import yaml
from conftest import CASES, analysis, loaded
from test_flexlink_builder import invariant_zeros

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.case.published import published_checks
from dtctl.models.flexlink import flexlink_case
from dtctl.studies.table41 import (
    closed_loop_at_rest,
    controller_case_yaml,
    first_crossing,
    law_gain,
    linear_plant,
    scan,
    table_metrics,
    zoh_matrices,
)
from dtctl.numeric.compile import compile_model
from dtctl.sim.controllers import LinearizingLaw
from dtctl.sim.scenario import simulate
from dtctl.testing.spectra import assert_same_spectrum

MULTIMODE = CASES  # the multi-mode cases live in cases/ (moved from cases/multimode/, issue 13)
ML = 0.5


@pytest.fixture(scope="module")
def controller():
    """(case, analysis, compiled) of the controller case."""
    case = load_case(MULTIMODE / "flexlink-m1.yaml")
    result = analyze(case)
    return case, result, compile_model(result)


@pytest.fixture(scope="module")
def plants(controller):
    """The plants m = 1, 2, 3 linearized at rest (M_L = 0.5)."""
    case = controller[0]
    cases = {1: case, 2: load_case(MULTIMODE / "flexlink-m2.yaml"), 3: load_case(MULTIMODE / "flexlink-m3.yaml")}
    return {m: linear_plant(c, {"ML": ML}) for m, c in cases.items()}


@pytest.fixture(scope="module")
def table_runs(controller):
    """Table 4.1's runs: m = 1 over the whole reference, m = 2, 3 over the first move (3.2 s)."""
    case, result, compiled = controller
    full = {1: simulate(case, result, "table4.1-m1", compiled=compiled)}
    short = {m: _first_move(case, result, compiled, f"table4.1-m{m}") for m in (2, 3)}
    return full, short


def _first_move(case, result, compiled, name, steps=640):
    """A recorded run of scenario ``name`` over its first ``steps`` samples (batch engine, B = 1)."""
    from dataclasses import replace

    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    spec = replace(build_run(case, result, compiled, name), steps=steps)
    return run_batch(spec, compiled, reference_function(case, spec))


# ---------------------------------------------------------------- the case file

def test_controller_case_is_the_generators_output_on_the_builders_one_mode_model():
    text = (MULTIMODE / "flexlink-m1.yaml").read_text()
    assert text == controller_case_yaml()
    document = yaml.safe_load(text)
    for key, value in flexlink_case(modes=1, design_T=0.005, name="flexlink-m1").items():
        assert document[key] == value, key  # the model is the builder's, untouched
    spec = load_case(MULTIMODE / "flexlink-m1.yaml").spec
    assert spec.design == {"T": 0.005, "beta1": 1.0}
    assert spec.scenarios["table4.1-m2"].plant_case == "flexlink-m2.yaml"
    assert spec.scenarios["table4.1-m3"].plant_case == "flexlink-m3.yaml"
    for m in (1, 2, 3):  # the table's runs at its settings, 10 s of the case reference
        run = spec.scenarios[f"table4.1-m{m}"]
        assert run.design == {"T": 0.005, "beta1": 1.0} and run.steps == 2000 and run.plant == "zoh"
    assert spec.estimator.P0 == 1 and spec.estimator.initial == {"ML": 0.1}
    assert document["published"]["table"] == "4.1" and len(published_checks(load_case(MULTIMODE / "flexlink-m1.yaml"))) == 19


# ---------------------------------------------------------------- the linearized loop at rest

@pytest.mark.parametrize("T, beta1", [(0.005, 1.0), (0.01, 1.3)])
def test_loop_on_its_own_euler_model_has_the_tracking_poles_and_the_zero_dynamics(controller, plants, T, beta1):
    # Feedback linearization of the Euler model: the closed loop at rest is the tracking-error
    # dynamics z^2 + alpha1 z + alpha2 (poles 0.45, 0.5) and the zero dynamics E (eq 4.47).
    _, result, compiled = controller
    loop = closed_loop_at_rest(result, plants[1], T, beta1, ML, plant="euler")
    values = compiled.nominal_values.copy()
    names = [s.name for s in compiled.value_symbols]
    values[names.index("T")], values[names.index("beta1")] = T, beta1
    E = compiled.functions["zero_jacobian"](*values).reshape(2, 2)
    expected = np.concatenate([[0.45, 0.5], np.linalg.eigvals(E)])
    assert_same_spectrum(loop.eigenvalues, expected, atol=1e-9)  # matched, not sorted (issue 11)


def test_zoh_matrices_are_scipys_cont2discrete(plants):
    linear = plants[3]
    Ad, Bd = zoh_matrices(linear.Ac, linear.Bc, 0.005)
    reference = scipy.signal.cont2discrete((linear.Ac, linear.Bc, np.eye(8), np.zeros((8, 1))), 0.005, method="zoh")
    assert np.allclose(Ad, reference[0], rtol=0, atol=1e-12 * np.abs(Ad).max())
    assert np.allclose(Bd, reference[1], rtol=0, atol=1e-12 * np.abs(Bd).max())


def test_linearized_law_is_the_engines_law_to_first_order(controller):
    _, result, compiled = controller
    gain = law_gain(result, {"T": 0.005, "beta1": 1.0, "ML": ML})
    law = LinearizingLaw(compiled, np.asarray(result.tracking.alpha))
    h = 1e-6  # central differences: truncation ~h^2 |u'''|, rounding ~1e-16 |u|/h; friction is tanh(50 x2)
    x = np.vstack([h * np.eye(4), -h * np.eye(4)])
    values = np.tile(compiled.nominal_values, (8, 1))
    u, held = law.input(x, np.zeros((8, 3)), values, np.zeros(8))
    assert not held.any()
    assert np.allclose((u[:4] - u[4:]) / (2 * h), gain, rtol=1e-6, atol=1e-6 * np.abs(gain).max())


def test_printed_case_zoh_loop_matches_docs_reproduction():
    # docs/reproduction.md, from finite differences of one RK4 period (40 substeps):
    # rho = 1.00345 at T = 0.02, beta1 = 1.4; 0.99858 (Fig 4.8); 0.99774 (Fig 4.9); unstable for beta1 > 1.341 at T = 0.02
    case, result = loaded("flexlink"), analysis("flexlink")
    linear = linear_plant(case, {"ML": ML})
    assert closed_loop_at_rest(result, linear, 0.02, 1.4).spectral_radius == pytest.approx(1.00345, abs=5e-6)
    assert closed_loop_at_rest(result, linear, 0.005, 1.4).spectral_radius == pytest.approx(0.99858, abs=5e-6)
    assert closed_loop_at_rest(result, linear, 0.02, 1.1).spectral_radius == pytest.approx(0.99774, abs=5e-6)
    threshold = first_crossing(lambda b: closed_loop_at_rest(result, linear, 0.02, b).spectral_radius, 1.0, 1.6, points=13, tolerance=1e-4)
    assert threshold == pytest.approx(1.341, abs=1e-3)


def _bound(radius, lower, upper, points, tolerance):
    return first_crossing(radius, lower, upper, points=points, tolerance=tolerance)


def test_small_signal_bounds_tighten_with_the_number_of_modes(controller, plants):
    # At rest with the estimate at the truth: the beta1 bound (T = 0.005) and the T bound
    # (beta1 = 1) of the ZOH loop, to 1e-3 and 1e-5.  Thesis Table 4.1, last row: the
    # conditions "occur for lower values of beta1 and T when m is increased".
    result = controller[1]
    beta1_bound, T_bound = {}, {}
    for m, linear in plants.items():
        beta1_bound[m] = _bound(lambda b, lin=linear: closed_loop_at_rest(result, lin, 0.005, b).spectral_radius, 1.0, 1.6, 13, 1e-3)
        T_bound[m] = _bound(lambda T, lin=linear: closed_loop_at_rest(result, lin, T, 1.0).spectral_radius, 0.004, 0.024, 11, 1e-5)
    assert 1.436 < beta1_bound[1] < 1.442  # the Euler zero-dynamics bound is 1.4387 (eq 4.48 with the builder's numbers)
    assert 1.140 < beta1_bound[2] < 1.152 and 1.132 < beta1_bound[3] < 1.146
    assert 0.0181 < T_bound[1] < 0.0184  # the Euler bound D2/k2 = 0.0275: the ZOH tightens it
    assert 0.0058 < T_bound[2] < 0.0060 and 0.0058 < T_bound[3] < 0.0060
    assert beta1_bound[1] > beta1_bound[2] > beta1_bound[3] and T_bound[1] > 3 * T_bound[2]
    # the table's own setting T = 0.005, beta1 = 1 is inside every bound
    assert all(closed_loop_at_rest(result, linear, 0.005, 1.0).spectral_radius < 1 for linear in plants.values())


def test_with_the_friction_saturated_the_beta1_bound_is_where_runs_diverge(controller):
    # While the hub moves the Coulomb friction is saturated: its slope 238.5 N m s at rest is gone
    # (Fc = 0 in plant and law).  The beta1 bounds of that loop, 1.438, 1.273, 1.243, are where the
    # nominal-law runs of docs/table4.1.md start to diverge (1.44, 1.28, 1.25 on a 0.01 grid); the
    # bounds at rest (1.439, 1.146, 1.139) are where the error stops settling in the final hold.
    case, result, compiled = controller
    saturated = {"Fc": 0.0}
    cases = {1: case, 2: load_case(MULTIMODE / "flexlink-m2.yaml"), 3: load_case(MULTIMODE / "flexlink-m3.yaml")}
    for m, expected in ((1, 1.438), (2, 1.273), (3, 1.243)):
        linear = linear_plant(cases[m], {"ML": ML, **saturated})
        bound = _bound(lambda b, lin=linear: closed_loop_at_rest(result, lin, 0.005, b, overrides=saturated).spectral_radius, 1.0, 1.6, 13, 1e-3)
        assert bound == pytest.approx(expected, abs=2e-3)
        # the nominal law on each side of it, 0.03 away: 2 s (the divergences come within 1.5 s)
        run = scan(case, result, compiled, f"hold-m{m}", [0.005, 0.005], [bound - 0.03, bound + 0.03], seconds=2.0, controller="nominal")
        assert run.stable.tolist() == [True, False], m


def test_the_m_mode_euler_models_are_not_minimum_phase_at_the_tables_period():
    # Their own zero dynamics (designing with m modes): forward Euler keeps the mode-i zeros
    # inside the unit circle only for T below ~2 D2/k2_i-like bounds: 1.82 ms for m = 2 and
    # 0.12 ms for m = 3 (docs/table4.1.md, from the analysis), so the thesis designs with m = 1.
    assert np.abs(invariant_zeros(1, T=0.005)).max() < 1
    for m, bound in ((2, 1.818e-3), (3, 1.206e-4)):
        assert np.abs(invariant_zeros(m, T=0.995 * bound)).max() < 1 < np.abs(invariant_zeros(m, T=1.005 * bound)).max()
        assert np.abs(invariant_zeros(m, T=0.005)).max() > 1


# ---------------------------------------------------------------- closed-loop runs

def test_the_one_mode_plant_under_its_own_design_converges(table_runs):
    metrics = table_metrics(table_runs[0][1])
    assert metrics["stable"] and metrics["held_steps"] == 0
    assert metrics["steady_state_e1"] < 1e-4  # last second (final hold): 3.4e-5 rad, from 5e-5 during the moves
    assert abs(metrics["final_estimate"] - ML) < 0.005  # 0.4994 after 10 s from M_L-hat(0) = 0.1
    assert metrics["max_eta1"] == metrics["max_x3"]  # eta1 = x3 for m = 1 (thesis prints 0.847 vs 0.7764)


def test_two_and_three_mode_plants_stay_stable_and_the_tip_error_grows_with_m(table_runs):
    full, short = table_runs
    first_move = 640
    tip = {1: np.nanmax(np.abs(full[1].batch.trajectories.outputs[:first_move, 0, 0] - full[1].batch.trajectories.y_m[:first_move, 0]))}
    for m in (2, 3):
        run = short[m]
        assert run.stable[0]
        trajectories = run.trajectories
        tip[m] = np.nanmax(np.abs(trajectories.outputs[:, 0, 0] - trajectories.y_m[:, 0]))
    # Thesis: max e_t is higher for m = 2 and m = 3 than for m = 1.  dtctl: 0.0804, 0.0828, 0.0847
    # rad over the first move (the extra modes add tip deflection the design does not see).
    assert tip[1] < tip[2] < tip[3]
    assert tip[2] / tip[1] > 1.02 and tip[3] / tip[1] > 1.04


def test_instability_thresholds_in_beta1_fall_with_m(controller):
    # The last row of Table 4.1 at T = 0.005 (thesis: beta1 >= 1.4, 1.3, 1.2 for m = 1, 2, 3).
    # dtctl's 30 s scans with the adaptive law (docs/table4.1.md, grid 0.01): every run diverges
    # from beta1 = 1.44, 1.29, 1.24, every run settles up to 1.43, 1.22, 1.15.  Here one second
    # on each side: the divergences come within 0.5 s.
    case, result, compiled = controller
    for m, below, above in ((1, 1.40, 1.44), (2, 1.22, 1.30), (3, 1.15, 1.30)):
        run = scan(case, result, compiled, f"hold-m{m}", [0.005, 0.005], [below, above], seconds=1.0)
        assert run.stable.tolist() == [True, False], m
        assert 0 < run.unstable_at[1] < 100


def test_the_sampling_period_bound_falls_with_m(controller):
    # beta1 = 1, the nominal law: two modes diverge from T = 0.0175 (step 819, 14 s) and at
    # T = 0.02 within 420 steps, where one mode only oscillates (stick-slip, T >= 0.02) and
    # T = 0.015 stays bounded for two modes.  Thesis: T >= 0.02 for m = 1 and 2.
    case, result, compiled = controller
    two = scan(case, result, compiled, "hold-m2", [0.015, 0.02], [1.0, 1.0], seconds=10.0, controller="nominal")
    assert two.stable.tolist() == [True, False] and two.unstable_at[1] < 450
    one = scan(case, result, compiled, "hold-m1", [0.02], [1.0], seconds=10.0, controller="nominal")
    assert one.stable.tolist() == [True]
