"""The exact arithmetic that makes the multi-mode flexible link analyzable in seconds.

dtctl.symbolic.exact evaluates values and first derivatives in a fraction
field; internal.py samples the input direction fraction-free and takes its
null space in sympy's polynomial domains; regressor.py rules out affinity by
an exact second difference.  Each route is checked here against the plain
sympy computation it replaces (sympy.diff + substitution + cancel,
Matrix.nullspace, the symbolic route of the zero-dynamics Jacobian): the
results must be *identical* expressions, not merely close numbers.
"""

from __future__ import annotations

import pytest
import sympy
from conftest import CASES, loaded

from dtctl.case.loader import load_case
from dtctl.symbolic import internal, regressor, zero_dynamics
from dtctl.symbolic.exact import ExactPoint, NotRational, fraction_field
from dtctl.symbolic.normal_form import normal_form
from dtctl.symbolic.relative_degree import probe_center, relative_degree
from dtctl.tolerances import DEFAULT

MULTIMODE = CASES  # the multi-mode cases live in cases/ (moved from cases/multimode/, issue 13)

x, y, a, b = sympy.symbols("x y a b", real=True)


def _pieces(path_or_name):
    case = loaded(path_or_name) if isinstance(path_or_name, str) else load_case(path_or_name)
    model = case.model
    degree = relative_degree(model, DEFAULT)
    form = normal_form(model, degree, DEFAULT)
    eta = internal.internal_coordinates(model, form.xi, DEFAULT).eta
    return model, form, eta


# ---------------------------------------------------------------- dtctl.symbolic.exact

EXPRESSIONS = [
    (x * y + a) / (1 + a * x**2),
    1 / (1 / (x + a) + 1 / (y - b)) + x**3 * b,
    sympy.tanh(50 * y) * a + x / (a + b * x) ** 2,
    (x + a * y) ** -3 + sympy.exp(x) * b,
]


@pytest.mark.parametrize("expr", EXPRESSIONS)
def test_gradient_equals_sympy_diff_then_substitution(expr):
    # at x = 1/3, y = 0: tanh(0) and exp(1/3)?  exp(1/3) is irrational: that case must refuse
    point = {x: sympy.Rational(1, 3), y: sympy.Integer(0)}
    exact = ExactPoint(point, (x, y), {a, b})
    try:
        gradient = exact.gradient(expr)
    except NotRational:
        assert expr.has(sympy.exp)  # exp(1/3) is not rational: the exact route says so
        return
    for var, derivative in zip((x, y), gradient):
        expected = sympy.cancel(sympy.diff(expr, var).xreplace(point))
        assert exact.to_sympy(derivative) == expected  # identical canonical forms, not just equal values
    assert exact.to_sympy(exact.value(expr)) == sympy.cancel(expr.xreplace(point))


def test_values_are_computed_only_where_a_derivative_needs_them():
    # d/du of v + T (u - tanh(50 v))/m needs no value of the tanh (irrational at v = 1/7)
    u, v, T, m = sympy.symbols("u v T m")
    expr = v + T * (u - sympy.tanh(50 * v)) / m
    exact = ExactPoint({u: 0, v: sympy.Rational(1, 7)}, (u,), {T, m})
    assert exact.to_sympy(exact.gradient(expr)[0]) == T / m
    with pytest.raises(NotRational):
        exact.value(expr)
    with pytest.raises(NotRational):
        ExactPoint({v: 0}, (v,), {a}).gradient(sympy.sin(a) * v)  # a function of a free symbol
    with pytest.raises(NotRational):
        ExactPoint({v: 2}, (v,), ()).gradient(sympy.sqrt(v))  # a non-integer power
    assert fraction_field(()) == sympy.QQ


# ---------------------------------------------------------------- null space and sampled directions

def _normalized(vectors):
    out = []
    for vector in vectors:
        vector = vector.applyfunc(sympy.cancel)
        pivot = [c for c in vector if c != 0][-1]
        out.append((vector / pivot).applyfunc(sympy.cancel))
    return out


