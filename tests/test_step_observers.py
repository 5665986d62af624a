"""The observer steps of the one definition (dtctl/sim/step/observers.py) and the RLS options
(dtctl/sim/step/estimators.py: rls_options) against independent numpy formulas, on the numpy
float64/float32 bindings and bound to numba (numba.njit on the same function objects)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dtctl.sim.estimators import RLSState, rls_update, rls_weight
from dtctl.sim.step import numpy_backend

B = 4
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _spd(rng, size, batch):
    a = rng.normal(size=(batch, size, size))
    return a @ np.swapaxes(a, 1, 2) + np.eye(size)


def _last(a):
    return np.ascontiguousarray(np.moveaxis(a, 0, -1))


def _first(a):
    return np.moveaxis(a, -1, 0)


def _kalman_workspace(n, r, tail=(B,), dtype=np.float64):
    return tuple(np.zeros(shape + tail, dtype) for shape in ((r, n), (r, r), (r, n), (n, n), (n, n), (n, r)))


def _kalman_reference(x, P, H, nu, R):
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return x + K @ nu, (np.eye(len(x)) - K @ H) @ P


def test_kalman_update_matches_textbook_formula():
    # the Joseph form equals (I - K H) P for the optimal gain K: an independent formula;
    # condition numbers of S here are < 1e3, so 1e-10 relative leaves room for rounding
    rng = np.random.default_rng(2)
    n, r = 4, 2
    P, R = _spd(rng, n, B), _spd(rng, r, B) * 0.1
    H, x, nu = rng.normal(size=(B, r, n)), rng.normal(size=(B, n)), rng.normal(size=(B, r))
    x_out, P_out = np.zeros((n, B)), np.zeros((n, n, B))
    numpy_backend(None).kalman_update(_last(x), _last(P), _last(H), _last(nu), _last(R), x_out, P_out, *_kalman_workspace(n, r), n, r)
    for b in range(B):
        xr, Pr = _kalman_reference(x[b], P[b], H[b], nu[b], R[b])
        np.testing.assert_allclose(x_out[:, b], xr, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(P_out[:, :, b], 0.5 * (Pr + Pr.T), rtol=1e-9, atol=1e-11)


def test_covariance_predict_and_luenberger_update():
    rng = np.random.default_rng(3)
    n, r = 3, 2
    J, P, Q = rng.normal(size=(B, n, n)), _spd(rng, n, B), _spd(rng, n, B)
    out = np.zeros((n, n, B))
    ops = numpy_backend(None)
    ops.covariance_predict(_last(J), _last(P), _last(Q), out, np.zeros((n, n, B)), n)
    np.testing.assert_allclose(_first(out), J @ P @ np.swapaxes(J, 1, 2) + Q, rtol=1e-12, atol=1e-12)
    K, x, y = rng.normal(size=(B, n, r)), rng.normal(size=(B, n)), rng.normal(size=(B, r))
    measured = np.array([2, 0])
    nu, x_out = np.zeros((r, B)), np.zeros((n, B))
    ops.measured_innovation(_last(y), _last(x), measured, nu, r)
    np.testing.assert_array_equal(_first(nu), y - x[:, measured])
    ops.luenberger_update(_last(x), _last(K), nu, x_out, n, r)
    np.testing.assert_allclose(_first(x_out), x + np.einsum("bij,bj->bi", K, y - x[:, measured]), rtol=1e-13, atol=1e-14)


def test_rls_options_forgetting_scales_the_one_rls_update():
    # rls_update then rls_options(lambda): theta as plain RLS, P as plain RLS's divided by lambda
    rng = np.random.default_rng(3)
    p, r = 3, 2
    theta, P = rng.normal(size=(B, p)), _spd(rng, p, B)
    psi, Y = rng.normal(size=(B, r, p)), rng.normal(size=(B, r))
    reference = rls_update(RLSState(theta, P), psi, Y, rls_weight(1.0, r))
    ops = numpy_backend(None)
    active = np.ones(B, dtype=bool)
    for forgetting in (1.0, 0.9):
        th, Pc = _last(theta).copy(), _last(P).copy()
        work = np.zeros((p, r, B)), np.zeros((r, r, B)), np.zeros((r, 1 + p, B))
        ops.rls_update(th, Pc, _last(psi.reshape(B, r * p)), _last(Y), np.eye(r), p, r, *work, active)
        ops.rls_options(Pc, _last(P), forgetting, 0.0, p, active)
        np.testing.assert_allclose(_first(th), reference.theta, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(_first(Pc), reference.P / forgetting, rtol=1e-10, atol=1e-12)


def test_covariance_reset_and_inactive_runs():
    p, r = 1, 1
    theta = np.array([[0.5, 0.5]])
    P = np.full((1, 1, 2), 1e-3)
    psi, Y = np.full((1, 2), 10.0), np.ones((1, 2))
    P0 = np.full((1, 1, 2), 5.0)
    active = np.array([True, False])
    ops = numpy_backend(None)
    ops.rls_update(theta, P, psi, Y, np.ones((1, 1)), p, r, np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 2, 2)), active)
    # P+ = P - P^2 psi^2 / (psi^2 P + 1) = 1e-3 / 1.1 < 1e-2: reset to P0 on the active run only
    ops.rls_options(P, P0, 1.0, 1e-2, p, active)
    assert P[0, 0, 0] == 5.0
    assert P[0, 0, 1] == 1e-3 and theta[0, 1] == 0.5
    # theta+ = 0.5 + 1e-3 * 10 * (1 - 5) / 1.1
    np.testing.assert_allclose(theta[0, 0], 0.5 + 1e-2 * (1.0 - 5.0) / 1.1, rtol=1e-14)


def test_regressor_lowpass_is_two_unit_gain_sections():
    # a constant input w through z <- a z + (1 - a) w twice from rest: second = w (1 - a^k (1 + k (1 - a)))
    r, rp, a, steps = 1, 2, 0.8, 7
    first, second = np.zeros((r + rp, 1)), np.zeros((r + rp, 1))
    for k in range(1, steps + 1):
        Y, psi = np.array([[2.0]]), np.array([[1.0], [-3.0]])
        numpy_backend(None).regressor_lowpass(Y, psi, first, second, a, r, rp)
    expected = 1.0 - a ** steps * (1.0 + steps * (1.0 - a))
    np.testing.assert_allclose(Y[0, 0], 2.0 * expected, rtol=1e-13)
    np.testing.assert_allclose(psi[:, 0], np.array([1.0, -3.0]) * expected, rtol=1e-13)


def test_float32_binding_computes_in_float32():
    rng = np.random.default_rng(4)
    n, r = 3, 1
    P, H = _spd(rng, n, B), rng.normal(size=(B, r, n))
    x, nu, R = rng.normal(size=(B, n)), rng.normal(size=(B, r)), np.ones((B, r, r))
    results = {}
    for dtype in (np.float64, np.float32):
        x_out, P_out = np.zeros((n, B), dtype), np.zeros((n, n, B), dtype)
        args = [_last(a).astype(dtype) for a in (x, P, H, nu, R)]
        numpy_backend(None, dtype).kalman_update(*args, x_out, P_out, *_kalman_workspace(n, r, dtype=dtype), n, r)
        results[dtype] = x_out
    assert results[np.float32].dtype == np.float32
    # a few dozen float32 operations on O(10) numbers: within 1e-4 relative of float64
    np.testing.assert_allclose(results[np.float32], results[np.float64], rtol=1e-4, atol=1e-4)
    assert not np.array_equal(results[np.float32].astype(float), results[np.float64])


def test_kalman_update_binds_to_numba():
    # the same function objects, numba.njit-compiled per run (dtctl.sim.step.numba_backend)
    pytest.importorskip("numba")
    from dtctl.sim.step import numba_backend

    rng = np.random.default_rng(5)
    n, r = 4, 2
    P, R = _spd(rng, n, B), _spd(rng, r, B) * 0.1
    H, x, nu = rng.normal(size=(B, r, n)), rng.normal(size=(B, n)), rng.normal(size=(B, r))
    x_out, P_out = np.zeros((n, B)), np.zeros((n, n, B))
    numpy_backend(None).kalman_update(_last(x), _last(P), _last(H), _last(nu), _last(R), x_out, P_out, *_kalman_workspace(n, r), n, r)
    compiled = numba_backend({}, {"cache": False})
    for b in range(B):
        xb, Pb = np.zeros(n), np.zeros((n, n))
        compiled.kalman_update(x[b], P[b], H[b], nu[b], R[b], xb, Pb, *_kalman_workspace(n, r, tail=()), n, r)
        # the same operations in the same order: equal up to FMA contraction by LLVM
        np.testing.assert_allclose(xb, x_out[:, b], rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(Pb, P_out[:, :, b], rtol=1e-12, atol=1e-14)
    P1 = P[0].copy()
    compiled.rls_options(P1, np.eye(n), 0.5, 0.0, n, True)
    np.testing.assert_allclose(P1, 2.0 * P[0], rtol=1e-15)


def test_operation_counts_match_closed_forms():
    from dtctl.observe.ops import count_operations, rls_operations

    # an n x m by m x l product: n l (2 m - 1) operations
    assert count_operations("matrix_product", (3, 4), (4, 2), (3, 2), structural=(3, 4, 2)) == 3 * 2 * 7
    # two first-order sections per signal: 4 operations each (a z, (1 - a) w, their sum, twice: 6), plus 1 - pole once
    assert count_operations("regressor_lowpass", (1,), (2,), (3,), (3,), 0.9, structural=(1, 2)) == 3 * 6 + 1
    # p = r = 1 RLS, counted by hand: P psi (mul + add to F(0): 2), S (2 + 1), the innovation
    # (2 + 1), the L D L' solve (r = 1: one division per column, 2), theta (2 + 1 + select),
    # P (2 + 1 + select), symmetrize (2 + 2 selects): 22
    assert count_operations("rls_update", (1,), (1, 1), (1,), (1,), (1, 1), 1, 1, (1, 1), (1, 1), (1, 2), True) == 22
    # the options' step: trace (1), / lambda (1), the test (1 + both), the scaling (1) and 2 selects
    assert count_operations("rls_options", (1, 1), (1, 1), 1.0, 0.0, 1, True) == 7
    assert rls_operations(1, 1, False) == 29 and rls_operations(1, 1, False, options=False) == 22


def test_observer_registry_equals_the_case_schema_choices():
    import typing

    from dtctl.case.observer_schema import EstimationSpec, ObserverSpec
    from dtctl.observe.spec import ESTIMATOR_TYPES, OBSERVER_TYPES
    from dtctl.sim import registry

    assert set(typing.get_args(ObserverSpec.model_fields["type"].annotation)) == set(registry.OBSERVERS) == set(OBSERVER_TYPES)
    kinds = {a for arg in typing.get_args(EstimationSpec.model_fields["type"].annotation) for a in typing.get_args(arg)}
    assert kinds == set(registry.ESTIMATION_OPTIONS) == set(ESTIMATOR_TYPES)
    # every observer and estimation option runs on the numpy engine and the numba kernels (issue 15;
    # tests/test_observer_kernel.py), not in the generated C (refused there)
    assert all(part.engines == {"numpy", "numba"} for part in (*registry.OBSERVERS.values(), *registry.ESTIMATION_OPTIONS.values()))


def test_case_errors_name_the_observer_key(tmp_path):
    from dtctl import analyze, load_case
    from dtctl.errors import CaseError
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.scenario import build_run

    base = (ROOT / "cases" / "ch2-full.yaml").read_text()
    case_text = base
    assert case_text.count("\nscenarios:") == 1
    bad = {
        "observer: {type: ekf, measured: [x9]}": "observer.measured",
        "observer: {type: ekf, Q: [1.0, 2.0, 3.0, 4.0, 5.0]}": "observer.Q",
        "observer: {type: ekf, model: zoh}": "observer.model",
    }
    for block, where in bad.items():
        path = tmp_path / "bad.yaml"
        path.write_text(case_text.replace("\nscenarios:", f"\n{block}\nscenarios:", 1))
        case = load_case(str(path))
        analysis = analyze(case)
        name = next(iter(case.spec.scenarios))
        with pytest.raises(CaseError) as caught:
            build_run(case, analysis, compile_model(analysis), name)
        assert caught.value.issues[0].path == where, block
    path = tmp_path / "nominal-joint.yaml"
    nominal = next(n for n, sc in load_case(str(ROOT / "cases" / "ch2-full.yaml")).spec.scenarios.items() if sc.controller == "nominal")
    path.write_text(case_text.replace("\nscenarios:", "\nobserver: {type: joint-ekf}\nscenarios:", 1))
    case = load_case(str(path))
    analysis = analyze(case)
    with pytest.raises(CaseError, match="feed an adaptive law"):
        build_run(case, analysis, compile_model(analysis), nominal)
    path = tmp_path / "joint.yaml"
    path.write_text(case_text.replace("\nscenarios:", "\nobserver: {type: joint-ekf, estimation: {type: rls}}\nscenarios:", 1))
    with pytest.raises(CaseError, match="estimates the parameters itself"):
        load_case(str(path))


def test_observer_steps_transpile_to_c_and_agree():
    # the C backend (dtctl.codegen) takes the same functions: transpiled, compiled, and equal bit for
    # bit to the same functions on Python floats (the same operations in the same order)
    import ctypes
    import shutil

    if not shutil.which("cc"):
        pytest.skip("no C compiler")
    from dtctl.codegen.build import compile_shared
    from dtctl.codegen.generate import _PRELUDE, _math_block
    from dtctl.codegen.transpile import Scope, transpile_function
    from dtctl.sim.step import STEP_FUNCTIONS, estimators, observers
    from dtctl.sim.step.lang import bind, numba_namespace

    n, r = 4, 2
    scope = Scope(constants={"N": ("long", n), "R": ("long", r)}, dtype=np.float64)
    real = lambda shape: f"real[{shape}]"  # noqa: E731
    signatures = [
        (estimators.spd_solve, {"S": real("R,R"), "M": real("R,N"), "r": "long", "c": "long"}),
        (observers.matrix_product, {"a": real("N,N"), "b": real("N,N"), "out": real("N,N"), "n": "long", "m": "long", "l": "long"}),
        (observers.symmetrize, {"P": real("N,N"), "n": "long"}),
        (observers.covariance_predict, {"J": real("N,N"), "P": real("N,N"), "Q": real("N,N"), "out": real("N,N"), "JP": real("N,N"), "n": "long"}),
        (observers.kalman_update, {"x": real("N"), "P": real("N,N"), "H": real("R,N"), "innovation": real("R"), "R": real("R,R"), "x_out": real("N"),
                                   "P_out": real("N,N"), "HP": real("R,N"), "S": real("R,R"), "Kt": real("R,N"), "IKH": real("N,N"), "A": real("N,N"),
                                   "KR": real("N,R"), "n": "long", "r": "long"}),
        (estimators.rls_options, {"P": real("N,N"), "P0": real("N,N"), "forgetting": "real", "reset_trace": "real", "p": "long", "active": "long"}),
    ]
    sources = [transpile_function(f, scope, signature=sig).source for f, sig in signatures]
    wrappers = ("void kalman(const dt_real *x, const dt_real *P, const dt_real *H, const dt_real *nu, const dt_real *R, dt_real *xo, dt_real *Po,"
                " dt_real *w1, dt_real *w2, dt_real *w3, dt_real *w4, dt_real *w5, dt_real *w6) {"
                f" dt_kalman_update(x, P, H, nu, R, xo, Po, w1, w2, w3, w4, w5, w6, {n}L, {r}L); }}\n"
                f"void predict(const dt_real *J, const dt_real *P, const dt_real *Q, dt_real *out, dt_real *JP) {{ dt_covariance_predict(J, P, Q, out, JP, {n}L); }}\n"
                f"void options(dt_real *P, const dt_real *P0) {{ dt_rls_options(P, P0, 0.9, 30.0, {n}L, 1L); }}\n")
    header = _PRELUDE
    lib = ctypes.CDLL(str(compile_shared("#include \"observers.h\"\n" + _math_block("float64") + "\n".join(sources) + "\n" + wrappers, header, "observers")))
    space = {k: v for k, v in numba_namespace().items() if k not in ("select", "both", "either", "negate")}
    space.update(select=lambda c, a, b: a if c else b, both=lambda a, b: a and b, either=lambda a, b: a or b, negate=lambda a: not a)
    python = bind(STEP_FUNCTIONS, space)
    ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    rng = np.random.default_rng(6)
    P, R = _spd(rng, n, 1)[0], _spd(rng, r, 1)[0] * 0.1
    H, x, nu, J = rng.normal(size=(r, n)), rng.normal(size=n), rng.normal(size=r), rng.normal(size=(n, n))
    outs = {}
    for name in ("python", "c"):
        xo, Po = np.zeros(n), np.zeros((n, n))
        work = [np.zeros(shape) for shape in ((r, n), (r, r), (r, n), (n, n), (n, n), (n, r))]
        Pp, JP = np.zeros((n, n)), np.zeros((n, n))
        Popt = P.copy()
        if name == "python":
            python.kalman_update(x, P, H, nu, R, xo, Po, *work, n, r)
            python.covariance_predict(J, Po, P, Pp, JP, n)
            python.rls_options(Popt, np.eye(n), 0.9, 30.0, n, True)
        else:
            lib.kalman(ptr(x), ptr(P), ptr(H), ptr(nu), ptr(R), ptr(xo), ptr(Po), *(ptr(w) for w in work))
            lib.predict(ptr(J), ptr(Po), ptr(P), ptr(Pp), ptr(JP))
            lib.options(ptr(Popt), ptr(np.eye(n)))
        outs[name] = (xo, Po, Pp, Popt)
    for a, b in zip(outs["python"], outs["c"]):
        np.testing.assert_array_equal(b, a)
    np.testing.assert_allclose(outs["python"][0], _kalman_reference(x, P, H, nu, R)[0], rtol=1e-10)


@pytest.mark.parametrize("estimation", ["{forgetting: 0.95}", "{type: filtered-rls, bandwidth: 0.3, reset: 250.0}"])
def test_engine_estimation_options_match_a_direct_recursion(tmp_path, estimation):
    # ch2-full's adaptive run with the estimation options of an observer: filter block (no observer):
    # the engine's theta-hat trajectory against RLS written out here with numpy.linalg on the run's
    # recorded states and inputs (the regressor from the compiled model): forgetting P / lambda,
    # the two low-pass sections on Y and Psi', covariance resetting to P0 below the trace
    from dataclasses import replace

    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    text = (ROOT / "cases" / "ch2-full.yaml").read_text()
    path = tmp_path / "options.yaml"
    path.write_text(text.replace("\nscenarios:", f"\nobserver: {{type: filter, estimation: {estimation}}}\nscenarios:", 1))
    case = load_case(str(path))
    analysis = analyze(case)
    compiled = compile_model(analysis)
    spec = replace(build_run(case, analysis, compiled, "adaptive"), steps=60)
    setup = spec.observer
    tr = run_batch(spec, compiled, reference_function(case, spec)).trajectories
    x, u = tr.x[:, 0], tr.u[:, 0]
    p = len(compiled.unknown_index)
    theta, P, P0 = spec.theta0[0].copy(), spec.P0.copy(), spec.P0.copy()
    lam, reset = setup.estimation.forgetting, setup.estimation.reset_trace
    filtered = setup.estimation.type == "filtered-rls"
    a = math.exp(-setup.estimation.bandwidth * float(spec.period[0]))
    first = second = None
    resets = 0
    for k in range(1, spec.steps + 1):
        Y, Psi = compiled.regressor(x[k - 1][None], u[k - 1 : k], x[k][None], spec.controller_values[:1])
        Y, Psi = Y[0], Psi[0]
        if filtered:
            w = np.concatenate([Y, Psi.ravel()])
            first = (1 - a) * w if first is None else a * first + (1 - a) * w
            second = (1 - a) * first if second is None else a * second + (1 - a) * first
            Y, Psi = second[: len(Y)], second[len(Y):].reshape(Psi.shape)
        S = Psi @ P @ Psi.T + spec.R
        gain = P @ Psi.T @ np.linalg.inv(S)
        theta = theta + gain @ (Y - Psi @ theta)
        P = (P - gain @ Psi @ P) / lam
        P = 0.5 * (P + P.T)
        if np.trace(P) < reset:
            P, resets = P0.copy(), resets + 1
        # the engine's theta at k is the estimate after the update on the transition k-1 -> k;
        # 60 steps of a well-conditioned recursion (S >= 1): rounding only
        np.testing.assert_allclose(tr.theta[k, 0], theta, rtol=1e-9, atol=1e-12)
    assert p == 3 and (resets > 0) == (reset > 0)  # the resetting was exercised
