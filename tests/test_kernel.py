"""The compiled (numba) closed-loop kernel against the numpy engine (dtctl.sim.kernel, dtctl.sim.codegen).

Tolerance.  Both backends evaluate the same printed expressions (the same ``sympy.cse``, the
same NumPyPrinter text), in the same order, with the same guards, so they differ only where
the same operation is rounded differently: numpy's SIMD ``tanh`` against libm's (1 ulp, the
flexible link's friction, 40 evaluations per ZOH step), LAPACK's solve against the kernel's
LU in the RLS, and the summation order of 2-4 term dot products.  That is ~1e-16 relative per
step; a stable closed loop does not amplify it beyond its gains (the flexible link's input
carries a 1/T^2 = 1e4 gain on the state: measured |du| <= 7e-12 for |u| ~ 7, i.e. 1e-12
relative).  1e-9 relative leaves three orders of margin while any difference of semantics (a
guard, an index, a step off by one) shows at 1e-4 or more.  Errors such as the steady-state
error are differences of O(1) signals, so their rounding is absolute: their floor is 1e-9
times the reference's amplitude; the estimation error's floor is 1e-9 ||theta||.  On the
ch2/ch3/ch5 cases (no tanh, the same LU order on diagonal or scalar systems) the two
backends agree to the last bit on almost every run.

A run that blows up within a few samples (the flexible link's centrifugal divergence on the
ZOH plant) amplifies any perturbation: there the two backends are required to agree better
than the numpy engine agrees with itself when x0 moves by 1e-15 (see the last tests).

Each case's kernel is compiled once for the module (numba JIT, a few seconds per case).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import analysis, loaded

from dtctl.numeric.compile import compile_model
from dtctl.sim.codegen import generate_functions
from dtctl.sim.engine import RunSpec, run_batch
from dtctl.sim.kernel import compile_kernel, run_batch_compiled
from dtctl.sim.reference import make_reference
from dtctl.sim.scenario import build_run, reference_function

RTOL = 1e-9
"""Relative agreement of the two backends (module docstring)."""

STEPS = 300
"""Horizon of the comparisons (the cases' scenarios are capped to it)."""

NONAFFINE_CASE = """\
name: nonaffine
title: y(k+2) = theta1 x1 + u + u^3/10 is not affine in u (the law inverts it by Newton steps)
kind: discrete
states: [x1, x2]
input: u
parameters:
  theta1: {value: 0.5, unknown: true}
dynamics:
  x1: x2
  x2: theta1*x1 + u + 0.1*u**3
output: x1
tracking:
  poles: [0.5, 0.5]
lyapunov:
  Q: 1
reference:
  type: sines
  terms:
    - {amplitude: 0.5, period: 40}
estimator:
  type: rls
  P0: 10
  R: 1
  initial: {theta1: 0.3}
scenarios:
  nominal: {controller: nominal, plant: discrete, steps: 200}
  adaptive: {controller: adaptive, plant: discrete, steps: 200}
"""


@pytest.fixture(scope="module")
def prepared():
    """``prepared(name[, case]) -> (case, analysis, compiled, kernel)``, compiled once per case for the module."""
    from dtctl.analysis import analyze

    cache = {}

    def get(name, case=None):
        if name not in cache:
            result = analysis(name) if case is None else analyze(case)
            case = loaded(name) if case is None else case
            compiled = compile_model(result)
            cache[name] = (case, result, compiled, compile_kernel(result, compiled))
        return cache[name]

    return get


def _spec(case, result, compiled, name, batch=1, steps=STEPS):
    spec = build_run(case, result, compiled, name, batch=batch)
    return replace(spec, steps=min(spec.steps, steps))


def _both(spec, compiled, kernel, reference):
    return run_batch(spec, compiled, reference), run_batch_compiled(spec, kernel, reference)


def _floor_before_divergence(values, unstable_at):
    """max |values| of each run over its samples before the one it diverged at (all samples if stable).

    values : (K+1, B, ...) -> (B, ...).  The magnitude a signal reaches while the run is sound: the
    floor of its comparison near zero crossings (the blow-up samples are compared relative to themselves).
    """
    steps = np.arange(values.shape[0]).reshape((-1, 1) + (1,) * (values.ndim - 2))
    limit = np.where(unstable_at < 0, values.shape[0], unstable_at).reshape((1, -1) + (1,) * (values.ndim - 2))
    sound = np.where(steps < limit, np.abs(np.nan_to_num(values)), 0.0)
    return np.max(sound, axis=0, initial=0.0)


def assert_same_result(mine, ref, compiled, spec, label):
    """Same verdicts exactly; metrics and trajectories within RTOL (module docstring)."""
    np.testing.assert_array_equal(mine.stable, ref.stable, err_msg=f"{label}: stable")
    np.testing.assert_array_equal(mine.unstable_at, ref.unstable_at, err_msg=f"{label}: unstable_at")
    np.testing.assert_array_equal(mine.held_steps, ref.held_steps, err_msg=f"{label}: held_steps")
    y_scale = float(np.max(np.abs(ref.trajectories.y_m))) if ref.trajectories is not None else 1.0
    theta_scale = float(np.max(np.linalg.norm(spec.plant_values[:, compiled.unknown_index], axis=1), initial=0.0))
    floors = {
        "max_error": y_scale, "steady_state_error": y_scale, "output_max_error": y_scale,
        "output_steady_state_error": y_scale, "max_input": 0.0, "estimation_error": theta_scale,
    }
    for name, floor in floors.items():
        a, b = getattr(mine, name), getattr(ref, name)
        if b is None:
            assert a is None, f"{label}: {name}"
            continue
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * floor, equal_nan=True, err_msg=f"{label}: {name}")
    assert (mine.trajectories is None) == (ref.trajectories is None)
    if ref.trajectories is None:
        return
    for name in ("x", "y", "y_m", "u", "theta", "outputs"):
        a, b = getattr(mine.trajectories, name), getattr(ref.trajectories, name)
        assert a.shape == b.shape, f"{label}: trajectory {name} shape"
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{label}: trajectory {name} NaN pattern")
        floor = _floor_before_divergence(b, ref.unstable_at)
        difference = np.abs(np.nan_to_num(a) - np.nan_to_num(b))
        allowed = RTOL * np.maximum(np.abs(np.nan_to_num(b)), floor)
        worst = np.unravel_index(np.argmax(difference - allowed), difference.shape) if difference.size else None
        assert np.all(difference <= allowed), f"{label}: trajectory {name} at {worst}: {difference[worst]:.3g} > {allowed[worst]:.3g}"


