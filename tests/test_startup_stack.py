"""A command's imports on a frame stack of their own, console only (dtctl.cli.process.import_command_modules).

CPython 3.11 maps and unmaps a 16 KiB frame-stack chunk on every call of a loop that runs at
a chunk's end (https://github.com/python/cpython/issues/142183); from a click command's depth,
sympy's import did so about 2,950 times.  The console process therefore imports a command's
modules in a short-lived thread, whose stack starts empty.  These tests check where the
imports run (the thread, or the caller outside the console), that the caller gets the modules
and an import's exception, and that ``dtctl analyze`` and ``dtctl simulate`` use it.  What it
saves is measured in benchmarks/bench_startup.py (the chunks mapped, counted by strace, and
the CPU time), never here.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from dtctl.cli.process import import_command_modules
from dtctl.testing.small_cases import ONE_STATE_CASE

ROOT = Path(__file__).resolve().parents[1]

RECORDER = "import threading\nTHREAD = threading.current_thread().name\nGC_ENABLED = __import__('gc').isenabled()\n"


@pytest.fixture
def recorder(tmp_path, monkeypatch):
    """A module that records, when it is executed, the name of the thread that imports it and the collector's state."""
    name = f"dtctl_probe_{os.getpid()}_{abs(hash(tmp_path)) % 10**8}"
    (tmp_path / f"{name}.py").write_text(RECORDER)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.modules.pop(name, None)


def test_console_imports_run_in_another_thread_without_collections(recorder):
    assert gc.isenabled()
    before = gc.get_freeze_count()
    import_command_modules([recorder], console=True)
    module = sys.modules[recorder]
    assert module.THREAD == "dtctl-imports" and module.THREAD != threading.current_thread().name
    assert module.GC_ENABLED is False  # imported inside imports_without_collections
    assert gc.isenabled()  # and the collector is on again afterwards, the imported objects frozen
    assert gc.get_freeze_count() >= before
    gc.unfreeze()  # the test process's objects are not ours to keep frozen


def test_outside_the_console_the_caller_imports(recorder):
    import_command_modules([recorder], console=False)
    assert sys.modules[recorder].THREAD == threading.current_thread().name
    assert sys.modules[recorder].GC_ENABLED is True


@pytest.mark.parametrize("console", [True, False])
def test_an_import_error_reaches_the_caller(console):
    with pytest.raises(ModuleNotFoundError, match="dtctl_no_such_module"):
        import_command_modules(["json", "dtctl_no_such_module"], console=console)
    gc.unfreeze()


