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


# ---------------------------------------------------------------------------
# a lock that never times out (session 8): DTCTL_LOCK_TIMEOUT
# ---------------------------------------------------------------------------

DIE_WHILE_HOLDING = """\
import os, signal, sys, time
from dtctl.sim.jitcache import cache_lock
lock = cache_lock(sys.argv[1])
print(lock.__enter__(), flush=True)
time.sleep(float(sys.argv[2]))
os.kill(os.getpid(), signal.SIGKILL)  # a crash: no __exit__, no clean-up
"""


class _StuckHolder:
    """A thread that holds the flock on ``path`` (its own open file: flock conflicts across descriptions) until released."""

    def __init__(self, path: Path):
        import threading

        path.parent.mkdir(parents=True, exist_ok=True)
        self.handle = open(path, "a+b")  # noqa: SIM115 - closed in release
        self.held, self.done = threading.Event(), threading.Event()
        self.thread = threading.Thread(target=self._hold, daemon=True)
        self.thread.start()
        assert self.held.wait(30)

    def _hold(self):
        fcntl.flock(self.handle, fcntl.LOCK_EX)
        self.held.set()
        self.done.wait(600)
        fcntl.flock(self.handle, fcntl.LOCK_UN)

    def release(self):
        self.done.set()
        self.thread.join(30)
        self.handle.close()


class _Cached:
    """Stands for a disk-cached dispatcher: only its ``dtctl_cache_path`` names the lock."""

    dtctl_cache_path = "/nonexistent/kernels/" + "ab" * 32


def test_a_stuck_holder_is_waited_for_at_most_the_timeout(tmp_path, monkeypatch, capsys):
    from dtctl.sim.jitcache import LOCK_TIMEOUT_SECONDS, LockTimeout, lock_timeout

    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    monkeypatch.setenv("DTCTL_LOCK_TIMEOUT", "0.3")
    holder = _StuckHolder(tmp_path / "locks" / "kernel-test.lock")
    kernel_holder = _StuckHolder(tmp_path / "locks" / f"kernel-{'ab' * 16}.lock")
    try:
        start = time.monotonic()
        with cache_lock("kernel-test") as held:
            waited = time.monotonic() - start
            assert held is False  # given up after DTCTL_LOCK_TIMEOUT, not granted
        assert waited >= 0.3  # it did wait that long (a lock that gave up at once would fail here)
        err = capsys.readouterr().err
        assert err.count("DTCTL_LOCK_TIMEOUT") == 1 and "going on without the lock" in err  # said once
        with pytest.raises(LockTimeout):  # the kernels' lock raises: they then compile in memory
            with first_call_lock(_Cached()):
                pytest.fail("the block must not run without the lock")
        assert "compiling in memory" in capsys.readouterr().err
        with cache_lock("kernel-test", timeout=0) as held:  # an explicit timeout wins over the variable
            assert held is False
        assert "for 0 s" in capsys.readouterr().err
    finally:
        holder.release()
        kernel_holder.release()
    with cache_lock("kernel-test") as held, first_call_lock(_Cached()) as kernel_held:
        assert held is True and kernel_held is True  # released: granted at once
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("DTCTL_LOCK_TIMEOUT", "soon")
    assert lock_timeout() == LOCK_TIMEOUT_SECONDS == 600.0 and "ignoring DTCTL_LOCK_TIMEOUT" in capsys.readouterr().err
    monkeypatch.setenv("DTCTL_LOCK_TIMEOUT", "inf")
    assert lock_timeout() == float("inf")
    monkeypatch.delenv("DTCTL_LOCK_TIMEOUT")
    assert lock_timeout() == 600.0


def test_a_holder_that_dies_while_waited_for_releases_the_lock(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    holder = subprocess.Popen([sys.executable, "-c", DIE_WHILE_HOLDING, "kernel-test", "0.5"], env=_env(tmp_path), stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "True"
        with cache_lock("kernel-test", timeout=300) as held:  # waits (blocking) until the holder's death drops the flock
            assert held is True
            assert holder.wait(timeout=60) == -signal.SIGKILL  # it died holding the lock: the OS released it
    finally:
        if holder.poll() is None:
            holder.kill()
        holder.wait(timeout=30)
        holder.stdout.close()


def test_the_kernel_compiles_in_memory_behind_a_stuck_holder(tmp_path, monkeypatch, capsys):
    """Cost: one in-memory compilation of the one-state kernel (about 7 CPU s)."""
    import numpy as np

    import dtctl.sim.kernel as kernel_module
    from dtctl.case.loader import load_case
    from dtctl.sim.backend import run
    from dtctl.sim.jitcache import CacheLock
    from dtctl.sim.prepared import PreparedCase
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.testing.small_cases import TANH_ONE_STATE_TEMPLATE

    cache = tmp_path / "cache"
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(cache))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    monkeypatch.setenv("DTCTL_LOCK_TIMEOUT", "0.2")
    holders = []
    real_lock = kernel_module.first_call_lock

    def behind_a_stuck_holder(dispatcher, *args, **options):
        lock = real_lock(dispatcher, *args, **options)
        assert isinstance(lock, CacheLock)  # the disk-cached loop: a real lock
        holders.append(_StuckHolder(cache / "locks" / f"{lock.name}.lock"))
        return lock

    monkeypatch.setattr(kernel_module, "first_call_lock", behind_a_stuck_holder)
    path = tmp_path / "onestate.yaml"
    path.write_text(TANH_ONE_STATE_TEMPLATE.format(gain=1.75, steps=60))
    prepared = PreparedCase.from_case(load_case(path))
    spec = build_run(prepared.case, prepared.analysis, prepared.compiled, "adaptive")
    reference = reference_function(prepared.case, spec)
    try:
        fast, used = run(spec, prepared.analysis, prepared.compiled, reference, engine="numba")
    finally:
        for holder in holders:
            holder.release()
    assert used == "numba" and len(holders) == 1
    assert not hasattr(prepared.compiled.built["kernel"].loop(), "dtctl_cache_path")  # the in-memory loop
    assert list(cache.rglob("*.nbi")) == [] and list(cache.rglob("*.nbc")) == []  # no machine code written by the waiter
    assert capsys.readouterr().err.count("compiling in memory") == 1
    slow, _ = run(spec, prepared.analysis, prepared.compiled, reference, engine="numpy")
    np.testing.assert_allclose(fast.trajectories.x, slow.trajectories.x, rtol=1e-9, atol=1e-12)  # tanh: last-bit differences only
