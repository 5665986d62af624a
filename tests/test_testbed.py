"""The emulated DSP test-bed (thesis Chapter 6, ``plant: testbed``) and cases/flexlink-testbed.yaml.

Each experiment of section 6.3 is a scenario of the case; what the thesis
observed is asserted where the emulation reproduces it, and where it does
not the test pins down what the emulation does instead (with the reason).
"""

from __future__ import annotations

import json
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES, analysis, loaded

from dtctl.case.loader import load_case
from dtctl.case.testbed_spec import TestbedSpec, merge_testbed
from dtctl.cli.main import cli
from dtctl.errors import CaseError
from dtctl.numeric.compile import compile_model
from dtctl.sim.controllers import LinearizingLaw
from dtctl.sim.engine import run_batch
from dtctl.sim.plants import ZohPlant
from dtctl.sim.scenario import build_run, reference_function, simulate
from dtctl.sim.testbed import (
    law_input_float32,
    make_testbed_plant,
    operation_count,
    resolve_testbed,
    rls_flops,
    sliding_loop_radius,
)

CASE = "flexlink-testbed"
ML = 0.55  # the true payload of every Chapter 6 experiment
F32 = np.float32


@cache
def _compiled():
    return compile_model(analysis(CASE))


@cache
def shipped(name: str):
    """A shipped scenario's result (each run once per test session)."""
    return simulate(loaded(CASE), analysis(CASE), name, compiled=_compiled())


def variant(name: str, *, board=None, **changes):
    """Run scenario ``name`` with RunSpec ``changes`` and TestbedConfig ``board`` changes."""
    case, compiled = loaded(CASE), _compiled()
    spec = build_run(case, analysis(CASE), compiled, name, batch=changes.pop("batch", 1))
    if board:
        spec = replace(spec, testbed=replace(spec.testbed, **board))
    spec = replace(spec, **changes)
    return spec, run_batch(spec, compiled, reference_function(case, spec))


def _estimate(result, k=-1):
    return float(result.batch.trajectories.theta[k, 0, 0])


# --- configuration --------------------------------------------------------------------------

def test_defaults_are_the_thesis_board():
    config = resolve_testbed(TestbedSpec(), loaded(CASE))
    assert config.period == 0.005 and config.float32 and not config.delay and config.noise
    assert config.actuator.torque_limit == pytest.approx(35.25)  # 0.1175 x 6 x 50 (the thesis prints 32.25)
    assert config.encoder.counts == 2000 and config.encoder.bits == 16 and config.encoder.gear == 50
    assert config.camera.range == 0.25 and config.camera.adc.full_scale == 3.0 and config.camera.adc.bits == 16
    assert (config.camera.noise_near, config.camera.noise_knee, config.camera.noise_far) == (0.0025, 0.10, 0.01)
    assert config.filter_type == "printed" and (config.filter_gain, config.filter_pole) == (9.09091, 0.9802)
    assert config.tip_factor == 2.0  # phi1L of the case
    assert (config.hub, config.mode, config.velocities) == (0, 2, ((1, 0), (3, 2)))
    assert config.capacity(0.005) == pytest.approx(166_500)  # 33.3 MFLOPS x 1/200 s


def test_scenario_block_overrides_the_case_block_key_by_key():
    case_block = TestbedSpec.model_validate({"filter": {"type": "tustin", "bandwidth": 200}, "seed": 1})
    scenario_block = TestbedSpec.model_validate({"filter": {"type": "printed"}, "camera": {"bits": 12}})
    merged = merge_testbed(case_block, scenario_block)
    assert merged.filter.type == "printed" and merged.filter.bandwidth == 200 and merged.seed == 1
    assert merged.camera.bits == 12 and merged.camera.range == 0.25
    spec = build_run(loaded(CASE), analysis(CASE), _compiled(), "fig6.9-printed-filter")
    assert spec.testbed.filter_type == "printed" and spec.testbed.seed == 1
    assert build_run(loaded(CASE), analysis(CASE), _compiled(), "fig6.9").testbed.filter_type == "tustin"


