"""Zero dynamics of the flexible arms per design point (dtctl/numeric/mimo_region.py; docs/mimo.md).

Cases: ``cases/mimo/arm2-flexible.yaml`` (elbow link flexible, one mode,
n = 6) and ``cases/mimo/arm2-flexible2.yaml`` (both links flexible, n = 8),
read without the symbolic M^-1 solve (``load_mimo_mechanics``, 0.2 s and
1.7 s).  Modal damping Dm = 0.4, modal stiffness K1_1 = 572.33, K2_1 = 593.39.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CASES

from dtctl.case.mimo_loader import load_mimo_mechanics
from dtctl.numeric.mimo_region import (
    euler_frontier,
    invariant_zeros,
    linearize_mechanics,
    zero_dynamics_matrix,
    zero_dynamics_sweep,
    zero_dynamics_with_basis,
)
from dtctl.testing.spectra import assert_same_spectrum


def linearization(name):
    states, _, mechanics, controlled, values, _, equilibrium = load_mimo_mechanics(CASES / "mimo" / f"{name}.yaml")
    return linearize_mechanics(states, mechanics, controlled, values, equilibrium)


@pytest.fixture(scope="module")
def elbow():
    return linearization("arm2-flexible")


@pytest.fixture(scope="module")
def both():
    return linearization("arm2-flexible2")


def symbolic_elbow_jacobian(T, beta2, ML):
    """The exact Jacobian of the symbolic route, as docs/mimo.md prints it (5 significant digits)."""
    den = 2.2627e19 * ML * beta2 - 1.28e20 * ML + 5.148e18 * beta2 - 2.56e19
    return np.array([[1.0, -T / beta2], [-9.4943e21 * T * beta2 / den, 1 + 6.4e18 * T / den]])


@pytest.mark.parametrize("T, beta2, ML", [(0.01, -0.5, 0.3), (0.0005, 1.5, 0.0), (0.002, -2.0, 2.0)])
def test_elbow_zero_dynamics_match_the_symbolic_route(elbow, T, beta2, ML):
    J, degrees, _ = zero_dynamics_matrix(*elbow.euler(elbow.values_with(T=T, beta2=beta2, ML=ML)))
    assert degrees == (2, 2) and J.shape == (2, 2)
    # eigenvalues z = 1 + T lambda: compare lambda, which the printed 5 digits fix to about 1e-4 relative
    lam = (np.linalg.eigvals(J) - 1) / T
    reference = (np.linalg.eigvals(symbolic_elbow_jacobian(T, beta2, ML)) - 1) / T
    assert_same_spectrum(lam, reference, rtol=2e-4)


def test_default_elbow_case_is_not_minimum_phase_as_the_symbolic_analysis_says(elbow):
    J, _, _ = zero_dynamics_matrix(*elbow.euler(elbow.defaults))
    # docs/mimo.md (exact symbolic route at T = 0.01, beta2 = -0.5, M_L = 0.3): 0.99954 +- 0.11649j, radius 1.0063
    assert_same_spectrum(np.linalg.eigvals(J), [0.99954 + 0.11649j, 0.99954 - 0.11649j], atol=1e-5)


@pytest.mark.parametrize("name", ["arm2-flexible", "arm2-flexible2"])
def test_zero_dynamics_are_the_invariant_zeros(name, request):
    # a second method: the finite generalized eigenvalues of the Rosenbrock pencil [[Phi, Gamma], [C, 0]]
    lin = request.getfixturevalue({"arm2-flexible": "elbow", "arm2-flexible2": "both"}[name])
    for T in (0.0005, 0.01):
        Phi, Gamma, C = lin.euler(lin.values_with(T=T))
        J, _, _ = zero_dynamics_matrix(Phi, Gamma, C)
        zeros = invariant_zeros(Phi, Gamma, C)
        assert zeros.size == J.shape[0] == lin.n - 4
        # |z| ~ 1 and the QZ / eig backward errors are ~1e-12 of the pencil's norm (entries up to 1/T)
        assert_same_spectrum(zeros, np.linalg.eigvals(J), atol=1e-8)


@pytest.mark.parametrize("beta2", [-3.0, -0.5, 0.5, 3.0])
@pytest.mark.parametrize("ML", [0.0, 0.3, 2.0])
def test_elbow_frontier_is_damping_over_stiffness_whatever_beta(elbow, beta2, ML):
    # held outputs leave the modal oscillator m_r e'' + Dm e' + K2_1 e = 0 (m_r > 0 depends on beta2 and M_L):
    # Euler keeps |1 + T lambda| < 1 exactly for T < -2 Re(lambda)/|lambda|^2 = (Dm/m_r)/(K/m_r) = Dm/K
    values = elbow.values_with(beta2=beta2, ML=ML)
    assert euler_frontier(elbow, values) == pytest.approx(0.4 / 593.39344168, rel=1e-9)


def test_elbow_sweep_agrees_with_the_frontier(elbow):
    frontier = 0.4 / 593.39344168
    T = np.concatenate([np.linspace(0.2e-3, 20e-3, 25), frontier * np.array([0.999, 1.001])])
    beta2 = np.linspace(-3, 3, 13)
    for ML in (0.0, 2.0):
        radius = zero_dynamics_sweep(elbow, {"T": T, "beta2": beta2}, base=elbow.values_with(ML=ML))
        # |z|^2 - 1 = T |lambda|^2 (T - T*): 0.1 % from the frontier is |z| - 1 ~ +-5e-8, far above rounding
        np.testing.assert_array_equal(radius < 1, np.broadcast_to((T < frontier)[:, None], radius.shape))


def test_both_flexible_region_in_beta1_beta2_T_is_below_the_analytic_frontier(both):
    betas = np.linspace(-3, 3, 7)
    frontier = np.array([[euler_frontier(both, both.values_with(beta1=b1, beta2=b2)) for b2 in betas] for b1 in betas])
    # measured: T* between Dm/K2_1 = 0.6741 ms and Dm/K1_1 = 0.6989 ms, each mode's Dm / (its stiffness share);
    # not a theorem here (the constrained mass M_r is not symmetric), so checked as a measurement
    assert np.all(frontier > 0.4 / 593.39344168 * (1 - 1e-9)) and np.all(frontier < 0.4 / 572.331637423)
    assert frontier.max() - frontier.min() > 5e-6  # the frontier does move with beta (0.6746 .. 0.6827 ms)
    T = np.concatenate([np.linspace(0.3e-3, 1.2e-3, 10), [0.675e-3, 0.678e-3, 0.681e-3]])
    radius = zero_dynamics_sweep(both, {"beta1": betas, "beta2": betas, "T": T})
    expected = T[None, None, :] < frontier[:, :, None]
    near = np.abs(T[None, None, :] / frontier[:, :, None] - 1) < 1e-6
    assert np.array_equal((radius < 1) | near, expected | near)
    assert expected.any() and (~expected).any()


def test_discrete_zero_dynamics_are_the_euler_steps_of_the_continuous_ones(both):
    # on ker [C; C A_c] the closed loop is I + T A_zd: the eigenvalues are 1 + T lambda_zd for every T
    from dtctl.numeric.mimo_region import continuous_zero_dynamics

    values = both.values_with(beta1=0.7, beta2=-1.2, ML=1.1)
    lam = np.linalg.eigvals(continuous_zero_dynamics(*both.continuous(values)))
    for T in (1e-4, 1e-3, 1e-2):
        values[both.index("T")] = T
        J, _, _ = zero_dynamics_matrix(*both.euler(values))
        assert_same_spectrum(np.linalg.eigvals(J), 1 + T * lam, atol=1e-9)


@pytest.fixture(scope="module")
def elbow_loop():
    from dtctl.case.loader import load_case
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_batch import compile_mimo

    case = load_case(CASES / "mimo" / "arm2-flexible.yaml")
    result = analyze_mimo(case, zero_dynamics=False)  # the loop needs no symbolic zero-dynamics Jacobian
    return case, result, compile_mimo(result)


def loop_values(compiled, **changes):
    names = [s.name for s in compiled.value_symbols]
    out = compiled.nominal_values.copy()
    for name, value in changes.items():
        out[names.index(name)] = value
    return out


def test_nonlinear_loop_on_the_zero_dynamics_follows_the_linearization(elbow, elbow_loop):
    # y_m = 0 and x0 on the zero-dynamics manifold (e2_1 = 1e-3, q2 = -beta2 e2_1, at rest: y(0) = y(1) = 0):
    # the nominal law keeps y = 0 and the state moves by the zero dynamics alone, eta(k) = J^k eta(0)
    from dtctl.sim.mimo_batch import simulate_mimo

    _, result, compiled = elbow_loop
    alpha = [ch.alpha for ch in result.tracking.channels]
    zero = [lambda k: 0.0 * k, lambda k: 0.0 * k]
    for T, steps in ((0.5e-3, 600), (10e-3, 600)):
        values = loop_values(compiled, T=T)
        x0 = np.array([0.0, 0.5e-3, 1e-3, 0.0, 0.0, 0.0])  # q1, q2 = -beta2 e2_1 (beta2 = -0.5), e2_1, w1, w2, r2_1
        run = simulate_mimo(compiled, alpha, zero, steps, controller="nominal", x0=x0, truth=values, controller_values=values, period=T)
        assert run.stable.all() and np.max(run.max_error) < 1e-13  # y held at 0 but for rounding
        values = elbow.values_with(T=T)
        J, _, _, N = zero_dynamics_with_basis(*elbow.euler(values), elbow.step_matrix(values))
        eta = run.x[:, :, 0] @ N  # coordinates on the manifold (the state stays in ker [C; C Phi], N orthonormal)
        predicted = np.array([np.linalg.matrix_power(J, k) @ eta[0] for k in range(steps + 1)])
        # the deflection is 1e-3: the neglected terms are second order, ~1e-3 relative over these horizons
        np.testing.assert_allclose(eta, predicted, rtol=0, atol=5e-3 * np.max(np.abs(predicted)))
    # outside the region (T = 10 ms, |z| = 1.0063) the internal motion grows: 1.0063^600 = 43
    assert np.max(np.abs(eta[-50:])) > 20 * np.max(np.abs(eta[:50]))


def test_shipped_adaptive_runs_inside_and_outside_the_region(elbow, elbow_loop):
    # the case's scenarios (dtctl case arm --flexible 1): T = 0.5 ms (inside: T* = Dm/K2_1 = 0.674 ms) and the
    # default T = 10 ms (outside), both estimating a 1 kg payload from 0.15 on references 0.3 sin, 0.15 sin
    from dtctl.sim.mimo_scenario import simulate_mimo_scenario, zero_dynamics_linearization

    case, result, compiled = elbow_loop
    linearization = zero_dynamics_linearization(result)  # the analysis skipped the symbolic Jacobian
    inside = simulate_mimo_scenario(case, result, "adaptive-inside", compiled=compiled, linearization=linearization).run_dict()
    outside = simulate_mimo_scenario(case, result, "adaptive-outside", compiled=compiled, linearization=linearization).run_dict()
    for run, T in ((inside, 0.5e-3), (outside, 10e-3)):
        J, _, _ = zero_dynamics_matrix(*elbow.euler(elbow.values_with(T=T, ML=1.0)))
        assert run["zero_dynamics_radius"] == pytest.approx(np.max(np.abs(np.linalg.eigvals(J))), rel=1e-12)
    assert inside["zero_dynamics_stable"] and not outside["zero_dynamics_stable"]
    # inside: stable, the regressor is exact on the Euler plant (measured |ML_hat - 1| = 1.1e-8, steady errors 1.6e-13)
    assert inside["stable"] and abs(inside["final_estimates"]["ML"] - 1.0) < 1e-6
    assert inside["steady_state_error"] < 1e-9 and inside["max_error"] < 2e-3


def test_map_linearization_of_a_discrete_case_gives_the_hand_worked_zero_dynamics(tmp_path):
    # the linear case of test_mimo_analysis (worked by hand: 0.7 - 0.4 * 0.3 = 0.58), with a quadratic term
    # that vanishes at the equilibrium: the map route (no mechanics) linearizes x3(k+1) = 0.7 x3 + 0.4 u1 + x3^2
    from test_mimo_analysis import write_case

    from dtctl.case.loader import load_case
    from dtctl.numeric.mimo_region import MapLinearization, linearize_model, zero_dynamics_radius

    case = load_case(write_case(tmp_path, "zd2", "x1: u1 + 0.3*x3\nx2: u2 + x3\nx3: 0.7*x3 + 0.4*u1 + x3**2"))
    lin = linearize_model(case.model)
    assert isinstance(lin, MapLinearization)
    J, degrees, D = zero_dynamics_matrix(*lin.discrete(lin.defaults))
    assert degrees == (1, 1)
    np.testing.assert_allclose(D, np.eye(2), atol=1e-15)
    assert J.shape == (1, 1) and J[0, 0] == pytest.approx(0.58, abs=1e-14)
    assert zero_dynamics_radius(lin, lin.defaults) == pytest.approx(0.58, abs=1e-14)


def test_analyze_numeric_route_gives_the_eta_block_and_the_frontier_as_interval(elbow_loop, monkeypatch):
    # zero dynamics above SYMBOLIC_MAX_ORDER (two flexible links: order 4) go the numeric route; forced here on
    # the elbow case (order 2), whose symbolic eta-eta block is E = [[1, -T/beta2], [., .]] in eta = (e2_1, w2)
    import dtctl.mimo_analysis as mimo_analysis

    import dtctl.numeric.mimo_region as mimo_region

    case, _, _ = elbow_loop
    monkeypatch.setattr(mimo_analysis, "SYMBOLIC_MAX_ORDER", 1)
    built = []
    original = mimo_region.linearize_model
    monkeypatch.setattr(mimo_region, "linearize_model", lambda model: built.append(model) or original(model))
    result = mimo_analysis.analyze_mimo(case, free=("T",))
    assert len(built) == 1  # the numeric zero dynamics and the frontiers share one linearization (symbolic work once)
    assert result.zero_jacobian is None and [str(e) for e in result.internal.eta] == ["e2_1", "w2"]
    J = result.zero_verdict.jacobian
    # first row exact in the symbolic route: e2_1(k+1) = e2_1 - (T/beta2) w2 on the manifold (T = 0.01, beta2 = -0.5)
    np.testing.assert_allclose(J[0], [1.0, 0.02], rtol=0, atol=1e-12)
    assert result.zero_verdict.spectral_radius == pytest.approx(1.0063074676, rel=1e-9)  # the symbolic route's value
    interval = result.jury.regions["T"]
    assert result.jury.method == "eigenvalues" and not interval.contains_default  # T = 10 ms is outside
    data = result.to_dict()
    assert data["zero_dynamics"]["method"].startswith("numeric") and data["zero_dynamics"]["jacobian_symbolic"] is None
    # with the default T inside (0.5 ms) the interval's upper end is the frontier Dm/K2_1, whatever M_L in [0, 2]
    import dataclasses

    T = case.model.symbol("T")
    inside = dataclasses.replace(case, model=dataclasses.replace(case.model, values={**case.model.values, T: 0.0005}))
    interval = mimo_analysis.analyze_mimo(inside, free=("T",)).jury.regions["T"]
    assert interval.contains_default and interval.upper == pytest.approx(0.4 / 593.39344168, rel=1e-9)
    assert interval.lower == pytest.approx(0.0, abs=1e-9)  # T -> 0: z -> 1 (the Euler step vanishes)
