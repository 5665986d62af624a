"""Output feedback beyond the flexible link (issue 15): thesis section 3.5's example with only
y = x3 + x4 measured (cases/ch3-output.yaml), observers on y, and what y alone can identify."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import sympy

from conftest import CASES

TRUE_THETA = np.array([0.01, 0.05, 0.1, 0.15])
"""cases/ch3-output.yaml's (= ch3-partial's) parameter values, thesis eq 3.30."""


@pytest.fixture(scope="module")
def ch3():
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(CASES / "ch3-output.yaml")
    analysis = analyze(case)
    return case, analysis, compile_model(analysis)


@pytest.fixture(scope="module")
def runs(ch3):
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    case, analysis, compiled = ch3
    out = {}
    for name in ("adaptive", "adaptive-joint", "nominal-ekf", "nominal-luenberger"):
        spec = build_run(case, analysis, compiled, name)
        out[name] = run_batch(spec, compiled, reference_function(case, spec))
        if name.startswith("nominal"):  # the same law on exact states: the comparison
            out[name + "/exact"] = run_batch(replace(spec, observer=None), compiled, reference_function(case, spec))
    return out


def test_the_measured_output_is_its_row_of_the_measurement_matrix(ch3):
    from dtctl.observe.spec import output_rows

    _case, analysis, _compiled = ch3
    np.testing.assert_array_equal(output_rows(analysis.model, ["y"]), [[0.0, 0.0, 1.0, 1.0]])  # y = x3 + x4
    np.testing.assert_array_equal(output_rows(analysis.model, ["x1", "y"]), [[1.0, 0, 0, 0], [0, 0, 1.0, 1.0]])
    assert output_rows(analysis.model, ["x1", "x3"]) is None  # states only: y = x[measured] as before
    x1, x2 = sympy.symbols("x1 x2")
    curved = SimpleNamespace(states=(x1, x2), h=x1 * x2, outputs={}, values={})
    with pytest.raises(ValueError, match="not linear in the states"):
        output_rows(curved, ["y"])
    with pytest.raises(ValueError, match="not a state or an output"):
        output_rows(curved, ["tip"])


def test_output_innovation_is_y_minus_c_x_and_the_measured_states_special_case():
    # the step function on batch-last arrays (numpy binding) against numpy's y - C x, and against
    # measured_innovation where C holds rows of the identity (the same subtractions, 0 * x terms exact)
    from dtctl.sim.step import numpy_backend

    ops = numpy_backend(None)
    rng = np.random.default_rng(11)
    n, r, B = 5, 2, 7
    x, y, C = rng.normal(size=(n + 1, B)), rng.normal(size=(r, B)), rng.normal(size=(r, n))
    out = np.zeros((r, B))
    ops.output_innovation(y, x, np.repeat(C[:, :, None], B, axis=2), out, n, r)
    np.testing.assert_allclose(out, y - C @ x[:n], rtol=0, atol=1e-14)  # 5 products of O(1) numbers
    measured = np.array([3, 0])
    direct = np.zeros((r, B))
    ops.measured_innovation(y, x, measured, direct, r)
    ops.output_innovation(y, x, np.repeat(np.eye(n)[measured][:, :, None], B, axis=2), out, n, r)
    np.testing.assert_array_equal(out, direct)


def test_the_scaling_of_x1_leaves_the_input_output_map_unchanged(ch3):
    # Why y alone cannot give theta: with x1' = c x1, eq 3.30 becomes
    #   x1'+ = x1' + (c theta1)(1 + x2) u,  x2+ = 0.2 x2 + (theta2/c) x1' x3,  x4+ = x4 + (theta4/c) x1',
    # x3 and y = x3 + x4 unchanged: (c theta1, theta2/c, theta3, theta4/c) from (c x1(0), ...) gives the
    # same y for every input.  Checked on the case's own map (sympy, independent of the engine).
    _case, analysis, _compiled = ch3
    model = analysis.model
    theta = list(model.unknown)
    f = sympy.lambdify([*model.states, model.input, *theta], list(model.f))
    h = sympy.lambdify([*model.states], model.h)
    rng = np.random.default_rng(3)
    u = rng.uniform(-2, 2, 60)
    c = 1.25
    outputs = []
    for values, x in ((TRUE_THETA, np.array([0.1, 0.2, -0.1, 0.05])), (TRUE_THETA * [c, 1 / c, 1, 1 / c], np.array([0.1 * c, 0.2, -0.1, 0.05]))):
        ys = []
        for uk in u:
            ys.append(h(*x))
            x = np.array(f(*x, uk, *values), dtype=float)
        outputs.append(ys)
    # 60 steps of O(1) arithmetic: equal to rounding (1e-12 leaves 1e4 ulps of O(1) values)
    np.testing.assert_allclose(outputs[1], outputs[0], rtol=0, atol=1e-12)
    assert not np.allclose(TRUE_THETA * [c, 1 / c, 1, 1 / c], TRUE_THETA)


def test_joint_ekf_on_y_alone_tracks_and_estimates_what_y_determines(runs):
    full, joint = runs["adaptive"], runs["adaptive-joint"]
    assert joint.stable[0] and full.stable[0]
    # tracking: no worse than the adaptive loop with every state measured (the engine's metrics:
    # max |e| 0.378, steady 6.9e-5 with full state; the joint EKF's model is the plant's map)
    assert joint.max_error[0] <= full.max_error[0]
    assert joint.steady_state_error[0] <= full.steady_state_error[0]
    theta = joint.trajectories.theta[:, 0, :]
    final = theta[-1]
    # what y determines (the scaling above): theta3, theta1 theta4 and theta1 theta2.  Tolerance: the
    # estimate still moves by < 1e-6 over the last 100 samples (about 1e-5 relative): rel 1e-4 leaves 10x
    assert final[2] == pytest.approx(TRUE_THETA[2], rel=1e-4)
    assert final[0] * final[3] == pytest.approx(TRUE_THETA[0] * TRUE_THETA[3], rel=1e-4)
    assert final[0] * final[1] == pytest.approx(TRUE_THETA[0] * TRUE_THETA[1], rel=1e-4)
    c = final[0] / TRUE_THETA[0]
    assert abs(c - 1.0) > 0.1  # theta1 itself is not recovered (1.25 x here): the symmetry is real
    # the full-state run, which measures x1, does recover theta1 (RLS: 0.0100 to 1e-3)
    assert full.trajectories.theta[-1, 0, 0] == pytest.approx(TRUE_THETA[0], rel=1e-3)
    # the observer's error, in the coordinates the symmetry picks (x1 scaled by c), decays
    tr = joint.trajectories
    scaled = np.abs(tr.x_hat[:, 0, :] - tr.x[:, 0, :] * [c, 1, 1, 1]).max(axis=1)
    assert scaled[-1] < 1e-2 * scaled[:100].max()


@pytest.mark.parametrize("name", ["nominal-ekf", "nominal-luenberger"])
def test_state_observers_on_y_converge_from_a_wrong_start_and_the_law_tracks(runs, name):
    run, exact = runs[name], runs[name + "/exact"]
    tr = run.trajectories
    error = np.abs(tr.x_hat[:, 0, :] - tr.x[:, 0, :]).max(axis=1)
    assert error[0] == pytest.approx(0.1)  # observer.x0 of the case: 0.1 off in every state
    # the observer's model is the plant's map, noise-free: the error goes to rounding
    assert error[300:].max() < 1e-9 * error[0]
    # once the estimate has converged the law is the exact-state law: the same steady error (the
    # exact-state run's is rounding, 1e-15) and a transient of the same size (the observer's
    # initial error moves the first samples' input: within 10 % of the exact run's max |e|)
    assert run.steady_state_error[0] < 1e-9 and exact.steady_state_error[0] < 1e-9
    assert run.max_error[0] == pytest.approx(exact.max_error[0], rel=0.1)


def test_validate_checks_observer_names_and_covariance_sizes(tmp_path):
    # dtctl validate (no analysis) finds what build_run would refuse: a measured name that is not a
    # state or an output, an R of the wrong size for what is measured, an x0 name; exit 1 (checks
    # against the model), each with its key path, in the command's message format
    from click.testing import CliRunner

    from dtctl.cli.main import cli

    text = (CASES / "ch3-output.yaml").read_text()
    assert "measured: [y], model: map, Q: 1.0e-8, R: 1.0e-6, P0: 1.0e-4" in text
    bad = (text.replace("measured: [y], model: map, Q: 1.0e-8, R: 1.0e-6, P0: 1.0e-4", "measured: [y], model: map, Q: 1.0e-8, R: [1.0e-6, 1.0e-6], P0: 1.0e-4")
           .replace("measured: [y], model: map, Q: 1.0e-8, R: 1.0e-6, P0: 1.0e-2", "measured: [z], model: map, Q: 1.0e-8, R: 1.0e-6, P0: 1.0e-2")
           .replace("x0: {x1: 0.1, x2: 0.1, x3: -0.1, x4: 0.1}, estimation: {type: none}}\n", "x0: {x9: 0.1}, estimation: {type: none}}\n"))
    path = tmp_path / "bad.yaml"
    path.write_text(bad)
    result = CliRunner().invoke(cli, ["validate", str(path)])
    assert result.exit_code == 1, result.output
    lines = result.output.splitlines()
    assert f"{path}: invalid case file" in lines
    assert "  scenarios.adaptive-joint.observer.R: R must be a number, 1 diagonal entries or a 1x1 matrix, got shape (2,)" in lines
    assert any(line.startswith("  scenarios.nominal-ekf.observer.measured: 'z' is not a state or an output") for line in lines)
    assert any(line.startswith("  scenarios.nominal-luenberger.observer.x0.x9: 'x9' is not a state") for line in lines)
    good = CliRunner().invoke(cli, ["validate", str(CASES / "ch3-output.yaml"), str(CASES / "flexlink-testbed.yaml")])
    assert good.exit_code == 0 and good.output.count(": ok (") == 2


def test_the_output_feedback_case_is_ch3_partial_with_observers():
    # cases/ch3-output.yaml restates ch3-partial's system, reference and estimator (a case file has no
    # include): they must not drift apart, and its full-state scenarios are ch3-partial's own
    import yaml

    partial = yaml.safe_load((CASES / "ch3-partial.yaml").read_text())
    output = yaml.safe_load((CASES / "ch3-output.yaml").read_text())
    shared = set(partial) - {"name", "title", "published", "scenarios"}
    assert set(output) - {"name", "title", "scenarios"} == shared
    assert {key: output[key] for key in shared} == {key: partial[key] for key in shared}
    for name in ("adaptive", "nominal"):
        assert output["scenarios"][name] == partial["scenarios"][name]
    assert all("observer" in s for n, s in output["scenarios"].items() if n not in ("adaptive", "nominal"))


METRICS = ("max_error", "steady_state_error", "max_input", "estimation_error", "held_steps", "unstable_at", "stable")
TRACES = ("x", "y", "y_m", "u", "theta", "x_hat")
OBSERVED = ("adaptive-joint", "nominal-ekf", "nominal-luenberger")
"""The scenarios whose observer measures y = x3 + x4 only."""


@pytest.fixture(scope="module")
def kernel(ch3):
    pytest.importorskip("numba")
    from dtctl.sim.kernel import compile_kernel

    _case, analysis, compiled = ch3
    return compile_kernel(analysis, compiled)


def _kernel_run(ch3, kernel, name):
    from dtctl.sim.kernel import run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function

    case, analysis, compiled = ch3
    spec = build_run(case, analysis, compiled, name)
    return run_batch_compiled(spec, kernel, reference_function(case, spec), compiled=compiled)


def _differences(a, b) -> list:
    """The BatchResult fields (metrics, trajectories) whose bytes differ."""
    out = []
    for field in METRICS:
        x, y = getattr(a, field), getattr(b, field)
        if (x is None) != (y is None) or (x is not None and not np.array_equal(x, y, equal_nan=True)):
            out.append(field)
    for field in TRACES:
        x, y = getattr(a.trajectories, field), getattr(b.trajectories, field)
        if (x is None) != (y is None) or (x is not None and not np.array_equal(x, y, equal_nan=True)):
            out.append("trajectories." + field)
    return out


def test_an_observer_measuring_an_output_is_sequenced_by_the_kernel(ch3):
    """y = C x is observer_update's structural ``outputs`` path on every engine: auto and numba may take the kernel."""
    from dtctl.sim.backend import choose_engine, kernel_supports
    from dtctl.sim.observer import kernel_observer
    from dtctl.sim.scenario import build_run

    case, analysis, compiled = ch3
    for name in OBSERVED:
        spec = build_run(case, analysis, compiled, name)
        assert spec.observer.model.output_rows is not None and kernel_supports(spec)
        assert choose_engine(spec, compiled, "numba") == "numba"
        obs = kernel_observer(spec, compiled, np.float64)
        assert obs["outputs"]  # C = H[:, :n] = [0, 0, 1, 1], the joint EKF's parameter columns zero
        np.testing.assert_array_equal(obs["H"][:, :4], [[0.0, 0.0, 1.0, 1.0]])
        assert not obs["H"][:, 4:].any()
    full = build_run(case, analysis, compiled, "adaptive")  # no observer
    assert kernel_supports(full)