def test_the_testbed_samples_at_its_period():
    spec = build_run(loaded(CASE), analysis(CASE), _compiled(), "fig6.9")
    column = [s.name for s in _compiled().value_symbols].index("T")
    assert spec.period[0] == 0.005 and spec.plant_values[0, column] == 0.005 == spec.controller_values[0, column]
    assert spec.substeps == 5  # RK4 steps of 1 ms, as the ZOH plant's 10 steps at T = 0.01


def _case_variant(tmp_path, old: str, new: str):
    text = (CASES / f"{CASE}.yaml").read_text()
    assert old in text
    path = tmp_path / "variant.yaml"
    path.write_text(text.replace(old, new))
    return load_case(path)


@pytest.mark.parametrize(
    ("old", "new", "where"),
    [
        ("fig6.4:  {controller: adaptive, plant: zoh, steps: 700}", "fig6.4:  {controller: adaptive, plant: zoh, steps: 700, testbed: {seed: 2}}", "scenarios.fig6.4.testbed"),
        ("fig6.9:  {controller: adaptive, plant: testbed, steps: 700}", "fig6.9:  {controller: adaptive, plant: testbed, steps: 700, design: {T: 0.01}}", "scenarios.fig6.9.design.T"),
        ("fig6.9:  {controller: adaptive, plant: testbed, steps: 700}", "fig6.9:  {controller: adaptive, plant: testbed, steps: 700, testbed: {camera: {state: x9}}}", "scenarios.fig6.9.testbed.camera.state"),
        ("  seed: 1\n", "  seed: 1\n  camera: {tip_factor: nothere}\n", "testbed.camera.tip_factor"),
        ("  seed: 1\n", "  seed: 1\n  velocities: {x2: x4}\n", "testbed.velocities.x2"),
    ],
)
def test_bad_testbed_settings_are_case_errors(tmp_path, old, new, where):
    case = _case_variant(tmp_path, old, new)
    name = "fig6.4" if "fig6.4" in where else "fig6.9"
    with pytest.raises(CaseError) as info:
        build_run(case, analysis(CASE), _compiled(), name)
    assert where in str(info.value)


def test_schema_errors_name_the_key(tmp_path):
    with pytest.raises(CaseError) as info:
        _case_variant(tmp_path, "  seed: 1\n", "  seed: 1\n  camera: {range: -1}\n")
    assert "testbed.camera.range" in str(info.value)
    result = CliRunner().invoke(cli, ["simulate", str(tmp_path / "variant.yaml"), "--json"])
    assert result.exit_code == 2


def test_a_testbed_needs_a_continuous_case(tmp_path):
    lines = (CASES / "ch3-partial.yaml").read_text().splitlines(keepends=True)
    at = next(i for i, line in enumerate(lines) if line.startswith("scenarios:"))
    lines.insert(at + 1, "  board: {controller: adaptive, plant: testbed, steps: 10}\n")
    path = tmp_path / "ch3.yaml"
    path.write_text("".join(lines))
    case = load_case(path)
    with pytest.raises(CaseError, match="continuous"):
        build_run(case, analysis("ch3-partial"), compile_model(analysis("ch3-partial")), "board")


# --- the plant ---------------------------------------------------------------------------------

def test_encoder_wraps_at_the_start_and_the_software_unwraps_it():
    spec = build_run(loaded(CASE), analysis(CASE), _compiled(), "fig6.9")
    plant = make_testbed_plant(_compiled(), spec.testbed, spec.period, 10)
    xp = plant.initial(np.array([[-0.01, 0.0, 0.0, 0.0]]))
    assert xp[0, 4 + 1] == 65536 - 160  # register: floor(-0.01/6.2832e-5) = -160, wrapped
    seen = plant.measure(xp, 0)
    assert seen[0, 0] == pytest.approx(-160 * plant.config.encoder.resolution, rel=1e-6)  # float32 product
    assert plant.guarded(xp).shape == (1, 4)  # counters are not divergence-checked


