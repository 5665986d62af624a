"""One compilation across processes (issue 13 item 3): ``dtctl.sim.jitcache.first_call_lock``.

Two processes that build the same kernel at once on one cache directory: the first
compiles it under the lock, the second waits and then loads numba's machine code (its
loop dispatcher counts a cache hit and no miss; without the lock it would compile too,
since the first has not written the cache yet when the second starts).  A holder that is
killed releases the lock (flock is dropped by the kernel at process exit).
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dtctl.sim.jitcache import cache_lock, first_call_lock

ROOT = Path(__file__).resolve().parent.parent

BUILD = """\
import json, sys
from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.numeric.compile import compile_model
from dtctl.sim.kernel import compile_kernel
case = load_case(sys.argv[1]); analysis = analyze(case); compiled = compile_model(analysis)
kernel = compile_kernel(analysis, compiled)
loop = kernel.loop()
stats = loop.stats
print(json.dumps({"path": getattr(loop, "dtctl_cache_path", None), "hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""

HOLD = """\
import sys, time
from dtctl.sim.jitcache import cache_lock
lock = cache_lock(sys.argv[1])
print(lock.__enter__(), flush=True)
time.sleep(600)
"""


def _env(cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DTCTL_CACHE_DIR": str(cache)}
    env.pop("DTCTL_NO_DISK_CACHE", None)
    return env


def _held_by_another(path: Path) -> bool:
    """Whether another process holds the flock on ``path`` (a non-blocking try, released at once)."""
    with open(path, "a+b") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
        return False


def test_killed_holder_does_not_block(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, "kernel-test"], env=_env(tmp_path), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "True"
        with cache_lock("kernel-test", wait=False) as held:
            assert held is False  # another live process holds it
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        holder.stdout.close()
    with cache_lock("kernel-test", wait=False) as held:
        assert held is True  # released by the kill, without any clean-up by the holder
    with cache_lock("kernel-test", wait=False) as held:
        assert held is True  # and released by our own exit from the block


def test_lock_names_and_no_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path))
    with pytest.raises(ValueError, match="lock name"):
        cache_lock("../escape")
    with first_call_lock(object()) as held:  # an in-memory dispatcher: nothing shared, nothing locked
        assert held is True
    assert not (tmp_path / "locks").exists()
    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")
    with cache_lock("x", wait=False) as first, cache_lock("x", wait=False) as second:
        assert first and second  # no disk cache: nothing to share, the lock is always granted
    assert not (tmp_path / "locks").exists()


def test_second_process_waits_and_loads(tmp_path):
    """Cost: one compilation of the ch3-partial loop (about 8 CPU s) and two case analyses."""
    case = str(ROOT / "cases" / "ch3-partial.yaml")
    env = _env(tmp_path)
    first = subprocess.Popen([sys.executable, "-c", BUILD, case], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    second = None
    try:
        deadline = time.monotonic() + 600
        while second is None:
            if first.poll() is not None:
                pytest.fail(f"the first process ended before its lock was seen held: {first.stderr.read()[-2000:]}")
            if time.monotonic() > deadline:
                pytest.fail("the first process never held a kernel lock")
            for path in (tmp_path / "locks").glob("kernel-*.lock"):
                if _held_by_another(path):  # the first is compiling now: the second starts while it does
                    second = subprocess.Popen([sys.executable, "-c", BUILD, case], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                              text=True, cwd=ROOT)
                    break
            time.sleep(0.02)
        out_first, err_first = first.communicate(timeout=900)
        out_second, err_second = second.communicate(timeout=900)
    finally:
        for process in (first, second):
            if process is None:
                continue
            if process.poll() is None:
                process.kill()
            process.wait(timeout=60)
            for stream in (process.stdout, process.stderr):
                if not stream.closed:
                    stream.close()
    assert first.returncode == 0, err_first[-2000:]
    assert second.returncode == 0, err_second[-2000:]
    a, b = json.loads(out_first.splitlines()[-1]), json.loads(out_second.splitlines()[-1])
    assert a["path"] is not None and a["path"] == b["path"]  # the same kernel directory
    assert (a["hits"], a["misses"]) == (0, 1)  # the first compiled
    assert (b["hits"], b["misses"]) == (1, 0)  # the second loaded the first's machine code
