"""Several inputs and outputs (issue 17): vector relative degree, decoupling matrix, dynamic extension.

The rigid two-link arm of ``cases/arm2-rigid.yaml`` (derived by
sympy.physics.mechanics in dtctl/models/arm.py) is checked against the
textbook two-link mass matrix and Coriolis terms written out here by hand
(uniform rods, elbow motor of mass mh and inertia J2, hub inertia J1, payload
ML at the tip, relative joint angles, joint damping Dj; e.g. Spong, Hutchinson
and Vidyasagar, Robot Modeling and Control, section 7.4.1, with the rods'
centres of mass at l_i / 2 and inertias m_i l_i^2 / 12).
"""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
import sympy
from click.testing import CliRunner
from conftest import CASES

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.cli.main import cli
from dtctl.errors import AnalysisError, CaseError


@pytest.fixture(scope="module")
def rigid():
    case = load_case(CASES / "arm2-rigid.yaml")
    return case, analyze(case)


def textbook_mass(q2, c, ML):
    """M(q) of the two-link arm, written out independently of sympy.physics.mechanics."""
    l1, l2, m1, m2, mh, J1, J2 = (c[k] for k in ("l1", "l2", "m1", "m2", "mh", "J1", "J2"))
    cos = np.cos(q2)
    m22 = J2 + m2 * l2**2 / 3 + ML * l2**2
    m12 = m22 + (m2 * l1 * l2 / 2 + ML * l1 * l2) * cos
    m11 = J1 + m1 * l1**2 / 3 + (m2 + mh + ML) * l1**2 + 2 * (m2 * l1 * l2 / 2 + ML * l1 * l2) * cos + m22
    return np.array([[m11, m12], [m12, m22]])


def textbook_forces(q2, w1, w2, c, ML):
    """C(q, qdot) qdot + joint damping: H = (m2 l1 l2 / 2 + ML l1 l2) sin q2."""
    H = (c["m2"] * c["l1"] * c["l2"] / 2 + ML * c["l1"] * c["l2"]) * np.sin(q2)
    return np.array([-H * (2 * w1 * w2 + w2**2) + c["Dj"] * w1, H * w1**2 + c["Dj"] * w2])


def test_rigid_arm_vector_relative_degree_is_two_two(rigid):
    case, result = rigid
    assert result.degree.degrees == (2, 2)
    data = result.to_dict()
    assert data["relative_degree"] == [2, 2]
    assert data["linearization"] == "full" and data["internal"] == []
    assert data["decoupling_rank"] == 2 and data["dynamic_extension"] is None


def test_rigid_arm_decoupling_matrix_is_T2_times_inverse_mass(rigid):
    case, result = rigid
    model = case.model
    sym = {s.name: s for s in (*model.states, *model.parameters, *model.constants, *model.design)}
    constants = {s.name: v for s, v in model.values.items() if s in model.constants}
    args = [sym[n] for n in ("q1", "q2", "w1", "w2", "ML", "T")]
    fixed = {s: v for s, v in model.values.items() if s in model.constants}
    D = sympy.lambdify(args, result.decoupling.matrix.xreplace(fixed), "numpy")
    A = sympy.lambdify(args, result.decoupling.A.xreplace(fixed), "numpy")
    rng = np.random.default_rng(17)
    for _ in range(8):
        q1, q2, w1, w2 = rng.uniform(-2, 2, 4)
        ML, T = rng.uniform(0, 2), rng.uniform(1e-3, 0.1)
        Minv = np.linalg.inv(textbook_mass(q2, constants, ML))
        # Euler model: q(k+2) = q + 2 T w + T^2 M^-1 (u - F): D = T^2 M^-1, A = q + 2 T w - T^2 M^-1 F
        # (rounding only: the entries are O(1) rational functions; 1e-12 relative)
        np.testing.assert_allclose(np.array(D(q1, q2, w1, w2, ML, T), dtype=float), T**2 * Minv, rtol=1e-12, atol=1e-16)
        expected_A = np.array([q1, q2]) + 2 * T * np.array([w1, w2]) - T**2 * Minv @ textbook_forces(q2, w1, w2, constants, ML)
        np.testing.assert_allclose(np.array(A(q1, q2, w1, w2, ML, T), dtype=float).ravel(), expected_A, rtol=1e-12, atol=1e-14)


