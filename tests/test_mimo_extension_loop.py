"""The closed loop of a dynamically extended case (issue 17; docs/mimo.md, "Closed loop").

The case of tests/test_mimo_analysis.py: x1(k+1) = u1 + x3, x2(k+1) = u1, x3(k+1) = u2, outputs
y = (x1, x2).  Its decoupling matrix D = [[1, 0], [1, 0]] is singular at every state (u2 reaches no
output at the first step), so no static law exists; dtctl delays u1 (z(k+1) = u1, the plant sees
u1(k) = z(k)), which gives D_e = [[1, 1], [1, 0]] and g = (2, 2) on n = 4.  The law
u = D_e^-1 (v - A_e) drives the new inputs; the plant is the extended map.

Checked here, independently of the loop's code:
* the error of each output obeys the tracking polynomial (z - 0.5)^2 = z^2 - z + 0.25 from the
  third sample on (y(k+2) = v exactly: the model is linear with integer coefficients, so only
  rounding of sums of numbers <= 0.3 remains: 1e-15);
* the original (unextended) plant, re-simulated from the recorded z and u2 (z(k) the applied u1),
  gives the recorded states, and z is the law's u1 one sample late (the delay).
"""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest
from click.testing import CliRunner
from test_mimo_analysis import write_case

from dtctl.cli.main import cli

STEPS = 60

REFERENCES = (
    "reference:\n- {type: sines, terms: [{amplitude: 0.1, period: 50}]}\n- {type: sines, terms: [{amplitude: 0.1, period: 70}]}\n"
    "scenarios:\n  track: {controller: nominal, steps: 60}\n  zoh: {controller: nominal, plant: zoh, steps: 10}\n"
)


@pytest.fixture(scope="module")
def extended(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ext")
    path = write_case(folder, "singular-ext", "x1: u1 + x3\nx2: u1\nx3: u2", poles="[[0.5, 0.5], [0.5, 0.5]]")
    path.write_text(path.read_text() + REFERENCES)
    return path


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    table = np.array([[float(v) if v else np.nan for v in row] for row in rows[1:]])
    return {name: table[:, i] for i, name in enumerate(rows[0])}


def test_extended_case_tracks_with_the_tracking_polynomial(extended, tmp_path):
    result = CliRunner().invoke(cli, ["simulate", str(extended), "--scenario", "track", "--json", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    run = json.loads(result.stdout)["scenarios"]["track"]
    assert run["stable"] and run["held_steps"] == 0 and run["zero_dynamics_radius"] == 0.0  # sum g = n: no internal dynamics
    s = read_csv(tmp_path / "singular-ext-track.csv")
    for label in ("y1", "y2"):
        e = s[label] - s[f"{label}_m"]
        residual = e[2:] - e[1:-1] + 0.25 * e[:-2]  # (z - 0.5)^2 with alpha = (-1, 0.25)
        assert np.max(np.abs(residual)) < 1e-15 and np.max(np.abs(e)) > 5e-3  # from rest: a real transient
        # e(k) = (c0 + c1 k) 0.5^k: 60 samples take it to rounding
        assert run["outputs"][label]["steady_state_error"] < 1e-15
    assert np.max(np.abs(s["y1"][40:] - s["y1_m"][40:])) < 1e-12


def test_extended_loop_is_the_original_plant_with_the_input_delayed(extended, tmp_path):
    result = CliRunner().invoke(cli, ["simulate", str(extended), "--scenario", "track", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    s = read_csv(tmp_path / "singular-ext-track.csv")
    applied_u1, u2, new_u1 = s["z1_u1"], s["u2"], s["u1"]
    # the delay: z(k+1) = the law's u1(k)
    np.testing.assert_array_equal(applied_u1[1:], new_u1[:-1])
    # the original plant (written out here) with u1(k) = z(k)
    x1, x2, x3 = np.zeros(STEPS + 1), np.zeros(STEPS + 1), np.zeros(STEPS + 1)
    for k in range(STEPS):
        x1[k + 1] = applied_u1[k] + x3[k]
        x2[k + 1] = applied_u1[k]
        x3[k + 1] = u2[k]
    np.testing.assert_array_equal(np.column_stack([x1, x2, x3]), np.column_stack([s["x1"], s["x2"], s["x3"]]))
    assert np.nanmax(np.abs(new_u1)) > 1e-2  # the law did act (NaN: no input at the last sample)


def test_zoh_plant_of_an_extended_case_is_refused_with_its_key(extended, tmp_path):
    result = CliRunner().invoke(cli, ["simulate", str(extended), "--scenario", "zoh", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "scenarios.zoh.plant" in result.output and "discrete map" in result.output


@pytest.mark.skipif(not os.environ.get("DTCTL_MIMO_KERNEL_ALL"), reason="compiles one more MIMO kernel (10-30 s cold): DTCTL_MIMO_KERNEL_ALL=1")
def test_extended_case_on_the_numba_kernel(extended, tmp_path):
    out = {}
    for engine in ("numpy", "numba"):
        result = CliRunner().invoke(cli, ["simulate", str(extended), "--scenario", "track", "--engine", engine, "--out", str(tmp_path / engine)])
        assert result.exit_code == 0, result.output
        out[engine] = (tmp_path / engine / "singular-ext-track.csv").read_text()
    assert out["numba"] == out["numpy"]  # no elementary function in this model: the same operations, the same text
