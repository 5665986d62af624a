"""The observer step functions (dtctl.observe.steps) against independent numpy formulas and
dtctl.sim.estimators, on the numpy float64/float32 bindings and the numba backend."""

from __future__ import annotations

import numpy as np
import pytest

from dtctl.observe.backends import count_operations
from dtctl.observe.steps import bound_steps, kalman_workspace, rls_workspace
from dtctl.sim.estimators import RLSState, rls_update, rls_weight

B = 4


def _spd(rng, size, batch):
    a = rng.normal(size=(batch, size, size))
    return a @ np.swapaxes(a, 1, 2) + np.eye(size)


def _last(a):
    return np.ascontiguousarray(np.moveaxis(a, 0, -1))


def _first(a):
    return np.moveaxis(a, -1, 0)


def test_cholesky_solve_matches_numpy():
    rng = np.random.default_rng(1)
    S = _spd(rng, 3, B)
    rhs = rng.normal(size=(B, 3, 2))
    out = np.zeros((3, 2, B))
    bound_steps().cholesky_solve(_last(S), _last(rhs), out, np.zeros((3, 3, B)), 3, 2)
    # condition numbers here are < 1e3: 1e-12 relative leaves room for rounding
    np.testing.assert_allclose(_first(out), np.linalg.solve(S, rhs), rtol=1e-12, atol=1e-12)


def _kalman_reference(x, P, H, nu, R):
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return x + K @ nu, (np.eye(len(x)) - K @ H) @ P


def test_kalman_update_matches_textbook_formula():
    # the Joseph form equals (I - K H) P for the optimal gain K: an independent formula
    rng = np.random.default_rng(2)
    n, r = 4, 2
    P = _spd(rng, n, B)
    R = _spd(rng, r, B) * 0.1
    H = rng.normal(size=(B, r, n))
    x = rng.normal(size=(B, n))
    nu = rng.normal(size=(B, r))
    x_out, P_out = np.zeros((n, B)), np.zeros((n, n, B))
    bound_steps().kalman_update(_last(x), _last(P), _last(H), _last(nu), _last(R), x_out, P_out, *kalman_workspace(n, r, B), n, r)
    for b in range(B):
        xr, Pr = _kalman_reference(x[b], P[b], H[b], nu[b], R[b])
        np.testing.assert_allclose(x_out[:, b], xr, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(P_out[:, :, b], 0.5 * (Pr + Pr.T), rtol=1e-9, atol=1e-11)


def test_rls_step_matches_the_engine_rls_and_forgetting_scales_P():
    rng = np.random.default_rng(3)
    p, r = 3, 2
    theta = rng.normal(size=(B, p))
    P = _spd(rng, p, B)
    psi = rng.normal(size=(B, r, p))
    Y = rng.normal(size=(B, r))
    R = np.eye(r)
    reference = rls_update(RLSState(theta, P), psi, Y, rls_weight(1.0, r))
    steps = bound_steps()
    active = np.ones(B, dtype=bool)
    for forgetting in (1.0, 0.9):
        theta_out, P_out = np.zeros((p, B)), np.zeros((p, p, B))
        steps.rls_step(_last(theta), _last(P), _last(psi), _last(Y), _last(np.tile(R, (B, 1, 1))), forgetting, _last(P), 0.0, active, theta_out, P_out, *rls_workspace(p, r, B), p, r)
        np.testing.assert_allclose(_first(theta_out), reference.theta, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(_first(P_out), reference.P / forgetting, rtol=1e-10, atol=1e-12)


def test_covariance_reset_and_inactive_runs():
    p, r = 1, 1
    theta = np.array([[0.5], [0.5]])
    P = np.array([[[1e-3]], [[1e-3]]])
    psi = np.array([[[10.0]], [[10.0]]])
    Y = np.array([[1.0], [1.0]])
    P0 = np.array([[[5.0]], [[5.0]]])
    active = np.array([True, False])
    theta_out, P_out = np.zeros((p, 2)), np.zeros((p, p, 2))
    steps = bound_steps(np.float64, 2)
    # P+ = P - P^2 psi^2 / (psi^2 P + 1) = 1e-3 / 1.1 < 1e-2: reset to P0 on the active run only
    steps.rls_step(_last(theta), _last(P), _last(psi), _last(Y), np.ones((1, 1, 2)), 1.0, _last(P0), 1e-2, active, theta_out, P_out, *rls_workspace(p, r, 2), p, r)
    assert P_out[0, 0, 0] == 5.0
    assert P_out[0, 0, 1] == 1e-3 and theta_out[0, 1] == 0.5
    # theta+ = 0.5 + 1e-3 * 10 * (1 - 5) / 1.1
    np.testing.assert_allclose(theta_out[0, 0], 0.5 + 1e-2 * (1.0 - 5.0) / 1.1, rtol=1e-14)


def test_float32_binding_computes_in_float32():
    rng = np.random.default_rng(4)
    n, r = 3, 1
    P = _spd(rng, n, B)
    H = rng.normal(size=(B, r, n))
    x = rng.normal(size=(B, n))
    nu = rng.normal(size=(B, r))
    R = np.ones((B, r, r))
    results = {}
    for dtype in (np.float64, np.float32):
        x_out, P_out = np.zeros((n, B), dtype), np.zeros((n, n, B), dtype)
        args = [_last(a).astype(dtype) for a in (x, P, H, nu, R)]
        bound_steps(dtype, B).kalman_update(*args, x_out, P_out, *kalman_workspace(n, r, B, dtype), n, r)
        results[dtype] = (x_out, P_out)
    assert results[np.float32][0].dtype == np.float32
    # a few dozen float32 operations on O(10) numbers: within 1e-4 relative of float64
    np.testing.assert_allclose(results[np.float32][0], results[np.float64][0], rtol=1e-4, atol=1e-4)
    assert not np.array_equal(results[np.float32][0].astype(float), results[np.float64][0])


def test_numba_backend_equals_numpy_batch():
    pytest.importorskip("numba")
    from dtctl.observe.backends import numba_steps

    rng = np.random.default_rng(5)
    n, r = 4, 2
    P = _spd(rng, n, B)
    R = _spd(rng, r, B) * 0.1
    H = rng.normal(size=(B, r, n))
    x = rng.normal(size=(B, n))
    nu = rng.normal(size=(B, r))
    x_out, P_out = np.zeros((n, B)), np.zeros((n, n, B))
    bound_steps().kalman_update(_last(x), _last(P), _last(H), _last(nu), _last(R), x_out, P_out, *kalman_workspace(n, r, B), n, r)
    compiled = numba_steps()
    for b in range(B):
        xb, Pb = np.zeros(n), np.zeros((n, n))
        compiled.kalman_update(x[b], P[b], H[b], nu[b], R[b], xb, Pb, *kalman_workspace(n, r, 0), n, r)
        # the same operations in the same order: equal up to FMA contraction by LLVM
        np.testing.assert_allclose(xb, x_out[:, b], rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(Pb, P_out[:, :, b], rtol=1e-12, atol=1e-14)


def test_operation_counts_match_closed_forms():
    # an n x m by m x l product: n l (2 m - 1) operations
    assert count_operations("matrix_product", (3, 4), (4, 2), (3, 2), structural=(3, 4, 2)) == 3 * 2 * 7
    # two first-order sections per signal: 3 operations each, plus 1 - pole once
    assert count_operations("lowpass_step", (6,), (6,), (6,), 0.9, structural=(6,)) == 6 * 6 + 1
