"""Budgets of the zero test (dtctl/symbolic/probe.py): exact modular test, size and time limits."""

from __future__ import annotations

import time

import pytest
import sympy

from dtctl.errors import BudgetError
from dtctl.symbolic.probe import SymbolicBudget, is_identically_zero, modular_zero_test
from dtctl.tolerances import DEFAULT

x, y, theta = sympy.symbols("x y theta", real=True)


def _product(n):
    return sympy.Mul(*[(x + i) for i in range(1, n + 1)], evaluate=True)


def test_modular_test_decides_rational_functions_exactly_and_fast():
    # the expression: (x+1)...(x+20) minus its expansion is identically zero; sympy.simplify of
    # the composed version never finished.  The modular test is linear in the tree: well under a second.
    expr = _product(20) - sympy.expand(_product(20))
    started = time.process_time()
    assert modular_zero_test(expr) is True
    # one coefficient off by one in 20! ~ 2.4e18: a relative change of 4e-19 that 30-digit floats at
    # |x| ~ 0.3 would not see against the terms' size, but the exact test does
    assert modular_zero_test(expr + x**7) is False
    assert modular_zero_test((x**2 - y**2) / (x - y) - (x + y)) is True
    assert time.process_time() - started < 5.0  # generous bound on a shared machine; typical 0.05 s
    assert modular_zero_test(sympy.sin(x) ** 2 + sympy.cos(x) ** 2 - 1) is None  # not rational: undecided here
    assert modular_zero_test(sympy.Float(0.3) * x * y - x / 3) is None  # a float coefficient: not exact


def test_is_identically_zero_agrees_with_sympy_on_small_cases():
    center = {x: 0.0, y: 0.0, theta: 1.0}
    cases = [
        (sympy.sin(x) ** 2 + sympy.cos(x) ** 2 - 1, True),
        (sympy.exp(x) * sympy.exp(-x) - 1, True),
        (theta * x - theta * x, True),
        (sympy.tanh(x) - sympy.sinh(x) / sympy.cosh(x), True),
        (sympy.tanh(x) - x, False),
        (_product(12) - sympy.expand(_product(12)), True),
        (_product(12) - sympy.expand(_product(12)) + theta * 1e-3, False),
    ]
    for expr, expected in cases:
        assert is_identically_zero(expr, center, DEFAULT) is expected, expr
        assert (sympy.simplify(expr) == 0) is expected, expr  # the independent oracle


def test_size_budget_names_the_expression_and_the_budget():
    # 1e-20 sin(x): every probe is below the zero tolerance (1e-9) but not tiny, it is not rational,
    # and 60-digit probes see 1e-21: only a simplification decides, and max_ops = 1 forbids it
    expr = sympy.Rational(1, 10**20) * sympy.sin(x) * sympy.cos(y)
    with pytest.raises(BudgetError, match=r"sin\(x\).*simplification budget of 1 .*DTCTL_SYMBOLIC_OPS"):
        is_identically_zero(expr, {}, DEFAULT, SymbolicBudget(max_ops=1))
    assert is_identically_zero(expr, {}, DEFAULT, SymbolicBudget()) is False


def test_time_budget_and_node_budget():
    expr = sympy.Rational(1, 10**20) * sympy.sin(x)
    with pytest.raises(BudgetError, match="time budget of 1e-09 s.*DTCTL_SYMBOLIC_SECONDS"):
        is_identically_zero(expr, {}, DEFAULT, SymbolicBudget(seconds=1e-9))
    with pytest.raises(BudgetError, match="size budget of 5"):
        is_identically_zero(_product(10) - sympy.expand(_product(10)), {}, DEFAULT, SymbolicBudget(max_nodes=5))


def test_budget_from_environment(monkeypatch):
    monkeypatch.setenv("DTCTL_SYMBOLIC_SECONDS", "2.5")
    monkeypatch.setenv("DTCTL_SYMBOLIC_OPS", "77")
    monkeypatch.setenv("DTCTL_SYMBOLIC_NODES", "900")
    assert SymbolicBudget.from_env() == SymbolicBudget(seconds=2.5, max_ops=77, max_nodes=900)
    monkeypatch.setenv("DTCTL_SYMBOLIC_SECONDS", "nan")
    assert SymbolicBudget.from_env().seconds == SymbolicBudget().seconds