def test_rigid_arm_decoupling_at_equilibrium_and_condition_number(rigid):
    case, result = rigid
    constants = {s.name: v for s, v in case.model.values.items() if s in case.model.constants}
    T = case.model.values[case.model.symbol("T")]
    ML = case.model.values[case.model.symbol("ML")]
    expected = T**2 * np.linalg.inv(textbook_mass(0.0, constants, ML))
    np.testing.assert_allclose(result.decoupling.at_equilibrium, expected, rtol=1e-12)
    assert result.decoupling.condition == pytest.approx(np.linalg.cond(expected), rel=1e-9)


def test_rigid_arm_stacked_tracking_design(rigid):
    _, result = rigid
    t = result.tracking
    # (z - 0.8)^2 = z^2 - 1.6 z + 0.64 per channel; the stacked Lyapunov solution (scipy) is block diagonal
    assert [list(c.alpha) for c in t.channels] == [pytest.approx([-1.6, 0.64])] * 2
    np.testing.assert_allclose(t.Lambda[:2, :2], t.channels[0].Lambda, rtol=1e-9)
    np.testing.assert_allclose(t.Lambda[:2, 2:], 0.0, atol=1e-9)
    assert t.residual < 1e-9


def test_rigid_arm_regressor_is_multi_output(rigid):
    case, result = rigid
    reg = result.regressor
    assert reg.source == "mechanics" and reg.observation.shape == (2, 1) and reg.matrix.shape == (2, 1)
    # Y = M1 dv + F11 - u, Psi' = -(M2 dv + F12): at rest, dv = e1 / T and Psi'/(-1/T) is the payload column of M
    model = case.model
    x = {s: 0 for s in model.states}
    names = {s.name: s for s in reg.next_symbols}
    T = model.values[model.symbol("T")]
    point = {**{s: v for s, v in model.values.items()}, **x, names["w1_next"]: T, names["w2_next"]: 0}
    column = np.array([float(e.xreplace(point)) for e in reg.matrix[:, 0]])
    c = {s.name: v for s, v in model.values.items() if s in model.constants}
    dM = textbook_mass(0.0, c, 1.0) - textbook_mass(0.0, c, 0.0)  # M is affine in ML
    np.testing.assert_allclose(column, -dM[:, 0], rtol=1e-12)


