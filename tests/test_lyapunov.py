"""Tests of dtctl.numeric.lyapunov (tracking-error design, thesis eqs 2.18–2.40)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dtctl.numeric.lyapunov import (
    SteadyStateBound,
    TrackingDesign,
    companion_matrix,
    design_tracking,
    steady_state_bound,
    tracking_alpha,
)

THESIS_POLES = {
    "ch2": (-0.1, -0.15, -0.33),
    "ch3": (0.9, 0.9),
    "flexlink": (0.45, 0.5),
    "ch5": (0.5,),
}


@pytest.fixture(params=sorted(THESIS_POLES), ids=sorted(THESIS_POLES))
def design(request) -> TrackingDesign:
    return design_tracking(THESIS_POLES[request.param], Q=1.0)


def test_residual(design):
    assert design.residual < 1e-9
    A, Lam, Q = design.A, design.Lambda, design.Q
    recomputed = np.max(np.abs(A.T @ Lam @ A - Lam + np.eye(A.shape[0]) + Q))
    assert recomputed < 1e-9
    assert design.residual == pytest.approx(recomputed, abs=1e-15)


def test_lambda_agrees_with_python_control(design):
    # The hot path solves with scipy; python-control's dlyap (same convention
    # A X A' - X + Q = 0, slycot when installed) is the independent cross-check.
    control = pytest.importorskip("control")
    W = design.Q + np.eye(design.A.shape[0])
    reference = np.asarray(control.dlyap(design.A.T, W), dtype=float)
    # relative 1e-9: both solve a well-conditioned g <= 3 system in double precision
    assert np.allclose(design.Lambda, reference, rtol=1e-9, atol=1e-9 * np.max(np.abs(reference)))


@pytest.mark.parametrize("order", [1, 3, 9, 10, 14])
def test_solver_agrees_with_the_kronecker_closed_form(order):
    # The solver (scipy's) against an independent closed form, vec(X) = (I - a kron a)^-1 vec(q),
    # on a random stable non-normal a.
    from dtctl.numeric.lyapunov import solve_discrete_lyapunov

    rng = np.random.default_rng(order)
    a = rng.standard_normal((order, order))
    a *= 0.9 / np.max(np.abs(np.linalg.eigvals(a)))
    m = rng.standard_normal((order, order))
    q = m @ m.T + np.eye(order)
    x = solve_discrete_lyapunov(a, q)
    reference = np.linalg.solve(np.eye(order * order) - np.kron(a, a), q.flatten()).reshape(order, order)
    # radius 0.9: cond(I - a kron a) is at most ~1e3 here, so 1e-9 relative is far above rounding
    assert np.allclose(x, reference, rtol=1e-9, atol=1e-9 * np.max(np.abs(reference)))
    assert np.max(np.abs(a @ x @ a.T - x + q)) < 1e-9 * np.max(np.abs(x))


def test_lambda_agrees_with_kronecker_closed_form(design):
    A, g = design.A, design.A.shape[0]
    W = design.Q + np.eye(g)
    # vec(A' L A) = (A' kron A') vec(L) for column-major vec
    vec = np.linalg.solve(np.eye(g * g) - np.kron(A.T, A.T), W.flatten(order="F"))
    reference = vec.reshape((g, g), order="F")
    assert np.allclose(design.Lambda, reference, rtol=1e-9, atol=1e-9 * np.max(np.abs(reference)))


def test_lambda_is_symmetric_positive_definite(design):
    assert np.array_equal(design.Lambda, design.Lambda.T)
    assert np.min(np.linalg.eigvalsh(design.Lambda)) > 0


def test_alpha_of_ch3():
    assert tracking_alpha([0.9, 0.9]) == pytest.approx([-1.8, 0.81], abs=1e-15)
    assert design_tracking([0.9, 0.9]).alpha == pytest.approx((-1.8, 0.81), abs=1e-15)


def test_companion_matrix_has_the_poles_as_eigenvalues():
    poles = [-0.1, -0.15, -0.33]
    A = companion_matrix(tracking_alpha(poles))
    assert A.shape == (3, 3)
    assert np.array_equal(A[:-1], np.eye(3, k=1)[:-1])
    assert np.sort(np.linalg.eigvals(A).real) == pytest.approx(np.sort(poles), abs=1e-12)
    assert companion_matrix([0.25]).tolist() == [[-0.25]]
    alpha = [1.0, 2.0, 3.0]
    assert companion_matrix(alpha)[-1].tolist() == [-3.0, -2.0, -1.0]


def test_decay_bound_holds(design):
    A = design.A
    power = np.eye(A.shape[0])
    for k in range(301):
        # 1e-9 relative slack for the rounding of the matrix powers
        assert np.linalg.norm(power, 2) <= design.alpha1 * design.alpha2**k * (1 + 1e-9)
        power = power @ A
    assert 0.0 <= design.alpha2 < 1.0 and design.alpha1 >= 1.0


def test_derived_constants(design):
    A, Lam = design.A, design.Lambda
    assert design.K2 == pytest.approx(np.max(np.linalg.eigvalsh(A.T @ Lam @ A)), rel=1e-12)
    assert design.c2 == pytest.approx(design.K2 + 1.0, rel=1e-15)
    eig = np.linalg.eigvalsh(Lam)
    assert design.alpha1 == pytest.approx(np.sqrt(eig[-1] / eig[0]), rel=1e-12)
    w_min = np.min(np.linalg.eigvalsh(design.Q + np.eye(A.shape[0])))
    assert design.alpha2 == pytest.approx(np.sqrt(1 - w_min / eig[-1]), rel=1e-12)
    assert design.bound_factor == pytest.approx(design.alpha1 / (1 - design.alpha2), rel=1e-12)
    assert design.schur_stable is True


def test_to_dict_is_json(design):
    data = design.to_dict()
    assert set(data) == {
        "poles", "alpha", "A", "Q", "schur_stable", "Lambda", "residual",
        "K2", "c2", "alpha1", "alpha2", "bound_factor",
    }
    assert json.loads(json.dumps(data)) == data
    assert np.array_equal(np.array(data["Lambda"]), design.Lambda)


@pytest.mark.parametrize("poles", [(1.0,), (1.2,), (0.5, 1.0), (0.3, -1.2)])
def test_unstable_poles_raise(poles):
    with pytest.raises(ValueError, match="unit circle"):
        design_tracking(poles)


@pytest.mark.parametrize(
    "Q",
    [0.0, -1.0, [[1.0, 2.0], [2.0, 1.0]], [[1.0, 0.5], [0.0, 1.0]], [[1.0]], np.nan],
)
def test_bad_Q_raises(Q):
    with pytest.raises(ValueError, match="Q"):
        design_tracking((0.45, 0.5), Q=Q)


def test_matrix_Q_is_used():
    Q = np.array([[2.0, 0.3], [0.3, 0.5]])
    design = design_tracking((0.45, 0.5), Q=Q)
    assert np.array_equal(design.Q, Q)
    A = design.A
    assert np.max(np.abs(A.T @ design.Lambda @ A - design.Lambda + np.eye(2) + Q)) < 1e-9


def test_invalid_poles_raise():
    for poles in ([], [np.inf], [0.5 + 0.1j, 0.5 - 0.1j]):
        with pytest.raises(ValueError):
            design_tracking(poles)
    with pytest.raises(ValueError):
        tracking_alpha([0.5 + 0.1j])  # unpaired complex pole
    assert tracking_alpha([0.5 + 0.1j, 0.5 - 0.1j]) == pytest.approx([-1.0, 0.26], abs=1e-15)


def test_steady_state_bound():
    design = design_tracking((0.45, 0.5))
    norm = np.linalg.norm(design.Lambda, 2)
    factor = design.alpha1 / (np.sqrt(design.c2) * (1 - design.alpha2))
    for mu in (1e-3, 1.0, 1e3):
        result = steady_state_bound(design, mu)
        beta = factor * np.sqrt(mu * 1.0 / norm)  # lambda_min(Q) = 1
        assert isinstance(result, SteadyStateBound)
        assert result.beta == pytest.approx(beta, rel=1e-12)
        expected = np.sqrt((beta**2 - 1) / (mu * norm)) if beta > 1 else 0.0
        assert result.bound == pytest.approx(expected, rel=1e-12, abs=0.0)
        assert json.loads(json.dumps(result.to_dict())) == result.to_dict()
    assert steady_state_bound(design, 1e-6).bound == 0.0  # beta < 1 for tiny mu
    assert steady_state_bound(design, 1e6).bound > 0.0
    explicit = steady_state_bound(design, 2.0, lambda_min_Q=4.0)
    assert explicit.beta == pytest.approx(factor * np.sqrt(8.0 / norm), rel=1e-12)
    with pytest.raises(ValueError):
        steady_state_bound(design, 0.0)
    with pytest.raises(ValueError):
        steady_state_bound(design, 1.0, lambda_min_Q=-1.0)


def test_design_is_immutable():
    design = design_tracking((0.5,))
    with pytest.raises(ValueError):
        design.Lambda[0, 0] = 0.0
    with pytest.raises(AttributeError):
        design.K2 = 0.0
