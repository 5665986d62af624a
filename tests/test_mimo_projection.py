"""The multi-output normalized projection (dtctl/sim/step/mimo_estimators.py; eq 5.14 for r outputs)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import analysis, loaded

from dtctl.sim.step import estimators, mimo_estimators
from dtctl.sim.step.lang import bind, numpy_namespace

B = 64
"""Runs of every random batch (batch-last arrays, as the numpy engine passes them)."""


def backend(dtype):
    return bind((estimators.projection_update, mimo_estimators.mimo_projection_update), numpy_namespace(dtype))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_one_output_is_the_siso_projection_bit_for_bit(dtype):
    be = backend(dtype)
    rng = np.random.default_rng(5)
    for p in (1, 2, 4):
        theta = rng.normal(size=(p, B)).astype(dtype)
        psi = (rng.normal(size=(p, B)) * rng.uniform(0.01, 100, size=B)).astype(dtype)
        y = rng.normal(size=(1, B)).astype(dtype)
        a, c = dtype(0.7), dtype(0.05)
        active = rng.uniform(size=B) < 0.8
        siso, mimo = theta.copy(), theta.copy()
        be.projection_update(siso, psi, y[0], a, c, p, active)
        be.mimo_projection_update(mimo, psi, y, a, c, p, 1, np.zeros((1, B), dtype=dtype), active)
        assert mimo.dtype == dtype
        np.testing.assert_array_equal(mimo, siso)
        np.testing.assert_array_equal(mimo[:, ~active], theta[:, ~active])


def test_several_outputs_match_the_matrix_formula():
    be = backend(np.float64)
    rng = np.random.default_rng(11)
    p, r = 3, 4
    theta = rng.normal(size=(p, B))
    Psi_t = rng.normal(size=(r, p, B))  # Psi' per run
    Y = rng.normal(size=(r, B))
    a, c = 1.3, 0.2
    out = theta.copy()
    be.mimo_projection_update(out, Psi_t.reshape(r * p, B), Y, a, c, p, r, np.zeros((r, B)), np.ones(B, dtype=bool))
    for b in range(B):
        P = Psi_t[:, :, b].T  # p x r
        expected = theta[:, b] - a * P @ (P.T @ theta[:, b] - Y[:, b]) / (c + np.sum(P * P))
        # a handful of roundings on O(1) numbers: 1e-13 relative
        np.testing.assert_allclose(out[:, b], expected, rtol=1e-13, atol=1e-14)


def test_parameter_error_never_grows_for_a_gain_below_two():
    # eq 5.24 generalized (module docstring): ||theta~+||^2 <= ||theta~||^2 - a e'e (2 - a N/(c + N))/(c + N)
    be = backend(np.float64)
    rng = np.random.default_rng(3)
    p, r = 3, 2
    truth = rng.normal(size=(p, 1))
    for a in (0.2, 1.0, 1.9):
        theta = rng.normal(size=(p, B)) * 5
        for _ in range(30):
            Psi_t = rng.normal(size=(r, p, B)) * rng.uniform(0.1, 10, size=B)
            Y = np.einsum("ijb,jb->ib", Psi_t, np.broadcast_to(truth, (p, B)))
            before = np.sum((theta - truth) ** 2, axis=0)
            e = np.einsum("ijb,jb->ib", Psi_t, theta - truth)
            N = np.sum(Psi_t**2, axis=(0, 1))
            be.mimo_projection_update(theta, Psi_t.reshape(r * p, B), Y, a, 1e-3, p, r, np.zeros((r, B)), np.ones(B, dtype=bool))
            after = np.sum((theta - truth) ** 2, axis=0)
            bound = before - a * np.sum(e * e, axis=0) * (2 - a * N / (1e-3 + N)) / (1e-3 + N)
            assert np.all(after <= bound * (1 + 1e-12) + 1e-15)


def test_adaptive_arm_with_the_projection_estimator_converges_in_the_payload():
    from dtctl.sim.mimo_batch import compile_mimo, simulate_mimo

    case, result = loaded("arm2-rigid"), analysis("arm2-rigid")
    compiled = compile_mimo(result)
    alpha = [ch.alpha for ch in result.tracking.channels]
    truth = compiled.nominal_values.copy()
    truth[compiled.unknown_index[0]] = 1.0
    run = simulate_mimo(compiled, alpha, case.spec.reference, 600, controller="adaptive", truth=truth, initial=[0.15],
                        estimator="projection", gain=1.0, offset=1e-3)
    assert run.stable.all()
    error = np.abs(run.theta[:, 0, 0] - 1.0)
    # the regressor is exact on the Euler plant: |theta~| never grows (p = 1: a contraction by |1 - a N/(c+N)|)
    # until it reaches the rounding of Y (terms J w_next / T of size 1e2 cancel: a few 1e-13 absolute; with
    # c = 1e-3 << N ~ 1e2 each step all but replaces theta by that step's Y / Psi, so it wanders at that floor)
    above = error[:-1] > 1e-12
    assert np.all(np.diff(error)[above] <= 0) and np.max(error[10:]) < 1e-12 and error[0] == pytest.approx(0.85)
    assert error[3] < 1e-4 * error[0]  # measured 0 (below 1e-15) after three steps: the excitation is strong
    # the first step's contraction is c / (c + N) with N = ||Psi(0)||^2 recomputed here from the regressor (p = r = 1
    # would be eq 5.14 by hand); this checks the offset c reaches the estimator (the loop once passed the
    # reference layout's offset, sum (g_i + 1) = 6, in its place)
    cv = compiled.nominal_values.copy()
    cv[compiled.unknown_index[0]] = 0.15
    psi = compiled.functions["regressor"](*run.x[0, :, 0], *run.u[0, :, 0], *run.x[1, :, 0], *cv)
    N = float(np.sum(np.square(psi)))
    assert error[1] / error[0] == pytest.approx(1e-3 / (1e-3 + N), rel=1e-6)  # rel: error[1] ~ 8e-6 carries the 1e-13 floor
