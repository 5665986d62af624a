"""The observers and estimation options on the compiled test-bed kernel against the numpy engine (issue 15).

Both engines sequence the same step functions (dtctl/sim/step/observers.py: the Kalman and
Luenberger updates, the covariance prediction, the RK4 tangent recursion of the prediction
model over the printed ``model_tangent``, the filtered regressor), in the same order and the
same float types (the update in the board's float32, the prediction in float64).

Two comparisons:

* On a variant of cases/flexlink-testbed.yaml whose friction is tanh-free (s = 50 x2 /
  sqrt(1 + 2500 x2^2) for tanh(50 x2): sqrt is correctly rounded in numpy and libm alike), every
  option is **bit for bit**: trajectories (x, u, theta, x_hat), metrics, counts.  Measured over
  the full 700 samples of fig6.9 too; 100 here for CI time.
* On the shipped case, numba's tanh differs from numpy's by an ulp (tests/test_testbed_kernel.py),
  and the observer loops amplify it: the first difference is 1 float32 ulp of u at k = 4
  (as without an observer); after 150 samples the EKF with the filtered RLS is the most sensitive
  loop: u within 1.6e-4 of max |u|, theta 1.9e-6 kg, the metrics within 9e-5 relative (the
  other options: u within 5e-6, metrics within 1e-12).  The bounds below are 6x the measured
  worst.  (Over 1600 samples the EKF and filtered-RLS runs drift apart by about 2 % in u: the
  loop is sensitive to the last bit, and the tanh-free variant shows it is nothing else.)

Cost: two kernels (one per case: an observer kernel runs the runs without observer too),
compiled once per machine (disk cache), and 150-sample numpy runs (about 1 s each).
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dtctl.testing.small_cases import OBSERVER_DISCRETE_CASE as DISCRETE_CASE

numba = pytest.importorskip("numba")

CASE = Path(__file__).resolve().parents[1] / "cases" / "flexlink-testbed.yaml"
TANH = "fri: tanh(50*x2)*(Fcp*(1 + tanh(50*x2)) + Fcn*(1 - tanh(50*x2)))/2"
SMOOTH = "fri: 50*x2/sqrt(1 + 2500*x2**2)*(Fcp*(1 + 50*x2/sqrt(1 + 2500*x2**2)) + Fcn*(1 - 50*x2/sqrt(1 + 2500*x2**2)))/2"
STEPS = 150
SMOOTH_STEPS = 100
OPTIONS = ("fig6.9-ekf", "fig6.9-joint", "fig6.9-luenberger", "fig6.9-filtered-rls")
"""One scenario per observer x estimation path: EKF + filtered RLS, joint EKF (no RLS), Luenberger + filtered RLS, filter + filtered RLS."""
METRICS = ("max_error", "steady_state_error", "max_input", "estimation_error")
TRACES = ("x", "u", "theta", "x_hat", "y", "y_m")


def _prepare(path):
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.scenario import build_run
    from dtctl.sim.testbed_kernel import compile_testbed_kernel

    case = load_case(path)
    analysis = analyze(case)
    compiled = compile_model(analysis)
    model = build_run(case, analysis, compiled, "fig6.9-ekf").observer.model
    return case, analysis, compiled, compile_testbed_kernel(analysis, compiled, np.float32, model)


@pytest.fixture(scope="module")
def shipped():
    return _prepare(CASE)


@pytest.fixture(scope="module")
def smooth(tmp_path_factory):
    text = CASE.read_text()
    assert TANH in text  # the variant changes exactly the friction's tanh
    path = tmp_path_factory.mktemp("case") / "flexlink-testbed-smooth.yaml"
    path.write_text(text.replace(TANH, SMOOTH))
    return _prepare(path)


_NUMPY_RUNS = {}  # (case, scenario, options) -> the numpy engine's run: each is made once per module (CI time)


def _pair(bed, name, steps=STEPS, **estimation):
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import run_testbed_compiled

    case, analysis, compiled, kernel = bed
    spec = replace(build_run(case, analysis, compiled, name), steps=steps)
    if estimation:
        spec = replace(spec, observer=replace(spec.observer, estimation=replace(spec.observer.estimation, **estimation)))
    reference = reference_function(case, spec)
    key = (id(compiled), name, steps, tuple(sorted(estimation.items())))
    if key not in _NUMPY_RUNS:
        _NUMPY_RUNS[key] = run_batch(spec, compiled, reference)
    return _NUMPY_RUNS[key], run_testbed_compiled(spec, kernel, reference, compiled=compiled)


def _identical(a, b, label):
    for field in (*METRICS, "held_steps", "unstable_at", "stable"):
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None) == (y is None), f"{label}: {field}"
        if x is not None:
            np.testing.assert_array_equal(y, x, err_msg=f"{label}: {field}")
    for field in TRACES:
        x, y = getattr(a.trajectories, field), getattr(b.trajectories, field)
        assert (x is None) == (y is None), f"{label}: {field}"
        if x is not None:
            np.testing.assert_array_equal(y, x, err_msg=f"{label}: {field}")


def _close(a, b, label):
    """The shipped case's bounds: 6x the measured worst (module docstring)."""
    for field in METRICS:
        x, y = getattr(a, field), getattr(b, field)
        if x is not None:
            np.testing.assert_allclose(y, x, rtol=6e-4, atol=0, err_msg=f"{label}: {field}")
    for field in ("held_steps", "unstable_at", "stable"):
        np.testing.assert_array_equal(getattr(b, field), getattr(a, field), err_msg=f"{label}: {field}")
    ta, tb = a.trajectories, b.trajectories
    assert np.nanmax(np.abs(ta.u - tb.u)) <= 1e-3 * np.nanmax(np.abs(ta.u)), f"{label}: u"
    np.testing.assert_allclose(tb.theta, ta.theta, rtol=0, atol=1.2e-5, err_msg=f"{label}: theta")
    if ta.x_hat is not None:
        scale = np.nanmax(np.abs(ta.x_hat), axis=(0, 1))
        assert np.all(np.nanmax(np.abs(ta.x_hat - tb.x_hat), axis=(0, 1)) <= 1e-3 * scale), f"{label}: x_hat"


