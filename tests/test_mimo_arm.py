"""The arm builder (dtctl/models/arm.py): the flexible arm's equations against independent facts."""

from __future__ import annotations

import numpy as np
import pytest
import sympy
from test_mimo_analysis import textbook_mass

from dtctl.models.arm import ArmParameters, arm_equations
from dtctl.models.flexlink import mode_shapes


@pytest.fixture(scope="module")
def elbow_flexible():
    return arm_equations(links=2, flexible=1, modes=1)


def test_rigid_block_of_the_flexible_arm_at_zero_deflection_is_the_textbook_mass(elbow_flexible):
    eq = elbow_flexible
    values = {sympy.Symbol(k, real=True): v for k, v in eq.constants.items()}
    q2, e, ML = (sympy.Symbol(n, real=True) for n in ("q2", "e2_1", "ML"))
    rng = np.random.default_rng(7)
    for _ in range(4):
        angle, payload = rng.uniform(-2, 2), rng.uniform(0, 2)
        point = {**values, q2: angle, e: 0, ML: payload}
        block = np.array(eq.mass[:2, :2].xreplace(point).evalf(20).tolist(), dtype=float)
        # with delta = 0 the flexible link is the rigid rod (int rhoA x^a dx): 1e-12 relative is rounding
        np.testing.assert_allclose(block, textbook_mass(angle, eq.constants, payload), rtol=1e-12)


def test_modal_mass_and_stiffness_of_the_flexible_link(elbow_flexible):
    eq = elbow_flexible
    p = ArmParameters()
    shape = mode_shapes(1, p.lengths[1])[0]
    values = {sympy.Symbol(k, real=True): v for k, v in eq.constants.items()}
    ML = sympy.Symbol("ML", real=True)
    m33 = float(eq.mass[2, 2].xreplace({**values, ML: 0.7, sympy.Symbol("e2_1", real=True): 0, sympy.Symbol("q2", real=True): 0}))
    # int rhoA phi^2 dx = rhoA (normalization int phi^2 = 1) plus the payload's M_L phi(L)^2
    assert m33 == pytest.approx(p.masses[1] / p.lengths[1] + 0.7 * shape.phi_L**2, rel=1e-10)
    # the elastic force is EI k^4 delta: omega^2 = EI k^4 / rhoA (Appendix C)
    e = sympy.Symbol("e2_1", real=True)
    stiffness = float(sympy.diff(eq.forces[2], e).xreplace({**values, ML: 0, e: 0, **{s: 0 for s in eq.positions + eq.velocities if s != e}}))
    assert stiffness == pytest.approx(p.EI[1] * shape.k**4, rel=1e-10)
    # torques enter the joints only: G = [I; 0]
    assert eq.input_map.tolist() == [[1, 0], [0, 1], [0, 0]]