# ----------------------------------------------------------------------------- codegen


@pytest.mark.parametrize("name", ["ch2-full", "ch3-partial", "flexlink", "flexlink-sigma2", "ch5-io"])
def test_scalar_functions_equal_the_batch_functions(name, prepared):
    # Plain Python, before numba: the same cse and printer as lambdify.  The only difference
    # allowed is Python's pow(x, 2.0) against numpy's x*x for squares (1 ulp; numba's x**2 is x*x).
    _case, result, compiled, _kernel = prepared(name)
    functions = generate_functions(result, compiled)
    rng = np.random.default_rng(7)
    B, n, V = 6, compiled.n, len(compiled.value_symbols)
    x, x_next = rng.uniform(-1, 1, (B, n)), rng.uniform(-1, 1, (B, n))
    u = rng.uniform(-3, 3, B)
    values = compiled.nominal_values * rng.uniform(0.8, 1.2, (B, V))
    columns = lambda a: [a[:, j] for j in range(a.shape[1])]  # noqa: E731
    for key, scalar in functions.items():
        if key not in compiled.functions:
            continue
        batch = compiled.functions[key]
        if key in ("map", "rhs", "y_ahead"):
            expected = batch(*columns(x), u, *columns(values))
        elif key in ("observation", "regressor"):
            expected = batch(*columns(x), u, *columns(x_next), *columns(values))
        else:
            expected = batch(*columns(x), *columns(values))
        mine = np.empty_like(expected)
        for b in range(B):
            scalar.function(x[b], float(u[b]), x_next[b], values[b], mine[b])
        np.testing.assert_allclose(mine, expected, rtol=3e-15, atol=1e-300, err_msg=f"{name}: {key}")  # a few ulps
        assert "sympy" not in scalar.source


def test_printer_handles_min_max_and_refuses_what_numba_cannot_compile():
    import sympy

    from dtctl.sim.codegen import scalar_function

    x, y = sympy.symbols("x y")
    where = {x: "_dtx[0]", y: "_dtx[1]"}
    both = scalar_function("f", (x, y), [sympy.Min(x, y, 0.5), sympy.Max(x, y), x**3, 1 / x], where)
    assert "reduce" not in both.source and "minimum(minimum(" in both.source
    out = np.empty(4)
    both.function(np.array([0.7, -2.0]), 0.0, np.zeros(2), np.zeros(0), out)
    np.testing.assert_array_equal(out, [-2.0, 0.7, 0.7**3, 1 / 0.7])  # 0.7**3 is pow(), as numpy's
    with pytest.raises(NotImplementedError, match="select"):  # Heaviside prints as numpy.select
        scalar_function("g", (x,), [sympy.Heaviside(x)], where)


