"""The test-bed kernel over windows of steps gives the whole-horizon run bit for bit (issue 13 item 6).

``run_testbed_compiled`` calls its loop once per window of ``window`` steps, each with its own
reference table (``window + g`` samples) and the camera noise of its samples, drawn from the one
seeded stream (``dtctl.sim.testbed.noise_stream``); the loop's state arrays are carried from one
window to the next.  Nothing in a run's arithmetic depends on where the windows fall, so every
metric, counter and recorded array must be *identical* (compared by bit pattern): a noise sample
or a reference sample read one step off, or a state not carried across a boundary (the encoder's
count, the velocity filter, the delayed torque), moves the trajectories at the first sample after
a boundary by far more than one ulp - the last test shows that a one-sample shift of the noise
alone is seen.

``window=None`` with the default ``REFERENCE_WINDOW`` (16,384) larger than these horizons is one
call over one table and one draw of the noise: the code path of before windows.  Windows 1 and 7
put a boundary at almost every sample, 1000 none inside the 600-step runs but after the first.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

numba = pytest.importorskip("numba")

CASES = Path(__file__).resolve().parents[1] / "cases"
WINDOWS = [1, 7, 250, None]


@pytest.fixture(scope="module")
def bed():
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.testbed_kernel import compile_testbed_kernel

    case = load_case(CASES / "flexlink-testbed.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    return case, analysis, compiled, compile_testbed_kernel(analysis, compiled, np.float32)


def _spec(bed, name, steps, record, **board):
    from dtctl.sim.scenario import build_run

    case, analysis, compiled, _ = bed
    spec = replace(build_run(case, analysis, compiled, name), steps=steps, record=record)
    return replace(spec, testbed=replace(spec.testbed, **board)) if board else spec


def _same_bits(a, b):
    """Same dtype, shape and bytes (NaN payloads included); None only with None."""
    if a is None or b is None:
        return a is None and b is None
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


def _differences(mine, whole):
    """The BatchResult fields (diagnostics and trajectories included) that are not identical."""
    out = []
    for field in dataclasses.fields(whole):
        if field.name in ("trajectories", "diagnostics"):
            continue
        if not _same_bits(getattr(mine, field.name), getattr(whole, field.name)):
            out.append(field.name)
    for key, counts in (whole.diagnostics or {}).items():
        if not _same_bits(mine.diagnostics[key], counts):
            out.append(key)
    if (mine.trajectories is None) != (whole.trajectories is None):
        return [*out, "trajectories"]
    if whole.trajectories is not None:
        for field in dataclasses.fields(whole.trajectories):
            if not _same_bits(getattr(mine.trajectories, field.name), getattr(whole.trajectories, field.name)):
                out.append(f"trajectory {field.name}")
    return out


def _runs(bed, spec, reference=None, **options):
    from dtctl.sim.scenario import reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    reference = reference or reference_function(bed[0], spec)
    return {window: run_testbed_compiled(spec, bed[3], reference, window=window, **options) for window in WINDOWS}


def _assert_window_free(runs, label):
    whole = runs[None]
    for window in WINDOWS[:-1]:
        assert _differences(runs[window], whole) == [], f"{label}, window {window}"


def test_the_noise_stream_is_one_draw_whatever_the_cuts(bed):
    from dtctl.sim.testbed import noise_stream, testbed_noise

    config = _spec(bed, "fig6.9", 10, 1).testbed
    assert config.noise
    # the definition before streams: one uniform draw of steps + 1 values from default_rng(seed)
    expected = np.random.default_rng(config.seed).uniform(-1.0, 1.0, size=10_001)
    assert _same_bits(testbed_noise(config, 10_000), expected)
    for sizes in ([1] * 50 + [9_951], [7] * 1428 + [5], [16_384], [3, 0, 4_000, 5_998]):
        draw = noise_stream(config)
        got = np.concatenate([draw(size) for size in sizes])[:10_001]
        assert _same_bits(got, expected), sizes
    quiet = replace(config, noise=False)
    assert not np.any(testbed_noise(quiet, 99)) and testbed_noise(quiet, 99).shape == (100,)
    assert np.array_equal(noise_stream(quiet)(5), np.zeros(5))


@pytest.mark.parametrize("record", [1, 3, 0], ids=["every-sample", "every-3", "no-recording"])
def test_windows_do_not_change_an_adaptive_run_with_camera_noise(bed, record):
    # fig6.9: RLS on the noisy camera, the encoder count and the Tustin velocity filter carried
    spec = _spec(bed, "fig6.9", 600, record)
    runs = _runs(bed, spec)
    whole = runs[None]
    assert spec.testbed.noise and bool(whole.stable[0]) and float(whole.estimation_error[0]) > 0
    if record:
        assert whole.trajectories.x.shape[0] == 600 // record + 1
        from dtctl.sim.scenario import reference_function

        expected = reference_function(bed[0], spec)(np.arange(0, 601, record))[0]  # the recorded y_m is the reference itself
        assert _same_bits(whole.trajectories.y_m[:, 0], expected)
    else:
        assert whole.trajectories is None
    _assert_window_free(runs, f"fig6.9 record {record}")


def test_windows_with_the_delay_a_pd_law_and_progress(bed):
    # the delayed torque (pending) and the PD law's previous error are carried across windows;
    # with progress the cuts at 1, 251, 501 fall inside windows of 7 and on a window of 250
    spec = _spec(bed, "fig6.13", 600, 4, delay=True)
    seen = {}
    from dtctl.sim.scenario import reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    reference = reference_function(bed[0], spec)
    runs = {}
    for window in WINDOWS:
        seen[window] = []
        runs[window] = run_testbed_compiled(spec, bed[3], reference, progress=seen[window].append, window=window)
    assert all(reports == [0, 250, 500] for reports in seen.values())  # as the numpy engine reports
    _assert_window_free(runs, "fig6.13 delayed, with progress")
    assert _differences(runs[None], run_testbed_compiled(spec, bed[3], reference)) == []  # progress or not: one run


def test_windows_with_three_runs_one_of_which_diverges(bed):
    # three runs, each with its own reference row (scaled 1, 0.5, 40): the last drives the link
    # beyond the divergence bound inside a window, the others go on
    spec = _spec(bed, "fig6.9", 400, 5)
    B = 3
    rep = lambda a: np.repeat(np.asarray(a), B, axis=0)  # noqa: E731
    spec = replace(spec, x0=rep(spec.x0), plant_values=rep(spec.plant_values), controller_values=rep(spec.controller_values),
                   theta0=rep(spec.theta0), period=rep(spec.period), divergence_bound=50.0)
    from dtctl.sim.scenario import reference_function

    shared = reference_function(bed[0], spec)
    scales = np.array([[1.0], [0.5], [40.0]])
    runs = _runs(bed, spec, lambda k: shared(k) * scales)
    whole = runs[None]
    assert whole.stable.tolist() == [True, True, False], whole.stable
    assert 0 < int(whole.unstable_at[2]) < 400 and int(whole.unstable_at[2]) % 7 != 0
    assert not np.array_equal(whole.trajectories.y_m[:, 0], whole.trajectories.y_m[:, 1])
    _assert_window_free(runs, "three runs")


def test_a_noise_sample_off_by_one_is_seen(bed, monkeypatch):
    # the check above could not pass an indexing mistake: the same run with the stream shifted by
    # one sample (y_m and everything else unchanged) differs in its trajectories and metrics
    from dtctl.sim import testbed_kernel
    from dtctl.sim.testbed import noise_stream

    spec = _spec(bed, "fig6.9", 600, 1)
    whole = _runs(bed, spec)[None]

    def shifted(config):
        draw = noise_stream(config)
        draw(1)
        return draw

    monkeypatch.setattr(testbed_kernel, "noise_stream", shifted)
    from dtctl.sim.scenario import reference_function

    moved = testbed_kernel.run_testbed_compiled(spec, bed[3], reference_function(bed[0], spec))
    assert "trajectory x" in _differences(moved, whole) and "max_error" in _differences(moved, whole)


def test_zero_steps_and_a_bad_window(bed):
    from dtctl.sim.scenario import reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    spec = _spec(bed, "fig6.9", 0, 1)
    reference = reference_function(bed[0], spec)
    assert _differences(run_testbed_compiled(spec, bed[3], reference, window=1), run_testbed_compiled(spec, bed[3], reference)) == []
    with pytest.raises(ValueError, match="window must be >= 1"):
        run_testbed_compiled(spec, bed[3], reference, window=0)