def test_an_exception_raised_by_the_module_reaches_the_caller(tmp_path, monkeypatch):
    (tmp_path / "dtctl_probe_broken.py").write_text("raise RuntimeError('broken at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        with pytest.raises(RuntimeError, match="broken at import"):
            import_command_modules(["dtctl_probe_broken"], console=True)
        assert "dtctl_probe_broken" not in sys.modules  # a failed import leaves nothing behind, as `import` does
    finally:
        sys.modules.pop("dtctl_probe_broken", None)
        gc.unfreeze()


# the console process: which thread imports sympy, dtctl.symbolic.model (by dtctl.case.loader) and dtctl.numeric.loop
# (by dtctl.sim.scenario): an audit hook sees each ``import`` statement
THREAD_PROBE = (
    "import atexit, json, sys, threading\n"
    "probe = sys.argv.pop(1)\n"
    "sys.argv[0] = 'dtctl'\n"
    "seen = {}\n"
    "def hook(event, args):\n"
    "    if event == 'import' and args[0] in ('sympy', 'dtctl.symbolic.model', 'dtctl.numeric.loop') and args[0] not in seen:\n"
    "        seen[args[0]] = threading.current_thread().name\n"
    "sys.addaudithook(hook)\n"
    "atexit.register(lambda: open(probe, 'w').write(json.dumps(seen)))\n"
    "from dtctl.cli.main import main\n"
    "main()\n"
)


def _imports_seen(tmp_path, *args):
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    probe = tmp_path / "threads.json"
    environ = {**os.environ, "PYTHONPATH": str(ROOT), "DTCTL_NO_DISK_CACHE": "1", "DTCTL_NO_C_LOOP": "1"}
    done = subprocess.run([sys.executable, "-c", THREAD_PROBE, str(probe), *args], cwd=tmp_path, env=environ, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(probe.read_text()), done.stdout


def test_console_analyze_imports_sympy_in_the_import_thread(tmp_path):
    seen, out = _imports_seen(tmp_path, "analyze", "one.yaml")
    assert "2.08333" in out  # the analysis ran (Lambda = 2 / (1 - 0.2^2), thesis eq 2.25)
    assert seen == {"sympy": "dtctl-imports", "dtctl.symbolic.model": "dtctl-imports"}  # analyze never loads the loop module


def test_console_simulate_imports_its_modules_in_the_import_thread(tmp_path):
    case = ONE_STATE_CASE + ("reference: {type: sines, terms: [{amplitude: 0.1, period: 50}]}\n"
                             "scenarios:\n  run: {controller: nominal, plant: discrete, steps: 20}\n")
    (tmp_path / "sim.yaml").write_text(case)
    seen, _ = _imports_seen(tmp_path, "simulate", "sim.yaml", "--out", str(tmp_path / "out"))
    assert seen == {"sympy": "dtctl-imports", "dtctl.symbolic.model": "dtctl-imports", "dtctl.numeric.loop": "dtctl-imports"}
    assert (tmp_path / "out").is_dir()  # and the run was written


# the probe module, imported in the import thread: it says so, then (``to_itself``) sends SIGINT to its own
# thread, the delivery that a wait without a timeout in the command's thread would not notice, and sleeps
SLOW_PROBE = ("import signal, sys, threading, time\nprint('importing', flush=True)\n"
              "if {to_itself}:\n    signal.pthread_kill(threading.get_ident(), signal.SIGINT)\ntime.sleep(60)\n")


@pytest.mark.parametrize("to_itself", [False, True], ids=["sigint-to-the-process", "sigint-to-the-import-thread"])
def test_ctrl_c_during_the_imports_ends_the_command_at_once(tmp_path, to_itself):
    """Exit 130 and "interrupted" at once, not after the import, whichever thread the kernel hands SIGINT to.

    The command's thread waits with a timeout (``JOIN_POLL_S``), so it runs Python's SIGINT handler
    even when the signal went to the import thread (delivered here deterministically with
    ``pthread_kill``); the import thread is a daemon, so the process does not wait for it at exit.
    """
    import signal
    import time

    (tmp_path / "dtctl_probe_slow.py").write_text(SLOW_PROBE.format(to_itself=to_itself))
    # Python's own SIGINT handler first: a process started in the background by a non-interactive
    # shell (.ci/run's steps) inherits SIGINT ignored, and Python then leaves it ignored
    code = ("import signal\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from dtctl.cli.main import run_guarded\nfrom dtctl.cli.process import import_command_modules\n"
            "run_guarded(lambda: import_command_modules(['dtctl_probe_slow'], console=True))\nprint('not reached')\n")
    environ = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path)])}
    with subprocess.Popen([sys.executable, "-c", code], cwd=tmp_path, env=environ, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as process:
        try:
            assert process.stdout.readline().strip() == "importing"  # the probe's import has started, in the import thread
            if not to_itself:
                process.send_signal(signal.SIGINT)
            start = time.monotonic()
            out, err = process.communicate(timeout=30)
        finally:
            if process.poll() is None:
                process.kill()
                process.communicate()
    assert process.returncode == 130, err
    assert "interrupted" in err and "not reached" not in out
    assert time.monotonic() - start < 20  # not after the probe's 60 s sleep