def test_a_testbed_run_is_repeatable_bit_for_bit_and_seeded():
    _, first = variant("fig6.9", steps=300)
    _, again = variant("fig6.9", steps=300)
    for field in ("x", "y", "u", "theta", "outputs"):
        assert np.array_equal(getattr(first.trajectories, field), getattr(again.trajectories, field), equal_nan=True), field
    _, other = variant("fig6.9", steps=300, board={"seed": 2})
    assert not np.array_equal(first.trajectories.u, other.trajectories.u)
    # every run of a batch sees the same noise sequence: each equals the single run
    _, pair = variant("fig6.9", steps=300, batch=2)
    assert np.array_equal(pair.trajectories.u[:, 0], first.trajectories.u[:, 0])
    assert np.array_equal(pair.trajectories.u[:, 1], first.trajectories.u[:, 0])


def test_the_computation_delay_applies_each_input_one_sample_later():
    compiled = _compiled()
    for delay in (False, True):
        spec, result = variant("fig6.9", steps=40, board={"delay": delay, "noise": False})
        tr = result.trajectories
        zoh = ZohPlant(compiled, spec.period, spec.substeps)
        actuator = spec.testbed.actuator
        for k in (5, 20, 39):
            applied = actuator.torque(tr.u[k - 1, :] if delay else tr.u[k, :])
            assert np.array_equal(zoh.step(tr.x[k], applied, spec.plant_values), tr.x[k + 1])
        if delay:
            assert np.array_equal(tr.x[1], tr.x[0])  # the D/A outputs 0 over the first period (at rest)


def test_float32_is_used_by_the_law_and_the_estimator():
    result = shipped("fig6.9")
    tr = result.batch.trajectories
    u, theta = tr.u[:-1, 0], tr.theta[:, 0, 0]
    assert np.array_equal(u.astype(F32).astype(float), u)  # every input is a float32 number
    assert np.array_equal(theta[1:].astype(F32).astype(float), theta[1:])  # theta[0] = 0.1 is the case's float64
    _, double = variant("fig6.9", steps=300, board={"float32": False})
    u64 = double.trajectories.u[:-1, 0]
    assert not np.array_equal(u64.astype(F32).astype(float), u64)


def test_float32_law_differs_from_float64_by_its_rounding():
    compiled = _compiled()
    law = LinearizingLaw(compiled, np.asarray(analysis(CASE).tracking.alpha, dtype=float))
    spec = build_run(loaded(CASE), analysis(CASE), compiled, "fig6.6")
    tr = shipped("fig6.6").batch.trajectories
    x = tr.x[100:400, 0, :].astype(F32).astype(float)  # a stretch of the run, as float32 numbers
    ahead = reference_function(loaded(CASE), spec)
    y_m = np.vstack([ahead(np.arange(k, k + 3))[0] for k in range(100, 400)]).astype(F32).astype(float)
    values = np.tile(spec.controller_values[0].astype(F32).astype(float), (x.shape[0], 1))
    u32, held32 = law_input_float32(law, x, y_m, values, np.zeros(x.shape[0]))
    u64, held64 = law.input(x, y_m, values, np.zeros(x.shape[0]))
    assert not held32.any() and not held64.any()
    a, b = compiled.law_terms(x, values)
    v = law.external_input(x, y_m, values)
    # u = (v - A)/B: float32 rounds v and A (about 0.3 rad) by eps32 = 1.2e-7 each and B cancels
    # nothing, so |du| is of order eps32 (|v| + |A|)/|B|: 1e-3 N m here (B = 3.5e-5)
    bound = 8 * np.finfo(F32).eps * (np.abs(v) + np.abs(a) + np.abs(b * u64)) / np.abs(b)
    difference = np.abs(u32 - u64)
    assert np.all(difference <= bound)
    assert np.median(difference / np.abs(u64)) > 1e-8  # it is really computed in float32
    assert np.median(difference / bound) > 1e-3


# --- what the thesis observed -------------------------------------------------------------------

def test_noise_free_simulation_estimate_converges_to_the_payload():
    # Figure 6.4 (exact states, ZOH): thesis "within 0.2 s it converges to ... 0.55 kg".  Here it
    # is within 2.5 % from 1 s on (k = 200; our quintic starts at rest, so the first 0.2 s excite
    # little): the Euler regressor on the ZOH plant is off by up to 2.2 % while the hub decelerates,
    # and the step of 2.6 s, with its large accelerations, leaves it 4 % off at the end
    theta = shipped("fig6.4").batch.trajectories.theta[:, 0, 0]
    assert np.all(np.abs(theta[200:515] - ML) < 0.025 * ML)
    assert abs(theta[250] - ML) < 0.001 * ML  # 0.5495 at 1.25 s
    assert abs(theta[-1] - ML) < 0.05 * ML
    assert shipped("fig6.4").batch.max_error[0] < 3e-3  # the step's own 2-sample error is 0.0025