def test_kernel_is_compiled_once_per_model_and_reports_its_jit_time(prepared):
    _case, result, compiled, kernel = prepared("ch3-partial")
    assert compile_kernel(result, compiled) is kernel
    assert kernel.jit_seconds["serial"] > 0.0 and kernel.codegen_seconds > 0.0
    assert "def _dt_map(" in kernel.sources["map"] and "_dtout[3]" in kernel.sources["map"]


def test_one_compiled_loop_serves_every_scenario_without_recompiling(prepared):
    # numba compiles one version per argument type: every spec must reach the warm-up's version
    case, result, compiled, kernel = prepared("flexlink")
    for scenario, record, batch in (("fig4.14", False, 1), ("fig4.4", True, 3), ("fig4.5", False, 2)):
        spec = replace(_spec(case, result, compiled, scenario, batch=batch, steps=20), record=record)
        run_batch_compiled(spec, kernel, reference_function(case, spec))
    assert len(kernel.loop().signatures) == 1


# ----------------------------------------------------------------------------- the cases' scenarios

FLEXLINK_SCENARIOS = ("fig4.4", "fig4.5", "fig4.14", "fig4.9-discrete", "fig4.10", "zoh-T0.02-beta1-1.5")
"""Discrete and ZOH adaptive, PD on the ZOH plant, T = 0.02, the quintic + steps reference."""


@pytest.mark.parametrize("name", ["ch2-full", "ch3-partial", "ch5-io", "flexlink"])
def test_every_scenario_agrees_with_the_numpy_engine(name, prepared):
    case, result, compiled, kernel = prepared(name)
    scenarios = [s for s in FLEXLINK_SCENARIOS if s in case.spec.scenarios] if name == "flexlink" else list(case.spec.scenarios)
    assert scenarios
    verdicts = set()
    for scenario in scenarios:
        spec = _spec(case, result, compiled, scenario)
        ref, mine = _both(spec, compiled, kernel, reference_function(case, spec))
        assert_same_result(mine, ref, compiled, spec, label=f"{name}/{scenario}")
        verdicts.add(bool(ref.stable[0]))
    if name in ("ch2-full", "ch3-partial", "ch5-io"):
        assert verdicts == {True, False}  # stable and diverging scenarios both compared


PERTURBED = {
    # case: (scenario, truth scale of the unknowns per run, x0 per run or None)
    "ch2-full": ("nominal", [1.0, 1.2, 1.1, 1.59], [[0, 0, 0], [0.8, -0.9, 0], [0.1, 0, 0], [0, 0, 0]]),
    "ch3-partial": ("adaptive", [1.0, 1.3, 2.2, 5.0], None),
    "ch3-partial/nominal": ("nominal", [1.0, 1.3, 2.2, 0.7], None),
    "ch5-io": ("fig5.1", [1.0, 1.1, 0.9, 1.0], [[0, 0, 0], [0, 0.5, 0], [0, 0, 0], [0, 5.0, 0]]),
    "flexlink": ("fig4.4", [1.0, 1.2, 0.8, 1.0], [[0, 0, 0, 0], [0, 3.0, 0, 0], [0, 10.0, 0, 0], [0.5, 0, 0.2, 0]]),
    "flexlink/zoh": ("fig4.5", [1.0, 1.2, 0.8], [[0, 0, 0, 0], [0, 3.0, 0, 0], [0.1, 0, 0.05, 0]]),
}


@pytest.mark.parametrize("key", list(PERTURBED))
def test_perturbed_batch_with_diverging_runs_agrees(key, prepared):
    name = key.split("/")[0]
    scenario, scales, x0 = PERTURBED[key]
    case, result, compiled, kernel = prepared(name)
    B = len(scales)
    spec = _spec(case, result, compiled, scenario, batch=B)
    truth = spec.plant_values.copy()
    truth[:, compiled.unknown_index] *= np.array(scales)[:, None]
    spec = replace(spec, plant_values=truth, x0=np.array(x0, dtype=float) if x0 is not None else spec.x0)
    ref, mine = _both(spec, compiled, kernel, reference_function(case, spec))
    assert_same_result(mine, ref, compiled, spec, label=key)
    assert ref.stable.any() and not ref.stable.all(), ref.unstable_at  # both kinds of run in the batch


