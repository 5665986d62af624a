"""Process-wide start-up settings of the console command only (docs/speed.md): one BLAS thread, the collector around imports.

:func:`dtctl.cli.main.main` sets ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and
``MKL_NUM_THREADS`` to 1 when they are not set, before numpy is imported.  The probes run
the entry point in a fresh process and look, at exit, at the environment and at the thread
count OpenBLAS actually runs with (threadpoolctl, a dependency of the sweeps).  ``dtctl
analyze`` imports its modules with the garbage collector off, then freezes their objects and
turns it back on (the last two tests).  Nothing is timed here: the CPU it saves is in
benchmarks/bench_startup.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from dtctl.cli.process import THREAD_VARIABLES, single_threaded_blas_default
from dtctl.testing.small_cases import ONE_STATE_CASE

ROOT = Path(__file__).resolve().parents[1]

# at exit: the three variables and the thread counts of the BLAS libraries numpy loaded
PROBE = (
    "import atexit, json, os, sys\n"
    "probe = sys.argv.pop(1)\n"
    "def report():\n"
    "    from threadpoolctl import threadpool_info\n"
    "    blas = [p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas']\n"
    "    open(probe, 'w').write(json.dumps({'env': {k: os.environ.get(k) for k in %r}, 'blas': blas}))\n"
    "atexit.register(report)\n"
    "sys.argv[0] = 'dtctl'\n"
    "import runpy\n"
    "runpy.run_module('dtctl', run_name='__main__')\n" % (THREAD_VARIABLES,)
)


def _probe(tmp_path, *args, env=None):
    probe = tmp_path / "probe.json"
    environ = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    environ.update({"PYTHONPATH": str(ROOT), "DTCTL_NO_DISK_CACHE": "1", **(env or {})})
    done = subprocess.run([sys.executable, "-c", PROBE, str(probe), *args], cwd=tmp_path, env=environ, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(probe.read_text()), done.stdout


def test_python_m_dtctl_runs_blas_on_one_thread(tmp_path):
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    found, out = _probe(tmp_path, "analyze", "one.yaml")
    assert "2.08333" in out  # the analysis ran (Lambda = 2 / (1 - 0.2^2), thesis eq 2.25): numpy and scipy were loaded
    assert found["env"] == {name: "1" for name in THREAD_VARIABLES}
    assert found["blas"] and set(found["blas"]) == {1}  # set before numpy loaded OpenBLAS: it took effect


def test_a_users_setting_is_kept(tmp_path):
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    found, _ = _probe(tmp_path, "analyze", "one.yaml", env={"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "3"})
    assert found["env"] == {"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "3", "MKL_NUM_THREADS": "1"}


def test_importing_dtctl_or_calling_cli_changes_no_environment(tmp_path):
    code = ("import json, os, sys\nimport dtctl, dtctl.cli.main\nfrom click.testing import CliRunner\n"
            "CliRunner().invoke(dtctl.cli.main.cli, ['--help'])\n"
            "print(json.dumps({k: os.environ.get(k) for k in %r}))" % (THREAD_VARIABLES,))
    environ = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env={**environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == {name: None for name in THREAD_VARIABLES}


def test_single_threaded_blas_default_sets_only_what_is_missing():
    environ = {"OMP_NUM_THREADS": "4", "OTHER": "x"}
    added = single_threaded_blas_default(environ)
    assert added == {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    assert environ == {"OMP_NUM_THREADS": "4", "OTHER": "x", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


# the collector around the imports of `dtctl analyze`: frozen objects and on again before the analysis, console only
GC_PROBE = (
    "import atexit, gc, json, sys\n"
    "probe = sys.argv.pop(1)\n"
    "sys.argv[0] = 'dtctl'\n"
    "import dtctl.cli.main as m\n"
    "import dtctl.analysis as a\n"
    "seen = {}\n"
    "original = a.analyze\n"
    "def analyze(*args, **kwargs):\n"
    "    seen.update(frozen=gc.get_freeze_count(), enabled=gc.isenabled())\n"
    "    return original(*args, **kwargs)\n"
    "a.analyze = analyze\n"
    "atexit.register(lambda: open(probe, 'w').write(json.dumps(seen)))\n"
    "m.main()\n"
)


def test_console_analyze_imports_without_collections_then_collects(tmp_path):
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    probe = tmp_path / "gc.json"
    environ = {**os.environ, "PYTHONPATH": str(ROOT), "DTCTL_NO_DISK_CACHE": "1"}
    done = subprocess.run([sys.executable, "-c", GC_PROBE, str(probe), "analyze", "one.yaml"], cwd=tmp_path, env=environ,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    seen = json.loads(probe.read_text())
    assert seen["enabled"] is True  # the analysis itself runs with the collector on
    assert seen["frozen"] > 10_000  # the imported modules' objects were frozen before it (numpy + sympy alone: ~60,000)


def test_analyze_from_python_leaves_the_collector_alone(tmp_path):
    import gc

    from click.testing import CliRunner

    from dtctl.cli.main import cli

    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    before = gc.get_freeze_count()
    done = CliRunner().invoke(cli, ["analyze", str(tmp_path / "one.yaml"), "--json"])
    assert done.exit_code == 0, done.output
    assert gc.get_freeze_count() == before and gc.isenabled()