@pytest.mark.parametrize("name", OBSERVED)
def test_an_observer_measuring_an_output_is_bit_for_bit_on_the_kernel(ch3, runs, kernel, name):
    # float64 on both engines and no elementary function in eq 3.30's map or its Jacobians (x4**2 is
    # x4*x4 in both printers): y = C x, the innovation, the Joseph-form / fixed-gain update and the
    # prediction are the same IEEE operations in the same order, so every byte agrees
    numpy_run = runs[name]
    kernel_run = _kernel_run(ch3, kernel, name)
    assert numpy_run.stable[0]
    assert _differences(numpy_run, kernel_run) == []


def test_the_kernel_comparison_sees_the_measurement(ch3, runs, kernel, monkeypatch):
    """The kernel told to measure the state x1 (measured[0] = 0) instead of y = C x: the runs differ."""
    import dtctl.sim.kernel as module

    original = module.kernel_observer

    def states(spec, compiled, dtype):
        return {**original(spec, compiled, dtype), "outputs": False}

    monkeypatch.setattr(module, "kernel_observer", states)
    changed = _kernel_run(ch3, kernel, "nominal-ekf")
    assert "trajectories.x_hat" in _differences(runs["nominal-ekf"], changed)


def _update_case(seed=5, n=4, p=2, r=2, B=6):
    """Random batch-last arrays for observer_update: a joint-EKF-sized prediction (na = n + p), C (r, n), H = [C, 0]."""
    rng = np.random.default_rng(seed)
    na = n + p
    C = rng.normal(size=(r, n))
    H = np.zeros((r, na))
    H[:, :n] = C
    root = rng.normal(size=(na, na))
    P = root @ root.T + na * np.eye(na)  # well conditioned: cond < 10
    R = np.diag(rng.uniform(0.5, 1.5, r))
    gain = rng.normal(size=(n, r))
    z = rng.normal(size=(na, B))
    x_meas = rng.normal(size=(n, B))

    def tile(a):
        return np.ascontiguousarray(np.repeat(a[..., None], B, axis=-1))

    return SimpleNamespace(n=n, na=na, r=r, B=B, C=C, H=H, P=P, R=R, gain=gain, z=z, x_meas=x_meas, tile=tile)