def test_ideal_sensors_on_the_board_recover_the_payload():
    # float32, D/A and the quantized positions, but exact velocities and no camera noise: the
    # estimate is nearly as good as the simulation's over the quintic (within 3 %; 2.6 % at worst, as
    # the hub decelerates) - the bias is the noisy filtered velocities'.  (The step, clipped at
    # 35.25 N m here, leaves it 15 % off.)
    _, result = variant("fig6.9", board={"noise": False, "filter_type": "none"})
    assert np.all(np.abs(result.trajectories.theta[200:515, 0, 0] - ML) < 0.03 * ML)


def test_noisy_filtered_velocities_bias_the_estimate():
    # Thesis Figures 6.9-6.11: "converges to 0.4 kg instead of ... 0.55 kg".  Here the camera's
    # +/-0.25 cm error, differentiated twice (filter, then the regressor's backward difference) makes
    # the regressor noise-dominated from the first sample: with noise n in Delta x4 only, least squares
    # gives theta = -(p1 p2 + q1 q2)/(p2^2 + q2^2) = -0.4005 (the mass m22 that makes the noise vanish).
    # The estimate is biased to about -0.39, whatever M_L-hat(0) (tested as a range around that limit).
    c = loaded(CASE).spec.constants
    limit = -(c["p1"] * c["p2"] + c["q1"] * c["q2"]) / (c["p2"] ** 2 + c["q2"] ** 2)
    assert limit == pytest.approx(-0.4005, abs=1e-4)
    finals = [_estimate(shipped(name)) for name in ("fig6.9", "fig6.10", "fig6.11")]
    for final in finals:
        assert limit - 0.03 < final < limit + 0.03
        assert abs(final - ML) > 0.9  # biased by about 0.94 kg
    assert max(finals) - min(finals) < 0.005
    assert all(shipped(name).batch.stable[0] for name in ("fig6.9", "fig6.10", "fig6.11", "fig6.12"))
    _, seeded = variant("fig6.9", steps=300, board={"seed": 7})
    assert limit - 0.03 < seeded.trajectories.theta[-1, 0, 0] < limit + 0.03


def test_adaptive_testbed_tracks():
    for name in ("fig6.9", "fig6.12"):
        run = shipped(name).run_dict()
        assert run["stable"] and run["max_error"] < 5e-3 and run["steady_state_error"] < 1.5e-3, name
        assert run["testbed"]["camera_saturated_steps"] == 0  # the tip stays within +/-25 cm


def test_pd_leaves_a_steady_state_error():
    # Figures 6.13-6.15: noticeable steady-state errors (Coulomb friction), smaller for a larger Kp
    adaptive = shipped("fig6.9").run_dict()["steady_state_error"]
    errors = {name: shipped(name).run_dict()["steady_state_error"] for name in ("fig6.13", "fig6.14", "fig6.15")}
    assert all(error > 10 * adaptive for error in errors.values())
    assert errors["fig6.14"] < errors["fig6.13"] and errors["fig6.15"] < errors["fig6.13"]


def test_pd_is_not_unstable_for_large_kp_here():
    # "The closed-loop system becomes unstable for Kp greater than 200": not reproduced.  Kp = 1000 is
    # stable with a smaller steady-state error; the torque limit bounds larger gains (what made the
    # real loop unstable is not in this model: higher modes, amplifier and camera dynamics)
    run = shipped("pd-kp1000").run_dict()
    assert run["stable"] and run["steady_state_error"] < shipped("fig6.15").run_dict()["steady_state_error"]


def _quintic_error(result):
    # max |y - y_m| over the quintic (k < 500), before the step of 2.6 s
    tr = result.trajectories if hasattr(result, "trajectories") else result.batch.trajectories
    return float(np.nanmax(np.abs(tr.y[:500, 0] - tr.y_m[:500, 0])))


