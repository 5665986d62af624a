"""The flexible-link model builder (dtctl.models.flexlink) against thesis section 4.6 and Appendix C.

Independent computations (closed forms of the clamped-free beam, the kinetic
energy of eq C.3 by quadrature, the Christoffel terms of M, the invariant zeros
of the Euler linearization) are written out here, not taken from the builder.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
import scipy.linalg
import sympy
import yaml
from conftest import CASES

MULTIMODE = CASES  # the multi-mode cases live in cases/ (moved from cases/multimode/, issue 13)
from scipy.integrate import quad

from dtctl.analysis import analyze
from dtctl.case.expr import parse_expression
from dtctl.case.loader import load_case
from dtctl.models.flexlink import (
    FlexlinkParameters,
    assemble,
    flexlink_case,
    flexlink_case_yaml,
    mode_shapes,
)
from dtctl.symbolic.normal_form import normal_form
from dtctl.symbolic.relative_degree import relative_degree
from dtctl.testing.spectra import as_complex, assert_same_spectrum
from dtctl.tolerances import DEFAULT

L = 1.2
RHOA = 1.42 / 1.2
EI = 2.44

# Roots k_i L of cosh(kL) cos(kL) + 1 = 0 (the classical clamped-free values, 15 digits).
BETA = (1.875104068711961, 4.694091132974175, 7.854757438237613, 10.995540734875467)

# Section 4.6 as printed.
PRINTED = {
    "r1": 0.9497, "r2": 1.44, "r3": 4.00, "p1": 0.9983, "p2": 2.00, "q1": 1.5035, "q2": 4.00,
    "phi1L": 2.00, "k2": 17.45, "omega1": 3.511, "J0": 0.6797,
}


_FOLDER = {}


@pytest.fixture(scope="module", autouse=True)
def _case_folder(tmp_path_factory):
    _FOLDER["path"] = tmp_path_factory.mktemp("flexlink-builder")


@cache
def written_case(modes: int, internal=None, friction="sigmoid"):
    """The builder's YAML, written to a temporary file and loaded with dtctl's loader."""
    path = _FOLDER["path"] / f"m{modes}-{internal}-{friction}.yaml"
    path.write_text(flexlink_case_yaml(modes=modes, internal=internal, friction=friction))
    return load_case(path)


@cache
def analysis_of(modes: int, internal=None):
    if modes > 1 and internal is None:
        return analyze(load_case(MULTIMODE / f"flexlink-m{modes}.yaml"))  # the shipped file
    return analyze(written_case(modes, internal))


def invariant_zeros(modes: int, T: float = 0.01, beta1: float = 1.0, ML: float = 0.5) -> np.ndarray:
    """Zeros of the Euler linearization at the origin (= the zero-dynamics eigenvalues, g = 2).

    Written from Appendix C directly: M(0) q'' + (D + dFri/dx2(0)) q' + K q = e1 u,
    then x(k+1) = x + T (A_c x + B_c u), y = x1 + beta1 x3, and the finite generalized
    eigenvalues of the Rosenbrock pencil [[A - zI, B], [C, 0]].
    """
    model = assemble(FlexlinkParameters(payload=ML), modes)
    size = modes + 1
    M0 = model.mass_matrix(np.zeros(modes), ML)
    K = np.diag([0.0, *np.diag(model.k2)])
    D = np.diag([0.59 + 4.77 * 50.0, *model.D2])  # d/dx2 of 4.77 tanh(50 x2) at 0
    Minv = np.linalg.inv(M0)
    # state order x1 = q, x2 = q', x3 = delta1, x4 = delta1', ...
    n = 2 * size
    Ac = np.zeros((n, n))
    Bc = np.zeros((n, 1))
    for a in range(size):
        Ac[2 * a, 2 * a + 1] = 1.0
        for b in range(size):
            Ac[2 * a + 1, 2 * b] = -(Minv @ K)[a, b]
            Ac[2 * a + 1, 2 * b + 1] = -(Minv @ D)[a, b]
        Bc[2 * a + 1, 0] = Minv[a, 0]
    A = np.eye(n) + T * Ac
    B = T * Bc
    C = np.zeros((1, n))
    C[0, 0], C[0, 2] = 1.0, beta1
    pencil = np.block([[A, B], [C, np.zeros((1, 1))]])
    weight = np.block([[np.eye(n), np.zeros((n, 1))], [np.zeros((1, n + 1))]])
    alpha, beta = scipy.linalg.eig(pencil, weight, homogeneous_eigvals=True)[0]
    finite = np.abs(beta) > 1e-9 * np.abs(alpha)
    return alpha[finite] / beta[finite]  # a set: compared by matching (dtctl.testing.spectra), never sorted


def zero_eigenvalues(result) -> np.ndarray:
    # sorting the complex eigenvalues made the comparisons machine-dependent (issue 11): a conjugate pair whose real
    # parts agree to rounding sorts either way; the sets are matched instead
    return as_complex(result.to_dict()["zero_dynamics"]["eigenvalues"])


# ---------------------------------------------------------------- mode shapes (eq C.13)

def test_roots_of_the_frequency_equation():
    shapes = mode_shapes(4, L)
    assert [round(s.beta, 4) for s in shapes[:3]] == [1.8751, 4.6941, 7.8548]
    for s, b in zip(shapes, BETA):
        assert s.beta == pytest.approx(b, abs=1e-12)
        assert math.cosh(s.beta) * math.cos(s.beta) + 1 == pytest.approx(0, abs=1e-10)
        assert s.k == pytest.approx(b / L, rel=1e-15)
    # the roots do not depend on L (only k = beta / L does)
    assert [s.beta for s in mode_shapes(3, 0.7)] == [s.beta for s in shapes[:3]]


@pytest.mark.parametrize("index", [0, 1, 2, 3])
def test_mode_shapes_satisfy_the_clamped_free_boundary_conditions(index):
    shape = mode_shapes(4, L)[index]
    scale = 2 / math.sqrt(L)  # |phi| <= 2/sqrt(L) for the normalized shapes
    assert abs(shape(0.0)) < 1e-12 * scale                  # w(0) = 0
    assert abs(shape(0.0, 1)) < 1e-12 * scale * shape.k     # w'(0) = 0 (clamped)
    assert abs(shape(L, 2)) < 1e-8 * scale * shape.k**2     # w''(L) = 0 (free: no moment)
    assert abs(shape(L, 3)) < 1e-8 * scale * shape.k**3     # w'''(L) = 0 (free: no shear)
    # it solves EI phi'''' = omega^2 rhoA phi, i.e. phi'''' = k^4 phi
    x = np.linspace(0, L, 7)
    assert np.allclose(shape(x, 4), shape.k**4 * shape(x), atol=1e-9 * scale * shape.k**4)


def test_mode_shapes_are_orthonormal_and_tip_values_follow_the_closed_form():
    shapes = mode_shapes(4, L)
    gram = np.array([[quad(lambda x, a=a, b=b: a(x) * b(x), 0, L, epsabs=1e-13, limit=200)[0] for b in shapes] for a in shapes])
    assert np.abs(gram - np.eye(4)).max() < 1e-8
    for s in shapes:
        # clamped-free identity: int_0^L phi^2 dx = L phi(L)^2 / 4, so phi(L) = 2/sqrt(L) here (sign chosen > 0)
        assert s.phi_L == pytest.approx(2 / math.sqrt(L), rel=1e-10)
        assert s.phi_L == pytest.approx(s(L), rel=1e-15)
        assert s.dphi_L == pytest.approx(s(L, 1), rel=1e-15)
    model = assemble(m=4)
    assert np.abs(model.gram - np.eye(4)).max() < 1e-8


def test_stiffness_is_diagonal_and_equals_omega_squared_times_modal_mass():
    model = assemble(m=4)
    k4 = np.array([(b / L) ** 4 for b in BETA])
    # int phi''^2 = k^4 int phi^2 (two integrations by parts with the four boundary conditions)
    assert np.allclose(np.diag(model.k2), EI * k4, rtol=1e-9)
    off = model.k2 - np.diag(np.diag(model.k2))
    assert np.abs(off).max() < 1e-9 * np.diag(model.k2).max()
    assert np.allclose(model.omega, np.sqrt(EI * k4 / RHOA), rtol=1e-14)
    assert np.allclose(np.diag(model.k2), model.omega**2 * RHOA, rtol=1e-9)


# ---------------------------------------------------------------- m = 1 against section 4.6

def test_m1_numbers_against_the_printed_ones():
    t = assemble(m=1).thesis_names()
    rounded = assemble(FlexlinkParameters(link_mass=1.18 * L)).thesis_names()  # rho A = 1.18 kg/m

    # r2 = L^2: agrees.
    assert t["r2"] == pytest.approx(PRINTED["r2"], abs=1e-12)

    # J0 = rhoA L^3/3 = (1/3)(1.42)(1.2^2) = 0.6816.  Printed J0 = 0.6797 is off by -0.0019:
    # it is 1.18 * 1.2^3/3 = 0.67968, rho A rounded from 1.1833 to 1.18 kg/m.
    assert t["J0"] == pytest.approx(0.6816, abs=1e-12)
    assert t["J0"] - PRINTED["J0"] == pytest.approx(0.0019, abs=1e-9)
    assert round(rounded["J0"], 4) == PRINTED["J0"]
    # r1 = I0 + J0 = 0.27 + 0.6816 = 0.9516; printed 0.9497 carries the same -0.0019.
    assert t["r1"] == pytest.approx(0.9516, abs=1e-12)
    assert t["r1"] - PRINTED["r1"] == pytest.approx(0.0019, abs=1e-9)
    assert round(rounded["r1"], 4) == PRINTED["r1"]

    # omega1 = k1^2 sqrt(EI/rhoA) = 3.5061 rad/s; printed 3.511 is +0.0049 (0.14 %) high,
    # again rho A = 1.18: 3.5111.
    assert t["omega1"] == pytest.approx(3.5061430, abs=1e-7)
    assert PRINTED["omega1"] - t["omega1"] == pytest.approx(0.004857, abs=1e-6)
    assert round(rounded["omega1"], 3) == PRINTED["omega1"]

    # phi1(L): with int_0^L phi^2 dx = 1 (Appendix C), phi1(L) = 2/sqrt(L) = 1.8257.
    # Printed 2.00 is the shape normalized int_0^L phi^2 dx = L (then phi(L) = 2 for every mode):
    # off by the factor sqrt(L) = 1.0954.
    assert t["phi1L"] == pytest.approx(1.8257418584, abs=1e-10)
    assert t["phi1L"] * math.sqrt(L) == pytest.approx(PRINTED["phi1L"], abs=1e-12)
    # r3 = q2 = phi1(L)^2 = 4/L = 3.3333; printed 4.00 belongs to the same normalization (factor L).
    for key in ("r3", "q2"):
        assert t[key] == pytest.approx(4 / L, abs=1e-12)
        assert t[key] * L == pytest.approx(PRINTED[key], abs=1e-12)

    # k2 = EI int phi1''^2 = EI k1^4 = omega1^2 rhoA (modal mass rhoA int phi^2 = rhoA) = 14.5468.
    # Printed 17.45: the normalization int phi^2 = L multiplies k2 by L, 17.4561, printed
    # truncated (rounding gives 17.46).  Printed k2/omega1^2 = 1.4156 = 1.18 * 1.2, the modal
    # mass rhoA L of that normalization with rho A = 1.18.
    assert t["k2"] == pytest.approx(14.546762451, abs=1e-8)
    assert t["k2"] * L == pytest.approx(17.456115, abs=1e-6)
    assert t["k2"] * L - PRINTED["k2"] == pytest.approx(0.006115, abs=1e-6)
    assert PRINTED["k2"] / PRINTED["omega1"] ** 2 == pytest.approx(1.18 * L, abs=5e-4)  # 1.4156 (printed roundings)
    # normalization-free check k2/q2 = EI k1^4 L / 4 = 4.3640; printed 17.45/4 = 4.3625 (0.03 %, the truncation)
    assert t["k2"] / t["q2"] == pytest.approx(4.364029, abs=1e-6)
    assert PRINTED["k2"] / PRINTED["q2"] / (t["k2"] / t["q2"]) - 1 == pytest.approx(-3.5e-4, abs=1e-5)

    # p2 = L phi1(L) = 2 sqrt(L) = 2.1909 (2.40 with int phi^2 = L).  Printed 2.00 equals the printed
    # phi1(L): the factor L = 1.2 is missing.  Normalization-free: p2^2/q2 = L^2 = 1.44, printed 1.00.
    assert t["p2"] == pytest.approx(2 * math.sqrt(L), abs=1e-12)
    assert t["p2"] ** 2 / t["q2"] == pytest.approx(L**2, abs=1e-12)
    assert PRINTED["p2"] ** 2 / PRINTED["q2"] == pytest.approx(1.0)
    assert t["p2"] * math.sqrt(L) - PRINTED["p2"] == pytest.approx(0.4, abs=1e-12)

    # q1: eq C.11 has m22 = rhoA + M_L phi1(L)^2 + J_p phi1'(L)^2, so q1 = rhoA int phi1^2
    # + J_p phi1'(L)^2 = rhoA = 1.1833 (J_p = 0), or rhoA L = 1.42 (the link mass) with
    # int phi^2 = L.  Printed 1.5035 is neither: +0.320 (+27 %), or +0.0835 (+5.9 %) against
    # the normalization of the printed q2.  Normalization-free: q2/q1 = phi1(L)^2 / (rhoA int phi1^2)
    # = 4/(rhoA L) = 2.8169, printed 4/1.5035 = 2.6605; and k2/q1 = omega1^2: printed
    # 17.45/1.5035 gives 3.407 rad/s, not the printed 3.511.
    assert t["q1"] == pytest.approx(RHOA, abs=1e-12)
    assert PRINTED["q1"] - t["q1"] * L == pytest.approx(0.0835, abs=1e-9)
    assert t["q2"] / t["q1"] == pytest.approx(4 / 1.42, abs=1e-12)
    assert PRINTED["q2"] / PRINTED["q1"] == pytest.approx(2.660459, abs=1e-6)
    assert math.sqrt(PRINTED["k2"] / PRINTED["q1"]) == pytest.approx(3.40679, abs=1e-5)

    # p1 = U = rhoA int x phi1 dx = 0.8848 (0.9693 with int phi^2 = L); printed 0.9983 is
    # +0.1135, or +0.0290 (+3.0 %) against the normalization int phi^2 = L.  Normalization-free:
    # p1^2/q1 = 0.66162 (builder) vs 0.66286 (printed), 0.19 % apart: the printed p1 and q1 are
    # consistent with each other, for a shape normalized int phi^2 dx ~ 1.27 m (q1/rhoA = 1.2706,
    # (p1/U)^2 = 1.2729), neither Appendix C's 1 nor the L = 1.2 of phi1(L), r3, q2 and k2.
    assert t["p1"] == pytest.approx(0.88482668, abs=1e-8)
    assert t["p1"] * math.sqrt(L) == pytest.approx(0.96927907, abs=1e-8)
    assert PRINTED["p1"] - t["p1"] * math.sqrt(L) == pytest.approx(0.029021, abs=1e-6)
    assert t["p1"] ** 2 / t["q1"] == pytest.approx(0.661621, abs=1e-6)
    assert PRINTED["p1"] ** 2 / PRINTED["q1"] == pytest.approx(0.662855, abs=1e-6)
    assert PRINTED["q1"] / t["q1"] == pytest.approx(1.27056, abs=1e-5)
    assert (PRINTED["p1"] / t["p1"]) ** 2 == pytest.approx(1.27293, abs=1e-5)


def test_the_normalization_is_a_pure_rescaling_of_delta():
    # delta -> delta / s (phi -> s phi) with s^2 = int phi^2 = L gives the thesis's phi1(L), r3, q2, k2:
    # the model is the same, only the coordinate delta1 (hence y = x1 + beta1 x3) changes.
    model = assemble(m=1)
    s = math.sqrt(L)
    M = model.mass_matrix([0.0])
    S = np.diag([1.0, s])
    Ms = S @ M @ S  # mass matrix in the coordinates (q, s delta)
    assert Ms[1, 1] == pytest.approx(RHOA * L + 0.5 * 4.0)  # q1 + ML q2 with q1 = rhoA L, q2 = 4
    assert (model.k2[0, 0] * s**2) == pytest.approx(17.456115, abs=1e-6)


# ---------------------------------------------------------------- the assembly (eqs C.3, C.10, C.11)

def test_mass_matrix_is_the_kinetic_energy_of_eq_C3():
    params = FlexlinkParameters(payload=0.7, payload_inertia=0.02)
    model = assemble(params, 3)
    rng = np.random.default_rng(7)
    for _ in range(3):
        qd, delta, deltad = rng.normal(), 0.05 * rng.normal(size=3), rng.normal(size=3)
        def w(x, delta=delta):
            return sum(d * s(x) for d, s in zip(delta, model.modes))

        def wd(x, deltad=deltad):
            return sum(d * s(x) for d, s in zip(deltad, model.modes))

        def density(x, qd=qd):  # (C.2): |V(x)|^2 = (x^2 + w^2) q'^2 + w'^2 + 2 x q' w'  (w' = dw/dt here)
            return ((x**2 + w(x) ** 2) * qd**2 + wd(x) ** 2 + 2 * x * qd * wd(x)) * RHOA

        link = quad(density, 0, L, epsabs=1e-13)[0]
        tip = params.payload * ((L**2 + w(L) ** 2) * qd**2 + wd(L) ** 2 + 2 * L * qd * wd(L))
        slope_rate = sum(d * s.dphi_L for d, s in zip(deltad, model.modes))
        energy = 0.5 * (params.hub_inertia * qd**2 + link + tip + params.payload_inertia * (qd + slope_rate) ** 2)
        v = np.array([qd, *deltad])
        assert 0.5 * v @ model.mass_matrix(delta, params.payload) @ v == pytest.approx(energy, rel=1e-10)


def test_h_terms_are_the_christoffel_terms_of_the_mass_matrix():
    mech = written_case(2).model.mechanics
    q, v = sympy.Matrix(mech.positions), sympy.Matrix(mech.velocities)
    M = mech.mass
    kinetic = (v.T * M * v)[0] / 2
    # Lagrange: d/dt(M v) - dT/dq = M v' + (dM/dt) v - dT/dq, so h = (dM/dt) v - dT/dq
    mdot = sum((M.diff(qk) * vk for qk, vk in zip(q, v)), sympy.zeros(3, 3))
    c = mdot * v - sympy.Matrix([kinetic]).jacobian(q).T
    model = written_case(2).model
    sym = model.symbol
    x2 = sym("x2")
    linear = sympy.Matrix([
        sym("D1") * x2 + sym("Fc") * sympy.tanh(50 * x2),
        sym("D2") * sym("x4") + sym("k2_1") * sym("x3"),
        sym("D2") * sym("x6") + sym("k2_2") * sym("x5"),
    ])
    residual = (mech.forces - linear - c).applyfunc(sympy.expand)
    assert residual == sympy.zeros(3, 1)


def test_first_mode_numbers_do_not_depend_on_the_number_of_modes():
    one = assemble(m=1)
    for m in (2, 3):
        more = assemble(m=m)
        assert more.thesis_names() == one.thesis_names()
        assert more.modes[0] == one.modes[0]
        assert more.k2[0, 0] == one.k2[0, 0] and more.U[0] == one.U[0] and more.gram[0, 0] == one.gram[0, 0]
        constants = flexlink_case(modes=m)["constants"]
        for key, value in flexlink_case(modes=1)["constants"].items():
            assert constants[key] == value, key


# ---------------------------------------------------------------- case files

def test_yaml_is_deterministic_and_reads_back_as_the_case():
    for m in (1, 2):
        text = flexlink_case_yaml(modes=m)
        assert text == flexlink_case_yaml(modes=m)
        assert yaml.safe_load(text) == flexlink_case(modes=m)
        assert text.startswith(f"# Generated by `dtctl case flexlink --modes {m}`")
    case = flexlink_case(modes=3)
    assert case["name"] == "flexlink-m3"
    assert case["states"] == [f"x{i}" for i in range(1, 9)]
    assert case["mechanics"]["positions"] == ["x1", "x3", "x5", "x7"]
    assert case["mechanics"]["velocities"] == ["x2", "x4", "x6", "x8"]
    assert case["mechanics"]["input_map"] == [1, 0, 0, 0]
    assert case["output"] == "x1 + beta1*x3"
    assert case["parameters"] == {"ML": {"value": 0.5, "unknown": True, "bounds": [0.0, 2.0]}}
    assert "internal" not in case and flexlink_case(modes=1)["internal"] == ["x3", "-c1*x2 + x4"]
    assert flexlink_case(modes=2, name="my-link", beta1=1.2, design_T=0.005)["design"] == {"T": 0.005, "beta1": 1.2}


@pytest.mark.parametrize("m", [2, 3])
def test_shipped_case_files_are_the_builders_output(m):
    assert (MULTIMODE / f"flexlink-m{m}.yaml").read_text() == flexlink_case_yaml(modes=m)


def test_tip_output_is_eq_4_4():
    model = written_case(2).model
    sym = model.symbol
    expected = sym("x1") + (sym("phi1L") * sym("x3") + sym("phi2L") * sym("x5")) / sym("Llink")
    assert sympy.expand(model.outputs["yt"] - expected) == 0


def test_friction_models():
    names = {n: sympy.Symbol(n, real=True) for n in ("x2", "Fc", "Fcp", "Fcn")}
    x2 = names["x2"]
    sigmoid = parse_expression(flexlink_case(modes=1)["definitions"]["fri"], names).subs(names["Fc"], 4.77)
    for value in (-0.3, -0.01, 0.0, 0.004, 0.2):  # 4.77 [2/(1 + exp(-100 x2)) - 1] as printed
        assert float(sigmoid.subs(x2, value)) == pytest.approx(4.77 * (2 / (1 + math.exp(-100 * value)) - 1), abs=1e-12)
    asym = parse_expression(flexlink_case(modes=1, friction="asymmetric")["definitions"]["fri"], names)
    asym = asym.subs({names["Fcp"]: 4.8, names["Fcn"]: 4.55})
    assert float(asym.subs(x2, 0)) == 0.0  # the origin stays an equilibrium
    assert float(asym.subs(x2, 1)) == pytest.approx(4.8, abs=1e-12)  # section 6.2: 4.8 N m for q' > 0
    assert float(asym.subs(x2, -1)) == pytest.approx(-4.55, abs=1e-12)  # 4.55 N m for q' < 0
    assert float(sympy.diff(asym, x2).subs(x2, 0)) == pytest.approx(50 * (4.8 + 4.55) / 2)
    assert written_case(1, None, "asymmetric").model.n == 4  # loads


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        flexlink_case(modes=0)
    with pytest.raises(ValueError):
        flexlink_case(payload=2.5)
    with pytest.raises(ValueError):
        flexlink_case(friction="viscous")
    with pytest.raises(ValueError):
        assemble(FlexlinkParameters(D2=[0.4]), 2)
    assert list(assemble(FlexlinkParameters(D2=[0.4, 0.3, 0.2]), 2).D2) == [0.4, 0.3]


# ---------------------------------------------------------------- analysis of the built cases

def test_m1_case_analyzes_and_its_zero_dynamics_is_eq_4_47():
    result = analysis_of(1)
    assert result.degree.g == 2
    t = assemble(m=1).thesis_names()
    T, beta1, ML, D2 = 0.01, 1.0, 0.5, 0.4
    m12, m22 = t["p1"] + t["p2"] * ML, t["q1"] + t["q2"] * ML
    a = 1 - m12 / m22 * beta1
    E = np.array([[1, T / a], [-T * t["k2"] / m22, 1 - T * D2 / (a * m22)]])  # eq 4.47
    assert np.allclose(np.asarray(result.zero_verdict.jacobian, dtype=float), E, atol=1e-10)
    assert_same_spectrum(zero_eigenvalues(result), np.linalg.eigvals(E), atol=1e-10)
    assert_same_spectrum(zero_eigenvalues(result), invariant_zeros(1), atol=1e-9)
    assert result.zero_verdict.minimum_phase


def test_m2_case_analyzes_with_constructed_internal_coordinates():
    result = analysis_of(2)
    data = result.to_dict()
    assert data["relative_degree"] == 2
    assert data["internal_constructed"] is True and data["internal_input_free"] is True
    assert data["diffeomorphism_rank"] == 6
    zeros = invariant_zeros(2)
    assert_same_spectrum(zero_eigenvalues(result), zeros, atol=1e-9)
    # With two modes the Euler model at T = 0.01 is not minimum phase: forward Euler maps each
    # continuous zero s to 1 + T s, outside the unit circle when T > -2 Re(s)/|s|^2; the
    # second-mode zero pair (s ~ -0.36 +- 20 j) needs T < 1.8 ms (cf. eq 4.48, T < D2/k2).
    assert not data["zero_dynamics"]["minimum_phase"]
    assert data["zero_dynamics"]["spectral_radius"] == pytest.approx(1.01626, abs=1e-5)
    continuous = (zeros - 1) / 0.01
    bound = min(-2 * s.real / abs(s) ** 2 for s in continuous)
    assert 1.7e-3 < bound < 1.9e-3
    assert np.abs(invariant_zeros(2, T=0.9 * bound)).max() < 1 < np.abs(invariant_zeros(2, T=1.1 * bound)).max()


def test_m2_given_internal_coordinates_of_eq_4_13_agree():
    result = analysis_of(2, True)
    data = result.to_dict()
    assert data["internal_constructed"] is False and data["internal_input_free"] is True
    assert data["diffeomorphism_rank"] == 6
    assert_same_spectrum(zero_eigenvalues(result), zero_eigenvalues(analysis_of(2)), atol=1e-10)


def test_m3_case_loads_and_has_relative_degree_2():
    case = load_case(MULTIMODE / "flexlink-m3.yaml")
    assert case.name == "flexlink-m3" and case.model.n == 8
    degree = relative_degree(case.model, DEFAULT)
    assert degree.g == 2
    assert normal_form(case.model, degree, DEFAULT).affine
    zeros = invariant_zeros(3)
    assert len(zeros) == 6
    assert np.abs(zeros).max() > 1  # the third mode makes it worse (T < D2/k2_3 = 9e-5 s territory)


def test_m3_case_full_analysis():
    # seconds since dtctl.symbolic.exact (it ran for more than 15 minutes before)
    result = analysis_of(3)
    data = result.to_dict()
    assert result.degree.g == 2
    assert data["internal_constructed"] and data["internal_input_free"] and data["diffeomorphism_rank"] == 8
    assert data["internal"][:3] == ["x7", "x5", "x3"]  # the modal positions, then d delta/dt - c dq/dt
    assert data["regressor"]["source"] == "mechanics"
    assert_same_spectrum(zero_eigenvalues(result), invariant_zeros(3), atol=1e-9)
    # the other three coordinates are eq 4.13 for m modes: d delta_i/dt - c_i dq/dt with
    # c = -M3^-1 m2 (m2 = U + L M_L Phi(L), M3 = rhoA I + M_L Phi(L) Phi(L)^T), numerically
    model = result.model
    built = assemble(m=3)
    c = -np.linalg.solve(built.M3_0 + 0.5 * built.M3_ML, built.m2_0 + 0.5 * built.m2_ML)
    x2 = model.symbol("x2")
    values = {s: sympy.Float(v, 30) for s, v in model.values.items()}
    for i, (eta, v) in enumerate(zip(result.internal.eta[3:], ("x4", "x6", "x8"))):
        assert sympy.diff(eta, model.symbol(v)) == 1
        assert float(sympy.diff(eta, x2).xreplace(values)) == pytest.approx(-c[i], rel=1e-9)  # 12-digit constants
    # T = 0.01 is far from minimum phase with three modes (README: radius 1.123)
    assert data["zero_dynamics"]["spectral_radius"] == pytest.approx(np.abs(invariant_zeros(3)).max(), abs=1e-9)
    assert data["zero_dynamics"]["spectral_radius"] == pytest.approx(1.123, abs=5e-4)


def test_m3_given_internal_coordinates_of_eq_4_13_agree():
    result = analysis_of(3, True)
    data = result.to_dict()
    assert data["internal_constructed"] is False and data["internal_input_free"] is True
    assert data["diffeomorphism_rank"] == 8
    assert_same_spectrum(zero_eigenvalues(result), zero_eigenvalues(analysis_of(3)), atol=1e-10)


def test_case_flexlink_cli_prints_the_builder_yaml():
    from click.testing import CliRunner

    from dtctl.cli.main import cli

    result = CliRunner().invoke(cli, ["case", "flexlink", "--modes", "2"])
    assert result.exit_code == 0, result.output
    assert result.stdout == flexlink_case_yaml(modes=2)
    bad = CliRunner().invoke(cli, ["case", "flexlink", "--modes", "0"])
    assert bad.exit_code == 2
