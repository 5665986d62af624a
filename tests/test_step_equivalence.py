"""The equivalence harness of the one definition (dtctl.sim.step): every combination the registries allow.

Both engines run the same step functions (numpy on batch-last arrays, numba on scalars) over the
same printed model expressions, so on polynomial and trigonometric-free models they perform the
same floating-point operations in the same order: the results must agree to the last bit up to
the summation order numpy may pick for a broadcast (none here), i.e. we allow 1e-12 relative.
Where the model calls tanh (the continuous hand case), numpy's SIMD tanh and libm's differ by
about 1 ulp per call (issue 13 item 8), amplified by the loop's gains: there 1e-9 relative, as
tests/test_kernel.py (whose docstring derives that bound).  A semantic difference (a guard, an
index, a step off by one) shows at 1e-4 or more, and the mutation test below shows that a
perturbation of 1e-10 relative in one backend already fails the comparison.

Cases: two small hand cases (a discrete one, with sin, RLS/projection, held input and
divergence; a continuous one, with tanh, on the discrete Euler model and behind the ZOH); the
shipped cases' scenarios are compared by tests/test_kernel.py.  One kernel per case for the
module (numba JIT dominates this module's cost).
"""

from __future__ import annotations

import typing
from dataclasses import replace

import numpy as np
import pytest

from dtctl.case.loader import load_case
from dtctl.case.schema import EstimatorSpec, ScenarioSpec
from dtctl.numeric.compile import compile_model
from dtctl.sim import registry
from dtctl.sim.engine import run_batch
from dtctl.sim.estimators import rls_init, rls_update
from dtctl.sim.kernel import compile_kernel, run_batch_compiled
from dtctl.sim.scenario import build_run, reference_function
from dtctl.sim.step import numpy_backend

STEPS = 120
"""Horizon of each comparison: long enough for the estimator to move and runs to diverge."""

DISCRETE_CASE = """\
name: hand-discrete
title: y(k+2) = a1 sin(x1) + 0.3 x2 + b1 u, two unknowns entering linearly (r = 1, p = 2)
kind: discrete
states: [x1, x2]
input: u
parameters:
  a1: {value: 0.4, unknown: true}
  b1: {value: 1.5, unknown: true}
dynamics:
  x1: x2
  x2: a1*sin(x1) + 0.3*x2 + b1*u
output: x1
tracking:
  poles: [0.3, 0.4]
lyapunov:
  Q: 1
reference:
  type: sines
  terms:
    - {amplitude: 0.5, period: 25}
estimator:
  type: rls
  P0: 10
  R: 1
  initial: {a1: 0.1, b1: 1.0}
scenarios:
  adaptive: {controller: adaptive, plant: discrete, steps: 120, truth: {scale: 1.3}}
  held: {controller: adaptive, plant: discrete, steps: 120, initial: {b1: 0.0}}
  nominal: {controller: nominal, plant: discrete, steps: 120, truth: {scale: 1.1}}
  pd: {controller: pd, plant: discrete, steps: 120, kp: 0.3, kd: 0.05}
  diverging: {controller: pd, plant: discrete, steps: 120, kp: 40.0, kd: 0.0}
"""

CONTINUOUS_CASE = """\
name: hand-continuous
title: dv/dt = -2 q - c tanh(v) + u with an unknown friction c, Euler model and ZOH plant
kind: continuous
states: [q, v]
input: u
parameters:
  c: {value: 0.8, unknown: true}
dynamics:
  q: v
  v: -2*q - c*tanh(v) + u
output: q
discretization:
  method: euler
  period: 0.05
tracking:
  poles: [0.5, 0.5]
lyapunov:
  Q: 1
reference:
  type: sines
  terms:
    - {amplitude: 0.3, period: 60}
estimator:
  type: rls
  P0: 5
  R: 1
  initial: {c: 0.2}
scenarios:
  adaptive-zoh: {controller: adaptive, plant: zoh, steps: 120}
  adaptive-discrete: {controller: adaptive, plant: discrete, steps: 120}
  nominal-zoh: {controller: nominal, plant: zoh, steps: 120, truth: {scale: 1.5}}
  pd-zoh: {controller: pd, plant: zoh, steps: 120, kp: 20.0, kd: 2.0}
  plant-case-zoh: {controller: adaptive, plant: zoh, steps: 120, plant_case: hand-plant.yaml}
  plant-case-discrete: {controller: adaptive, plant: discrete, steps: 120, plant_case: hand-plant.yaml}
"""

