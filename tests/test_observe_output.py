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


def test_an_observer_measuring_an_output_runs_on_numpy_and_numba_is_refused_with_the_reason(ch3):
    """The kernels sequence state measurements only (observer_update): y = C x goes to numpy under auto."""
    from dtctl.sim.backend import choose_engine, kernel_supports
    from dtctl.sim.scenario import build_run

    case, analysis, compiled = ch3
    spec = build_run(case, analysis, compiled, "nominal-ekf")
    assert spec.observer.model.output_rows is not None and not kernel_supports(spec)
    assert choose_engine(spec, compiled, "auto") == "numpy"
    with pytest.raises(ValueError, match="measuring an output"):
        choose_engine(spec, compiled, "numba")
    full = build_run(case, analysis, compiled, "adaptive")  # no observer: the kernel covers it
    assert kernel_supports(full)