def _observer_update(ops, c, kind, outputs, H, measured):
    from dtctl.sim.observer import kalman_workspace

    y, innovation = np.zeros((c.r, c.B)), np.zeros((c.r, c.B))
    z_post, P_post = np.zeros((c.na, c.B)), np.zeros((c.na, c.na, c.B))
    ops.observer_update(kind, outputs, c.x_meas, c.z, c.tile(c.P), c.tile(H), c.tile(c.R), c.tile(c.gain), measured, y, innovation,
                        z_post, P_post, *kalman_workspace(c.na, c.r, c.B), c.n, c.na, c.r)
    return y, innovation, z_post, P_post


def test_the_output_measurement_update_against_the_kalman_equations():
    # observer_update with ``outputs`` (y = C x_meas, C = H[:, :n]) on the numpy binding against numpy's
    # matrices: y, the innovation y - H z, the fixed-gain update z + K nu and the EKF's
    # K = P H' (H P H' + R)^-1, x+ = x + K nu, P+ = (I - K H) P (I - K H)' + K R K'.  O(1) numbers, a
    # 2x2 solve of condition < 10: the two orders of summation agree to a few 1e-15; 1e-12 leaves 100x
    from dtctl.sim.step import numpy_backend

    ops = numpy_backend(None)
    c = _update_case()
    unused = np.zeros(c.r, np.int64)
    y, innovation, z_post, _ = _observer_update(ops, c, 3, True, c.H, unused)
    np.testing.assert_allclose(y, c.C @ c.x_meas, rtol=0, atol=1e-12)
    np.testing.assert_allclose(innovation, c.C @ c.x_meas - c.H @ c.z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(z_post[: c.n], c.z[: c.n] + c.gain @ innovation, rtol=0, atol=1e-12)
    y, innovation, z_post, P_post = _observer_update(ops, c, 2, True, c.H, unused)
    K = np.linalg.solve(c.H @ c.P @ c.H.T + c.R, c.H @ c.P).T
    IKH = np.eye(c.na) - K @ c.H
    np.testing.assert_allclose(z_post, c.z + K @ (c.C @ c.x_meas - c.H @ c.z), rtol=0, atol=1e-12)
    np.testing.assert_allclose(P_post, np.repeat((IKH @ c.P @ IKH.T + K @ c.R @ K.T)[..., None], c.B, axis=-1), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(P_post[:, :, 0], P_post[:, :, 0].T)


def test_outputs_that_are_states_give_the_measured_states_update_bit_for_bit():
    # C with rows of the identity: y_i = 0 x_0 + ... + 1 x_m + ... is x_m exactly (products by 0 and 1 are
    # exact, adding +-0 to a nonzero number changes nothing), so both structural paths give the same bytes
    from dtctl.sim.step import numpy_backend

    ops = numpy_backend(None)
    c = _update_case(seed=8)
    measured = np.array([2, 0])
    H = np.zeros((c.r, c.na))
    H[:, : c.n] = np.eye(c.n)[measured]
    for kind in (1, 2, 3):
        by_rows = _observer_update(ops, c, kind, True, H, measured)
        by_index = _observer_update(ops, c, kind, False, H, measured)
        for a, b in zip(by_rows, by_index):
            np.testing.assert_array_equal(a, b)
    # and the comparison can fail: a C that is not rows of the identity gives another update
    assert not np.array_equal(_observer_update(ops, c, 1, True, c.H, measured)[2], _observer_update(ops, c, 1, False, H, measured)[2])
