"""One BLAS thread by default for the console command, the user's setting kept, the library untouched (docs/speed.md).

:func:`dtctl.cli.main.main` sets ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and
``MKL_NUM_THREADS`` to 1 when they are not set, before numpy is imported.  The probes run
the entry point in a fresh process and look, at exit, at the environment and at the thread
count OpenBLAS actually runs with (threadpoolctl, a dependency of the sweeps).  Nothing is
timed here: the CPU it saves is in benchmarks/bench_startup.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from dtctl.cli.main import THREAD_VARIABLES, single_threaded_blas_default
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
