"""`.ci/run`'s `step`: a step over its time limit fails with every Python thread's stack, leftovers are ended.

The function is taken from the script itself and run by bash on small commands, with limits of
a few seconds: what CI does with a test run or a report that hangs (instead of holding the
run until an outer limit ends it without a word).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not all(shutil.which(tool) for tool in ("bash", "setsid", "ps")),
                                reason="needs bash, util-linux's setsid and procps' ps")


def _step_function() -> str:
    """The script's steps part: its traps and the ``step`` function."""
    text = (ROOT / ".ci" / "run").read_text()
    found = re.search(r"^# >>> steps.*?^# <<< steps\n", text, re.S | re.M)
    assert found and "step() {" in found.group(0), "no steps part in .ci/run"
    return found.group(0)


def _bash(script: str, tmp_path: Path) -> subprocess.CompletedProcess:
    program = "set -euo pipefail\nexport PYTHONFAULTHANDLER=1\nWORK=\"$PWD\"\n" + _step_function() + script
    return subprocess.run(["bash", "-c", program], cwd=tmp_path, capture_output=True, text=True, timeout=60)


def test_a_step_that_succeeds_passes_its_output_through(tmp_path):
    done = _bash(f"step 20 hello {sys.executable} -c \"print('made it')\"\necho after\n", tmp_path)
    assert done.returncode == 0, done.stderr
    assert "made it" in done.stdout and "== hello: done" in done.stdout and done.stdout.rstrip().endswith("after")


def test_a_failing_step_stops_the_script_with_its_status(tmp_path):
    done = _bash(f"step 20 failing {sys.executable} -c 'raise SystemExit(3)'\necho not reached\n", tmp_path)
    assert done.returncode == 3
    assert "ci: FAILED: 'failing' exited with status 3" in done.stderr and "not reached" not in done.stdout


def test_a_hanging_step_is_stopped_with_the_stacks_of_its_threads(tmp_path):
    hang = ("import threading, time\n"
            "def waiting_for_a_worker():\n    time.sleep(60)\n"
            "threading.Thread(target=waiting_for_a_worker).start()\n"
            "time.sleep(60)\n")
    (tmp_path / "hang.py").write_text(hang)
    done = _bash(f"step 2 hanging {sys.executable} hang.py\necho not reached\n", tmp_path)
    assert done.returncode == 124
    assert "ci: FAILED: 'hanging' did not finish within 2 s" in done.stderr
    assert "in waiting_for_a_worker" in done.stderr  # faulthandler: the other thread's stack too ...
    assert 'File "' + str(tmp_path / "hang.py") + '", line 5 in <module>' in done.stderr  # ... and the main thread's, whole
    assert "not reached" not in done.stdout


def test_processes_left_behind_are_named_and_ended(tmp_path):
    marker = tmp_path / "survived"
    done = _bash(f"step 20 leaving bash -c '(sleep 3; touch {marker}) & echo parent done'\necho after\n", tmp_path)
    assert done.returncode == 0, done.stderr
    assert "processes left behind by 'leaving'" in done.stderr and "sleep 3" in done.stderr
    subprocess.run(["sleep", "4"], check=True)
    assert not marker.exists()  # the child was ended before it could write


def test_a_process_that_ends_within_the_grace_is_not_left_behind(tmp_path):
    """Like multiprocessing's resource tracker, which exits just after the command that started it: not listed, not killed."""
    marker = tmp_path / "finished"
    done = _bash(f"step 20 tracker bash -c '(sleep 0.5; touch {marker}) & echo parent done'\necho after\n", tmp_path)
    assert done.returncode == 0, done.stderr
    assert "left behind" not in done.stderr, done.stderr
    assert marker.exists()  # it ended on its own, within the 2 s of grace


def test_a_zombie_is_not_a_process_left_behind(tmp_path):
    """A child that exited and whose parent never waited for it holds no pipe: not listed, not an error.

    (Where PID 1 reaps orphans at once the zombie is gone before the check and this cannot fail;
    on this project's VMs it is not, and the unfiltered listing named it.)
    """
    script = "import os, time\nif os.fork() == 0:\n    os._exit(0)\ntime.sleep(1)\n"  # the parent sleeps, the child is a zombie meanwhile
    (tmp_path / "zombie.py").write_text(script)
    done = _bash(f"step 20 zombie {sys.executable} zombie.py\n", tmp_path)
    assert done.returncode == 0 and "left behind" not in done.stderr, done.stderr


def test_a_step_ends_with_the_script(tmp_path):
    """The script stopped (SIGTERM, or Ctrl-C at a terminal) while a step runs: the step's processes end too."""
    marker = tmp_path / "survived"
    program = ("set -euo pipefail\nWORK=\"$PWD\"\n" + _step_function()
               + f"step 60 long bash -c 'sleep 3; touch {marker}'\n")
    script = subprocess.Popen(["bash", "-c", program], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)  # the step has started
    script.terminate()
    script.communicate(timeout=30)
    assert script.returncode == 143
    time.sleep(3.5)
    assert not marker.exists()  # the step's sleep did not outlive the script


@pytest.mark.parametrize("how", ["passes", "fails", "terminated", "group gone"])
def test_the_run_folder_is_removed_however_the_script_ends(tmp_path, how):
    """`.ci/run` names its mktemp folder (venv, caches: about 1.4 GB) in ``_remove``; the EXIT trap removes it.

    "group gone": the script ends while ``_running`` names a process group that no longer exists, so
    the trap's kill fails (a CI run stopped by hand left its 1.4 GB so: under ``set -e`` the failed kill
    ended the trap before its ``rm``).
    """
    folder = tmp_path / "work"
    (folder / "venv" / "bin").mkdir(parents=True)
    (folder / "venv" / "bin" / "python").write_text("#")
    command = {"passes": "true", "fails": "false", "terminated": "sleep 30", "group gone": "true"}[how]
    after = "_running=2147480000\n_watchdog=2147480001\n" if how == "group gone" else ""  # no such processes
    program = (f"set -euo pipefail\nWORK=\"$PWD\"\n_remove={folder}\n" + _step_function()
               + f"step 60 {how.replace(' ', '-')} {command}\n" + after)
    script = subprocess.Popen(["bash", "-c", program], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if how == "terminated":
        time.sleep(1.0)
        script.terminate()
    script.communicate(timeout=30)
    assert script.returncode == {"passes": 0, "fails": 1, "terminated": 143, "group gone": 0}[how]
    assert not folder.exists()
    assert tmp_path.exists()  # only the named folder


def test_the_script_keeps_its_folder_when_asked():
    """DTCTL_CI_KEEP_WORK=1: ``_remove`` is never set, so the trap removes nothing (the script's own lines)."""
    text = (ROOT / ".ci" / "run").read_text()
    assert 'if [ "${DTCTL_CI_KEEP_WORK:-0}" = 1 ]; then echo "ci: keeping $WORK"; else _remove="$WORK"; fi' in text
    assert text.index('_remove="$WORK"') < text.index("# >>> steps")  # set before the trap can run
