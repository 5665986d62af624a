"""One writer per sweep folder: a second sweep is refused while the first runs; --resume after kill -9 takes over.

Real processes: the first sweep runs in a child Python process that pauses
after its first stored batch (``on_chunk``) until the test releases it, so the
overlap does not depend on timing; the second sweep is the ``dtctl`` command.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from attack_cases import TINY

WAIT_SECONDS = 150.0
"""Longest wait for the child to store its first batch (imports and the analysis on a shared machine)."""

GRID = "theta1=0.4:0.6:6"
OTHER_GRID = "theta1=0.45:0.65:4"


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _first_sweep(case: Path, out: Path, marker: Path, release: Path) -> subprocess.Popen:
    script = textwrap.dedent(
        f"""
        import time
        from pathlib import Path
        from dtctl.sweep.api import run_definition
        from dtctl.sweep.grid import parse_grid
        from dtctl.sweep.plan import SweepDefinition

        def pause(chunk):
            Path({str(marker)!r}).write_text(str(chunk))
            deadline = time.monotonic() + {WAIT_SECONDS}
            while not Path({str(release)!r}).exists() and time.monotonic() < deadline:
                time.sleep(0.05)

        definition = SweepDefinition({str(case)!r}, "nominal", (parse_grid({GRID!r}),), steps=20, batch=2)
        run_definition(definition, {str(out)!r}, on_chunk=pause)
        """
    )
    return subprocess.Popen([sys.executable, "-c", script], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path: Path, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + WAIT_SECONDS
    while not path.exists():
        if process.poll() is not None:
            raise AssertionError(f"the first sweep ended early: {process.communicate()}")
        if time.monotonic() > deadline:
            process.kill()
            raise AssertionError("the first sweep did not store a batch in time")
        time.sleep(0.1)


def _dtctl(*args):
    return subprocess.run([sys.executable, "-m", "dtctl.cli.main", *args], env=_env(), capture_output=True, text=True, timeout=WAIT_SECONDS)


def _in_process(case_file: Path, out: Path, resume: bool = False):
    from dtctl.sweep.api import run_definition
    from dtctl.sweep.grid import parse_grid
    from dtctl.sweep.plan import SweepDefinition

    definition = SweepDefinition(str(case_file), "nominal", (parse_grid(GRID),), steps=20, batch=2)
    return run_definition(definition, out, resume=resume)


@pytest.fixture
def case_file(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


def test_second_sweep_into_a_busy_folder_is_refused_and_the_first_is_complete(tmp_path, case_file):
    from dtctl.sweep.store import read_table

    out, marker, release = tmp_path / "out", tmp_path / "started", tmp_path / "release"
    first = _first_sweep(case_file, out, marker, release)
    try:
        _wait_for(marker, first)
        second = _dtctl("sweep", str(case_file), "--scenario", "nominal", "--grid", OTHER_GRID, "--steps", "20", "--out", str(out), "--json")
    finally:
        release.write_text("go")
        stdout, stderr = first.communicate(timeout=WAIT_SECONDS)
    assert second.returncode == 1, (second.stdout, second.stderr)
    assert "being written by another dtctl sweep" in second.stderr and str(out) in second.stderr
    assert f"pid {first.pid}" in second.stderr
    assert "Traceback" not in second.stderr and second.stdout == ""
    assert first.returncode == 0, stderr
    # the first sweep's table holds its own grid, complete, and the metrics of an independent run of it
    table = read_table(next(p for p in out.iterdir() if p.name.startswith("sweep.") and p.suffix in (".parquet", ".csv")))
    np.testing.assert_allclose(np.sort(table["theta1"]), np.linspace(0.4, 0.6, 6), rtol=0, atol=1e-15)
    reference = _in_process(case_file, tmp_path / "again").outcome.table  # an independent run of the same grid
    order, reference_order = np.argsort(table["theta1"]), np.argsort(reference["theta1"])
    for column in ("max_error", "max_input", "stable"):
        # the same runs in the same order of operations: equal to the last bit (NaN for a diverged cell)
        np.testing.assert_array_equal(np.asarray(table[column])[order], np.asarray(reference[column])[reference_order])


def test_resume_after_kill_9_takes_the_lock_over(tmp_path, case_file):
    from dtctl.sweep.store import read_table

    out, marker, release = tmp_path / "out", tmp_path / "started", tmp_path / "release"
    first = _first_sweep(case_file, out, marker, release)
    _wait_for(marker, first)
    first.send_signal(signal.SIGKILL)  # the kernel releases the flock with the process
    first.communicate(timeout=WAIT_SECONDS)
    resumed = _in_process(case_file, out, resume=True)  # this process takes the dead one's lock over
    assert resumed.outcome.complete and 0 < resumed.outcome.cells_computed < 6  # the stored batch was kept
    table = read_table(next(p for p in out.iterdir() if p.name.startswith("sweep.") and p.suffix in (".parquet", ".csv")))
    assert len(table["theta1"]) == 6
