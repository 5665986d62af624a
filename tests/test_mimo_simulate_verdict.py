"""The closed-loop verdict of ``dtctl simulate`` for cases with several inputs (issue 17; docs/mimo.md).

``loop_radius`` / ``loop_radius_true`` / ``loop_stable`` are the SISO keys
(dtctl/numeric/loop.py, docs/any-system.md): the whole MIMO loop linearized at
rest, the plant at the run's true values and the law at the controller's
(adaptive: theta_hat(0), and the truth).  Checked against

* the tracking poles and the zero dynamics: with the law at the plant's values
  the loop's eigenvalues are the tracking poles of every channel and the zero
  dynamics' eigenvalues, here the invariant zeros of the Euler linearization
  built by another loader (``load_mimo_mechanics``, no symbolic M^-1) and a
  second method (the Rosenbrock pencil);
* the engine itself: central differences of the simulated one-step map x(0) ->
  x(1) (a batch of 2n runs, y_m = 0) for a law whose payload is wrong;
* a PD loop chosen unstable: radius > 1, the run diverges, and the text says so.

Cost: the rigid arm 3 s, the elbow-flexible arm about 10 s (its numeric analysis).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from conftest import CASES

from dtctl.cli.main import cli

RIGID = CASES / "arm2-rigid.yaml"
ELBOW = CASES / "mimo" / "arm2-flexible.yaml"


def shortened(source, target, steps: int, extra: dict, **top) -> str:
    """The case at ``source`` with every scenario cut to ``steps`` samples, ``extra`` scenarios added, top-level keys replaced."""
    spec = yaml.safe_load(source.read_text())
    for scenario in spec["scenarios"].values():
        scenario["steps"] = steps
    spec["scenarios"].update(extra)
    spec.update(top)
    target.write_text(yaml.safe_dump(spec, sort_keys=False))
    return str(target)


def simulate(path, out, *flags):
    result = CliRunner().invoke(cli, ["simulate", path, "--out", str(out), *flags])
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def rigid(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rigid")
    # kd = 100 per joint: the sweep test's diverging PD (tests/test_sweep_mimo.py, within 120 samples)
    stiff = {"controller": "pd", "steps": 200, "truth": {"ML": 1.0}, "kp": [20.0, 10.0], "kd": [100.0, 100.0]}
    path = shortened(RIGID, folder / "arm2-rigid.yaml", 200, {"pd-stiff": stiff})
    return path, json.loads(simulate(path, folder / "out", "--json").stdout)["scenarios"]


def test_rigid_nominal_loop_radius_is_the_tracking_poles(rigid):
    _, runs = rigid
    run = runs["nominal"]  # the law at the plant's values: no internal dynamics (n = 4 = g1 + g2)
    poles = yaml.safe_load(RIGID.read_text())["tracking"]["poles"]
    expected = max(abs(p) for channel in poles for p in channel)
    # a double pole per channel is a Jordan block: rounding of ~1e-16 in the loop matrix moves it by
    # ~sqrt(1e-16 ||K||) ~ 1e-7 (measured 5e-9), so 1e-6
    assert run["loop_radius"] == pytest.approx(expected, abs=1e-6)
    assert run["loop_radius_true"] == run["loop_radius"] and run["loop_stable"] is True
    assert run["zero_dynamics_radius"] == 0.0
    adaptive = runs["adaptive"]  # the law at the truth is the nominal loop; at theta_hat(0) = 0.15 another one
    assert adaptive["loop_radius_true"] == pytest.approx(expected, abs=1e-6)
    assert abs(adaptive["loop_radius"] - expected) > 1e-3 and adaptive["loop_stable"] is True


def test_the_loop_at_the_initial_estimate_is_the_engines_one_step_map():
    # central differences of x(1) = F(x(0)) simulated by the numpy engine (nominal law at ML = 0.15, the
    # adaptive scenario's theta_hat(0); plant ML = 1; y_m = 0), one run per +-h e_j in a batch of 2n runs
    from dtctl.case.loader import load_case
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_batch import simulate_mimo
    from dtctl.sim.mimo_scenario import compile_model_or_refuse, simulate_mimo_scenario

    case = load_case(RIGID)
    analysis = analyze_mimo(case, zero_dynamics=False)
    compiled = compile_model_or_refuse(case, analysis)
    names = [s.name for s in compiled.value_symbols]
    truth, law = compiled.nominal_values.copy(), compiled.nominal_values.copy()
    truth[names.index("ML")], law[names.index("ML")] = 1.0, 0.15
    n, h = compiled.n, 1e-6
    x0 = np.hstack([h * np.eye(n), -h * np.eye(n)])
    zero = [lambda k: 0.0 * k] * compiled.m
    alpha = [channel.alpha for channel in analysis.tracking.channels]
    run = simulate_mimo(compiled, alpha, zero, 1, controller="nominal", truth=truth, controller_values=law, x0=x0)
    jacobian = (run.x[1, :, :n] - run.x[1, :, n:]) / (2 * h)
    fd_radius = np.max(np.abs(np.linalg.eigvals(jacobian)))
    verdict = simulate_mimo_scenario(case, analysis, "adaptive", compiled=compiled).run_dict()
    # the dominant pair is simple (|z| = 0.9356, moved off the double pole 0.8 by the mismatch): truncation
    # O(h^2 F''') (measured 7.6e-12 at h = 1e-4, so ~1e-15 here) and rounding ~eps |x(1)| / h ~ 1e-16 per
    # entry (|u| = 4.5e-4 for |x0| = 1e-6); measured 1.6e-15 apart, so 1e-9 is a generous bound
    assert verdict["loop_radius"] == pytest.approx(fd_radius, abs=1e-9)


def test_a_loop_chosen_unstable_is_reported_so_and_diverges(rigid, tmp_path):
    path, runs = rigid
    run = runs["pd-stiff"]
    assert run["loop_radius"] > 1.0 and run["loop_stable"] is False
    assert run["stable"] is False and run["unstable_at"] is not None
    assert runs["pd"]["loop_stable"] is True and runs["pd"]["stable"] is True
    text = simulate(path, tmp_path / "text").output
    assert "pd-stiff: loop at rest" in text and "diverged; loop at rest unstable" in text
    assert "nominal: loop at rest 0.8 at the controller's values: stable; loop at rest stable" in text
    assert "at the initial estimates" in text and "at the true values" in text  # the adaptive run's two radii


@pytest.fixture(scope="module")
def elbow(tmp_path_factory):
    folder = tmp_path_factory.mktemp("elbow")
    # the nominal law at the plant's values (M_L = 0.3 in both), inside (T = 0.5 ms) and outside (10 ms) the region
    nominal = {"inside": {"controller": "nominal", "steps": 20, "design": {"T": 0.0005}},
               "outside": {"controller": "nominal", "steps": 20}}
    path = shortened(ELBOW, folder / "arm2-flexible.yaml", 20, nominal)
    return json.loads(simulate(path, folder / "out", "--json").stdout)["scenarios"]


def test_elbow_nominal_loop_radius_is_the_poles_and_the_zero_dynamics(elbow):
    from test_mimo_region import linearization

    from dtctl.numeric.mimo_region import invariant_zeros

    runs = elbow
    lin = linearization("arm2-flexible")
    poles = yaml.safe_load(ELBOW.read_text())["tracking"]["poles"]
    pole_radius = max(abs(p) for channel in poles for p in channel)
    for name, T, ML in (("inside", 0.0005, 0.3), ("outside", 0.01, 0.3), ("adaptive-inside", 0.0005, 1.0)):
        zeros = invariant_zeros(*lin.euler(lin.values_with(T=T, ML=ML)))
        expected = max(pole_radius, float(np.max(np.abs(zeros))))
        run = runs[name]
        # the zero dynamics' eigenvalues are simple: to ~1e-12 in the loop (entries up to 1/T^2 in the
        # law, cond ~ 1e3), the pencil's finite zeros to ~1e-10; 1e-9 (the double poles 0.8 do not decide)
        assert run["loop_radius_true"] == pytest.approx(expected, abs=1e-9), name
        assert run["zero_dynamics_radius"] == pytest.approx(np.max(np.abs(zeros)), abs=1e-9)
    for name in ("inside", "outside"):  # the law at the plant's values: both radii are the same loop
        assert runs[name]["loop_radius"] == runs[name]["loop_radius_true"]
    assert runs["inside"]["loop_stable"] is True and runs["inside"]["loop_radius"] > pole_radius  # the zero dynamics decide
    assert runs["outside"]["loop_radius"] > 1.0 and runs["outside"]["loop_stable"] is False
    # adaptive: theta_hat(0) = 0.15 against the true 1 kg is another loop, stable at T = 0.5 ms
    assert runs["adaptive-inside"]["loop_radius"] != runs["adaptive-inside"]["loop_radius_true"]
    assert runs["adaptive-inside"]["loop_stable"] is True


def test_a_dynamically_extended_loop_has_the_tracking_poles(tmp_path):
    # y1(k+1) = u1 + x3, y2(k+1) = u1: D singular, u1 delayed (tests/test_mimo_extension_loop.py); the extended
    # map has n = 4 = g1 + g2, so the loop at rest is the two channels' (z - 0.5)^2 and nothing else.  The
    # model is linear: the loop matrix is exact, the double poles' Jordan blocks move by sqrt(eps) at most
    from test_mimo_analysis import write_case

    path = write_case(tmp_path, "singular-ext", "x1: u1 + x3\nx2: u1\nx3: u2", poles="[[0.5, 0.5], [0.5, 0.5]]")
    path.write_text(path.read_text() + "reference:\n- {type: sines, terms: [{amplitude: 0.1, period: 50}]}\n"
                    "- {type: sines, terms: [{amplitude: 0.1, period: 70}]}\nscenarios:\n  run: {controller: nominal, steps: 20}\n")
    run = json.loads(simulate(str(path), tmp_path / "out", "--json").stdout)["scenarios"]["run"]
    assert run["loop_radius"] == pytest.approx(0.5, abs=1e-7) and run["loop_stable"] is True and run["stable"] is True
