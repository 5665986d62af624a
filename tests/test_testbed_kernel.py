"""The test-bed on the numba kernel (dtctl.sim.testbed_kernel) against the numpy engine.

Both bind the same step functions (sensors, law, RLS, RK4); the kernel's board side is
float32 through the namespace dtype with the case's functions printed with float32
literals, and its float32 RLS solve is numpy's LAPACK call (as the numpy engine's).
What differs is the elementary functions: numba's tanh against numpy's SIMD tanh, one
ulp on about 1 % of the float32 observations and of the float64 right-hand sides here.
The D/A's quantization absorbs it on the shipped scenarios, so:

* every metric equal to 1e-9 relative (measured: at most 2e-13), held steps, divergence
  step and the saturation counts exactly;
* u(k) within 2e-5 of the run's largest |u| (measured: at most 5e-6, a three-run batch of
  fig6.9; the law's u = (v - A)/B turns one ulp of a tanh in A into |A|/|B| x 6e-8, and the
  D/A codes are 1.1e-3 N m apart, so such moves rarely change the torque), the state within
  1e-9 of its scale, theta within 1e-6 (measured: equal).

Two variants off the shipped file (no camera noise; filter none) move the steady-state
error by 6e-4 relative: the numpy engine moves by the same amount, bit for bit, when its
float32 tanh is replaced by the correctly rounded one (checked in the session; the
report has it), so that is the ulp of tanh amplified by the loop, not the kernel.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

numba = pytest.importorskip("numba")

CASES = Path(__file__).resolve().parents[1] / "cases"
METRICS = ("max_error", "steady_state_error", "max_input", "estimation_error")
EXACT = ("held_steps", "unstable_at", "stable")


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


def _pair(bed, name, steps=None, **board):
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    case, analysis, compiled, kernel = bed
    spec = build_run(case, analysis, compiled, name)
    spec = replace(spec, steps=steps or spec.steps, testbed=replace(spec.testbed, **board))
    reference = reference_function(case, spec)
    return run_batch(spec, compiled, reference), run_testbed_compiled(spec, kernel, reference)


def _agree(numpy_run, kernel_run, label):
    for field in METRICS:
        a, b = getattr(numpy_run, field), getattr(kernel_run, field)
        if a is not None:
            np.testing.assert_allclose(b, a, rtol=1e-9, atol=0, err_msg=f"{label}: {field}")
    for field in EXACT:
        np.testing.assert_array_equal(getattr(kernel_run, field), getattr(numpy_run, field), err_msg=f"{label}: {field}")
    for key, counts in numpy_run.diagnostics.items():
        np.testing.assert_array_equal(kernel_run.diagnostics[key], counts, err_msg=f"{label}: {key}")
    a, b = numpy_run.trajectories, kernel_run.trajectories
    assert np.nanmax(np.abs(a.u - b.u)) <= 2e-5 * np.nanmax(np.abs(a.u)), f"{label}: u"
    scale = np.nanmax(np.abs(a.x), axis=(0, 1))
    assert np.all(np.nanmax(np.abs(a.x - b.x), axis=(0, 1)) <= 1e-9 * np.maximum(scale, 1e-300)), f"{label}: x"
    if a.theta.size:
        np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=1e-6, err_msg=f"{label}: theta")
    np.testing.assert_array_equal(b.y_m, a.y_m, err_msg=f"{label}: y_m")


# full horizons (700) for fig6.9 and the saturating printed filter, 200-400 samples for the rest (CI time)
SCENARIOS = [("fig6.9", None), ("fig6.10", 300), ("fig6.12", 400), ("fig6.9-printed-filter", None), ("fig6.5", 300), ("fig6.8", 200),
             ("fig6.13", 300), ("fig6.16", 200), ("pd-kp1000", 200)]


@pytest.mark.parametrize(("name", "steps"), SCENARIOS)
def test_kernel_reproduces_the_numpy_testbed_runs(bed, name, steps):
    _agree(*_pair(bed, name, steps), name)


def test_kernel_with_the_delay_and_a_backward_filter(bed):
    _agree(*_pair(bed, "fig6.9", 300, delay=True), "fig6.9 delayed")
    _agree(*_pair(bed, "fig6.13", 200, delay=True), "fig6.13 delayed")
    _agree(*_pair(bed, "fig6.9", 200, filter_type="backward"), "fig6.9 backward")


def test_a_batch_runs_as_its_runs(bed):
    """Three estimates M_L-hat(0) in one batch: each run equals the numpy engine's batch."""
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    case, analysis, compiled, kernel = bed
    spec = build_run(case, analysis, compiled, "fig6.9")
    B = 3
    rep = lambda a: np.repeat(np.asarray(a), B, axis=0)  # noqa: E731
    theta0 = rep(spec.theta0)
    theta0[1], theta0[2] = 1.0, 1.5
    spec = replace(spec, steps=200, x0=rep(spec.x0), plant_values=rep(spec.plant_values), controller_values=rep(spec.controller_values),
                   theta0=theta0, period=rep(spec.period))
    reference = reference_function(case, spec)
    _agree(run_batch(spec, compiled, reference), run_testbed_compiled(spec, kernel, reference), "batch")