def test_analyze_json_and_summary_of_a_mimo_case():
    runner = CliRunner()
    result = runner.invoke(cli, ["analyze", str(CASES / "arm2-rigid.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["relative_degree"] == [2, 2] and data["m"] == 2
    assert len(data["decoupling_matrix"]) == 2 and all(len(row) == 2 for row in data["decoupling_matrix"])
    summary = runner.invoke(cli, ["analyze", str(CASES / "arm2-rigid.yaml")])
    assert summary.exit_code == 0 and "relative degrees g = [2, 2]" in summary.stdout


def test_case_arm_writes_the_shipped_rigid_case():
    result = CliRunner().invoke(cli, ["case", "arm", "--links", "2", "--flexible", "0"])
    assert result.exit_code == 0, result.output
    assert result.stdout == (CASES / "arm2-rigid.yaml").read_text()


DISCRETE = """\
name: {name}
kind: discrete
states: [x1, x2, x3]
inputs: [u1, u2]
dynamics:
{dynamics}
output: [x1, x2]
tracking:
  poles: {poles}
"""


def write_case(tmp_path, name, dynamics, poles="[[0.5], [0.5]]"):
    body = textwrap.indent(textwrap.dedent(dynamics).strip(), "  ")
    path = tmp_path / f"{name}.yaml"
    path.write_text(DISCRETE.format(name=name, dynamics=body, poles=poles))
    return path


def test_singular_decoupling_is_extended_by_an_input_delay(tmp_path):
    # y1(k+1) = u1 + x3, y2(k+1) = u1: D = [[1, 0], [1, 0]] is singular (u2 reaches no output first).
    # Delaying u1 (z(k+1) = u1): y1(k+2) = u1 + u2, y2(k+2) = u1, D = [[1, 1], [1, 0]], degrees (2, 2) = n + 1.
    path = write_case(tmp_path, "singular-ext", "x1: u1 + x3\nx2: u1\nx3: u2", poles="[[0.5, 0.5], [0.5, 0.5]]")
    result = analyze(load_case(path))
    assert result.original_decoupling.rank == 1
    assert result.extension.delayed == ("u1",)
    assert result.degree.degrees == (2, 2) and result.model.n == 4
    np.testing.assert_allclose(result.decoupling.at_equilibrium, [[1, 1], [1, 0]], atol=1e-12)
    assert "dynamic extension applied" in result.to_dict()["dynamic_extension"]["message"]


def test_singular_decoupling_without_remedy_is_refused(tmp_path):
    # y1 and y2 see only u1 + u2, at every horizon: the outputs are not independent; no delay helps
    path = write_case(tmp_path, "singular-no", "x1: x3 + u1 + u2\nx2: x3 + u1 + u2\nx3: 0.5*x3")
    with pytest.raises(AnalysisError, match=r"singular at the equilibrium \(rank 1 < m = 2\)"):
        analyze(load_case(path))
    result = CliRunner().invoke(cli, ["analyze", str(path)])
    assert result.exit_code == 1 and "no dynamic extension" in result.output and "Traceback" not in result.output


def test_mimo_zero_dynamics_jacobian_of_a_linear_case(tmp_path):
    # y1 = x1, y2 = x2 with degree 1 each; on y = 0 the internal state x3 follows x3(k+1) = 0.7 x3 + 0.2 x1 - u2 ...
    # The law u = -D^-1 A with A = (0.3 x3, x3), D = [[1, 0], [0, 1]] gives x3(k+1) = 0.7 x3 + 0.4 u1 with
    # u1 = -0.3 x3: the zero dynamics' Jacobian is 0.7 - 0.12 = 0.58 (worked by hand).
    path = write_case(tmp_path, "zd", "x1: u1 + 0.3*x3\nx2: u2 + x3\nx3: 0.7*x3 + 0.4*u1")
    # eta = x3 is not input free; dtctl constructs eta = x3 - 0.4 x1 (annihilates both input directions)
    result = analyze(load_case(path))
    assert result.degree.degrees == (1, 1)
    eta = result.internal.eta
    assert len(eta) == 1 and sympy.expand(eta[0] - (result.model.states[2] - sympy.Rational(2, 5) * result.model.states[0])) == 0
    assert result.internal.input_free
    # in eta = x3 - 0.4 x1 on x1 = 0: eta(k+1) = 0.7 x3 + 0.4 u1 - 0.4 (u1 + 0.3 x3) = 0.58 eta
    np.testing.assert_allclose(result.zero_verdict.jacobian, [[0.58]], atol=1e-12)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("output: [x1, x2]", "output: [x1]"), "'output' must be a list of 2 expressions"),
        (("  poles: [[0.5], [0.5]]", "  poles: [0.5, 0.5]"), "list of 2 lists of poles"),
        (("inputs: [u1, u2]", "input: u1\ninputs: [u1, u2]"), "exactly one of 'input'"),
    ],
)
def test_mimo_shape_errors_name_the_key(tmp_path, edit, message):
    path = write_case(tmp_path, "shape", "x1: u1\nx2: u2\nx3: 0.5*x3")
    path.write_text(path.read_text().replace(*edit))
    with pytest.raises(CaseError, match=message):
        load_case(path)


def test_siso_cases_keep_integer_relative_degrees():
    data = json.loads(CliRunner().invoke(cli, ["analyze", str(CASES / "ch3-partial.yaml"), "--json"]).stdout)
    assert data["relative_degree"] == 2 and "decoupling_matrix" not in data