PLANT_CASE = """\
name: hand-plant
title: the continuous hand case with one more (unmodelled) state w, listed first
kind: continuous
states: [w, q, v]
input: u
parameters:
  c: {value: 0.8, unknown: true}
dynamics:
  w: -3*w + q
  q: v
  v: -2*q - c*tanh(v) + u + 0.5*w
output: q
discretization:
  method: euler
  period: 0.05
tracking:
  poles: [0.5, 0.5]
lyapunov:
  Q: 1
"""


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    """name -> (case, analysis, compiled, kernel), compiled once per case for the module."""
    from dtctl.analysis import analyze

    folder = tmp_path_factory.mktemp("cases")
    cache = {}

    def get(name):
        if name not in cache:
            path = folder / f"{name}.yaml"
            path.write_text(DISCRETE_CASE if name == "hand-discrete" else CONTINUOUS_CASE)
            (folder / "hand-plant.yaml").write_text(PLANT_CASE)
            case = load_case(path)
            result = analyze(case)
            compiled = compile_model(result)
            cache[name] = (case, result, compiled, compile_kernel(result, compiled))
        return cache[name]

    return get


def _batch(case, result, compiled, scenario, estimator=None):
    """Three runs of a scenario: the case's x0 and two perturbed ones (one pushed far away)."""
    spec = build_run(case, result, compiled, scenario, batch=3)
    spec = replace(spec, steps=min(spec.steps, STEPS))
    x0 = spec.x0.copy()
    x0[1] += 0.05
    x0[2] += 0.5
    spec = replace(spec, x0=x0)
    if estimator in ("projection", "direct-adaptive"):
        spec = replace(spec, estimator="projection", gain=1.0, offset=0.5)
    if estimator == "direct-adaptive":
        spec = replace(spec, controller="direct-adaptive")
    return spec


def _compare(mine, ref, rtol, label):
    """Every field of two BatchResults: flags exactly, numbers to rtol (absolute floor rtol x scale)."""
    np.testing.assert_array_equal(mine.stable, ref.stable, err_msg=f"{label}: stable")
    np.testing.assert_array_equal(mine.unstable_at, ref.unstable_at, err_msg=f"{label}: unstable_at")
    np.testing.assert_array_equal(mine.held_steps, ref.held_steps, err_msg=f"{label}: held_steps")
    for name in ("max_error", "steady_state_error", "max_input", "estimation_error"):
        a, b = getattr(mine, name), getattr(ref, name)
        if a is None or b is None:
            assert a is None and b is None, f"{label}: {name}"
            continue
        np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * 1e-3, equal_nan=True, err_msg=f"{label}: {name}")
    for name in ("x", "u", "theta", "y"):
        a, b = getattr(mine.trajectories, name), getattr(ref.trajectories, name)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{label}: {name} NaN pattern")
        scale = max(1.0, float(np.nanmax(np.abs(b), initial=0.0)))
        np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale, equal_nan=True, err_msg=f"{label}: trajectory {name}")


def _matrix():
    """(case, scenario, estimator override) of every combination the registries allow on the cases."""
    rows = []
    for scenario in ("adaptive", "held", "nominal", "pd", "diverging"):
        rows.append(("hand-discrete", scenario, None))
    rows.append(("hand-discrete", "adaptive", "projection"))
    rows.append(("hand-discrete", "held", "projection"))
    for scenario in ("adaptive-zoh", "adaptive-discrete", "nominal-zoh", "pd-zoh"):
        rows.append(("hand-continuous", scenario, None))
    rows.append(("hand-continuous", "adaptive-zoh", "projection"))
    rows.append(("hand-continuous", "plant-case-zoh", None))
    rows.append(("hand-continuous", "plant-case-discrete", None))
    rows.append(("hand-discrete", "adaptive", "direct-adaptive"))
    rows.append(("hand-continuous", "adaptive-zoh", "direct-adaptive"))
    return rows


@pytest.mark.parametrize(("name", "scenario", "estimator"), _matrix())
def test_numpy_and_numba_backends_agree(name, scenario, estimator, prepared):
    case, result, compiled, kernel = prepared(name)
    spec = _batch(case, result, compiled, scenario, estimator)
    assert "numba" in registry.engines_for(spec.controller, spec.plant, spec.estimator, spec.plant_model is not None)
    reference = reference_function(case, spec)
    mine, ref = run_batch_compiled(spec, kernel, reference), run_batch(spec, compiled, reference)
    rtol = 1e-9 if name == "hand-continuous" else 1e-12  # tanh: numpy SIMD against libm (docstring)
    _compare(mine, ref, rtol, f"{name}/{scenario}/{estimator or spec.estimator}")


def test_the_matrix_covers_guards_and_every_registered_part(prepared):
    # the combinations above really exercise the guards: a held input, a diverging run
    case, result, compiled, _kernel = prepared("hand-discrete")
    held = run_batch(_batch(case, result, compiled, "held"), compiled, reference_function(case, _batch(case, result, compiled, "held")))
    assert held.held_steps[0] >= 1 and held.stable.all()
    spec = _batch(case, result, compiled, "diverging")
    diverging = run_batch(spec, compiled, reference_function(case, spec))
    assert not diverging.stable.any() and (diverging.unstable_at > 0).all()
    seen = {(row[0], row[1]) for row in _matrix()}
    controllers = set()
    for name, scenario in seen:
        if name.startswith("hand"):
            spec_case = DISCRETE_CASE if name == "hand-discrete" else CONTINUOUS_CASE
            controllers.add(next(line for line in spec_case.splitlines() if line.strip().startswith(scenario + ":")).split("controller: ")[1].split(",")[0])
    controllers |= {row[2] for row in _matrix() if row[2] == "direct-adaptive"}
    assert controllers == set(registry.CONTROLLERS)