def test_held_input_guard_counts_the_same_steps(prepared):
    # v1-hat = 0 and 1e-13: |B_hat| = |v1-hat| <= 1e-12 (1 + |A| + |v|), the input is held at 0 and,
    # since psi = (., u) then never moves v1-hat, every step is held; v1-hat = 0.8 is the scenario.
    case, result, compiled, kernel = prepared("ch5-io")
    spec = _spec(case, result, compiled, "fig5.1", batch=3, steps=120)
    theta0 = spec.theta0.copy()
    theta0[:, 1] = [0.0, 1e-13, 0.8]
    spec = replace(spec, theta0=theta0)
    ref, mine = _both(spec, compiled, kernel, reference_function(case, spec))
    assert_same_result(mine, ref, compiled, spec, label="held")
    assert list(ref.held_steps[:2]) == [120, 120] and ref.held_steps[2] == 0


def test_non_affine_law_inverts_by_newton_like_the_engine(prepared, tmp_path):
    from dtctl.case.loader import load_case

    path = tmp_path / "nonaffine.yaml"
    path.write_text(NONAFFINE_CASE)
    case, result, compiled, kernel = prepared("nonaffine", load_case(path))
    assert not compiled.affine and not kernel.affine
    for scenario in ("nominal", "adaptive"):
        spec = _spec(case, result, compiled, scenario)
        ref, mine = _both(spec, compiled, kernel, reference_function(case, spec))
        assert_same_result(mine, ref, compiled, spec, label=scenario)
        assert ref.stable[0] and ref.max_error[0] < 0.2


def test_taylor2_model_and_its_zoh_plant_agree(prepared):
    # flexlink-sigma2 ships no scenario: an adaptive run of the flexlink's quintic reference, by hand
    _case, result, compiled, kernel = prepared("flexlink-sigma2")
    flexlink = loaded("flexlink")
    reference = make_reference(flexlink.spec.reference, 0.01)
    unknown = compiled.unknown_index
    base = np.tile(compiled.nominal_values, (2, 1))
    truth = base.copy()
    truth[1, unknown] *= 1.1
    theta0 = np.full((2, len(unknown)), 0.1)
    for plant in ("discrete", "zoh"):
        spec = RunSpec(
            controller="adaptive", plant=plant, steps=STEPS, x0=np.zeros((2, 4)), plant_values=truth, controller_values=base,
            theta0=theta0, period=np.full(2, 0.01), alpha=np.asarray(result.tracking.alpha, dtype=float), estimator="rls",
            P0=10.0 * np.eye(1), R=np.eye(2),
        )
        values = lambda k: np.broadcast_to(reference.values(np.asarray(k)), (2, len(k)))  # noqa: E731
        ref, mine = _both(spec, compiled, kernel, values)
        assert_same_result(mine, ref, compiled, spec, label=f"sigma2/{plant}")
        assert ref.stable.all()


def test_the_comparison_detects_a_slightly_different_computation(prepared):
    # RK4 with 11 substeps instead of 10 (a 1e-6 change of the ZOH state), or y_m read one sample late
    case, result, compiled, kernel = prepared("flexlink")
    spec = _spec(case, result, compiled, "fig4.5", steps=100)
    reference = reference_function(case, spec)
    ref = run_batch(spec, compiled, reference)
    with pytest.raises(AssertionError):
        assert_same_result(run_batch_compiled(replace(spec, substeps=11), kernel, reference), ref, compiled, spec, "substeps")
    late = lambda k: reference(np.maximum(np.asarray(k) - 1, 0))  # noqa: E731
    with pytest.raises(AssertionError):
        assert_same_result(run_batch_compiled(spec, kernel, late), ref, compiled, spec, "late reference")


# ----------------------------------------------------------------------------- runs that blow up


