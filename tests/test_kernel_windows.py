"""The compiled loop over windows of steps gives the whole-horizon run bit for bit (issue 13 item 6).

``run_batch_compiled`` no longer builds a reference table over the horizon (8 bytes a sample,
80 MB at 10,000,000 steps): it calls the loop over windows of ``window`` steps, each reading a table
of ``window + g`` samples through the loop's ``ym_start`` offset, and carries the loop's state
arrays from one window to the next.  Nothing in a run's arithmetic depends on where the windows
fall, so every metric and every recorded array must be *identical* - compared by bit pattern, not
with a tolerance: an off-by-one in the offset (reading y_m(k +- 1)) or a state not carried across a
boundary changes the trajectories at the first sample after a boundary by far more than one ulp.

``window=None`` with the default ``REFERENCE_WINDOW`` (16,384) larger than these horizons is one
call over one table of ``steps + g + 1`` samples: the code path of before this change (ym_start = 0).
Windows 1 and 7 put a boundary at almost every sample; 1000 puts one inside the 2000-step run.
One kernel (ch3-partial, as tests/test_kernel.py) for the module.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import replace

import numpy as np
import pytest
from conftest import analysis, loaded

from dtctl.numeric.compile import compile_model
from dtctl.sim import kernel as K
from dtctl.sim.kernel import compile_kernel, run_batch_compiled
from dtctl.sim.scenario import build_run, reference_function

WINDOWS = [1, 7, 1000, None]


@pytest.fixture(scope="module")
def prepared():
    case, result = loaded("ch3-partial"), analysis("ch3-partial")
    compiled = compile_model(result)
    return case, result, compiled, compile_kernel(result, compiled)


def _spec(prepared, scenario, steps, record, batch=1):
    case, result, compiled, _ = prepared
    return replace(build_run(case, result, compiled, scenario, batch=batch), steps=steps, record=record)


def _same_bits(a, b):
    """Same dtype, shape and bytes (NaN payloads included); None only with None."""
    if a is None or b is None:
        return a is None and b is None
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


def _assert_identical(mine, whole, label):
    """Every field of the BatchResult and every recorded array, bit for bit."""
    for field in dataclasses.fields(whole):
        if field.name == "trajectories":
            continue
        assert _same_bits(getattr(mine, field.name), getattr(whole, field.name)), f"{label}: {field.name}"
    assert (mine.trajectories is None) == (whole.trajectories is None), label
    if whole.trajectories is not None:
        for field in dataclasses.fields(whole.trajectories):
            assert _same_bits(getattr(mine.trajectories, field.name), getattr(whole.trajectories, field.name)), f"{label}: trajectory {field.name}"


def _runs(prepared, spec, reference, **options):
    kernel = prepared[3]
    return {window: run_batch_compiled(spec, kernel, reference, window=window, **options) for window in WINDOWS}


@pytest.mark.parametrize("record", [1, 3, 0], ids=["every-sample", "every-3", "no-recording"])
def test_windows_do_not_change_a_stable_adaptive_run(prepared, record):
    # every 3 divides neither 7 nor 1000: recorded rows fall at different offsets in each window
    spec = _spec(prepared, "adaptive", 2000, record)
    runs = _runs(prepared, spec, reference_function(prepared[0], spec))
    whole = runs[None]
    assert bool(whole.stable[0]) and float(whole.estimation_error[0]) > 0  # the estimator moved: a run that could differ
    if record:
        assert whole.trajectories.x.shape[0] == 2000 // record + 1
        # the recorded y_m is the reference itself (filled window by window now)
        expected = reference_function(prepared[0], spec)(np.arange(0, 2001, record))[0]
        assert _same_bits(whole.trajectories.y_m[:, 0], expected)
    for window in WINDOWS[:-1]:
        _assert_identical(runs[window], whole, f"window {window}")


def test_windows_do_not_change_a_run_that_diverges_inside_a_window(prepared):
    # nominal-120 diverges at k = 23 (docs/speed.md): inside the window [21, 28) of 7 and [0, 1000) of 1000
    spec = _spec(prepared, "nominal-120", 600, 5)
    runs = _runs(prepared, spec, reference_function(prepared[0], spec))
    whole = runs[None]
    at = int(whole.unstable_at[0])
    assert not whole.stable[0] and 0 < at < 600 and at % 7 != 0
    assert np.isnan(whole.max_error[0]) and np.isfinite(whole.max_error_before_divergence[0])
    for window in WINDOWS[:-1]:
        _assert_identical(runs[window], whole, f"window {window}")


def test_windows_with_a_reference_row_per_run(prepared):
    # three runs, each its own reference (scaled 1, 0.6, 1.25: the table keeps one row per run and the
    # loop must read each run's row at the window's offset); the 1.25 scale makes the nominal law
    # diverge on one run while the others go on (runs die in different windows)
    spec = _spec(prepared, "nominal-30", 600, 4, batch=3)
    shared = reference_function(prepared[0], spec)
    scales = np.array([[1.0], [0.6], [1.25]])

    def per_run(k):
        return shared(k) * scales

    runs = _runs(prepared, spec, per_run)
    whole = runs[None]
    assert whole.stable.tolist().count(True) in (1, 2)  # some diverged, some did not: both paths checked
    assert not np.array_equal(whole.trajectories.y_m[:, 0], whole.trajectories.y_m[:, 1])
    for window in WINDOWS[:-1]:
        _assert_identical(runs[window], whole, f"window {window}")


def test_each_window_evaluates_only_its_own_samples_and_progress_still_advances(prepared):
    spec = _spec(prepared, "adaptive", 600, 7)
    reference = reference_function(prepared[0], spec)
    g = prepared[3].g
    calls, seen = [], []

    def recorded(k):
        calls.append((int(k[0]), int(k[-1])))
        return reference(k)

    windowed = run_batch_compiled(spec, prepared[3], recorded, progress=seen.append, window=100)
    # windows [0, 100), [100, 200), ..., [600, 601): a table of window + g samples each, the last up to steps + g
    assert calls == [(start, min(start + 100 + g, 601 + g) - 1) for start in range(0, 601, 100)]
    assert seen == [0, 250, 500]  # progress every 250 steps, as run_batch, whatever the window
    _assert_identical(windowed, run_batch_compiled(spec, prepared[3], reference), "window 100 with progress")


def test_zero_steps_and_a_bad_window(prepared):
    spec = _spec(prepared, "adaptive", 0, 1)
    reference = reference_function(prepared[0], spec)
    _assert_identical(run_batch_compiled(spec, prepared[3], reference, window=1), run_batch_compiled(spec, prepared[3], reference), "0 steps")
    with pytest.raises(ValueError, match="window must be >= 1"):
        run_batch_compiled(spec, prepared[3], reference, window=0)



@pytest.mark.parametrize("steps", [0, 1, 249, 250, 251, 600, 1001])
@pytest.mark.parametrize("window", [1, 7, 250, 251, 1000, 1 << 14])
@pytest.mark.parametrize("report_every", [0, 250])
def test_the_loop_calls_are_the_windows_and_the_progress_cuts(steps, window, report_every):
    # the definition: cut [0, steps + 1) at every multiple of the window and, with progress, at
    # 1, 251, 501, ... (the chunks [0, 1), [1, 251), ... of the engine's progress reports)
    bounds = {0, *range(window, steps + 1, window), steps + 1}
    if report_every:
        bounds.update(range(1, steps + 1, report_every))
    expected = list(itertools.pairwise(sorted(bounds)))
    calls = list(K._loop_calls(steps, window, report_every))
    assert [start for start, _ in calls] == list(range(0, steps + 1, window))
    assert [pair for _, cuts in calls for pair in itertools.pairwise(cuts)] == expected
    assert all(cuts[0] == start and cuts[-1] - start <= window for start, cuts in calls)