@pytest.mark.parametrize("name", (*OPTIONS, "fig6.9", "fig6.11-joint"))
def test_every_option_is_bit_for_bit_without_tanh(smooth, name):
    _identical(*_pair(smooth, name, SMOOTH_STEPS), name)


def test_forgetting_resetting_and_the_estimate_as_regressor_source_bit_for_bit(smooth):
    # rls_options after the one rls_update (forgetting 0.995, P reset below trace 0.5: both act within
    # 150 samples), and the EKF's estimate as the estimator's state (source: observer)
    numpy_run, kernel_run = _pair(smooth, "fig6.9-ekf", SMOOTH_STEPS, forgetting=0.995, reset_trace=0.5)
    _identical(numpy_run, kernel_run, "forgetting + resetting")
    plain, _ = _pair(smooth, "fig6.9-ekf", SMOOTH_STEPS)
    assert not np.array_equal(plain.trajectories.theta, numpy_run.trajectories.theta)  # the options did act
    _identical(*_pair(smooth, "fig6.9-ekf", SMOOTH_STEPS, source="observer"), "source: observer")
    _identical(*_pair(smooth, "fig6.9-luenberger", SMOOTH_STEPS, type="none"), "luenberger, no estimation")


@pytest.mark.parametrize("name", OPTIONS)
def test_every_option_agrees_on_the_shipped_case(shipped, name):
    _close(*_pair(shipped, name), name)


