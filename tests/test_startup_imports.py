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
WATCHED = HEAVY + ("numpy", "sympy", "scipy.linalg", "pydantic", "rich", "rich._emoji_codes")
# rich's table of emoji codes: loaded by a markup pass with emoji on; analyze prints its case name and
# expressions as text (Console(emoji=False), a Text panel title), so a ":name:" stays as written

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
    assert "one-state" in out.splitlines()[0]  # the panel's title: the case name
    assert "rich._emoji_codes" not in loaded


@pytest.mark.parametrize("engine", ["numpy"])
def test_simulate_loads_no_plotting_solver_or_cluster_package(tmp_path, engine):
    # the numpy engine (a kernel run would need a JIT or a warm disk cache: bench_memory.py checks that path)
    loaded, _ = _loaded(tmp_path, "simulate", str(ROOT / "cases" / "ch3-partial.yaml"), "--scenario", "adaptive",
                        "--engine", engine, "--out", str(tmp_path / "out"))
    assert (tmp_path / "out").is_dir() and any((tmp_path / "out").iterdir())
    assert "numpy" in loaded
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))


# the real entry point (main(): the analysis-result cache on); at exit, which watched modules were imported
MAIN_PROBE = (
    "import atexit, json, sys\n"
    "probe = sys.argv.pop(1)\n"
    "atexit.register(lambda: open(probe, 'w').write(json.dumps([n for n in %r if n in sys.modules])))\n"
    "sys.argv[0] = 'dtctl'\n"
    "from dtctl.cli.main import main\n"
    "main()\n" % (WATCHED,)
)


def test_cached_analyze_imports_no_numpy(tmp_path):
    # the cache reads only the cache directory of dtctl.sim.jitcache, whose numpy is deferred (dtctl.deferred)
    (tmp_path / "one.yaml").write_text(ONE_STATE)
    probe = tmp_path / "probe.json"
    environ = {k: v for k, v in os.environ.items() if k != "DTCTL_NO_DISK_CACHE"}
    environ.update({"PYTHONPATH": str(ROOT), "DTCTL_CACHE_DIR": str(tmp_path / "cache")})
    outputs = []
    for _ in range(2):  # computes and stores, then replays
        done = subprocess.run([sys.executable, "-c", MAIN_PROBE, str(probe), "analyze", "one.yaml"], cwd=tmp_path, env=environ,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        outputs.append((done.stdout, set(json.loads(probe.read_text()))))
    (fresh, fresh_loaded), (cached, cached_loaded) = outputs
    assert "2.08333" in fresh and cached == fresh  # Lambda = 2 / (1 - 0.2^2): the replay is the computed output
    assert {"numpy", "sympy", "scipy.linalg"} <= fresh_loaded  # the probe sees imports
    assert cached_loaded.isdisjoint({"numpy", "sympy", "scipy.linalg", "pydantic"}), sorted(cached_loaded)


def test_deferred_module_imports_on_first_attribute_access(tmp_path):
    code = textwrap.dedent(
        """
        import json, sys
        from dtctl.deferred import deferred_module
        import dtctl.sim.jitcache as jitcache
        out = {"numpy_after_jitcache": "numpy" in sys.modules}
        colours = deferred_module("colorsys")
        out["before"] = "colorsys" in sys.modules
        out["hsv"] = list(colours.rgb_to_hsv(0.0, 0.0, 1.0))
        import colorsys
        out["same"] = colours.rgb_to_hsv is colorsys.rgb_to_hsv and getattr(colours, "nope", 7) == 7
        try:
            colours.x = 1
            out["settable"] = True
        except AttributeError:
            out["settable"] = False
        import numpy
        # jitcache's writers through the deferred numpy: the same text as through numpy itself
        out["literal"] = [jitcache._literal(numpy.float64(0.1)), jitcache._literal(numpy.int64(3)), jitcache._literal(numpy.float32)]
        out["function"] = [jitcache._module_function(numpy.exp), jitcache._module_function(numpy.tanh)]
        print(json.dumps(out))
        """
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["numpy_after_jitcache"] is False and out["before"] is False
    assert out["hsv"] == [2 / 3, 1.0, 1.0]  # pure blue: hue 240 degrees = 2/3 of the circle
    assert out["same"] is True and out["settable"] is False
    assert out["literal"] == ["np.float64(0.1)", "3", "np.float32"]
    assert out["function"] == ["np.exp", "np.tanh"]
