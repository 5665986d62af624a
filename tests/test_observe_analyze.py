"""The observer loop at rest in ``dtctl analyze`` (issue 15, item 3): ``observer_loops`` of
``analyze --json`` and its table, checked against closed forms and python-control."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES

from dtctl.cli.main import cli
from dtctl.testing import assert_same_spectrum

DESIGN_CASE = """\
name: lin2-design
title: linear second-order case with a design symbol in its model (observer analysis tests)
kind: discrete
states: [x1, x2]
input: u
parameters:
  b: {value: 0.5, unknown: true}
design:
  a: 0.9
dynamics:
  x1: x2
  x2: -0.3*x1 + a*x2 + b*u
output: x1
tracking:
  poles: [0.2, 0.3]
estimator:
  type: rls
  P0: 10
  R: 1
reference:
  type: sines
  terms:
    - {amplitude: 0.1, period: 12}
scenarios:
  fixed-gain:
    controller: nominal
    steps: 40
    observer: {type: luenberger, measured: [x1], model: map, poles: [0.1, 0.25], estimation: {type: none}}
"""


def _analyze_json(*args):
    result = CliRunner().invoke(cli, ["analyze", *map(str, args), "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _complex(pairs):
    return np.array([re + 1j * im for re, im in pairs])


@pytest.fixture(scope="module")
def ch3_loops():
    return {entry["scenario"]: entry for entry in _analyze_json(CASES / "ch3-output.yaml")["observer_loops"]}


def _rest_matrices(theta4):
    # eq 3.30 linearized at x = 0, u = 0 (by hand): x1+ = x1, x2+ = 0.2 x2, x3+ = 0.5 x3,
    # x4+ = x4 + theta4 x1 (the u and x1 x3 terms vanish); y = x3 + x4
    A = np.array([[1.0, 0, 0, 0], [0, 0.2, 0, 0], [0, 0, 0.5, 0], [theta4, 0, 0, 1.0]])
    return A, np.array([[0.0, 0.0, 1.0, 1.0]])


@pytest.mark.parametrize("name, theta4", [("nominal-ekf", 0.15), ("nominal-luenberger", 0.15), ("adaptive-joint", 0.12)])
def test_ch3_output_loop_splits_into_tracking_zero_dynamics_and_the_dlqe_error_poles(ch3_loops, name, theta4):
    import control

    entry = ch3_loops[name]
    assert entry["gain"] == "dlqe" and entry["measured"] == ["y"] and entry["stable"]
    # the observer error: python-control's steady-state predictor on the hand-linearized model with the
    # case's Q = 1e-8 I, R = 1e-6 (theta-hat(0) in the observer's model: theta4 = 0.12 for adaptive);
    # eig(A - L C) of the predictor = eig(A - K C A) of the filter form (A (I - K C) ~ (I - K C) A).
    # x2 is unobservable at rest (u = 0): its 0.2 stays.  Tolerance: central differences at h ~ 1e-6
    # of a smooth map, ~1e-9 per entry; the eigenvalues are simple: 1e-7
    A, C = _rest_matrices(theta4)
    _L, _P, E = control.dlqe(A, np.eye(4), C, 1e-8 * np.eye(4), 1e-6 * np.eye(1))
    assert_same_spectrum(_complex(entry["loop"]["eigenvalues"]["observer_error"]), E, atol=1e-7)
    # the exact-state loop at the true values: the tracking poles 0.9, 0.9 (case file) and the zero
    # dynamics 0.5, 0.2 (eq 3.39); the double pole is a Jordan block: finite differences give it to
    # sqrt(1e-12 per entry) = 1e-6
    true = entry["loop_true"]["eigenvalues"]
    assert_same_spectrum(_complex(true["exact_state"]), np.array([0.9, 0.9, 0.5, 0.2]), atol=1e-6)
    # separation: at the true values the loop is the union (mismatch at the differences' accuracy)
    assert entry["loop_true"]["separation_mismatch"] < 1e-6
    assert_same_spectrum(_complex(true["loop"]), np.concatenate([_complex(true["exact_state"]), _complex(true["observer_error"])]), atol=1e-6)
    # the plain loop's radius equals numeric/loop.py's verdict (exact derivatives, a second method)
    assert entry["loop"]["plain_radius"] == pytest.approx(entry["plain_verdict"]["loop_radius"], abs=1e-6)
    assert entry["loop_true"]["plain_radius"] == pytest.approx(entry["plain_verdict"]["loop_radius_true"], abs=1e-6)


def test_joint_ekf_at_its_initial_estimate_couples_the_blocks(ch3_loops):
    entry = ch3_loops["adaptive-joint"]
    # theta-hat(0) = 0.8 x truth: the exact-state loop with the estimates frozen there has radius
    # 0.875 (numeric/loop.py's exact derivatives; the finite differences agree, test above), not the
    # design's 0.9; with the observer on the same wrong values the blocks no longer separate, and the
    # loop stays stable at rest
    assert entry["plain_verdict"]["loop_radius"] == pytest.approx(0.875, abs=1e-9)
    assert entry["loop"]["separation_mismatch"] > 1e-2
    assert entry["loop"]["radius"] < 1.0 and entry["parameter_eigenvalues_at_one"] == 4
    # d f/d theta at x = 0, u = 0 is (1 + x2) u, x1 x3, x4^2, x1 = 0: freezing theta is exact there
    assert entry["parameter_jacobian_at_rest"] == 0.0


def test_separation_interval_of_a_design_symbol_matches_jury_on_the_error_matrix(tmp_path):
    # x2+ = -0.3 x1 + a x2 + b u with the law cancelling the plant: the exact-state loop's poles are the
    # tracking poles 0.2, 0.3 for every a (unbounded interval).  The observer gain K is placed at
    # a = 0.9 (poles 0.1, 0.25) and kept: (I - K C) A(a) = [[0, 1 - k1], [-0.3, a - k2]] with
    # k1 = 11/12, k2 = 0.55, characteristic z^2 - (a - 0.55) z + 0.025; Jury: |a - 0.55| < 1.025,
    # a in (-0.475, 1.575).  The refinement's tolerance is 1e-6.
    path = tmp_path / "lin2-design.yaml"
    path.write_text(DESIGN_CASE)
    (entry,) = _analyze_json(path, "--free", "a")["observer_loops"]
    check = entry["intervals"]["a"]["start"]
    assert check["plain"]["lower"] is None and check["plain"]["upper"] is None and check["plain"]["contains_default"]
    for interval in (check["observer_error"], check["observer"]):  # the loop's by separation (nominal law, true values)
        assert interval["lower"] == pytest.approx(-0.475, abs=1e-5)
        assert interval["upper"] == pytest.approx(1.575, abs=1e-5)
    assert check["intact"] is False  # the observer poles cut the exact-state loop's (unbounded) interval
    assert entry["intervals"]["a"]["true"] == check  # nominal law at the case's values: one loop
    assert_same_spectrum(_complex(entry["loop"]["eigenvalues"]["loop"]), np.array([0.2, 0.3, 0.1, 0.25]), atol=1e-7)
    text = CliRunner().invoke(cli, ["analyze", str(path), "--free", "a"])
    assert text.exit_code == 0, text.output
    assert "Observer loop at rest" in text.stdout and "not intact" in text.stdout


def test_cases_without_observers_keep_their_analyze_json():
    # the key is added only for a case with a state observer: the text of --json is the analysis's own
    from dtctl import analyze, load_case

    for name in ("ch3-partial", "ch5-io"):
        result = CliRunner().invoke(cli, ["analyze", str(CASES / f"{name}.yaml"), "--json"])
        assert result.exit_code == 0
        assert result.stdout == json.dumps(analyze(load_case(CASES / f"{name}.yaml")).to_dict(), indent=2) + "\n"
        assert "observer_loops" not in result.stdout


def test_a_loop_that_is_not_finite_is_null_in_json_and_said_in_the_table():
    # a singular law at rest gives a non-finite Jacobian: JSON has no Infinity/NaN, the table says so
    from rich.console import Console

    from dtctl.cli.observer_render import render_observer_loops
    from dtctl.observe.analysis import ObserverLoop
    from dtctl.observe.case_loops import _loop_entry

    nan = np.full(2, np.nan + 0j)
    entry = _loop_entry(ObserverLoop(np.zeros((4, 4)), np.inf, np.inf, np.inf, np.inf, np.concatenate([nan, nan]), nan, nan))
    assert entry["radius"] is None and entry["eigenvalues"]["observer_error"] == [None, None] and entry["stable"] is False
    json.dumps(entry, allow_nan=False)
    console = Console(width=160, record=True)
    row = {"scenario": "s", "observer": "ekf", "measured": None, "gain": "dlqe", "loop": entry, "loop_true": entry, "stable": False, "parameter_eigenvalues_at_one": 0}
    render_observer_loops([row], console)
    text = console.export_text()
    assert "not finite" in text and "unstable" in text


def test_each_distinct_observer_loop_is_computed_once(monkeypatch):
    # ch3-output: its scenarios' loops at theta-hat(0) and at the truth, several with the same
    # numbers (a non-estimating law: theta-hat(0) is the truth); each distinct one is computed once
    # and shared, and the entries are those of a computation without sharing
    import dtctl.observe.case_loops as case_loops
    from dtctl import analyze, load_case

    case = load_case(CASES / "ch3-output.yaml")
    result = analyze(case)
    calls = []
    real = case_loops.observer_loop

    def counting(compiled, model, alpha, gain, plant_values, controller_values, x_rest, period):
        calls.append((np.asarray(gain).tobytes(), np.asarray(plant_values).tobytes(), np.asarray(controller_values).tobytes(), float(period)))
        return real(compiled, model, alpha, gain, plant_values, controller_values, x_rest, period)

    monkeypatch.setattr(case_loops, "observer_loop", counting)
    shared = case_loops.case_observer_loops(case, result)
    assert len(calls) == len(set(calls))  # no loop computed twice
    assert len(calls) < 2 * len(shared)  # and some were shared (2 loops per scenario)
    monkeypatch.setattr(case_loops, "_shared_loop", lambda memo, *args: real(*args))  # every loop computed afresh
    assert case_loops.case_observer_loops(case, result) == shared
