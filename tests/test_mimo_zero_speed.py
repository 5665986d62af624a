"""The zero-dynamics Jacobian of a mechanical MIMO case, solved in the fraction field (issue 13, docs/mimo.md).

``dtctl.symbolic.mimo_internal._exact_linearization`` gives Phi, Gamma of
:func:`dtctl.symbolic.mimo_internal.linearization` with M_e^-1 F_x and M_e^-1 G
solved by ``DomainMatrix.lu_solve`` in QQ(ML, T, beta1, beta2) instead of
sympy's ``LUsolve`` and ``cancel`` of every entry (11 of the elbow-flexible
arm's 14 CPU-seconds of ``analyze``).  Both are exact, so they must be the same
rational functions: checked here by exact evaluation at random rational
points (two rational functions of total degree d that differ agree at a random
point of a box of N values per coordinate with probability at most d / N,
Schwartz-Zippel; with N = 10**6 and d < 30 five points leave a chance below
1e-20).
"""

from __future__ import annotations

import random

import pytest
import sympy
from conftest import CASES

from dtctl.case.loader import load_case
from dtctl.symbolic import mimo_internal


@pytest.fixture(scope="module")
def flexible():
    return load_case(CASES / "mimo" / "arm2-flexible.yaml").model


def _field_value(element, field, point):
    """A field element (DomainMatrix entry) as a sympy expression, evaluated exactly at ``point``."""
    return field.to_sympy(element).xreplace(point)


@pytest.mark.parametrize("q2", [0.0, 0.3])
def test_exact_linearization_equals_the_sympy_one_at_random_rational_points(flexible, q2):
    # q2 = 0.3: cos(3/10) enters the mass matrix at rest (its sin(q2) terms multiply e2_1 = 0); both routes
    # (and the original cancel route's DomainMatrix.from_Matrix) treat it as a generator of the field, so the
    # entries must agree as rational functions of (ML, T, cos(3/10)) too; beta2 is in the outputs only
    import dataclasses

    model = dataclasses.replace(flexible, equilibrium=tuple(q2 if x.name == "q2" else v for x, v in zip(flexible.states, flexible.equilibrium)))
    point = mimo_internal._at_equilibrium(model)
    exact = mimo_internal._exact_linearization(model, point)
    assert exact is not None
    Phi_d, Gamma_d = exact
    Phi, Gamma = mimo_internal.linearization(model)  # sympy's LUsolve, not cancelled (cheap to build)
    generators = sorted(Phi.free_symbols | Gamma.free_symbols, key=lambda s: s.name)
    assert {s.name for s in generators} <= {"ML", "T", "beta1", "beta2"}
    generators += sorted((Phi.atoms(sympy.sin, sympy.cos) | Gamma.atoms(sympy.sin, sympy.cos)), key=str)
    assert len(generators) == (2 if q2 == 0.0 else 3)
    rng = random.Random(13)
    for _ in range(5):
        at = {g: sympy.Rational(rng.randint(1, 10**6), 10**6) for g in generators}
        for dm, sm in ((Phi_d, Phi), (Gamma_d, Gamma)):
            assert dm.shape == sm.shape
            for i in range(sm.rows):
                for j in range(sm.cols):
                    assert _field_value(dm[i, j].element, dm.domain, at) == sm[i, j].xreplace(at), (i, j)


def test_shipped_zero_dynamics_jacobian_entries(flexible):
    # the analysis' Jacobian at the case's values: (1, -T/beta2) in the first row (eta1 = e2_1, eta2 = w2:
    # e2_1(k+1) = e2_1 + T w2 and on y2 = q2 + beta2 e2_1 = 0 ... the row the output re-definition fixes),
    # and the frontier of docs/mimo.md: at beta2 = -0.5, ML = 0.3 the determinant's zero in T is Dm/K2_1
    from dtctl.symbolic.mimo import vector_relative_degree
    from dtctl.tolerances import DEFAULT

    model = flexible
    degree = vector_relative_degree(model, DEFAULT)
    internal = mimo_internal.mimo_internal_coordinates(model, degree.flat_xi, DEFAULT)
    J = mimo_internal.mimo_zero_dynamics_jacobian(model, degree.degrees, internal.eta)
    T, beta2 = model.symbol("T"), model.symbol("beta2")
    assert sympy.simplify(J[0, 0] - 1) == 0 and sympy.simplify(J[0, 1] + T / beta2) == 0
    # det J = 1 at T* = Dm / K2_1 (a complex pair on the unit circle: |z|^2 = det J), the frontier of docs/mimo.md
    values = {s: sympy.Rational(repr(v)) for s, v in model.values.items() if s.name not in ("T",)}
    det = sympy.cancel(J.det().xreplace(values))
    t_star = sympy.Rational(repr(model.values[model.symbol("Dm")])) / sympy.Rational(repr(model.values[model.symbol("K2_1")]))
    assert sympy.nsimplify(det.xreplace({T: t_star})) == 1
