"""Loops of one process that bind the same step functions share one imported binding module (dtctl.sim.jitcache).

Each disk-cached loop's folder keeps its own copy of every binding it uses; imported from
each folder, numba compiled the controller's step functions once per loop (flexlink-m1's
``plant_case`` loops: 34 compilations each instead of 12; docs/speed.md, "What a loop's
compilation costs").  Cost: two small loops over two step functions (about 2 CPU s).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

numba = pytest.importorskip("numba")

VALUES = np.array([0.5, -3.25, 1.0])


def _loop(scale):
    """A disk-cached loop over two bound step functions, closing over ``scale`` (another number: another loop)."""
    from dtctl.sim.jitcache import disk_cached
    from dtctl.sim.step import numba_backend

    step = numba_backend({}, {"error_model": "numpy", "nogil": True})
    running_max, within_bound = step.running_max, step.within_bound

    def loop(values, out):
        for i in range(values.shape[0]):
            out[0] = running_max(out[0], abs(values[i]) * scale)
        return within_bound(out, 1, 0.0, 10.0)

    return disk_cached(numba.njit(error_model="numpy", nogil=True)(loop))


def _fresh_process(monkeypatch):
    """Forget the kernel packages and bindings earlier tests of this process imported (the same small loop text in
    another cache folder has the same package name, ``_dtctl_kernel_<digest>``, and would be found in sys.modules)."""
    from dtctl.sim import jitcache

    for name in [name for name in sys.modules if name.startswith("_dtctl_kernel_")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(jitcache, "_BINDING_MODULES", {})


def test_two_loops_of_one_binding_import_it_once_and_compile_it_once(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    _fresh_process(monkeypatch)
    first, second = _loop(2.0), _loop(3.0)
    a, b = Path(first.dtctl_cache_path), Path(second.dtctl_cache_path)
    assert a != b and (a / "b0.py").read_text() == (b / "b0.py").read_text()  # two loops, one binding text, each folder its copy
    out = np.zeros(1)
    assert first(VALUES, out) and out[0] == 6.5  # max |v| scale: 3.25 x 2
    out = np.zeros(1)
    assert second(VALUES, out) and out[0] == 9.75
    shared = sys.modules[f"_dtctl_kernel_{a.name}.b0"]
    assert sys.modules[f"_dtctl_kernel_{b.name}.b0"] is shared and Path(shared.__file__).parent == a
    assert len(shared.running_max.signatures) == 1  # compiled for the first loop, reused by the second


def test_another_cache_directory_shares_nothing(tmp_path, monkeypatch):
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    _fresh_process(monkeypatch)
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "one"))
    a = Path(_loop(5.0).dtctl_cache_path)
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "two"))
    b = Path(_loop(7.0).dtctl_cache_path)
    assert sys.modules[f"_dtctl_kernel_{b.name}.b0"] is not sys.modules[f"_dtctl_kernel_{a.name}.b0"]
    assert Path(sys.modules[f"_dtctl_kernel_{b.name}.b0"].__file__).parent == b


CHILD = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from test_jitcache_bindings import VALUES, _loop
second = _loop(3.0)  # this process never imports the first loop's package
out = np.zeros(1)
ok = bool(second(VALUES, out))
print(json.dumps({"ok": ok, "out": float(out[0]), "hits": sum(second.stats.cache_hits.values()),
                  "misses": sum(second.stats.cache_misses.values()),
                  "first_package": [n for n in sys.modules if n.startswith("_dtctl_kernel_") and n.endswith(".b0")]}))
"""


def test_a_loop_that_shared_a_binding_loads_alone_in_another_process(tmp_path, monkeypatch):
    """numba's cached data of the second loop names the first loop's binding package (shared in the compiling
    process); another process that loads only the second loop finds that package in the cache folder
    (``jitcache._KernelPackages``) instead of failing to unpickle it and compiling in memory on every call."""
    import json
    import os
    import subprocess

    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    _fresh_process(monkeypatch)
    first, second = _loop(2.0), _loop(3.0)
    out = np.zeros(1)
    assert first(VALUES, out) and second(VALUES, out)  # both compiled here, the second with the first's binding module
    a, b = Path(first.dtctl_cache_path), Path(second.dtctl_cache_path)
    env = {**os.environ, "DTCTL_CACHE_DIR": str(tmp_path / "cache")}
    for _ in range(2):  # the first load, then again: nothing was compiled in memory in between
        done = subprocess.run([sys.executable, "-c", CHILD, str(Path(__file__).parent)], env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        child = json.loads(done.stdout.splitlines()[-1])
        assert child["ok"] and child["out"] == 9.75
        assert child["hits"] == 1 and child["misses"] == 0  # loaded from the disk cache, not compiled
        # the data named the first loop's package: the child imported it from the cache folder, beside its own
        assert sorted(child["first_package"]) == sorted([f"_dtctl_kernel_{a.name}.b0", f"_dtctl_kernel_{b.name}.b0"])
