"""Acceptance tests of `dtctl analyze` against the thesis (sections 2.5, 3.5, 4.6, 5.6).

Each test cites the equation it reproduces.  Independent computations are
written out by hand here (explicit compositions, closed forms), not taken
from dtctl.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import sympy
from conftest import analysis, loaded

from dtctl.case.expr import parse_expression
from dtctl.testing import assert_same_spectrum


def sym(name):
    return sympy.Symbol(name, real=True)


x1, x2, x3, x4 = (sym(f"x{i}") for i in range(1, 5))
u = sym("u")
th1, th2, th3, th4 = (sym(f"theta{i}") for i in range(1, 5))


def equivalent(a, b) -> bool:
    return sympy.simplify(sympy.expand(a - b)) == 0


# ---------------------------------------------------------------- chapter 2

def test_ch2_relative_degree_and_B():
    # thesis section 2.5: gamma = 3, b_k = theta1^3 theta3 (1 + x2)   (eq 2.42)
    result = analysis("ch2-full")
    assert result.degree.g == 3
    assert result.to_dict()["linearization"] == "full"
    assert result.form.affine
    assert equivalent(result.form.B, th1**3 * th3 * (1 + x2))
    # eq 2.42: a_k = theta1^3 theta2 x2 (theta1 x3 + theta2 x1 x2) + theta1^3 theta2 x2
    assert equivalent(result.form.A, th1**3 * th2 * x2 * (th1 * x3 + th2 * x1 * x2) + th1**3 * th2 * x2)
    # z-coordinates of section 2.5
    z = [th1 * x1, th1**2 * x2, th1**2 * (th1 * x3 + th2 * x1 * x2)]
    assert all(equivalent(a, b) for a, b in zip(result.form.xi, z))
    assert result.to_dict()["zero_dynamics"]["minimum_phase"] is None


def test_ch2_regressor_is_the_thesis_one():
    # section 2.5: Y = x(k+1), Psi' = [[x2, 0, 0], [x3, x1 x2, 0], [0, x2, (1 + x2) u]]
    reg = analysis("ch2-full").regressor
    expected = sympy.Matrix([[x2, 0, 0], [x3, x1 * x2, 0], [0, x2, (1 + x2) * u]])
    assert reg.matrix.applyfunc(sympy.expand) == expected.applyfunc(sympy.expand)
    assert list(reg.observation) == list(reg.next_symbols)


# ---------------------------------------------------------------- chapter 3

def ch3_map(x, uu):
    """Thesis eq 3.30, written out by hand."""
    a, b, c, d = x
    return [a + th1 * (1 + b) * uu, 0.2 * b + th2 * a * c, 0.5 * c + th3 * d**2, d + th4 * a]


def test_ch3_relative_degree_and_A_against_independent_composition():
    result = analysis("ch3-partial")
    assert result.degree.g == 2
    assert result.to_dict()["linearization"] == "partial"
    # independent composition: y = x3 + x4, y(k+1) = y(F(x, 0)), y(k+2) = y(k+1)(F(x, u))
    y = lambda x: x[2] + x[3]  # noqa: E731
    x = [x1, x2, x3, x4]
    y1 = y(ch3_map(x, 0))
    y2 = y(ch3_map(ch3_map(x, u), 0))  # y(k+1) composed with F(x, u)
    assert equivalent(result.form.xi[1], y1)
    y2_direct = y1.xreplace(dict(zip(x, ch3_map(x, u))))
    assert equivalent(y2, y2_direct)
    assert equivalent(result.form.A + result.form.B * u, y2_direct)
    # eq 3.32 as printed
    A_thesis = 0.5 * (0.5 * x3 + th3 * x4**2) + th3 * (x4 + th4 * x1) ** 2 + x4 + th4 * x1 + th4 * x1
    assert equivalent(result.form.A, sympy.nsimplify(A_thesis))
    assert equivalent(result.form.B, th1 * th4 * (1 + x2))


def test_ch3_zero_dynamics_eigenvalues_and_minimum_phase():
    # eq 3.39: E = diag(0.5, 0.2) at eta = 0
    zd = analysis("ch3-partial").to_dict()["zero_dynamics"]
    assert_same_spectrum([complex(re, im) for re, im in zd["eigenvalues"]], [0.2, 0.5], atol=1e-12)  # matched as sets, imaginary parts included
    assert zd["minimum_phase"] is True
    np.testing.assert_allclose(zd["spectral_radius"], 0.5, atol=1e-12)


def test_ch3_nonlinear_zero_dynamics_matches_eq_3_38():
    result = analysis("ch3-partial")
    q0 = result.zero.q0
    e1, e2 = result.zero.eta_symbols
    assert equivalent(q0[0], sympy.Rational(1, 2) * e1 - th3 * e1**2)
    assert equivalent(q0[1], sympy.Rational(1, 5) * e2 + th2 * e1**2 * (sympy.Rational(1, 2) + th3 * e1) / th4)
    # independent route: the inverse map of eq 3.37 substituted into eq 3.36 by hand
    x_of_eta = {x1: -(e1 / 2 + th3 * e1**2) / th4, x2: e2, x3: -e1, x4: e1}
    eta_next = [x4 + th4 * x1, sympy.Rational(1, 5) * x2 + th2 * x1 * x3]
    for mine, theirs in zip(q0, eta_next):
        assert equivalent(mine, theirs.xreplace(x_of_eta))


def test_ch3_jacobian_of_zero_dynamics_entry_by_entry():
    """Eq 3.39 entry by entry.

    The thesis prints E21 = (theta2/theta4) eta1 (0.25 + 3 theta3 eta1).  That entry
    is wrong: d/d eta1 of theta2 eta1^2 (0.5 + theta3 eta1)/theta4 is
    (theta2/theta4)(eta1 + 3 theta3 eta1^2) = (theta2/theta4) eta1 (1 + 3 theta3 eta1).
    Both vanish at eta = 0, so the printed E(0) = diag(0.5, 0.2) is right.
    """
    result = analysis("ch3-partial")
    e1, e2 = result.zero.eta_symbols
    jac = sympy.Matrix(result.zero.q0).jacobian([e1, e2])
    assert equivalent(jac[0, 0], sympy.Rational(1, 2) - 2 * th3 * e1)  # printed: 0.5 - 2 theta3 eta1, right
    assert jac[0, 1] == 0  # printed 0, right
    assert equivalent(jac[1, 1], sympy.Rational(1, 5))  # printed 0.2, right
    printed_21 = th2 / th4 * e1 * (sympy.Rational(1, 4) + 3 * th3 * e1)
    correct_21 = th2 / th4 * e1 * (1 + 3 * th3 * e1)
    assert equivalent(jac[1, 0], correct_21)
    assert not equivalent(jac[1, 0], printed_21)
    # and the IFT-route Jacobian at the equilibrium equals the Jacobian of q0 at 0
    at_zero = jac.xreplace({e1: 0, e2: 0})
    assert (result.zero.jacobian - at_zero).applyfunc(sympy.simplify) == sympy.zeros(2, 2)


def test_ch3_regressor_is_the_thesis_one():
    # section 3.5: Y = [x1+ - x1, x2+ - 0.2 x2, x3+ - 0.5 x3, x4+ - x4], Psi = diag((1+x2)u, x1 x3, x4^2, x1)
    reg = analysis("ch3-partial").regressor
    nxt = reg.next_symbols
    expected_obs = [nxt[0] - x1, nxt[1] - x2 / 5, nxt[2] - x3 / 2, nxt[3] - x4]
    assert all(equivalent(a, b) for a, b in zip(reg.observation, expected_obs))
    assert reg.matrix.applyfunc(sympy.expand) == sympy.diag((1 + x2) * u, x1 * x3, x4**2, x1).applyfunc(sympy.expand)


def test_ch3_lyapunov_against_scipy_and_closed_form():
    # eq 2.25 with A_g of eq 2.18, poles 0.9, 0.9 -> alpha = (-1.8, 0.81)
    lyap = analysis("ch3-partial").to_dict()["lyapunov"]
    assert lyap["residual"] < 1e-9
    A = np.array([[0.0, 1.0], [-0.81, 1.8]])
    independent = scipy.linalg.solve_discrete_lyapunov(A.T, 2 * np.eye(2))  # Q + I = 2 I
    np.testing.assert_allclose(lyap["Lambda"], independent, rtol=1e-9)
    np.testing.assert_allclose(lyap["K2"], np.linalg.eigvalsh(A.T @ independent @ A).max(), rtol=1e-9)
    np.testing.assert_allclose(lyap["c2"], lyap["K2"] + 1, rtol=1e-12)


# ---------------------------------------------------------------- chapter 4

P = {"p1": 0.9983, "p2": 2.0, "q1": 1.5035, "q2": 4.0, "k2": 17.45, "D2": 0.4}


def flexlink_E(T, beta1, ML):
    """Thesis eq 4.47, written out by hand."""
    m12 = P["p1"] + P["p2"] * ML
    m22 = P["q1"] + P["q2"] * ML
    s = 1 - m12 / m22 * beta1
    return np.array([[1.0, T / s], [-T * P["k2"] / m22, 1 - T * P["D2"] / (s * m22)]])


def test_flexlink_relative_degree_and_zero_dynamics_eq_4_47():
    result = analysis("flexlink")
    assert result.degree.g == 2
    data = result.to_dict()
    np.testing.assert_allclose(data["zero_dynamics"]["jacobian"], flexlink_E(0.01, 1.0, 0.5), rtol=1e-12)
    assert data["zero_dynamics"]["minimum_phase"] is True
    # B of section 4.6: T^2 (m22 - beta1 m12)/Delta at the equilibrium (x3 = 0, Delta = m11 m22 - m12^2)
    m12, m22 = 0.9983 + 2 * 0.5, 1.5035 + 4 * 0.5
    m11 = 0.9497 + 1.44 * 0.5
    B_expected = 0.01**2 * (m22 - m12) / (m11 * m22 - m12**2)
    model = result.model
    B_value = float(result.form.B.xreplace({**model.values, **model.equilibrium_point()}).evalf())
    np.testing.assert_allclose(B_value, B_expected, rtol=1e-12)


def test_flexlink_free_T_upper_bound_is_D2_over_k2():
    # eq 4.48: T < D2/k2 = 0.4/17.45 = 0.022922...; thesis prints 0.0229 (3 significant digits)
    region = analysis("flexlink", ("T",)).to_dict()["stability_region"]["T"]
    np.testing.assert_allclose(region["upper"], 0.4 / 17.45, rtol=1e-9)
    np.testing.assert_allclose(region["upper"], 0.0229, atol=5e-5)
    assert region["lower"] == pytest.approx(0.0, abs=1e-12)


def test_flexlink_free_beta1_upper_bound_eq_4_48():
    """Eq 4.48 at T = 0.01, robust over M_L in [0, 2].

    beta1 < m22/m12 - T D2/(2 m12) + T^2 k2/(4 m12) is tightest at M_L = 0:
    1.50611 - 0.00200 + 0.00044 = 1.50454.  The thesis quotes 1.51: m22/m12
    at M_L = 0 (1.5061) rounded, without the O(T) terms; we hold dtctl to the
    closed form at 1e-9 and to the printed value at its two decimals plus
    that O(T) difference (0.01).
    """
    region = analysis("flexlink", ("beta1",)).to_dict()["stability_region"]["beta1"]
    grid = np.linspace(0.0, 2.0, 2001)
    m12, m22 = P["p1"] + P["p2"] * grid, P["q1"] + P["q2"] * grid
    T = 0.01
    closed_form = np.min(m22 / m12 - T * P["D2"] / (2 * m12) + T**2 * P["k2"] / (4 * m12))
    np.testing.assert_allclose(region["upper"], closed_form, rtol=1e-9)
    np.testing.assert_allclose(region["upper"], 1.51, atol=0.01)


def test_flexlink_sigma2_free_T_upper_bound_eq_4_50():
    # eq 4.50: T < 2 D2/k2 = 0.045845...; thesis 0.0458
    result = analysis("flexlink-sigma2", ("T",))
    assert result.degree.g == 2
    region = result.to_dict()["stability_region"]["T"]
    np.testing.assert_allclose(region["upper"], 2 * 0.4 / 17.45, rtol=1e-9)
    np.testing.assert_allclose(region["upper"], 0.0458, atol=5e-5)


CONSTANTS = dict(r1=0.9497, r2=1.44, r3=4.0, p1=0.9983, p2=2.0, q1=1.5035, q2=4.0, phi1L=2.0,
                 rhoA=1.42 / 1.2, k2=17.45, D1=0.59, D2=0.4, Fc=4.77)


def flexlink_rates(x, u, ML, c=CONSTANTS):
    """dx/dt of the one-mode link (Appendix C eq C.11 with the printed numbers), by hand in numpy."""
    q, qd, d, dd = x
    m11 = c["r1"] + c["r2"] * ML + (c["rhoA"] + c["r3"] * ML) * d**2
    m12, m22 = c["p1"] + c["p2"] * ML, c["q1"] + c["q2"] * ML
    coriolis = c["phi1L"] ** 2 * ML + c["rhoA"]
    f1 = 2 * coriolis * qd * d * dd + c["D1"] * qd + c["Fc"] * np.tanh(50 * qd)
    f2 = -coriolis * qd**2 * d + c["D2"] * dd + c["k2"] * d
    acc = np.linalg.solve([[m11, m12], [m12, m22]], [u - f1, -f2])
    return np.array([qd, acc[0], dd, acc[1]])


def sigma2_map(x, u, T, ML):
    """Eq 4.8: X1 + T X2 + T^2/2 L, X2 + T L."""
    r = flexlink_rates(x, u, ML)
    return np.array([x[0] + T * x[1] + T**2 / 2 * r[1], x[1] + T * r[1], x[2] + T * x[3] + T**2 / 2 * r[3], x[3] + T * r[3]])


def sigma2_zero_dynamics_fd(T=0.01, a1=1.0, a3=1.0, ML=0.5, h=1e-6):
    """Jacobian of the Sigma2 zero dynamics by finite differences of the nonlinear maps.

    Independent of dtctl: the zero manifold a1 X1 = a1 X2 = 0 (z_n1 = z_n2 = 0 of eq 4.25)
    is parameterized by eta = (x3, x4 + (m12/m22) x2), the input solves y_n(k+2) = 0 with
    Brent's method, and eta(k+1) = eta(F(x, u)).
    """
    import scipy.optimize

    ratio = (CONSTANTS["p1"] + CONSTANTS["p2"] * ML) / (CONSTANTS["q1"] + CONSTANTS["q2"] * ML)

    def state(eta):
        dd = eta[1] / (1 - ratio * a3 / a1)
        return np.array([-a3 / a1 * eta[0], -a3 / a1 * dd, eta[0], dd])

    def y_n(x):
        return a1 * x[0] + a3 * x[2] - T / 2 * (a1 * x[1] + a3 * x[3])

    def q0(eta):
        x = state(eta)
        u = scipy.optimize.brentq(lambda v: y_n(sigma2_map(sigma2_map(x, v, T, ML), 0.0, T, ML)), -1e3, 1e3, xtol=1e-15)
        nxt = sigma2_map(x, u, T, ML)
        return np.array([nxt[2], nxt[3] + ratio * nxt[1]])

    columns = [(q0(h * e) - q0(-h * e)) / (2 * h) for e in np.eye(2)]
    return np.array(columns).T


def test_flexlink_sigma2_zero_dynamics_against_finite_differences_and_eq_4_49():
    """E_n of the Sigma2 model: dtctl against finite differences; eq 4.49 is not the exact Jacobian.

    The thesis's eq 4.49 takes eta_n1(k+1) = eta_n1(k) + T Gamma X2(k) (eqs 4.26, 4.28), the
    Euler row; but the first rows of Sigma2 (eq 4.8) carry + T^2/2 Gamma L(x, u), so eta_n1 = x3
    does see the input and the linearizing law enters its row.  The row-2 damping term
    D2 + (T/2) k2 of eq 4.49 comes from the inverse map (4.29), which is not consistent with
    eta_n1 = Gamma X1 (it gives delta = eta_n1 + O(T) eta_n2).  Both differences are O(T^2):
    at T = 0.01 they are 6e-4 in E11 and E22 and 3e-5 in E12; the T bound of eq 4.50,
    T < 2 D2/k2, is the same for the exact Jacobian (tested above).
    """
    T, a1, a3, ML = 0.01, 1.0, 1.0, 0.5
    data = analysis("flexlink-sigma2").to_dict()
    mine = np.array(data["zero_dynamics"]["jacobian"])
    # central differences with h = 1e-6 on functions of size ~1: truncation ~1e-12, rounding ~1e-10
    np.testing.assert_allclose(mine, sigma2_zero_dynamics_fd(T, a1, a3, ML), atol=1e-7)
    m12, m22 = P["p1"] + P["p2"] * ML, P["q1"] + P["q2"] * ML
    s = a1 - m12 / m22 * a3
    printed = np.array([[1.0, T * a1 / s], [-T * P["k2"] / m22, 1 - T * a1 * (P["D2"] + T / 2 * P["k2"]) / (s * m22)]])
    assert np.max(np.abs(mine - printed)) < 1e-3  # O(T^2) apart, as derived above
    assert abs(mine[0, 0] - printed[0, 0]) > 1e-4  # and really apart: the printed row 1 is the Euler one
    np.testing.assert_allclose(mine[1, 0], printed[1, 0], rtol=1e-12)  # -T k2/m22 agrees exactly


def test_flexlink_zero_dynamics_against_finite_differences():
    """The IFT-route Jacobian of Sigma1 equals finite differences of the nonlinear zero dynamics."""
    import scipy.optimize

    T, beta1, ML = 0.01, 1.0, 0.5
    ratio = (CONSTANTS["p1"] + CONSTANTS["p2"] * ML) / (CONSTANTS["q1"] + CONSTANTS["q2"] * ML)

    def euler(x, u):
        return x + T * flexlink_rates(x, u, ML)

    def q0(eta):
        dd = eta[1] / (1 - ratio * beta1)
        x = np.array([-beta1 * eta[0], -beta1 * dd, eta[0], dd])
        y = lambda z: z[0] + beta1 * z[2]  # noqa: E731
        u = scipy.optimize.brentq(lambda v: y(euler(euler(x, v), 0.0)), -1e3, 1e3, xtol=1e-15)
        nxt = euler(x, u)
        return np.array([nxt[2], nxt[3] + ratio * nxt[1]])

    h = 1e-6
    fd = np.array([(q0(h * e) - q0(-h * e)) / (2 * h) for e in np.eye(2)]).T
    np.testing.assert_allclose(analysis("flexlink").to_dict()["zero_dynamics"]["jacobian"], fd, atol=1e-7)


def test_flexlink_regressor_is_section_4_6():
    """Section 4.6's Y and Psi' with Delta x = (x(k+1) - x(k))/T (the thesis's backward difference shifted by one)."""
    result = analysis("flexlink")
    reg = result.regressor
    assert reg.source == "mechanics"
    model = result.model
    s = {name: model.symbol(name) for name in ("r1", "r2", "r3", "p1", "p2", "q1", "q2", "D1", "D2", "k2", "phi1L", "rhoA", "Fc", "T")}
    x2n, x4n = reg.next_symbols[1], reg.next_symbols[3]
    dx2, dx4 = (x2n - x2) / s["T"], (x4n - x4) / s["T"]
    fri = s["Fc"] * sympy.tanh(50 * x2)
    # M1 contains rhoA x3^2 (eq C.11); the thesis's printed Y drops it together with the x3^2 term of m11
    Y = [
        (s["r1"] + s["rhoA"] * x3**2) * dx2 + s["p1"] * dx4 + 2 * s["rhoA"] * x2 * x3 * x4 + s["D1"] * x2 + fri - u,
        s["p1"] * dx2 + s["q1"] * dx4 + s["D2"] * x4 + s["k2"] * x3 - s["rhoA"] * x2**2 * x3,
    ]
    Psi = [
        -((s["r2"] + s["r3"] * x3**2) * dx2 + s["p2"] * dx4 + 2 * s["phi1L"] ** 2 * x2 * x3 * x4),
        -(s["p2"] * dx2 + s["q2"] * dx4 - s["phi1L"] ** 2 * x2**2 * x3),
    ]
    assert all(equivalent(a, b) for a, b in zip(reg.observation, Y))
    assert all(equivalent(a, b) for a, b in zip(reg.matrix, Psi))


def test_flexlink_constructed_internal_coordinates_are_eq_4_13():
    """Without `internal`, dtctl finds eta = (x3, x4 + (m12/m22) x2) = (x3, -c1 x2 + x4)."""
    from dtctl.analysis import analyze
    from dtctl.case.loader import case_from_spec

    case = loaded("flexlink")
    spec = case.spec.model_copy(update={"internal": None})
    result = analyze(case_from_spec(spec))
    assert result.internal.constructed and result.internal.input_free
    model = result.model
    ML, p1, p2, q1, q2 = (model.symbol(n) for n in ("ML", "p1", "p2", "q1", "q2"))
    eta = result.internal.eta
    assert equivalent(eta[0], x3)
    assert equivalent(eta[1], x4 + (p1 + p2 * ML) / (q1 + q2 * ML) * x2)
    np.testing.assert_allclose(result.to_dict()["zero_dynamics"]["jacobian"], flexlink_E(0.01, 1.0, 0.5), rtol=1e-12)


# ---------------------------------------------------------------- chapter 5

def test_ch5_zero_dynamics_is_minus_w1_over_v1():
    # section 5.6: z21(k+1) = -(w1/v1) z21(k); the y(k-1) state adds an eigenvalue 0 (section 5.2: n-1 zeros)
    result = analysis("ch5-io")
    assert result.degree.g == 1
    eig = [complex(re, im) for re, im in result.to_dict()["zero_dynamics"]["eigenvalues"]]
    assert_same_spectrum(eig, [-0.5 / 1.0, 0.0], atol=1e-12)

    # regressor of eq 5.15: y(k+1) = [y(k) y(k-1) + u(k-1), u(k)] [w1, v1]'
    reg = result.regressor
    assert len(reg.observation) == 1
    z11, z12, z21 = (sym(n) for n in ("z11", "z12", "z21"))
    assert reg.matrix.applyfunc(sympy.expand) == sympy.Matrix([[z12 * z11 + z21, u]]).applyfunc(sympy.expand)


def test_parse_is_used_for_thesis_expressions():
    # the thesis's sigmoid friction equals the tanh form used in the shipped case
    x = sym("x2")
    sigmoid = parse_expression("4.77*(2/(1 + exp(-100*x2)) - 1)", {"x2": x})
    tanh_form = parse_expression("4.77*tanh(50*x2)", {"x2": x})
    for value in (-0.3, -0.01, 0.0, 0.004, 0.2):
        assert float(sigmoid.subs(x, value)) == pytest.approx(float(tanh_form.subs(x, value)), abs=1e-12)


def test_nonsmooth_functions_do_not_break_the_json(tmp_path):
    """min/max/abs differentiate to Heaviside/sign terms: the JSON falls back to sympy's notation there."""
    import json

    from click.testing import CliRunner

    from dtctl.cli.main import cli

    path = tmp_path / "nonsmooth.yaml"
    path.write_text(
        "name: nonsmooth\nkind: discrete\nstates: [x1, x2]\ninput: u\n"
        "dynamics: {x1: '0.5*x1 + (1 + abs(x2))*u', x2: '0.2*x2 + min(x1, 1) + max(x1, -1)'}\n"
        "output: x2\ntracking: {poles: [0.5, 0.5]}\n"
    )
    result = CliRunner().invoke(cli, ["analyze", str(path), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["relative_degree"] == 2
    assert data["linearization"] == "full"
