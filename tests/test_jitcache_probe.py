"""``engine="auto"`` knows what is on disk (issue 13, session 8): ``dtctl.sim.jitprobe.is_cached`` and its use in ``dtctl.sim.backend``.

What is checked, and why it could fail:

* on an empty kernel cache a lone run whose numpy estimate lies between the loaded loop's
  cost (``CACHED_LOAD_SECONDS``) and the JIT's (``AUTO_SECONDS``) stays on numpy, in
  ``choose_engine`` and in ``plan_engines`` alike (today's behaviour);
* once a run of that loop finished on the kernel with the disk cache on, a *new* compiled
  model of the same case (what the next process has: nothing built) sends the same run to
  numba - the probe found the machine code on disk - and so does another process, without
  importing numba (the probe must not pay what it is meant to save);
* ``dtctl cache clear``, ``DTCTL_NO_DISK_CACHE=1`` and a damaged numba index each make the probe
  False (a stale "cached" would send a run to a full JIT while claiming to save time);
* the numpy and numba results of the run agree (the agreement tolerance of tests/test_backend.py;
  the model has a tanh, whose numpy and libm values differ in the last bit: 1e-9 relative).

Cost: one compilation of the one-state kernel into a private cache (about 7 CPU s) and one
process that analyzes the case (about 2 s).  Nothing is timed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

from dtctl.testing.small_cases import TANH_ONE_STATE_TEMPLATE  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

STEPS = 8000
"""A horizon whose numpy estimate (8000 x 2.5e-4 s = 2 s at B = 1) is above the cached loop's bound and below the JIT's."""

PROBE = """\
import json, sys
from dtctl.case.loader import load_case
from dtctl.sim.prepared import PreparedCase
from dtctl.sim.backend import choose_engine, loop_cached
from dtctl.sim.scenario import scenario_spec
prepared = PreparedCase.from_case(load_case(sys.argv[1]))
spec = scenario_spec(prepared.case, prepared.analysis, prepared.compiled, "adaptive", steps=int(sys.argv[2]))
print(json.dumps({"cached": loop_cached(spec, prepared.compiled), "engine": choose_engine(spec, prepared.compiled, "auto"),
                  "numba_imported": "numba" in sys.modules}))
"""


def _prepare(path: Path):
    from dtctl.case.loader import load_case
    from dtctl.sim.prepared import PreparedCase

    return PreparedCase.from_case(load_case(path))


def _spec(prepared, steps=STEPS):
    from dtctl.sim.scenario import scenario_spec

    return scenario_spec(prepared.case, prepared.analysis, prepared.compiled, "adaptive", steps=steps)


def _plan(prepared):
    from dtctl.sim.backend import plan_engines

    return plan_engines(prepared.case, prepared.analysis, prepared.compiled, ["adaptive"], steps=STEPS)[0]["adaptive"]


def test_auto_takes_a_loop_from_the_disk_cache_and_only_then(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    from click.testing import CliRunner

    from dtctl.cli.main import cli
    from dtctl.sim import backend
    from dtctl.sim.scenario import reference_function

    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    case = tmp_path / "onestate.yaml"
    case.write_text(TANH_ONE_STATE_TEMPLATE.format(gain=1.25, steps=200))  # a gain no other test uses: its own kernel

    cold = _prepare(case)
    spec = _spec(cold)
    assert backend.CACHED_LOAD_SECONDS < backend.estimated_numpy_seconds(spec) < backend.AUTO_SECONDS
    assert not backend.loop_cached(spec, cold.compiled)
    assert backend.choose_engine(spec, cold.compiled, "auto") == "numpy"
    assert _plan(cold) == "auto"  # and auto then takes numpy

    short = replace(spec, steps=200)  # the numbers are compared on a short horizon (the engine does not depend on it)
    reference = reference_function(cold.case, short)
    slow, used_slow = backend.run(short, cold.analysis, cold.compiled, reference, engine="numpy")
    fast, used_fast = backend.run(short, cold.analysis, cold.compiled, reference, engine="numba")  # compiles into the cache, records the loop
    assert (used_slow, used_fast) == ("numpy", "numba")
    np.testing.assert_array_equal(slow.stable, fast.stable)
    np.testing.assert_allclose(fast.trajectories.x, slow.trajectories.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.trajectories.theta, slow.trajectories.theta, rtol=1e-9, atol=1e-12)

    warm = _prepare(case)  # a new compiled model: nothing built, as in the next process
    assert "kernel" not in warm.compiled.built
    assert backend.loop_cached(_spec(warm), warm.compiled)
    assert backend.choose_engine(_spec(warm), warm.compiled, "auto") == "numba"
    assert _plan(warm) == "numba"
    assert backend.choose_engine(_spec(warm, steps=200), warm.compiled, "auto") == "numpy"  # below the load's cost: still numpy

    # another process finds it too, and its probe imports no numba
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DTCTL_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("DTCTL_NO_DISK_CACHE", None)
    done = subprocess.run([sys.executable, "-c", PROBE, str(case), str(STEPS)], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"cached": True, "engine": "numba", "numba_imported": False}

    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")
    assert not backend.loop_cached(_spec(warm), warm.compiled)
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE")

    # a damaged numba index: numba would recompile, so the probe says no
    index = next((tmp_path / "cache" / "kernels").glob("*/__pycache__/loop.*.nbi"))
    data = index.read_bytes()
    index.write_bytes(data[: len(data) // 2])
    assert not backend.loop_cached(_spec(warm), warm.compiled)
    index.write_bytes(data)
    assert backend.loop_cached(_spec(warm), warm.compiled)

    done = CliRunner().invoke(cli, ["cache", "clear"])
    assert done.exit_code == 0, done.output
    assert not backend.loop_cached(_spec(warm), warm.compiled)
    again = _prepare(case)
    assert backend.choose_engine(_spec(again), again.compiled, "auto") == "numpy"


def test_the_loop_identity_is_the_model_not_the_file(tmp_path):
    """Two files with the same model name the same loop; another gain is another loop (another generated source)."""
    from dtctl.sim.backend import loop_identity

    texts = {"a": TANH_ONE_STATE_TEMPLATE.format(gain=1.25, steps=200), "b": TANH_ONE_STATE_TEMPLATE.format(gain=1.25, steps=300),
             "c": TANH_ONE_STATE_TEMPLATE.format(gain=1.5, steps=200)}
    identities = {}
    for name, text in texts.items():
        (tmp_path / f"{name}.yaml").write_text(text)
        prepared = _prepare(tmp_path / f"{name}.yaml")
        identities[name] = loop_identity(_spec(prepared), prepared.compiled)
    assert identities["a"] == identities["b"] and identities["a"] != identities["c"]
    testbed_like = replace(_spec(prepared), plant="testbed")
    assert loop_identity(testbed_like, prepared.compiled) != identities["c"]  # another loop of the same model
