"""Loading a case: the fast equilibrium check agrees with the exact one (issue 13, docs/mimo.md).

``dtctl.case.loader._clearly_an_equilibrium`` evaluates f(x_eq, u_eq) with
30-digit Floats through ``xreplace`` (each shared node once) instead of the
``evalf(subs=...)`` tree walk of ``_exact_equilibrium_check``; where it is not
conclusive the exact check runs and decides, with its message.  Both loaders
(one input and several) go through ``_check_equilibrium``.  These tests pin both halves: the verdicts agree on the shipped arms,
a wrong equilibrium gets the exact check's message, and a residual between
half the tolerance and the tolerance (where the fast check abstains) still
loads.
"""

from __future__ import annotations

import textwrap

import pytest
from conftest import CASES

import dtctl.case.loader as loader
from dtctl.case.loader import _Builder, _check_equilibrium, load_case, read_case_document, validate_document
from dtctl.errors import CaseError

CASE = """\
name: offset
kind: discrete
states: [x1, x2, x3]
inputs: [u1, u2]
constants: {{c: {c}}}
dynamics:
  x1: 0.5*x1 + u1 + c
  x2: 0.5*x2 + u2
  x3: 0.25*x3 + x1*x2
output: [x1, x2]
equilibrium: {{x1: {x1}}}
tracking:
  poles: [[0.5], [0.5]]
"""


def _builder(path):
    document, _ = read_case_document(path)
    spec = validate_document(document, str(path))
    builder = _Builder(spec, str(path))
    builder.names.update({"k": _symbol("k"), "t": _symbol("t")})
    return builder


def _symbol(name):
    import sympy

    return sympy.Symbol(name, real=True)


def _recording_fast_check(monkeypatch) -> dict:
    """The fast check's point, tolerance and verdict of the next load, recorded (the check itself unchanged)."""
    seen = {}
    fast = loader._clearly_an_equilibrium

    def record(model, point, tolerance):
        seen.update(point=point, tolerance=tolerance, verdict=fast(model, point, tolerance))
        return seen["verdict"]

    monkeypatch.setattr(loader, "_clearly_an_equilibrium", record)
    return seen


def _counting_exact_check(monkeypatch) -> list:
    """The exact check, counted (and still run)."""
    calls = []
    exact = loader._exact_equilibrium_check
    monkeypatch.setattr(loader, "_exact_equilibrium_check", lambda *args: (calls.append(1), exact(*args)))
    return calls


@pytest.mark.parametrize("name", ["arm2-rigid.yaml", "mimo/arm2-flexible.yaml", "flexlink.yaml", "ch3-partial.yaml"])
def test_fast_check_agrees_with_the_exact_check_on_shipped_cases(name, monkeypatch):
    seen = _recording_fast_check(monkeypatch)
    case = load_case(CASES / name)
    builder = _builder(CASES / name)
    _check_equilibrium(builder, case.model)
    assert seen["verdict"] is True
    loader._exact_equilibrium_check(builder, case.model, seen["point"], seen["tolerance"])  # the exact check on the same point: no issue either
    assert builder.issues == []


def test_shipped_two_flexible_links_pass_the_fast_check_without_the_exact_one(monkeypatch):
    # the exact check costs 9 s here (the reason for the fast one): it must not run for the shipped case
    def exact(*_):
        raise AssertionError("the exact equilibrium check ran")

    monkeypatch.setattr(loader, "_exact_equilibrium_check", exact)
    case = load_case(CASES / "mimo" / "arm2-flexible2.yaml")
    assert case.model.n == 8


def test_a_wrong_equilibrium_gets_the_exact_checks_message(tmp_path, monkeypatch):
    # x1 = 0.5 x1 + c has the fixed point x1 = 2c; x1 = 1 with c = 0.25 leaves f1 - x1 = 0.5 + 0.25 - 1 = -0.25
    path = tmp_path / "wrong.yaml"
    path.write_text(CASE.format(c=0.25, x1=1.0))
    calls = _counting_exact_check(monkeypatch)
    with pytest.raises(CaseError) as info:
        load_case(path)
    assert calls == [1]
    assert "not an equilibrium of the model" in str(info.value) and "x1: -0.25" in str(info.value)


def test_a_residual_inside_the_tolerance_but_above_half_of_it_still_loads(tmp_path, monkeypatch):
    # with x1 = 2c + r the residual of row 1 is 0.5 x1 + c - x1 = -r/2; the tolerance is 1e-9 (1 + |x1|) = 1.5e-9:
    # r = 2.4e-9 gives 1.2e-9, above half the tolerance (7.5e-10) and below it, so the fast check abstains
    # and the exact one accepts
    c = 0.25
    path = tmp_path / "near.yaml"
    path.write_text(CASE.format(c=c, x1=repr(2 * c + 2.4e-9)))
    calls = _counting_exact_check(monkeypatch)
    case = load_case(path)
    assert calls == [1] and case.model.equilibrium[0] == pytest.approx(0.5, abs=1e-8)


def test_an_exact_equilibrium_skips_the_exact_check(tmp_path, monkeypatch):
    path = tmp_path / "exact.yaml"
    path.write_text(CASE.format(c=0.25, x1=0.5))
    monkeypatch.setattr(loader, "_exact_equilibrium_check", lambda *_: (_ for _ in ()).throw(AssertionError("exact check ran")))
    assert load_case(path).model.equilibrium == (0.5, 0.0, 0.0)


def test_case_file_text_of_a_shared_dag_is_the_unmemoized_text():
    # to_text keeps the text of each distinct node (dtctl/case/expr.py); the printer without that memo
    # (StrPrinter's own _print, the case-file spellings kept) must write the same characters
    import sympy
    from sympy.printing.str import StrPrinter

    from dtctl.case.expr import _CaseFilePrinter, to_text

    class Plain(_CaseFilePrinter):
        def _print(self, expr, **kwargs):
            return StrPrinter._print(self, expr, **kwargs)

    q, ml, t = sympy.symbols("q ml t", real=True)
    M = sympy.Matrix([[2 + ml * sympy.cos(q), ml * sympy.sin(q), sympy.Rational(1, 3)],
                      [ml * sympy.sin(q), 3 + ml, sympy.Float(0.25) * t],
                      [sympy.Rational(1, 3), sympy.Float(0.25) * t, 1 + t**2]])
    solved = M.LUsolve(sympy.Matrix([1, abs(q), sympy.Max(q, t)]))  # nested quotients sharing subtrees
    for expr in solved:
        assert to_text(expr) == Plain().doprint(expr)
    assert to_text(solved[2] * solved[1] - solved[0] ** 2) == Plain().doprint(solved[2] * solved[1] - solved[0] ** 2)


def test_case_file_text_names_the_first_unwritable_node_in_preorder():
    # the distinct-node traversal meets the nodes in the order of their first occurrence in the tree's
    # preorder, so the refusal names the node the full traversal names
    import sympy

    from dtctl.case.expr import _check_writable, to_text
    from dtctl.errors import ExpressionError

    x = sympy.Symbol("x", real=True)
    first, second = sympy.Dummy("first"), sympy.Dummy("second")
    shared = sympy.sin(first) + x
    expr = shared * (shared + second) + sympy.cos(second) * shared
    with pytest.raises(ExpressionError) as full:
        for node in sympy.preorder_traversal(expr):
            _check_writable(node)
    with pytest.raises(ExpressionError) as info:
        to_text(expr)
    assert str(info.value) == str(full.value)
