"""`dtctl simulate --steps N --record-every M`: long runs in bounded memory (issue 13 item 6).

The decimated files must hold exactly the rows k = 0, M, 2M, ... of the full recording (same text, byte
for byte), and the metrics must not depend on the decimation (they are computed online over every
sample).  The memory itself (10,000,000 steps under 300 MB) is measured in benchmarks/bench_memory.py
and docs/speed.md, never here.  Runs use the numpy engine (no JIT), 2,000 samples at most.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from dtctl.cli.main import cli

CASE = str(Path(__file__).resolve().parent.parent / "cases" / "ch3-partial.yaml")


def _simulate(tmp_path: Path, name: str, scenario: str, *options: str):
    out = tmp_path / name
    done = CliRunner().invoke(cli, ["simulate", CASE, "--scenario", scenario, "--engine", "numpy", "--json", "--out", str(out), *options])
    assert done.exit_code == 0, done.output
    metrics = json.loads(done.output)["scenarios"][scenario]
    lines = (out / f"ch3-partial-{scenario}.csv").read_text().splitlines()
    return metrics, lines


def test_decimated_rows_are_the_full_recordings_rows_and_the_metrics_do_not_change(tmp_path):
    full, full_lines = _simulate(tmp_path, "full", "adaptive", "--steps", "2000")
    every, lines = _simulate(tmp_path, "every", "adaptive", "--steps", "2000", "--record-every", "150")
    assert full["steps"] == every["steps"] == 2000  # the scenario's 600 overridden
    assert len(full_lines) == 1 + 2001
    # header, then k = 0, 150, ..., 1950: the same text as those rows of the full file (k and t included)
    assert lines[0] == full_lines[0]
    assert lines[1:] == full_lines[1::150]
    assert [int(row.split(",")[0]) for row in lines[1:]] == list(range(0, 2001, 150))
    assert full == every  # max |e|, steady |e|, max |u|, estimation error: online over every sample


def test_a_diverging_run_reports_the_same_maxima_when_decimated(tmp_path):
    # nominal-120 diverges at k = 23 (thesis Fig 3.5): the maxima before divergence come from the recorded
    # trajectory when every sample is recorded, from the engine's online maxima when decimated
    full, _ = _simulate(tmp_path, "full", "nominal-120")
    every, lines = _simulate(tmp_path, "every", "nominal-120", "--record-every", "10")
    assert full["stable"] is False and full["unstable_at"] == 23
    assert full["max_error_before_divergence"] is not None and full["max_input_before_divergence"] is not None
    assert every == full
    assert [row.split(",")[0] for row in lines[1:4]] == ["0", "10", "20"]


@pytest.mark.parametrize("options, message", [
    (["--record-every", "0"], "--record-every"),
    (["--steps", "0"], "--steps"),
    (["--steps", "10000001"], "--steps"),
    (["--engine", "c", "--record-every", "10"], "--record-every needs --engine numpy, numba or auto"),
])
def test_bad_values_are_usage_errors(tmp_path, options, message):
    done = CliRunner().invoke(cli, ["simulate", CASE, "--scenario", "adaptive", "--out", str(tmp_path), *options])
    assert done.exit_code == 2 and message in done.output
    assert not any(tmp_path.iterdir())  # nothing written
