"""dtctl.symbolic.dag: sympy's diff, xreplace, free_symbols and jacobian, each distinct node once (issue 13).

The fast functions must return the *same* sympy objects as sympy's own (so that
``analyze --json``, which prints the derivatives, is unchanged): every check
compares against sympy's slow function on the same input, by structural
equality (``==`` of sympy objects) and by the printed text.  The decoupling
matrix at the equilibrium is also checked against an independent numeric
computation (the mechanical linearization's C Phi^(g-1) Gamma).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import sympy
from hypothesis import given
from hypothesis import strategies as st

from dtctl.symbolic import dag

ROOT = Path(__file__).resolve().parents[1]

x, y, u, w = sympy.symbols("x y u w", real=True)


def _same(fast, slow):
    assert fast == slow
    assert str(fast) == str(slow)


@lru_cache(maxsize=None)
def _arm(name: str):
    from dtctl.case.loader import load_case

    return load_case(ROOT / "cases" / "mimo" / f"{name}.yaml")


def _second_outputs(model):
    """y_i(k+2) of every output (the expressions whose derivatives the decoupling matrix prints)."""
    from dtctl.symbolic.mimo import mimo_compose

    zero = model.unforced()
    return [mimo_compose(mimo_compose(h, model, unforced=False).xreplace(zero), model, unforced=False) for h in model.controlled]


def test_arm_derivatives_equal_sympy():
    """On the elbow-flexible arm's y(k+2) (a DAG with M^-1 inside): diff, xreplace, free_symbols are sympy's."""
    model = _arm("arm2-flexible").model
    memo: dict = {}
    for expr in _second_outputs(model):
        assert dag.free_symbols(expr, memo) == expr.free_symbols
        for v in (*model.inputs, *model.states[:2]):
            first = dag.diff(expr, v, memo)
            _same(first, sympy.diff(expr, v))
        point = {s: sympy.Float(0.25 + 0.01 * i, 30) for i, s in enumerate(sorted(expr.free_symbols, key=str))}
        _same(dag.xreplace(expr, point), expr.xreplace(point))
        _same(dag.xreplace(expr, model.unforced()), expr.xreplace(model.unforced()))


def test_arm_force_jacobian_equals_sympy():
    mech = _arm("arm2-flexible").model.mechanics
    _same(dag.jacobian(list(mech.forces), mech.positions), sympy.Matrix(mech.forces).jacobian(mech.positions))
    _same(dag.jacobian(list(mech.forces), mech.velocities), sympy.Matrix(mech.forces).jacobian(mech.velocities))


def test_shared_subexpressions_and_fallback():
    """A DAG whose every level uses the previous one three times; unsupported nodes go to sympy.diff."""
    e = x + u
    for _ in range(4):
        e = sympy.sin(e) * e + e**2 * u
    assert dag.free_symbols(e) == {x, u}
    d = dag.diff(e, u)
    _same(d, sympy.diff(e, u))
    # and the derivative is right: a central difference at 30 digits (dag.xreplace with 30-digit Floats evaluates
    # each node once), step 1e-10: truncation ~1e-20 times the third derivative, rounding ~1e-30 / 1e-10, so 1e-12 relative is a wide margin
    h = sympy.Float("1e-10", 30)

    def at(expr, shift=0):
        return dag.xreplace(expr, {x: sympy.Float("0.3", 30), u: sympy.Float("0.2", 30) + shift})

    assert float(at(d)) == pytest.approx(float((at(e, h) - at(e, -h)) / (2 * h)), rel=1e-12)
    g = sympy.Function("g")
    for expr in (sympy.Abs(u) * x, g(u) * sympy.cos(u), sympy.Piecewise((u, x > 0), (u**2, True)), sympy.Max(u, x)):
        _same(dag.diff(expr, u), sympy.diff(expr, u))
    assert dag.diff(x * y, u) == 0
    _same(dag.xreplace(sympy.Integral(u * x, (x, 0, 1)), {u: y}), sympy.Integral(u * x, (x, 0, 1)).xreplace({u: y}))
    assert dag.free_symbols(sympy.Integral(u * x, (x, 0, 1))) == {u}


@st.composite
def expressions(draw):
    """Random expressions in x, y, u with shared subexpressions (a pool the later nodes reuse)."""
    pool = [x, y, u, w, sympy.Integer(draw(st.integers(-3, 3))), sympy.Rational(draw(st.integers(1, 5)), 7), sympy.Float(0.37)]
    for _ in range(draw(st.integers(1, 12))):
        kind = draw(st.sampled_from(["add", "mul", "pow", "sin", "cos", "exp", "tanh", "div"]))
        a, b = draw(st.sampled_from(pool)), draw(st.sampled_from(pool))
        if kind == "add":
            node = a + b
        elif kind == "mul":
            node = a * b
        elif kind == "pow":
            node = a ** draw(st.sampled_from([2, 3, -1, -2, sympy.Rational(1, 2), y]))
        elif kind == "div":
            node = a / (b + 2)
        else:
            node = getattr(sympy, kind)(a)
        pool.append(node)
    return sympy.Add(*pool[-3:]) * pool[-1]


@given(expressions(), st.sampled_from([x, u, w]))
def test_random_expressions_equal_sympy(expr, v):
    _same(dag.diff(expr, v), sympy.diff(expr, v))
    assert dag.free_symbols(expr) == expr.free_symbols
    point = {x: sympy.Float(0.3, 30), u: sympy.Rational(1, 3)}
    _same(dag.xreplace(expr, point), expr.xreplace(point))


def test_decoupling_matrix_against_linearization():
    """D(x_e) of the analysis (30-digit evaluation of the symbolic derivative, dag.diff) equals C_i Phi^(g_i-1) Gamma
    of the mechanical linearization (float64, no symbolic derivative of y(k+g)); the entries are O(T^2) = 1e-4 and
    well conditioned, so 1e-9 relative to the largest entry is far above rounding and far below any wrong term."""
    from dtctl.analysis import analyze
    from dtctl.numeric.mimo_region import linearize_model

    case = _arm("arm2-flexible2")
    result = analyze(case)
    lin = linearize_model(case.model)
    Phi, Gamma, C = lin.discrete(lin.defaults)
    degrees = result.degree.degrees
    expected = np.array([C[i] @ np.linalg.matrix_power(Phi, g - 1) @ Gamma for i, g in enumerate(degrees)])
    D = result.decoupling.at_equilibrium
    assert degrees == (2, 2)
    np.testing.assert_allclose(D, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
