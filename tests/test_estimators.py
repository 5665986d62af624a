"""Tests of dtctl.sim.estimators (multi-output RLS, eqs 2.8-2.12; projection, eqs 5.14/5.24)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dtctl.sim.estimators import (
    RLSState,
    projection_update,
    rls_init,
    rls_lyapunov,
    rls_update,
)


def random_spd(rng: np.random.Generator, n: int, low: float, high: float) -> np.ndarray:
    """Random SPD matrix with eigenvalues in [low, high]."""
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (q * rng.uniform(low, high, n)) @ q.T


def run_rls(theta0, P0, R, psis, Ys):
    """Feed the data one step at a time; psis (N, B, r, p), Ys (N, B, r)."""
    state = rls_init(theta0, P0, batch=psis.shape[1])
    for psi_t, Y in zip(psis, Ys):
        state = rls_update(state, psi_t, Y, R)
    return state


def batch_least_squares(theta0, P0, R, psis, Ys):
    """argmin J_N of section 2.3.1 for one run, psis (N, r, p), Ys (N, r).

    theta_N from numpy.linalg.lstsq on the whitened stacked system
        [ W0 ; Wr Psi_k' ] theta ~ [ W0 theta0 ; Wr Y_k ]
    with W0' W0 = P0^{-1}, Wr' Wr = R^{-1} (Cholesky factors), and P_N as the
    inverse of the information matrix P0^{-1} + sum Psi R^{-1} Psi'.
    """
    p = theta0.size
    W0 = np.linalg.cholesky(np.linalg.inv(P0)).T
    Wr = np.linalg.cholesky(np.linalg.inv(R)).T
    A = np.vstack([W0] + [Wr @ psi_t for psi_t in psis])
    b = np.concatenate([W0 @ theta0] + [Wr @ Y for Y in Ys])
    theta, *_ = np.linalg.lstsq(A, b, rcond=None)
    information = np.linalg.inv(P0) + sum(psi_t.T @ np.linalg.inv(R) @ psi_t for psi_t in psis)
    assert information.shape == (p, p)
    return theta, np.linalg.inv(information), np.linalg.cond(information)


def rel_err(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# ---------------------------------------------------------------- RLS vs batch least squares


@pytest.mark.parametrize("r", [1, 3])
@pytest.mark.parametrize("p", [2, 3, 4])
def test_rls_equals_regularized_batch_least_squares(r, p):
    rng = np.random.default_rng(100 * r + p)
    N = 40
    theta_true = rng.standard_normal(p)
    theta0 = rng.standard_normal(p)
    P0 = random_spd(rng, p, 0.5, 10.0)
    R = random_spd(rng, r, 0.5, 2.0) if r > 1 else 0.7
    psis = rng.standard_normal((N, r, p))
    Ys = psis @ theta_true + 0.3 * rng.standard_normal((N, r))  # noisy observations

    state = run_rls(theta0, P0, R, psis[:, None], Ys[:, None])
    R_matrix = R if r > 1 else R * np.eye(1)
    theta_ls, P_ls, cond = batch_least_squares(theta0, P0, R_matrix, psis, Ys)
    # Tolerance: with a well-conditioned problem (cond of the information matrix
    # checked below 1e4) the forward error of both float64 computations is about
    # N * cond * eps ~ 40 * 1e4 * 2.2e-16 ~ 1e-10, well below 1e-8.
    assert cond < 1e4
    assert rel_err(state.theta[0], theta_ls) < 1e-8
    assert rel_err(state.P[0], P_ls) < 1e-8
    # Not vacuous: the answer differs from the prior and from plain least squares without it.
    assert rel_err(theta0, theta_ls) > 1e-2
    assert np.all(np.linalg.eigvalsh(state.P[0]) > 0)
    np.testing.assert_array_equal(state.P[0], state.P[0].T)


def test_scalar_and_matrix_weights_agree():
    rng = np.random.default_rng(7)
    psis = rng.standard_normal((10, 1, 2, 3))
    Ys = rng.standard_normal((10, 1, 2))
    a = run_rls(np.zeros(3), 5.0, 0.4, psis, Ys)
    b = run_rls(np.zeros(3), 5.0 * np.eye(3), 0.4 * np.eye(2), psis, Ys)
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-14, atol=1e-15)


def test_single_update_by_hand():
    # p = 1, r = 1: theta+ = theta + P psi (y - psi theta) / (psi^2 P + R), P+ = P R / (psi^2 P + R).
    state = rls_init(np.array([1.0]), 4.0, batch=1)
    new = rls_update(state, np.array([[[2.0]]]), np.array([[3.0]]), 1.0)
    assert new.theta[0, 0] == pytest.approx(1.0 + 4 * 2 * (3 - 2) / (16 + 1), rel=1e-15)
    assert new.P[0, 0, 0] == pytest.approx(4.0 / 17.0, rel=1e-15)


@settings(max_examples=50, deadline=None)
@given(
    p=st.integers(1, 4),
    r=st.integers(1, 3),
    N=st.integers(1, 8),
    data=st.data(),
)
def test_property_rls_equals_batch_least_squares(p, r, N, data):
    value = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)
    positive = st.floats(0.1, 10.0, allow_nan=False, allow_infinity=False)
    psis = np.array(data.draw(st.lists(value, min_size=N * r * p, max_size=N * r * p))).reshape(N, r, p)
    Ys = np.array(data.draw(st.lists(value, min_size=N * r, max_size=N * r))).reshape(N, r)
    theta0 = np.array(data.draw(st.lists(value, min_size=p, max_size=p)))
    P0 = np.diag(data.draw(st.lists(positive, min_size=p, max_size=p)))
    R = np.diag(data.draw(st.lists(positive, min_size=r, max_size=r)))

    state = run_rls(theta0, P0, R, psis[:, None], Ys[:, None])
    theta_ls, P_ls, cond = batch_least_squares(theta0, P0, R, psis, Ys)
    # Entries in [-3, 3] and weights in [0.1, 10] bound the information matrix's
    # eigenvalues in [0.1, 10 + N r p 9 / 0.1] (cond <= ~9e4); the error of both
    # computations is then ~ N cond eps <~ 2e-10 relative to the scale of the
    # problem (norms of the solution, the prior and the data).
    assert cond < 1e5
    scale = 1.0 + np.linalg.norm(theta_ls) + np.linalg.norm(theta0) + np.linalg.norm(Ys)
    assert np.linalg.norm(state.theta[0] - theta_ls) <= 1e-8 * scale
    assert np.linalg.norm(state.P[0] - P_ls) <= 1e-8 * np.linalg.norm(P0)


# ---------------------------------------------------------------- Lyapunov decrease (eq 2.12)


@pytest.mark.parametrize("r", [1, 3])
def test_lyapunov_non_increasing_and_matches_eq_2_12(r):
    rng = np.random.default_rng(11 + r)
    p, N = 4, 60
    theta_true = rng.standard_normal(p)
    R = random_spd(rng, r, 0.5, 2.0)
    state = rls_init(theta_true + rng.standard_normal(p), random_spd(rng, p, 1.0, 20.0), batch=1)
    V = rls_lyapunov(state, theta_true)[0]
    for _ in range(N):
        psi_t = rng.standard_normal((1, r, p))
        tilde = state.theta[0] - theta_true
        # eq 2.12: Delta V = -tilde' Psi [Psi' P Psi + R]^{-1} Psi' tilde, computed independently.
        e = psi_t[0] @ tilde
        expected_drop = e @ np.linalg.solve(psi_t[0] @ state.P[0] @ psi_t[0].T + R, e)
        state = rls_update(state, psi_t, psi_t @ theta_true, R)  # noise-free Y = Psi' theta
        V_new = rls_lyapunov(state, theta_true)[0]
        assert V_new <= V * (1 + 1e-9)
        assert V_new < V  # strict: Psi' tilde != 0 for random Psi
        assert (V - V_new) == pytest.approx(expected_drop, rel=1e-6, abs=1e-9 * V)
        V = V_new
    assert V < 1e-3 * rls_lyapunov(rls_init(theta_true + 1, 1.0, 1), theta_true)[0]


def test_lyapunov_unchanged_when_regressor_orthogonal_to_error():
    # Psi' tilde = 0: eq 2.10 gives tilde_new = tilde, and eq 2.12 gives Delta V = 0.
    rng = np.random.default_rng(5)
    p = 3
    theta_true = rng.standard_normal(p)
    state = rls_init(theta_true + np.array([1.0, 0.0, 0.0]), 2.0, batch=1)
    psi_t = np.array([[[0.0, 1.0, -2.0]]])  # orthogonal to tilde = e1
    V = rls_lyapunov(state, theta_true)[0]
    new = rls_update(state, psi_t, psi_t @ theta_true, 1.0)
    assert rls_lyapunov(new, theta_true)[0] == pytest.approx(V, rel=1e-12)
    np.testing.assert_allclose(new.theta, state.theta, rtol=0, atol=1e-15)
    assert not np.allclose(new.P, state.P)  # P still shrinks along psi


def test_lyapunov_value_against_inverse():
    rng = np.random.default_rng(3)
    theta = rng.standard_normal((4, 3))
    P = np.stack([random_spd(rng, 3, 0.5, 5.0) for _ in range(4)])
    truth = rng.standard_normal(3)
    V = rls_lyapunov(RLSState(theta, P), truth)
    expected = [(t - truth) @ np.linalg.inv(Pb) @ (t - truth) for t, Pb in zip(theta, P)]
    np.testing.assert_allclose(V, expected, rtol=1e-12)


# ---------------------------------------------------------------- batch behaviour


def test_rls_batch_equals_single_runs():
    rng = np.random.default_rng(21)
    B, r, p, N = 5, 2, 3, 25
    theta0 = rng.standard_normal((B, p))
    P0 = random_spd(rng, p, 1.0, 10.0)
    R = random_spd(rng, r, 0.5, 2.0)
    psis = rng.standard_normal((N, B, r, p))
    Ys = rng.standard_normal((N, B, r))
    batched = run_rls(theta0, P0, R, psis, Ys)
    for b in range(B):
        single = run_rls(theta0[b], P0, R, psis[:, b : b + 1], Ys[:, b : b + 1])
        np.testing.assert_allclose(batched.theta[b], single.theta[0], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(batched.P[b], single.P[0], rtol=1e-14, atol=1e-14)
    assert not np.allclose(batched.theta[0], batched.theta[1])  # the runs really differ


def test_rls_inactive_rows_unchanged_bit_for_bit():
    rng = np.random.default_rng(22)
    B, r, p = 5, 2, 3
    state = rls_init(rng.standard_normal((B, p)), random_spd(rng, p, 1.0, 10.0), batch=B)
    for _ in range(3):
        state = rls_update(state, rng.standard_normal((B, r, p)), rng.standard_normal((B, r)), 1.0)
    active = np.array([True, False, True, False, False])
    psi_t = rng.standard_normal((B, r, p))
    Y = rng.standard_normal((B, r))
    psi_t[1] = np.nan  # junk data of an inactive run must not matter (nor warn)
    Y[3] = np.inf
    new = rls_update(state, psi_t, Y, 1.0, active=active)
    full = rls_update(state, np.nan_to_num(psi_t), np.nan_to_num(Y, posinf=0.0), 1.0)
    for b in range(B):
        if active[b]:
            np.testing.assert_array_equal(new.theta[b], full.theta[b])
            np.testing.assert_array_equal(new.P[b], full.P[b])
            assert not np.array_equal(new.theta[b], state.theta[b])
        else:
            assert np.array_equal(new.theta[b], state.theta[b])
            assert np.array_equal(new.P[b], state.P[b])


def test_rls_state_read_only_and_shapes():
    state = rls_init(np.zeros(2), 3.0, batch=4)
    assert state.theta.shape == (4, 2) and state.P.shape == (4, 2, 2)
    assert state.batch == 4 and state.n_params == 2
    with pytest.raises(ValueError):
        state.theta[0, 0] = 1.0
    np.testing.assert_array_equal(state.P[2], 3.0 * np.eye(2))


@pytest.mark.parametrize(
    "theta0, P0, batch",
    [
        (np.zeros(2), -1.0, 1),
        (np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]), 1),  # indefinite
        (np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]), 1),  # not symmetric
        (np.zeros(2), np.eye(3), 1),
        (np.zeros((3, 2)), 1.0, 2),
        (np.zeros(2), 1.0, 0),
    ],
)
def test_rls_init_rejects_bad_input(theta0, P0, batch):
    with pytest.raises(ValueError):
        rls_init(theta0, P0, batch)


def test_rls_update_rejects_bad_input():
    state = rls_init(np.zeros(2), 1.0, batch=3)
    with pytest.raises(ValueError):
        rls_update(state, np.zeros((3, 1, 3)), np.zeros((3, 1)), 1.0)
    with pytest.raises(ValueError):
        rls_update(state, np.zeros((3, 1, 2)), np.zeros((3, 2)), 1.0)
    with pytest.raises(ValueError):
        rls_update(state, np.zeros((3, 1, 2)), np.zeros((3, 1)), 0.0)
    with pytest.raises(ValueError):
        rls_update(state, np.zeros((3, 1, 2)), np.zeros((3, 1)), 1.0, active=np.array([1, 0, 1]))


# ---------------------------------------------------------------- projection (eqs 5.14, 5.24)


@pytest.mark.parametrize("a", [0.05, 1.0, 1.95])
@pytest.mark.parametrize("c", [1e-3, 1.0, 10.0])
def test_projection_error_non_increasing_and_converges(a, c):
    rng = np.random.default_rng(int(100 * a + c))
    p, N = 3, 3000
    theta_true = rng.standard_normal(p)
    theta = (theta_true + 2.0 * rng.standard_normal(p))[None]
    start = np.linalg.norm(theta[0] - theta_true)
    norm = start
    # theta is stored with absolute rounding ~eps |theta| per entry, so once tilde is
    # small the computed tilde, its norm and Delta ||tilde||^2 carry an absolute error
    # of a few `rounding`, resp. a few `rounding * ||tilde||`.
    rounding = 8 * np.finfo(float).eps * (1.0 + np.linalg.norm(theta_true) + start)
    for _ in range(N):
        psi = rng.standard_normal((1, p))  # persistently exciting i.i.d. Gaussian regressors
        tilde = theta[0] - theta_true
        s = psi[0] @ psi[0]
        # eq 5.24, computed independently: Delta ||tilde||^2 = a e^2/(c + s) (-2 + a s/(c + s)).
        expected = a * (psi[0] @ tilde) ** 2 / (c + s) * (-2 + a * s / (c + s))
        before = tilde @ tilde
        theta = projection_update(theta, psi, psi @ theta_true, a, c)  # noise-free y = psi' theta
        after = (theta[0] - theta_true) @ (theta[0] - theta_true)
        assert after - before == pytest.approx(expected, rel=1e-6, abs=4 * rounding * np.sqrt(before) + rounding**2)
        assert expected <= 0.0
        new_norm = np.sqrt(after)
        assert new_norm <= norm + rounding
        norm = new_norm
    # Expected contraction per step of ||tilde||^2 is at least ~a(2 - a) / (p + 2 + c)
    # for Gaussian regressors; the slowest case (a = 0.05, c = 10) still gives
    # (1 - 0.0065)^3000 ~ 3e-9 in squared norm.
    assert norm < 1e-3 * start


def test_projection_single_step_by_hand():
    theta = np.array([[1.0, 2.0]])
    psi = np.array([[3.0, -1.0]])
    y = np.array([0.5])
    a, c = 1.5, 2.0
    error = 3.0 * 1.0 - 1.0 * 2.0 - 0.5  # psi' theta - y = 0.5
    expected = theta - a * psi * error / (c + 10.0)
    np.testing.assert_allclose(projection_update(theta, psi, y, a, c), expected, rtol=1e-15)


@pytest.mark.parametrize(
    "a, c", [(2.5, 1.0), (2.0, 1.0), (0.0, 1.0), (-1.0, 1.0), (1.0, 0.0), (1.0, -1.0), (float("nan"), 1.0)]
)
def test_projection_rejects_bad_gain_or_offset(a, c):
    with pytest.raises(ValueError):
        projection_update(np.zeros((1, 2)), np.ones((1, 2)), np.zeros(1), a, c)


def test_projection_batch_equals_single_runs_and_inactive_rows():
    rng = np.random.default_rng(31)
    B, p, N = 5, 4, 40
    theta_true = rng.standard_normal((B, p))
    theta = rng.standard_normal((B, p))
    singles = [theta[b : b + 1] for b in range(B)]
    for _ in range(N):
        psi = rng.standard_normal((B, p))
        y = np.einsum("bp,bp->b", psi, theta_true)
        theta = projection_update(theta, psi, y, 0.8, 0.5)
        singles = [projection_update(s, psi[b : b + 1], y[b : b + 1], 0.8, 0.5) for b, s in enumerate(singles)]
    for b in range(B):
        np.testing.assert_allclose(theta[b], singles[b][0], rtol=1e-14, atol=1e-14)

    active = np.array([False, True, False, True, True])
    psi = rng.standard_normal((B, p))
    psi[0] = np.nan
    new = projection_update(theta, psi, np.ones(B), 0.8, 0.5, active=active)
    assert np.array_equal(new[~active], theta[~active])
    assert not np.any(np.all(new[active] == theta[active], axis=1))