def test_nominal_law_error_against_the_controllers_payload():
    # Figures 6.5-6.8: "the re-defined tracking error is almost zero when (M_L)controller = 0.55".
    # With exact states (ZOH plant) it is: smallest at 0.55, and 2.0 even diverges.
    zoh = {}
    for name in ("fig6.5", "fig6.6", "fig6.7", "fig6.8"):
        _, result = variant(name, plant="zoh", steps=500)  # RK4 steps of 1 ms, as the test-bed's
        zoh[name] = result
    assert not zoh["fig6.8"].stable[0]
    assert _quintic_error(zoh["fig6.6"]) < 0.7 * min(_quintic_error(zoh["fig6.5"]), _quintic_error(zoh["fig6.7"]))  # 1.4e-5, 3.5e-5, 2.3e-5
    # On the test-bed the sensors' noise, amplified by a gain proportional to the controller's inertia,
    # dominates the model error: smallest at 0.1 (1.7e-3), then 0.55 (2.2e-3), then 2.0 and 1.5 (3.6e-3, 4.0e-3).
    small, exact, large, largest = (_quintic_error(shipped(name)) for name in ("fig6.5", "fig6.6", "fig6.7", "fig6.8"))
    assert small < exact < min(large, largest)
    assert all(shipped(name).batch.stable[0] for name in ("fig6.5", "fig6.6", "fig6.7", "fig6.8"))


def test_the_printed_filter_saturates_the_loop():
    # The printed recursion lags the velocity (sliding_loop_radius 1.020 > 1, the next test): the
    # torque sits at the amplifier's limit and tracking is lost.  Whether the run then stays bounded
    # in a saturating cycle or diverges depends on float32 rounding: with LAPACK's sgesv as the RLS
    # solve (before every backend took the one L D L') it stayed bounded (282 of 700 samples
    # saturated, max |e| 0.127 rad); with the L D L' it diverges at k = 164 after 92 saturated
    # samples (docs/testbed.md).  Asserted: what both share, over the samples the run lasts.
    printed_run, tustin_run = shipped("fig6.9-printed-filter"), shipped("fig6.9")
    printed, tustin = printed_run.run_dict(), tustin_run.run_dict()
    assert printed["testbed"]["filter"] == "printed"
    lasted = printed["unstable_at"] or printed["steps"]
    assert printed["testbed"]["dac_saturated_steps"] > 0.3 * lasted
    assert tustin["testbed"]["dac_saturated_steps"] < 0.02 * tustin["steps"]
    trajectories = printed_run.batch.trajectories
    assert np.nanmax(np.abs(trajectories.y_m - trajectories.y)) > 10 * tustin["max_error"]


def test_sliding_loop_radius_explains_the_filter_choice():
    # The loop linearized while the hub slides at 0.3 rad/s (friction saturated)
    case, compiled = loaded(CASE), _compiled()
    law = LinearizingLaw(compiled, np.asarray(analysis(CASE).tracking.alpha, dtype=float))
    values = build_run(case, analysis(CASE), compiled, "fig6.9").plant_values[0]
    base = build_run(case, analysis(CASE), compiled, "fig6.9").testbed

    def radius(**board):
        return sliding_loop_radius(law, replace(base, **board), values, 0.3)

    assert radius(filter_type="printed") > 1.01  # 1.0196
    assert radius(filter_type="tustin", filter_bandwidth=10.0) > 1.05  # 1.0714
    assert radius(filter_type="tustin", filter_bandwidth=140.0) > 1.0  # 1.0025
    assert radius(filter_type="tustin", filter_bandwidth=145.0) < 1.0
    assert radius(filter_type="tustin", filter_bandwidth=200.0) < 1.0  # the case's
    assert radius(filter_type="backward") < 1.0
    assert radius(filter_type="none") < 1.0
    assert radius(filter_type="none", delay=True) > 1.1  # the one-sample delay: 1.12


# --- compute budget ------------------------------------------------------------------------------

