"""``dtctl simulate`` and ``dtctl report`` of a case with several inputs (issue 17; docs/mimo.md).

The shipped scenarios of ``cases/arm2-rigid.yaml`` (T = 0.01 s, references
0.3 sin(2 pi k/400) and 0.15 sin(2 pi k/550), 2000 steps, Euler plant):
``nominal`` (exact parameters, consistent start), ``nominal-heavy`` (the
law's M_L = 0.3, true 1 kg), ``adaptive`` (RLS from 0.15, true 1 kg) and
``pd`` (kp 20/10, kd 2/1, true 1 kg).  One ``simulate --json`` of all four
costs about 3 CPU-seconds (module fixture).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES

from dtctl.cli.main import cli

ARM = CASES / "arm2-rigid.yaml"


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("mimo")
    result = CliRunner().invoke(cli, ["simulate", str(ARM), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout)


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    header, body = rows[0], rows[1:]
    table = np.array([[float(v) if v else np.nan for v in row] for row in body])
    return {name: table[:, i] for i, name in enumerate(header)}


def test_nominal_law_with_exact_parameters_tracks_both_joints_to_rounding(simulated):
    _, payload = simulated
    run = payload["scenarios"]["nominal"]
    assert run["stable"] and run["held_steps"] == 0 and run["steps"] == 2000
    # y(k+2) = v exactly on the Euler model; the start is on the reference, so e = 0 but for the rounding
    # of each step's D^-1 solve (cond D = 29, about 3 digits lost on |y| <= 0.3): 1e-12 is a loose bound
    # (docs/mimo.md measures 1.0e-15 and 3.9e-16)
    for label in ("y1", "y2"):
        assert run["outputs"][label]["max_error"] < 1e-12
    assert run["outputs"]["y1"]["expression"] == "q1" and run["outputs"]["y2"]["expression"] == "q2"
    assert run["max_error"] == max(run["outputs"][o]["max_error"] for o in ("y1", "y2"))


def test_adaptive_law_converges_in_the_payload_and_removes_the_nominal_error(simulated):
    _, payload = simulated
    adaptive, heavy = payload["scenarios"]["adaptive"], payload["scenarios"]["nominal-heavy"]
    assert adaptive["stable"] and heavy["stable"]
    # docs/mimo.md: final estimate 0.9999967 from 0.15 (true 1.0): the prior P0 = 100 keeps a bias of
    # (0.15 - 1) / (1 + P0 sum |psi|^2) (checked exactly below); 1e-5 is three times it
    assert abs(adaptive["final_estimates"]["ML"] - 1.0) < 1e-5
    assert adaptive["estimation_error"] == pytest.approx(abs(adaptive["final_estimates"]["ML"] - 1.0), rel=1e-12)
    # steady state (last 10 %): 6.2e-10 and 1.2e-8 measured; the nominal law keeps 2.8e-4 and 5.2e-3
    for label in ("y1", "y2"):
        assert adaptive["outputs"][label]["steady_state_error"] < 1e-7
        assert heavy["outputs"][label]["steady_state_error"] > 1e-4
        assert adaptive["outputs"][label]["steady_state_error"] < 1e-3 * heavy["outputs"][label]["steady_state_error"]


def test_final_estimate_is_the_regularized_least_squares_solution(simulated):
    # RLS (eqs 2.8-2.9) from theta0 with P0 = 100 I and R = I equals, in exact arithmetic, the batch solution
    # theta = (theta0/P0 + sum psi'Y) / (1/P0 + sum psi'psi); psi and Y recomputed from the CSV's states and inputs
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.sim.mimo_batch import compile_mimo

    out, payload = simulated
    signals = read_csv(out / "arm2-rigid-adaptive.csv")
    compiled = compile_mimo(analyze(load_case(ARM)))
    values = compiled.nominal_values.copy()
    values[compiled.unknown_index[0]] = 1.0
    x = np.stack([signals[n] for n in ("q1", "q2", "w1", "w2")])
    u = np.stack([signals["tau1"], signals["tau2"]])
    args = (*x[:, :-1], *u[:, :-1], *x[:, 1:], *(np.full(x.shape[1] - 1, v) for v in values))
    psi = np.asarray(compiled.functions["regressor"](*args), dtype=float).reshape(2, -1)
    Y = np.asarray(compiled.functions["observation"](*args), dtype=float).reshape(2, -1)
    batch = (0.15 / 100 + np.sum(psi * Y)) / (1 / 100 + np.sum(psi * psi))
    final = payload["scenarios"]["adaptive"]["final_estimates"]["ML"]
    # the offset from the truth (3.3e-6) agrees to 1e-6 relative: the CSV's 17 digits and 2000 rank-one updates
    assert (final - 1.0) == pytest.approx(batch - 1.0, rel=1e-6)
    assert signals["theta_hat_ML"][0] == 0.15 and signals["theta_hat_ML"][-1] == final


def test_signals_csv_and_metrics_json_per_scenario(simulated):
    out, payload = simulated
    assert set(payload["scenarios"]) == {"nominal", "nominal-heavy", "adaptive", "pd"}
    for name, run in payload["scenarios"].items():
        document = json.loads((out / f"arm2-rigid-{name}.json").read_text())
        assert document == {"case": "arm2-rigid", "scenario": name, **run}
    with open(out / "arm2-rigid-nominal.csv", newline="") as handle:
        header = next(csv.reader(handle))
    assert header == ["k", "t", "y1", "y1_m", "e_y1", "y2", "y2_m", "e_y2", "tau1", "tau2", "q1", "q2", "w1", "w2", "theta_hat_ML"]
    signals = read_csv(out / "arm2-rigid-nominal.csv")
    assert len(signals["k"]) == 2001 and np.isnan(signals["tau1"][-1])
    k = signals["k"]
    # the references written are the case's sines, and y1 = q1 (the outputs are the joint angles); the
    # argument 2 pi k/N reaches 31 rad, whose ulp (3.6e-15) bounds the difference of two roundings of it
    np.testing.assert_allclose(signals["y1_m"], 0.3 * np.sin(2 * np.pi * k / 400), rtol=0, atol=4e-15)
    np.testing.assert_allclose(signals["y2_m"], 0.15 * np.sin(2 * np.pi * k / 550), rtol=0, atol=4e-15)
    np.testing.assert_array_equal(signals["y1"], signals["q1"])
    for label in ("y1", "y2"):
        assert np.nanmax(np.abs(signals[f"e_{label}"])) == pytest.approx(payload["scenarios"]["nominal"]["outputs"][label]["max_error"], rel=1e-12, abs=1e-300)
    assert payload["scenarios"]["nominal"]["inputs"]["tau1"]["max_input"] == pytest.approx(np.nanmax(np.abs(signals["tau1"])), rel=1e-15)


def test_pd_per_joint_is_the_written_law(simulated):
    # u_i(k) = kp_i e_i(k) + kd_i (e_i(k) - e_i(k-1)) / T with e = y_m - y, kp = (20, 10), kd = (2, 1), T = 0.01
    out, payload = simulated
    s = read_csv(out / "arm2-rigid-pd.csv")
    for label, tau, kp, kd in (("y1", "tau1", 20.0, 2.0), ("y2", "tau2", 10.0, 1.0)):
        e = s[f"{label}_m"] - s[label]
        expected = kp * e[1:-1] + kd * (e[1:-1] - e[:-2]) / 0.01
        np.testing.assert_allclose(s[tau][1:-1], expected, rtol=1e-12, atol=1e-12)
    run = payload["scenarios"]["pd"]
    assert run["stable"] and run["outputs"]["y1"]["steady_state_error"] > 10 * payload["scenarios"]["adaptive"]["max_error"]


def test_c_engine_is_refused_for_several_inputs(tmp_path):
    # the numba engine runs them (tests/test_mimo_kernel.py); the generated C controller is SISO
    result = CliRunner().invoke(cli, ["simulate", str(ARM), "--scenario", "nominal", "--engine", "c", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "not C yet" in result.output
    assert not list(tmp_path.iterdir())


def test_pd_gains_of_the_wrong_length_are_refused_with_their_key(tmp_path):
    text = ARM.read_text().replace("kp: [20.0, 10.0]", "kp: [20.0, 10.0, 5.0]")
    path = tmp_path / "arm.yaml"
    path.write_text(text)
    result = CliRunner().invoke(cli, ["simulate", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "scenarios.pd.kp" in result.output and "2 gains" in result.output


def test_a_list_of_pd_gains_is_refused_for_one_input(tmp_path):
    text = (CASES / "ch2-full.yaml").read_text()
    assert "scenarios:" in text
    text = text.replace("scenarios:", "scenarios:\n  pdlist: {controller: pd, steps: 10, kp: [1.0, 2.0], kd: 0.1}", 1)
    path = tmp_path / "siso.yaml"
    path.write_text(text)
    result = CliRunner().invoke(cli, ["simulate", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "lists of PD gains are for several joints" in result.output


def test_report_has_panels_and_metrics_per_output(tmp_path):
    from dtctl.case.loader import load_case
    from dtctl.report.collect import collect
    from dtctl.report.html import render_case

    data = collect(load_case(ARM), ["adaptive"], attraction=False)
    assert list(data.runs) == ["adaptive"] and data.runs["adaptive"]["final_estimates"]["ML"] == pytest.approx(1.0, abs=1e-5)
    assert {"y1", "y1_m", "e_y2", "tau2"} <= set(data.signals["adaptive"])
    page = render_case(data)
    assert "Metrics per output and input" in page and "xi2,1 = y2(k+1)" in page and "1/1 runs stable" in page
    # the closed-loop verdict of simulate --json (tests/test_mimo_simulate_verdict.py), in the runs table
    assert data.runs["adaptive"]["loop_stable"] is True and "at the initial estimates" in page and "stable; loop at rest stable" in page
    assert data.run_figures["adaptive"].startswith(("<svg", "<img"))


def test_report_of_an_extended_case_shows_the_analysis_and_its_runs(tmp_path):
    # the loop of a dynamically extended case runs its extended model (tests/test_mimo_extension_loop.py):
    # simulate runs it, the report shows the extension and the run (before: refused, exit 1, no runs)
    from test_mimo_analysis import write_case

    from dtctl.case.loader import load_case
    from dtctl.report.collect import collect

    path = write_case(tmp_path, "singular-ext", "x1: u1 + x3\nx2: u1\nx3: u2", poles="[[0.5, 0.5], [0.5, 0.5]]")
    path.write_text(path.read_text() + "reference:\n- {type: sines, terms: [{amplitude: 0.1, period: 50}]}\n"
                    "- {type: sines, terms: [{amplitude: 0.1, period: 70}]}\nscenarios:\n  run: {controller: nominal, steps: 20}\n")
    result = CliRunner().invoke(cli, ["simulate", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    data = collect(load_case(path), attraction=False)
    assert list(data.runs) == ["run"] and data.runs["run"]["stable"] and data.analysis["dynamic_extension"] is not None
    assert "z1_u1" in data.signals["run"]


# (moved) sweeps of cases with several inputs run now: tests/test_sweep_mimo.py (issue 17)