def test_blow_up_on_the_zoh_plant_agrees_better_than_its_own_conditioning(prepared):
    """beta1 = 1.76 (zero-dynamics radius 1.27): |u| grows by 1e4 in the last 5 samples.

    Rounding differences are amplified like any perturbation; the numpy engine itself, with the
    hub angle x1(0) moved by 1e-15, changes its input by ~1e-3 (relative) before the stop.  The
    kernel must stop at the same step, and its difference from the numpy engine must be smaller
    than that sensitivity.
    """
    case, result, compiled, kernel = prepared("flexlink")
    spec = _spec(case, result, compiled, "beta1-1.76", batch=2, steps=40)
    x0 = spec.x0.copy()
    x0[1, 0] += 1e-15
    spec = replace(spec, x0=x0)
    ref, mine = _both(spec, compiled, kernel, reference_function(case, spec))
    np.testing.assert_array_equal(mine.unstable_at, ref.unstable_at)
    assert not ref.stable.any() and ref.unstable_at[0] == ref.unstable_at[1]
    u_ref, u_mine = ref.trajectories.u, mine.trajectories.u
    relative = lambda a, b: np.nanmax(np.abs(a - b) / np.maximum(np.abs(b), 1.0))  # noqa: E731
    sensitivity = relative(u_ref[:, 1], u_ref[:, 0])
    difference = relative(u_mine[:, 0], u_ref[:, 0])
    assert difference < 1e-2 * sensitivity, (difference, sensitivity)


# ----------------------------------------------------------------------------- threads, progress, errors


def test_parallel_loop_is_bitwise_equal_to_the_serial_one(prepared):
    case, result, compiled, kernel = prepared("ch5-io")
    spec = _spec(case, result, compiled, "fig5.1", batch=5)
    truth = spec.plant_values.copy()
    truth[:, compiled.unknown_index] *= np.linspace(0.8, 1.2, 5)[:, None]
    spec = replace(spec, plant_values=truth)
    reference = reference_function(case, spec)
    serial = run_batch_compiled(spec, kernel, reference)
    parallel = run_batch_compiled(spec, kernel, reference, parallel=True)
    assert kernel.jit_seconds["parallel"] > 0.0
    for name in ("stable", "unstable_at", "held_steps", "max_error", "steady_state_error", "max_input", "estimation_error"):
        np.testing.assert_array_equal(getattr(parallel, name), getattr(serial, name), err_msg=name)
    for name in ("x", "y", "u", "theta"):
        np.testing.assert_array_equal(getattr(parallel.trajectories, name), getattr(serial.trajectories, name), err_msg=name)


def test_progress_is_reported_like_run_batch_and_does_not_change_the_result(prepared):
    case, result, compiled, kernel = prepared("ch3-partial")
    spec = replace(build_run(case, result, compiled, "adaptive"), steps=600)
    reference = reference_function(case, spec)
    seen_numpy, seen_kernel = [], []
    run_batch(spec, compiled, reference, progress=seen_numpy.append)
    chunked = run_batch_compiled(spec, kernel, reference, progress=seen_kernel.append)
    whole = run_batch_compiled(spec, kernel, reference)
    assert seen_kernel == seen_numpy == [0, 250, 500]
    np.testing.assert_array_equal(chunked.trajectories.u, whole.trajectories.u)
    np.testing.assert_array_equal(chunked.estimation_error, whole.estimation_error)


def test_unsupported_or_bad_specs_raise_clear_errors(prepared):
    case, result, compiled, kernel = prepared("ch3-partial")
    spec = _spec(case, result, compiled, "adaptive", steps=5)
    reference = reference_function(case, spec)
    with pytest.raises(NotImplementedError, match="zoh-reference"):
        run_batch_compiled(replace(spec, plant="zoh-reference"), kernel, reference)
    with pytest.raises(NotImplementedError, match="test-bed"):
        run_batch_compiled(replace(spec, plant="testbed"), kernel, reference)
    with pytest.raises(NotImplementedError, match="plant_case"):
        run_batch_compiled(replace(spec, plant_model=object()), kernel, reference)
    with pytest.raises(ValueError, match="continuous model"):
        run_batch_compiled(replace(spec, plant="zoh"), kernel, reference)
    with pytest.raises(ValueError, match="unknown controller"):
        run_batch_compiled(replace(spec, controller="lqr"), kernel, reference)
    with pytest.raises(ValueError, match="P0"):
        run_batch_compiled(replace(spec, P0=-np.eye(4)), kernel, reference)
    with pytest.raises(ValueError, match="reference_values"):
        run_batch_compiled(spec, kernel, lambda k: np.zeros((1, 2)))
    with pytest.raises(ValueError, match="x0 must have shape"):
        run_batch_compiled(replace(spec, x0=np.zeros((1, 3))), kernel, reference)
    case5, result5, compiled5, kernel5 = prepared("ch5-io")
    spec5 = _spec(case5, result5, compiled5, "fig5.1", steps=5)
    with pytest.raises(ValueError, match="0 < a < 2"):
        run_batch_compiled(replace(spec5, gain=2.5), kernel5, reference_function(case5, spec5))