def test_rls_flops_hand_count():
    # p = 1, r = 2, as rls_update does it (sums start from 0): P Psi 2 x (1 mul + 1 add) = 4; S 4 x (1 + 1) + 4 (R) = 12;
    # innovation 2 x (1 + 1 + 1) = 6; L D L' of the 2 x 2 S: d1 (2 mul, 1 sub), l21 (1 div), then for each of the
    # 2 right-hand sides forward 2, diagonal 2 divisions, backward 2: 3 + 1 + 12 = 16; theta 2 + 2 + 1 = 5;
    # P 2 + 2 + 1 = 5; symmetrize 1 + 1 = 2.  (The LU count of the earlier version gave 45.)
    assert rls_flops(1, 2) == 4 + 12 + 6 + 16 + 5 + 5 + 2 == 50


class _Counted:
    """A float that counts the operations done on it (an independent count of what a step function executes)."""

    counts = None

    def __init__(self, value):
        self.value = float(value)

    def _op(self, kind, value):
        _Counted.counts[kind] += 1
        return _Counted(value)

    def __add__(self, other):
        return self._op("add", self.value + float(other))

    __radd__ = __add__

    def __sub__(self, other):
        return self._op("add", self.value - float(other))

    def __rsub__(self, other):
        return self._op("add", float(other) - self.value)

    def __mul__(self, other):
        return self._op("mul", self.value * float(other))

    __rmul__ = __mul__

    def __truediv__(self, other):
        return self._op("div", self.value / float(other))

    def __rtruediv__(self, other):
        return self._op("div", float(other) / self.value)

    def __float__(self):
        return self.value


@pytest.mark.parametrize(("p", "r"), [(1, 1), (1, 2), (3, 2), (4, 4), (2, 5)])
def test_rls_flops_counts_what_the_step_function_executes(p, r):
    """rls_flops against the operations rls_update (with its L D L' spd_solve) performs on counting numbers."""
    from collections import Counter

    from dtctl.sim.step import estimators
    from dtctl.sim.step.lang import bind
    from dtctl.sim.testbed import rls_operations

    space = {"F": _Counted, "select": lambda c, a, b: a if c else b}
    rls = bind([estimators.spd_solve, estimators.rls_update], space).rls_update
    rng = np.random.default_rng(p * 10 + r)
    cast = np.vectorize(_Counted, otypes=[object])
    A = rng.standard_normal((p, p))
    theta, P = cast(rng.standard_normal(p)), cast(A @ A.T + np.eye(p))
    psi, Y, R = cast(rng.standard_normal(r * p)), cast(rng.standard_normal(r)), cast(np.eye(r))
    work = [np.empty(shape, dtype=object) for shape in ((p, r), (r, r), (r, 1 + p))]
    _Counted.counts = Counter()
    rls(theta, P, psi, Y, R, p, r, *work, True)
    assert dict(_Counted.counts) == rls_operations(p, r)
    assert rls_flops(p, r) == sum(_Counted.counts.values())


def test_operation_count_against_the_board():
    run = shipped("fig6.9").run_dict()["testbed"]
    breakdown = run["breakdown"]
    assert run["operations_per_sample"] == sum(breakdown.values())
    assert breakdown["sensors"] == 4 * 2 + 3
    assert breakdown["estimator"] > rls_flops(1, 2)
    assert run["capacity_per_sample"] == pytest.approx(166_500)
    assert run["utilization"] == pytest.approx(run["operations_per_sample"] / 166_500)
    assert run["within_budget"] and run["utilization"] < 0.01
    spec = build_run(loaded(CASE), analysis(CASE), _compiled(), "fig6.9")
    tight = operation_count(_compiled(), "adaptive", "rls", replace(spec.testbed, budget=100.0), 0.005)
    assert not tight["within_budget"] and tight["budget_per_sample"] == 100.0
    pd = operation_count(_compiled(), "pd", None, spec.testbed, 0.005)
    assert pd["operations_per_sample"] < run["operations_per_sample"]


def test_simulate_cli_reports_the_board(tmp_path):
    result = CliRunner().invoke(cli, ["simulate", str(CASES / f"{CASE}.yaml"), "--scenario", "fig6.13", "--json", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    run = json.loads(result.stdout)["scenarios"]["fig6.13"]
    assert run["plant"] == "testbed" and run["controller"] == "pd"
    board = run["testbed"]
    assert {"seed", "float32", "delay", "filter", "operations_per_sample", "within_budget", "dac_saturated_steps", "camera_saturated_steps"} <= set(board)
    assert board["torque_limit"] == pytest.approx(35.25)