@pytest.mark.parametrize(("name", "what"), [("fig6.9-luenberger", "gain"), ("fig6.9-ekf", "Q")])
def test_the_comparison_fails_on_a_perturbed_observer(smooth, monkeypatch, name, what):
    """The kernel's fixed gain or process covariance scaled by 1.02 (the kernel only): both comparisons see it."""
    import dtctl.sim.testbed_kernel as module

    original = module.kernel_observer

    def perturbed(spec, compiled, dtype):
        out = original(spec, compiled, dtype)
        out[what] = (out[what] * 1.02).astype(out[what].dtype)
        return out

    numpy_run, _ = _pair(smooth, name, SMOOTH_STEPS)
    monkeypatch.setattr(module, "kernel_observer", perturbed)
    _, kernel_run = _pair(smooth, name, SMOOTH_STEPS)
    with pytest.raises(AssertionError):
        _identical(numpy_run, kernel_run, "perturbed")
    with pytest.raises(AssertionError):
        _close(numpy_run, kernel_run, "perturbed")


def test_engine_choice_runs_observers_on_the_testbed_kernel(shipped, monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    from dtctl.sim.backend import choose_engine, run
    from dtctl.sim.scenario import build_run, reference_function

    case, analysis, compiled, _kernel = shipped
    spec = replace(build_run(case, analysis, compiled, "fig6.9-joint"), steps=50)
    assert choose_engine(spec, compiled, "numba") == "numba"
    assert choose_engine(spec, compiled, "auto") == "numba"  # the fixture built this observer model's kernel
    result, engine = run(spec, analysis, compiled, reference_function(case, spec), engine="numba")
    assert engine == "numba" and result.trajectories.x_hat is not None
    assert choose_engine(spec, compiled, "c") == "c"  # the generated C runs the observers too (tests/test_codegen_observer.py)


def test_an_observer_measuring_the_output_is_bit_for_bit_on_the_testbed_kernel(smooth):
    # measured: [y], y = x1 + beta1 x3 (C = [1, 0, 0.4167, 0]: a product that rounds in float32), formed on
    # the board in float32 from the encoder and camera readings by observer_update's ``outputs`` path,
    # the same operations on numpy and the kernel: every option bit for bit (tanh-free variant, 100 samples)
    from dtctl.observe.setup import observer_setup
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled

    case, analysis, compiled, _kernel = smooth
    for name in ("fig6.9-ekf", "fig6.9-luenberger", "fig6.9-joint"):
        spec = replace(build_run(case, analysis, compiled, name), steps=SMOOTH_STEPS)
        setup = spec.observer
        options = replace(setup.observer, measured=("y",), R=5.21e-7)  # the camera's variance for the one output
        spec = replace(spec, observer=observer_setup(analysis, compiled, options, setup.estimation, testbed=spec.testbed, substeps=setup.model.substeps))
        rows = spec.observer.model.output_rows
        assert rows.shape == (1, 4) and rows[0, 0] == 1.0 and rows[0, 2] != np.float32(rows[0, 2])
        reference = reference_function(case, spec)
        numpy_run = run_batch(spec, compiled, reference)
        kernel = compile_testbed_kernel(analysis, compiled, np.float32, spec.observer.model)
        kernel_run = run_testbed_compiled(spec, kernel, reference, compiled=compiled)
        assert numpy_run.stable.all()
        _identical(numpy_run, kernel_run, name)


# --- the plain kernel (dtctl.sim.kernel: discrete and zoh plants) --------------------------------



@pytest.fixture(scope="module")
def discrete(tmp_path_factory):
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.kernel import compile_kernel

    path = tmp_path_factory.mktemp("case") / "lin2nl.yaml"
    path.write_text(DISCRETE_CASE)
    case = load_case(path)
    analysis = analyze(case)
    compiled = compile_model(analysis)
    return case, analysis, compiled, compile_kernel(analysis, compiled)


def _plain_pair(bed, spec):
    from dtctl.sim.engine import run_batch
    from dtctl.sim.kernel import run_batch_compiled
    from dtctl.sim.scenario import reference_function

    case, _analysis, compiled, kernel = bed
    reference = reference_function(case, spec)
    return run_batch(spec, compiled, reference), run_batch_compiled(spec, kernel, reference, compiled=compiled)


@pytest.mark.parametrize("name", ["ekf", "joint", "luenberger-source", "ekf-forgetting", "filtered", "nominal-ekf"])
def test_every_option_on_the_plain_kernel_is_bit_for_bit(discrete, name):
    # float64 throughout, no tanh, x1**2 printed as numpy's square: the same operations in the same order
    from dtctl.sim.scenario import build_run

    case, analysis, compiled, _kernel = discrete
    numpy_run, kernel_run = _plain_pair(discrete, build_run(case, analysis, compiled, name))
    assert numpy_run.stable.all()
    _identical(numpy_run, kernel_run, name)
    if name in ("ekf", "joint"):  # the observer-based adaptive loop does estimate b = 0.5
        assert numpy_run.trajectories.theta[-1, 0, 0] == pytest.approx(0.5, abs=0.01)


def test_the_estimate_as_regressor_source_reads_the_last_estimate_not_the_current_one(discrete):
    # Regression (found by the kernel comparison): in float64 the numpy engine's estimate was a view of
    # the observer's posterior, so with source: observer the estimator's "previous" state was
    # overwritten by the next update, the regressor read (x_hat(k), u(k-1), x_hat(k)) and the loop
    # diverged at k = 7.  The transition it must read is (x_hat(k-1), u(k-1), x_hat(k)).
    from dtctl.sim.scenario import build_run

    case, analysis, compiled, _kernel = discrete
    run, _ = _plain_pair(discrete, build_run(case, analysis, compiled, "luenberger-source"))
    assert run.stable.all() and run.unstable_at[0] == -1
    x_hat = run.trajectories.x_hat[:, 0]
    assert not np.array_equal(x_hat[1:], x_hat[:-1])


@pytest.mark.skipif(os.environ.get("DTCTL_OBSERVER_KERNEL_ALL") != "1",
                    reason="two more JITs of the flexlink kernel (about 2 min cold on the shared CI machine): DTCTL_OBSERVER_KERNEL_ALL=1 runs it")
def test_joint_ekf_with_positions_only_on_the_plain_zoh_kernel():
    # cases/flexlink.yaml, Figure 4.5 behind the ZOH (test_observe_loop's run, 60 samples): the joint
    # EKF with the RK4 tangent recursion on the plain kernel.  The friction's tanh differs by an ulp
    # between numba and numpy (float64).  Measured: metrics within 1.2e-13 relative, the estimation
    # error within 1.5e-10 relative (|theta - 0.5| is small: theta itself moves by 4e-15), x_hat
    # 2e-14 and u 9e-14 of their scales; bounds 1e-9 (rtol 1e-9 on the estimation error: 6x).
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.observe.setup import observer_setup
    from dtctl.observe.spec import EstimatorOptions, ObserverOptions
    from dtctl.sim.kernel import compile_kernel
    from dtctl.sim.scenario import build_run

    case = load_case(CASE.parent / "flexlink.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    spec = replace(build_run(case, analysis, compiled, "fig4.5"), steps=60)
    observer = ObserverOptions(type="joint-ekf", measured=("x1", "x3"), model="zoh", Q=(1e-14, 1e-9, 1e-14, 1e-9), R=(1e-12, 1e-12), P0=1e-10, parameter_P0=1.0)
    spec = replace(spec, observer=observer_setup(analysis, compiled, observer, EstimatorOptions(type="none"), substeps=spec.substeps))
    numpy_run, kernel_run = _plain_pair((case, analysis, compiled, compile_kernel(analysis, compiled)), spec)
    for field in METRICS:
        np.testing.assert_allclose(getattr(kernel_run, field), getattr(numpy_run, field), rtol=1e-9, err_msg=field)
    a, b = numpy_run.trajectories, kernel_run.trajectories
    np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.x_hat, a.x_hat, rtol=0, atol=1e-9 * np.abs(a.x_hat).max())
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9 * np.abs(a.u).max())