@pytest.mark.parametrize(
    "columns",
    [
        sympy.Matrix([[1, a], [b, 0], [a + b, a * b], [0, 1 / (a - b)], [a**2, b]]),  # rational: the fraction field
        sympy.Matrix([[1, a, 2], [b, 0, 2 * b], [a + b, a * b, 2 * (a + b)], [0, a - b, 0], [a**2, b, 2 * a**2]]),  # polynomial, rank 2: the ring
    ],
)
def test_annihilators_match_sympy_nullspace(columns):
    assert _normalized(internal.annihilators(columns)) == _normalized(columns.T.nullspace())


def test_mechanical_samples_span_the_same_null_space_as_the_map():
    model = load_case(MULTIMODE / "flexlink-m2.yaml").model
    points = [{s: sympy.Rational(i + 2, 7 + offset) for i, s in enumerate((*model.states, model.input))} for offset in range(3)]
    fast = internal.sampled_directions(model, points)  # route 1: M(x_s) w = det G, fraction-free
    # route 2, independent of the mechanics: dF/du of the map itself, evaluated exactly
    direction = sympy.diff(model.f, model.input)
    columns = []
    for point in points:
        exact = ExactPoint(point, (), direction.free_symbols - set(point))
        columns.append([exact.to_sympy(exact.value(entry)) for entry in direction])
    slow = sympy.Matrix(columns).T
    # each column may carry its own nonzero scale (the determinant): columns are parallel ...
    for j in range(len(points)):
        ratios = {sympy.cancel(fast[i, j] / slow[i, j]) for i in range(model.n) if slow[i, j] != 0}
        assert len(ratios) == 1 and 0 not in ratios
        assert all(fast[i, j] == 0 for i in range(model.n) if slow[i, j] == 0)
    # ... so the null spaces, rref-normalized, are identical
    assert _normalized(internal.annihilators(fast)) == _normalized(slow.T.nullspace())


# ---------------------------------------------------------------- zero dynamics and regressor

@pytest.mark.parametrize("name", ["flexlink", "flexlink-sigma2", "ch3-partial", "multimode-m2"])
def test_exact_zero_dynamics_jacobian_is_the_symbolic_one(name):
    source = MULTIMODE / "flexlink-m2.yaml" if name == "multimode-m2" else name
    model, form, eta = _pieces(source)
    exact = zero_dynamics._jacobian_exact(model, form, eta)
    symbolic = zero_dynamics._jacobian_symbolic(model, form, eta)
    assert exact == symbolic  # the same canonical rational functions, entry by entry


def test_symbolic_route_is_taken_when_the_model_is_not_rational(tmp_path):
    # ch3 with a transcendental function of a parameter in the map: exact evaluation refuses,
    # the Jacobian comes from the symbolic route and equals it
    text = (CASES / "ch3-partial.yaml").read_text().replace("x4: x4 + theta4*x1", "x4: x4 + sin(theta4)*x1")
    path = tmp_path / "ch3-sin.yaml"
    path.write_text(text)
    model, form, eta = _pieces(path)
    with pytest.raises(NotRational):
        zero_dynamics._jacobian_exact(model, form, eta)
    assert zero_dynamics.zero_dynamics_jacobian(model, form, eta) == zero_dynamics._jacobian_symbolic(model, form, eta)


def test_second_difference_rules_out_affinity_exactly():
    model = load_case(MULTIMODE / "flexlink-m3.yaml").model
    center = probe_center(model)
    velocity_row = model.f[1]  # x2 + T (M^-1 (G u - F))_1: M_L inside M^-1
    assert not regressor._second_differences_vanish([velocity_row], list(model.unknown), center, model)
    ch3 = loaded("ch3-partial").model  # affine in theta: nothing is ruled out
    assert regressor._second_differences_vanish(list(ch3.f), list(ch3.unknown), probe_center(ch3), ch3)
