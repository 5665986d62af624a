"""The MIMO loop in bounded memory: reference windows, online metrics, decimated recording (issue 13 item 6).

Both MIMO engines (the numpy loop of dtctl/sim/mimo_batch.py and the numba kernel of
dtctl/sim/mimo_kernel.py) evaluate the references one window of steps at a time, compute the
metrics online (dtctl/sim/step/mimo_metrics.py) and, with ``record_every`` N, record the signals at
k = 0, N, 2N, ... only.  None of this changes a run's arithmetic, so everything must be
*identical* (compared by bit pattern, not with a tolerance):

* a windowed run and a decimated run against the one-window run recording every sample (its rows
  k = 0, N, 2N, ... of every signal; a reference sample read one step off, or a state not carried
  across a boundary, moves the trajectories by far more than one ulp - the mutation test shows it);
* the online metrics against their definition of before this change, evaluated here on the full
  recording: ``nanmax`` over k of |y - y_m| (and over the steady window), of |u| (NaN once a run is
  stopped), the sum of the held steps, the final estimates ``theta[-1]``.

arm2-rigid (as tests/test_mimo_kernel.py, one kernel for the module); horizons of 200-300 steps,
windows of 1 and 7 (a boundary at almost every step) and 100.  The memory itself is measured in
benchmarks/bench_memory.py and docs/speed.md, never here.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES, analysis, loaded

from dtctl.sim import mimo_batch
from dtctl.sim.mimo_batch import compile_mimo, reference_table, simulate_mimo
from dtctl.sim.step.constants import steady_state_start

numba = pytest.importorskip("numba")

WINDOWS = [1, 7, 100]
SIGNALS = ("y", "ym", "x", "theta")  # rows k = 0, N, ..., K
STEP_SIGNALS = ("u", "held")  # rows k = 0, N, ... < K


@pytest.fixture(scope="module")
def arm():
    from dtctl.sim.mimo_kernel import compile_mimo_kernel

    case, result = loaded("arm2-rigid"), analysis("arm2-rigid")
    compiled = compile_mimo(result)
    alpha = [channel.alpha for channel in result.tracking.channels]
    truth = compiled.nominal_values.copy()
    truth[compiled.unknown_index[0]] = 1.0
    return case, compiled, compile_mimo_kernel(result, compiled), alpha, truth


def _engines(arm):
    from dtctl.sim.mimo_kernel import simulate_mimo_compiled

    case, compiled, kernel, alpha, _ = arm
    return {
        "numpy": lambda steps, **kw: simulate_mimo(compiled, alpha, case.spec.reference, steps, **kw),
        "numba": lambda steps, **kw: simulate_mimo_compiled(compiled, kernel, alpha, case.spec.reference, steps, **kw),
    }


def _same_bits(a, b):
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


def _differences(mine, whole, every=1):
    """The MimoRun fields of ``mine`` (recorded every ``every``) that are not those of ``whole`` (every sample) bit for bit."""
    out = []
    for field in dataclasses.fields(whole):
        name = field.name
        a, b = getattr(mine, name), getattr(whole, name)
        if name in (*SIGNALS, *STEP_SIGNALS):
            b = b[::every]
        if name == "record_every":
            if a != every:
                out.append(name)
        elif not _same_bits(a, b):
            out.append(name)
    return out


def _old_metrics(run, steps):
    """The metrics as mimo_result computed them before (from the full recording)."""
    with np.errstate(all="ignore"):
        error = np.abs(run.y - run.ym)
        return {"max_error": np.nanmax(error, axis=0), "steady_state_error": np.nanmax(error[steady_state_start(steps):], axis=0),
                "max_input": np.nanmax(np.abs(run.u), axis=0), "held_steps": run.held.sum(axis=0), "final_theta": run.theta[-1]}


CONFIGURATIONS = {
    "adaptive-rls": {"controller": "adaptive", "initial": [0.15]},
    "adaptive-projection": {"controller": "adaptive", "initial": [0.15], "estimator": "projection", "offset": 1e-3},
    "pd": {"controller": "pd", "kp": [20.0, 10.0], "kd": [2.0, 1.0]},
}


@pytest.mark.parametrize("engine", ["numpy", "numba"])
@pytest.mark.parametrize("key", list(CONFIGURATIONS))
def test_windows_and_decimation_do_not_change_a_run(arm, engine, key):
    run = _engines(arm)[engine]
    kw = {**CONFIGURATIONS[key], "truth": arm[4]}
    steps = 300 if engine == "numba" else 120  # numpy: about 1 ms a step and a few ms a window
    whole = run(steps, **kw)
    assert whole.stable.all() and whole.y.shape[0] == steps + 1 and whole.u.shape[0] == steps
    old = _old_metrics(whole, steps)
    for name, value in old.items():  # the online metrics are the maxima over the recording, bit for bit
        assert _same_bits(getattr(whole, name), value), (key, name)
    if key.startswith("adaptive"):
        assert abs(whole.final_theta[0, 0] - 0.15) > 0.1  # the estimator moved: a run whose windows could differ
    for window in WINDOWS:
        assert _differences(run(steps, window=window, **kw), whole) == [], (key, window)
    for every in (3, 7, 1000):  # 3 divides the horizon, 7 does not (the last sample is then not recorded), 1000 > K
        for window in (7, None):
            decimated = run(steps, record_every=every, window=window, **kw)
            assert decimated.y.shape[0] == steps // every + 1 and decimated.u.shape[0] == -(-steps // every)
            assert _differences(decimated, whole, every) == [], (key, every, window)


def test_a_batch_with_a_run_that_stops_inside_a_window(arm):
    # as tests/test_mimo_kernel.py: the third run starts far away with a high-gain PD and diverges;
    # after its stop its output keeps entering the maxima against the moving reference
    case, compiled, kernel, alpha, truth = arm
    x0 = np.zeros((4, 3))
    x0[:, 1] = [0.05, -0.02, 0.1, 0.0]
    x0[:, 2] = [2.0, -2.0, 5.0, 5.0]
    kw = {"controller": "pd", "truth": truth, "x0": x0, "kp": [3e3, 3e3], "kd": [40.0, 40.0]}
    for engine, run in _engines(arm).items():
        whole = run(200, **kw)
        at = int(whole.unstable_at.max())
        assert not whole.stable.all() and 0 < at < 200 and at % 7 != 0, (engine, whole.unstable_at)
        stopped = int(np.argmax(whole.unstable_at))
        assert np.isnan(whole.u[at:, :, stopped]).all() and np.isfinite(whole.u[:at, :, stopped]).all()
        for name, value in _old_metrics(whole, 200).items():
            assert _same_bits(getattr(whole, name), value), (engine, name)
        for window in WINDOWS:
            assert _differences(run(200, window=window, **kw), whole) == [], (engine, window)
            assert _differences(run(200, window=window, record_every=4, **kw), whole, 4) == [], (engine, window)


def test_each_window_evaluates_only_its_own_samples(arm):
    case, compiled, kernel, alpha, truth = arm
    from dtctl.sim.mimo_kernel import simulate_mimo_compiled
    from dtctl.sim.reference import make_reference

    g = int(compiled.degrees.max())
    calls = []
    made = [make_reference(ref, compiled.period) for ref in case.spec.reference]

    def watched(i):
        def values(k):
            if i == 0:
                calls.append((int(k[0]), int(k[-1])))
            return made[i].values(k)

        return values

    refs = [watched(i) for i in range(compiled.m)]
    seen = []
    windowed = simulate_mimo_compiled(compiled, kernel, alpha, refs, 250, window=100, progress=seen.append, controller="nominal", truth=truth)
    # windows [0, 100), [100, 200), [200, 251): a table of window + g samples each, the last up to steps + g
    assert calls == [(0, 99 + g), (100, 199 + g), (200, 250 + g)]
    assert seen == [100, 200, 250]
    whole = simulate_mimo_compiled(compiled, kernel, alpha, case.spec.reference, 250, controller="nominal", truth=truth)
    assert _differences(windowed, whole) == []
    # the windows' columns are the horizon's table (the references are elementwise in k)
    table = reference_table(case.spec.reference, 250, compiled.degrees, compiled.period)
    assert _same_bits(whole.ym[:, :, 0], table[:, :251].T)


def test_a_window_read_one_sample_off_is_seen(arm, monkeypatch):
    # the comparisons above could not pass an indexing mistake: windows whose tables start one
    # sample late (from the second window on) give another run on both engines
    original = mimo_batch.MimoSetup.reference_window

    def late(self, start, length):
        return original(self, start + (start > 0), length)

    for engine, run in _engines(arm).items():
        whole = run(200, controller="adaptive", truth=arm[4], initial=[0.15])
        monkeypatch.setattr(mimo_batch.MimoSetup, "reference_window", late)
        moved = run(200, controller="adaptive", truth=arm[4], initial=[0.15], window=50)
        monkeypatch.setattr(mimo_batch.MimoSetup, "reference_window", original)
        assert {"y", "u", "x", "steady_state_error"} <= set(_differences(moved, whole)), engine


def test_bad_arguments():
    case, result = loaded("arm2-rigid"), analysis("arm2-rigid")
    compiled = compile_mimo(result)
    alpha = [channel.alpha for channel in result.tracking.channels]
    with pytest.raises(ValueError, match="record_every must be >= 1"):
        simulate_mimo(compiled, alpha, case.spec.reference, 10, record_every=0)
    with pytest.raises(ValueError, match="window must be >= 1"):
        simulate_mimo(compiled, alpha, case.spec.reference, 10, window=0)
    with pytest.raises(ValueError, match="one reference per output"):
        simulate_mimo(compiled, alpha, case.spec.reference[:1], 10)
    zero = simulate_mimo(compiled, alpha, case.spec.reference, 0)  # no step: one sample, no input
    assert zero.y.shape[0] == 1 and zero.u.shape[0] == 0 and np.isnan(zero.max_input).all() and np.isfinite(zero.max_error).all()


def _simulate(tmp_path, name, *options):
    from dtctl.cli.main import cli

    out = tmp_path / name
    done = CliRunner().invoke(cli, ["simulate", str(CASES / "arm2-rigid.yaml"), "--scenario", "adaptive", "--json", "--out", str(out), *options])
    assert done.exit_code == 0, done.output
    return json.loads(done.stdout)["scenarios"]["adaptive"], (out / "arm2-rigid-adaptive.csv").read_text().splitlines()


def test_simulate_steps_and_record_every_on_a_case_with_several_inputs(tmp_path):
    # refused before (a usage error for cases with several inputs): the same rows as the full file, the same metrics
    full, full_lines = _simulate(tmp_path, "full", "--engine", "numba", "--steps", "300")
    every, lines = _simulate(tmp_path, "every", "--engine", "numba", "--steps", "300", "--record-every", "40")
    assert full["steps"] == every["steps"] == 300  # the scenario's 2000 overridden
    assert len(full_lines) == 1 + 301 and lines[0] == full_lines[0]
    assert lines[1:] == full_lines[1::40]  # k = 0, 40, ..., 280: byte for byte (k, t, the inputs included)
    assert [int(float(row.split(",")[0])) for row in lines[1:]] == list(range(0, 301, 40))
    assert every["held_steps"] == full["held_steps"] and every["final_estimates"] == full["final_estimates"]
    for key in ("max_error", "steady_state_error", "max_input", "estimation_error"):  # one engine: exactly the same arithmetic
        assert every[key] == full[key], key
    assert full["engine"] == every["engine"] == "numba"
    assert every["outputs"] == full["outputs"] and every["inputs"] == full["inputs"]
