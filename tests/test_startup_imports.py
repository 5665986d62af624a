"""What `dtctl --help`, `dtctl analyze` and `dtctl simulate` import (issue 13 items 1 and 6; nothing is timed).

Each command runs in a fresh interpreter through the CLI (``cli.main(..., standalone_mode=False)``);
the child then reports which of the heavy packages are in ``sys.modules``.  The start-up budget itself
(CPU seconds, old tree against new) is measured in ``benchmarks/bench_startup.py``, never here.
The positive checks (sympy and scipy.linalg are loaded by `analyze`, numpy by `simulate`) show that the
probe sees imports at all, so an absent package means the command did not load it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from dtctl.testing.small_cases import ONE_STATE_CASE

ROOT = Path(__file__).resolve().parents[1]

# never needed by analyze of a small case or by a kernel/numpy simulation (docs/speed.md, "Start-up")
HEAVY = ("control", "cvxpy", "numba", "llvmlite", "matplotlib", "dask", "distributed", "pandas", "pyarrow",
         "scipy.signal", "scipy.optimize", "scipy.integrate", "scipy.sparse")
PROBE = textwrap.dedent(
    """
    import json, sys
    from dtctl.cli.main import cli
    try:
        cli.main(sys.argv[2:], prog_name="dtctl", standalone_mode=False)
        status = 0
    except SystemExit as exc:
        status = exc.code
    names = sys.argv[1].split(",")
    print(json.dumps({"status": status, "loaded": [n for n in names if n in sys.modules]}), file=sys.stderr)
    """
)
WATCHED = HEAVY + ("numpy", "sympy", "scipy.linalg", "pydantic", "rich")

ONE_STATE = ONE_STATE_CASE


def _loaded(tmp_path, *args) -> tuple[set[str], str]:
    """(the watched packages the command imported, its stdout) for ``dtctl <args>`` in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", PROBE, ",".join(WATCHED), *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    report = json.loads(done.stderr.strip().splitlines()[-1])
    assert report["status"] in (0, None), done.stderr
    return set(report["loaded"]), done.stdout


def test_help_loads_no_numeric_package(tmp_path):
    loaded, out = _loaded(tmp_path, "--help")
    assert "analyze" in out and "simulate" in out
    assert loaded == set(), loaded  # not even numpy: `dtctl --help` stays near 0.1 s


def test_analyze_of_a_one_state_case_loads_only_what_it_uses(tmp_path):
    (tmp_path / "one.yaml").write_text(ONE_STATE)
    loaded, out = _loaded(tmp_path, "analyze", "one.yaml")
    assert "Lambda" in out and "2.08333" in out  # the Lyapunov design ran: Lambda = 2 / (1 - 0.2^2) (thesis eq 2.25)
    assert {"numpy", "sympy", "scipy.linalg", "pydantic", "rich"} <= loaded  # what it does use (the probe works)
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))


@pytest.mark.parametrize("engine", ["numpy"])
def test_simulate_loads_no_plotting_solver_or_cluster_package(tmp_path, engine):
    # the numpy engine (a kernel run would need a JIT or a warm disk cache: bench_memory.py checks that path)
    loaded, _ = _loaded(tmp_path, "simulate", str(ROOT / "cases" / "ch3-partial.yaml"), "--scenario", "adaptive",
                        "--engine", engine, "--out", str(tmp_path / "out"))
    assert (tmp_path / "out").is_dir() and any((tmp_path / "out").iterdir())
    assert "numpy" in loaded
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))