def test_registries_are_the_case_schema_choices():
    assert set(typing.get_args(ScenarioSpec.model_fields["controller"].annotation)) == set(registry.CONTROLLERS)
    plants = set(typing.get_args(ScenarioSpec.model_fields["plant"].annotation))
    assert plants == set(registry.PLANTS) - {"zoh-reference"}  # zoh-reference: an override of simulate(), not a case key
    assert set(typing.get_args(EstimatorSpec.model_fields["type"].annotation)) == set(registry.ESTIMATORS)
    assert registry.engines_for("adaptive", "zoh-reference", "rls", False) == {"numpy"}
    assert registry.engines_for("adaptive", "zoh", "rls", True) == {"numpy", "numba"}  # a plant_case


def test_rls_step_equals_the_normal_equations_solved_by_lapack():
    # An independent oracle: theta + P Psi S^-1 (Y - Psi' theta) with numpy.linalg.solve (LU with
    # pivoting); the step's L D L' solve differs only by rounding: S = Psi' P Psi + R is SPD with
    # condition number below 1e3 here, so 1e-12 relative is ~ cond x eps x a few.
    rng = np.random.default_rng(3)
    B, p, r = 5, 3, 2
    A = rng.normal(size=(B, p, p))
    P0 = A @ np.swapaxes(A, 1, 2) + np.eye(p)
    state = rls_init(rng.normal(size=(B, p)), np.eye(p), B)
    state = type(state)(state.theta, P0)
    psi_t = rng.normal(size=(B, r, p))
    Y = rng.normal(size=(B, r))
    R = np.array([[1.0, 0.2], [0.2, 0.5]])
    new = rls_update(state, psi_t, Y, R)
    P_psi = P0 @ np.swapaxes(psi_t, 1, 2)
    S = psi_t @ P_psi + R
    gain = np.linalg.solve(S, np.concatenate([(Y - np.einsum("brp,bp->br", psi_t, state.theta))[:, :, None], np.swapaxes(P_psi, 1, 2)], axis=2))
    theta = state.theta + np.einsum("bpr,br->bp", P_psi, gain[:, :, 0])
    P = P0 - P_psi @ gain[:, :, 1:]
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    np.testing.assert_allclose(new.theta, theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(new.P, P, rtol=1e-12, atol=1e-12)


def test_the_comparison_fails_when_a_backend_is_perturbed(prepared, monkeypatch):
    # Mutation: the numpy backend's select() returns its second branch scaled by 1 + 1e-10 (as a
    # slightly different arithmetic would): the linearizing input moves by 1e-10 relative and the
    # harness must see it.
    import dtctl.sim.engine as engine

    case, result, compiled, kernel = prepared("hand-discrete")
    spec = _batch(case, result, compiled, "adaptive")
    reference = reference_function(case, spec)
    good = run_batch_compiled(spec, kernel, reference)
    _compare(good, run_batch(spec, compiled, reference), 1e-12, "unperturbed")

    def perturbed(functions, dtype=np.float64):
        return numpy_backend(functions, dtype, overrides={"select": lambda c, a, b: np.where(c, a, b * (1.0 + 1e-10))})

    monkeypatch.setattr(engine, "numpy_backend", perturbed)
    bad = run_batch(spec, compiled, reference)
    with pytest.raises(AssertionError):
        _compare(good, bad, 1e-12, "perturbed")


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_decimated_recording_is_the_full_recording_sliced(engine, prepared):
    # record=N keeps the rows k = 0, N, 2N, ... of the full recording, bit for bit, and leaves
    # the (online) metrics unchanged; record=0 keeps none.
    case, result, compiled, kernel = prepared("hand-discrete")
    spec = _batch(case, result, compiled, "adaptive")
    reference = reference_function(case, spec)

    def run(s):
        return run_batch(s, compiled, reference) if engine == "numpy" else run_batch_compiled(s, kernel, reference)

    full, sliced, none = run(spec), run(replace(spec, record=7)), run(replace(spec, record=0))
    assert none.trajectories is None
    assert sliced.trajectories.x.shape[0] == STEPS // 7 + 1
    for name in ("x", "y", "y_m", "u", "theta"):
        np.testing.assert_array_equal(getattr(sliced.trajectories, name), getattr(full.trajectories, name)[::7], err_msg=name)
    for name in ("max_error", "steady_state_error", "max_input", "estimation_error", "held_steps", "unstable_at"):
        np.testing.assert_array_equal(getattr(sliced, name), getattr(full, name), err_msg=name)
        np.testing.assert_array_equal(getattr(none, name), getattr(full, name), err_msg=name)
