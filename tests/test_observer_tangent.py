"""The observer's prediction model written once (dtctl/sim/step/observers.py: map_tangent_step,
rk4_tangent_step over the model function model_tangent), checked against independent
computations: central finite differences of the one ``rk4_step`` (the plant's own RK4), the numba
binding, and the operation count by closed form.  (The map's exact Jacobians on a linear case, and
the EKF built on them against python-control, are tests/test_observe_kalman.py's.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

CASES = Path(__file__).resolve().parents[1] / "cases"


@pytest.fixture(scope="module")
def link():
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.observe.model import build_observer_model

    case = load_case(CASES / "flexlink-testbed.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    return analysis, compiled, build_observer_model(analysis, ["x1", "x3"], "zoh", substeps=5)


def test_rk4_tangent_matches_finite_differences_of_rk4_step(link):
    from dtctl import load_case
    from dtctl.sim.plants import zoh_step
    from dtctl.sim.scenario import build_run
    from dtctl.sim.step import numpy_backend

    analysis, compiled, model = link
    case = load_case(CASES / "flexlink-testbed.yaml")
    spec = build_run(case, analysis, compiled, "fig6.9-joint", batch=3)
    rng = np.random.default_rng(5)
    x = rng.normal(scale=0.2, size=(3, 4))
    x[:, 1] += 1.0  # |x2| well away from 0: the friction's tanh(50 x2) is smooth there (finite differences hold)
    u = np.array([0.3, -1.0, 2.0])
    theta = np.array([[0.55], [0.1], [1.5]])
    values = compiled.values_with(spec.controller_values, theta)
    T = np.full(3, 1 / 200)
    x_next, phi, gamma = model.predict(x, u, values, T)
    plant = numpy_backend(compiled.functions)
    # the prediction is the plant's own RK4 (the same stages, the same order): bit for bit
    np.testing.assert_array_equal(x_next, zoh_step(plant, x, u, values, T, 5))
    # the Jacobians against central differences of that RK4: step 1e-6, error O(h^2 |f'''|) + 1e-16/1e-6
    # ~ 1e-10 relative to |phi| ~ 1 (Phi is near I at T = 5 ms); bound 1e-7
    step = 1e-6
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = step
        column = (zoh_step(plant, x + dx, u, values, T, 5) - zoh_step(plant, x - dx, u, values, T, 5)) / (2 * step)
        np.testing.assert_allclose(phi[:, :, j], column, rtol=0, atol=1e-7)
    unknown = compiled.unknown_index[0]
    up, down = values.copy(), values.copy()
    up[:, unknown] += step
    down[:, unknown] -= step
    column = (zoh_step(plant, x, u, up, T, 5) - zoh_step(plant, x, u, down, T, 5)) / (2 * step)
    np.testing.assert_allclose(gamma[:, :, 0], column, rtol=0, atol=1e-7 * max(1.0, np.abs(column).max()))
    assert np.abs(gamma).max() > 1e-6  # M_L does move the prediction (the check is not of zeros)


def test_rk4_tangent_binds_to_numba_and_agrees(link):
    numba = pytest.importorskip("numba")
    from dtctl.sim.step import numba_backend

    analysis, compiled, model = link
    options = {"error_model": "numpy"}
    step = numba_backend({"tangent": numba.njit(**options)(model.scalar_tangent().function)}, options)
    n, p = 4, 1
    x = np.array([0.1, 1.2, -0.05, 0.3])
    values = np.array([float(v) for v in np.linspace(0.2, 2.0, len(compiled.value_symbols))])
    out = [np.empty(s) for s in ((n,), (n, n), (n, p), (n,), (n,), (n,), (n, n), (n, n), (n, n), (n, p), (n, p), (n, p), (n + n * n + n * p,))]
    step.rk4_tangent_step(x, 0.4, values, 0.005 / 5, 5, n, p, *out)
    x_next, phi, gamma = model.predict(x[None], np.array([0.4]), values[None], np.array([0.005]))
    # the same operations in the same order; numba's tanh may differ from numpy's by an ulp
    # (about 1e-16 relative), the products then by a few ulp: 1e-13 relative
    np.testing.assert_allclose(out[0], x_next[0], rtol=1e-13, atol=0)
    np.testing.assert_allclose(out[1], phi[0], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(out[2], gamma[0], rtol=1e-12, atol=1e-17)


def test_prediction_operation_counts_match_closed_forms(link):
    from dtctl.observe.ops import count_operations, model_operations

    _analysis, _compiled, model = link
    n, p, s = 4, 1, 5
    counts = model_operations(model)
    e = counts["evaluation"]
    width = n + n * n + n * p
    # per substep: 4 stages of (the model function e, A Phi n^2 (2n - 1), A Gamma + B n p 2n), the
    # stage arguments of stages 2-4 (xn + (c h) k: 3 per entry), their weighted sums (2 per entry) and
    # the final xn + (h / 6) sum (3 per entry)
    stage = e + n * n * (2 * n - 1) + n * p * 2 * n
    assert counts["total"] == s * (4 * stage + 3 * 3 * width + 3 * 2 * width + 3 * width)
    # a map: the model function once, nothing else
    assert count_operations("map_tangent_step", (n,), 0.5, (1,), n, p, (n,), (n, n), (n, p), (width,), model_costs={"model_tangent": 17}) == 17