def test_the_comparison_fails_on_a_perturbed_kernel(bed):
    """The delay flipped in the kernel only: the comparison must see it (it does not pass anything)."""
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    case, analysis, compiled, kernel = bed
    spec = replace(build_run(case, analysis, compiled, "fig6.9"), steps=200)
    reference = reference_function(case, spec)
    perturbed = run_testbed_compiled(replace(spec, testbed=replace(spec.testbed, delay=True)), kernel, reference)
    with pytest.raises(AssertionError):
        _agree(run_batch(spec, compiled, reference), perturbed, "perturbed")


def test_auto_takes_the_kernel_once_built_and_numba_is_refused_nowhere(bed, monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    from dtctl.sim.backend import choose_engine
    from dtctl.sim.scenario import build_run

    case, analysis, compiled, _kernel = bed
    spec = build_run(case, analysis, compiled, "fig6.9")
    assert choose_engine(spec, compiled, "numba") == "numba"
    assert choose_engine(spec, compiled, "numpy") == "numpy"
    assert choose_engine(spec, compiled, "auto") == "numba"  # the fixture built the float32 kernel in compiled.built
    board64 = replace(spec, testbed=replace(spec.testbed, float32=False))
    assert choose_engine(board64, compiled, "auto") == "numpy"  # 700 samples: less than the float64 kernel's JIT
    assert choose_engine(replace(board64, steps=20_000), compiled, "auto") == "numba"


def test_kernel_refuses_the_other_precision(bed):
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    case, analysis, compiled, kernel = bed
    spec = build_run(case, analysis, compiled, "fig6.9")
    spec = replace(spec, testbed=replace(spec.testbed, float32=False))
    with pytest.raises(ValueError, match="float64"):
        run_testbed_compiled(spec, kernel, reference_function(case, spec))


@pytest.mark.skipif(not __import__("os").environ.get("DTCTL_TESTBED_KERNEL_ALL"),
                    reason="a second JIT (the float64 board, about 10 s): DTCTL_TESTBED_KERNEL_ALL=1 runs it")
def test_float64_board_on_the_kernel(bed):
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled

    case, analysis, compiled, _kernel = bed
    spec = build_run(case, analysis, compiled, "fig6.9")
    spec = replace(spec, testbed=replace(spec.testbed, float32=False))
    reference = reference_function(case, spec)
    kernel = compile_testbed_kernel(analysis, compiled, np.float64)
    _agree(run_batch(spec, compiled, reference), run_testbed_compiled(spec, kernel, reference), "fig6.9 float64")


def test_chunked_run_with_progress_equals_one_call(bed):
    """With a progress callback the loop runs in chunks of 250 samples; the carried state makes it the same run."""
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    case, analysis, compiled, kernel = bed
    spec = replace(build_run(case, analysis, compiled, "fig6.9"), steps=600)
    reference = reference_function(case, spec)
    seen = []
    whole = run_testbed_compiled(spec, kernel, reference)
    chunked = run_testbed_compiled(spec, kernel, reference, progress=seen.append)
    assert seen == [0, 250, 500]  # as the numpy engine reports
    for field in ("x", "u", "theta", "y"):
        np.testing.assert_array_equal(getattr(chunked.trajectories, field), getattr(whole.trajectories, field))
    for field in (*METRICS, *EXACT):
        np.testing.assert_array_equal(getattr(chunked, field), getattr(whole, field))
