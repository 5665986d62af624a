"""Tests of dtctl.case.expr: the safe case-file expression parser and printer."""

from __future__ import annotations

import time

import pytest
import sympy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dtctl.case.expr import ALLOWED_FUNCTIONS, RESERVED_NAMES, parse_expression, to_text
from dtctl.errors import DtctlError, ExpressionError

x, y, u, x1, x2, x3, x4 = sympy.symbols("x y u x1 x2 x3 x4")
theta1, theta3 = sympy.symbols("theta1 theta3")
NAMES = {s.name: s for s in (x, y, u, x1, x2, x3, x4, theta1, theta3)}
R = sympy.Rational


# ----------------------------------------------------------------------------
# accepted expressions
# ----------------------------------------------------------------------------

ACCEPTED = [
    ("x1 + theta1*(1 + x2)*u", x1 + theta1 * (1 + x2) * u),
    ("4.77*(2/(1 + exp(-100*x2)) - 1)", R(477, 100) * (2 / (1 + sympy.exp(-100 * x2)) - 1)),
    ("0.5*x3 + theta3*x4**2", R(1, 2) * x3 + theta3 * x4**2),
    ("2**-1*x", x / 2),
    ("-x**2", -(x**2)),
    ("-2**2", sympy.Integer(-4)),
    ("(-2)**2", sympy.Integer(4)),
    ("x**y**2", x ** (y**2)),
    ("min(x, 1, y)", sympy.Min(x, 1, y)),
    ("max(x, y)", sympy.Max(x, y)),
    ("0.1*x - x/10", sympy.Integer(0)),
    ("0.2*x - x/5", sympy.Integer(0)),
    ("1/3 + 1/6", R(1, 2)),
    ("1e-3", R(1, 1000)),
    ("1E3", sympy.Integer(1000)),
    ("2.5e-1*x", x / 4),
    ("0.10000000000000000001", R(10**19 + 1, 10**20)),
    ("1_000.5", R(2001, 2)),
    ("0x10 + 0b11", sympy.Integer(19)),
    ("1e-300", R(1, 10**300)),
    ("pi*x", sympy.pi * x),
    ("sin(x) + cos(y) + tan(u)", sympy.sin(x) + sympy.cos(y) + sympy.tan(u)),
    ("exp(x) + log(y)", sympy.exp(x) + sympy.log(y)),
    ("exp(1)", sympy.E),
    ("sqrt(x)", sympy.sqrt(x)),
    ("x**0.5", sympy.sqrt(x)),
    ("sqrt(4)", sympy.Integer(2)),
    ("tanh(x) + sinh(y) + cosh(u)", sympy.tanh(x) + sympy.sinh(y) + sympy.cosh(u)),
    ("abs(x) + sign(y)", sympy.Abs(x) + sympy.sign(y)),
    ("+x - -y", x + y),
    ("x - y + u - x1", x - y + u - x1),
    ("x/y/u", x / (y * u)),
    ("x/(y/u)", x * u / y),
    ("2**100", sympy.Integer(2) ** 100),
    ("x**-100", x**-100),
    ("10**100*10**100*x", sympy.Integer(10) ** 200 * x),
    ("((x))", x),
    (" x +\n y ", x + y),
    ("  0.5 +\n 0.25*x", R(1, 2) + x / 4),
    ("7", sympy.Integer(7)),
]


@pytest.mark.parametrize(("text", "expected"), ACCEPTED)
def test_accepted_expressions(text, expected):
    result = parse_expression(text, NAMES)
    assert result == expected
    assert isinstance(result, sympy.Expr)


def test_numbers_are_exact():
    assert parse_expression("0.1", {}) == R(1, 10)
    assert parse_expression("0.1", {}).is_Rational
    assert not parse_expression("0.1*x + 0.3", NAMES).atoms(sympy.Float)


def test_definition_is_substituted():
    assert parse_expression("2*m", {"m": x + 1}) == 2 * x + 2


def test_in_order_definitions():
    names = dict(NAMES)
    names["m"] = parse_expression("x + 1", names)
    names["n"] = parse_expression("m**2 - 1", names)
    assert parse_expression("n/m", names) == ((x + 1) ** 2 - 1) / (x + 1)


def test_unicode_name_is_looked_up_in_nfkc_form():
    # Python's parser normalises identifiers (NFKC): the ligature "ﬁ" becomes "fi".
    assert parse_expression("ﬁ + 1", {"ﬁ": x}) == x + 1
    assert parse_expression("θ1*2", {"θ1": y}) == 2 * y


@pytest.mark.parametrize(
    ("value", "expected"),
    [(0.01, R(1, 100)), (3, sympy.Integer(3)), (0, sympy.Integer(0)), (1e-3, R(1, 1000)),
     (-2.5, R(-5, 2)), (1e20, sympy.Integer(10**20))],
)
def test_number_inputs_from_yaml(value, expected):
    result = parse_expression(value, {})
    assert result == expected
    assert result.is_Rational


def test_long_sum_chain_is_flat_and_fast():
    start = time.perf_counter()
    result = parse_expression("+".join(["x"] * 2000), NAMES)
    assert result == 2000 * x
    assert time.perf_counter() - start < 5


def test_long_mixed_chains():
    assert parse_expression("-".join(["x"] * 2000), NAMES) == -1998 * x
    names = {f"z{i}": sympy.Symbol(f"z{i}") for i in range(2000)}
    product = parse_expression("*".join(names), names, max_length=20_000)
    assert product == sympy.Mul(*names.values())
    quotient = parse_expression("/".join(names), names, max_length=20_000)
    assert quotient == names["z0"] / sympy.Mul(*list(names.values())[1:])


def test_many_float_literals_are_read_quickly():
    start = time.perf_counter()
    assert parse_expression("+".join(["0.5"] * 2500), {}) == 1250
    assert time.perf_counter() - start < 2


def test_float_literal_text_after_non_ascii_names():
    # ast column offsets count UTF-8 bytes, not characters
    assert parse_expression("θ1*0.25 + 1.5e-1", {"θ1": x}) == x / 4 + R(3, 20)


def test_chain_too_long_for_python_parser_is_an_expression_error():
    # CPython 3.11 builds the syntax tree of a chain recursively and gives up
    # after ~3000 operators; that must surface as an ExpressionError.
    try:
        result = parse_expression("+".join(["2"] * 4900), {})
    except ExpressionError as exc:
        assert "too deeply nested or too large" in str(exc)
    else:
        assert result == 9800


def test_chains_do_not_count_as_nesting():
    text = "sin(" * 90 + "+".join(["x"] * 500) + ")" * 90
    result = parse_expression(text, NAMES)
    expected = 500 * x
    for _ in range(90):
        expected = sympy.sin(expected)
    assert result == expected


def test_max_depth_parameter():
    assert parse_expression("sin(sin(x))", NAMES, max_depth=3) == sympy.sin(sympy.sin(x))
    with pytest.raises(ExpressionError, match="nested deeper than 3 levels"):
        parse_expression("sin(sin(sin(x)))", NAMES, max_depth=3)


def test_max_length_parameter():
    assert parse_expression("x + y", NAMES, max_length=5) == x + y
    with pytest.raises(ExpressionError, match="6 characters long; expected at most 5"):
        parse_expression("x + y ", NAMES, max_length=5)


# ----------------------------------------------------------------------------
# rejected expressions
# ----------------------------------------------------------------------------

REJECTED = [
    ('__import__("os")', "call of '__import__' is not allowed; allowed functions: sin, cos"),
    ("__import__('os').system('true')", "attribute access"),
    ("x.__class__", "attribute access (a.b) is not allowed"),
    ("().__class__.__bases__[0]", "subscript"),
    ("(lambda: 1)()", "lambda"),
    ("lambda: 1", "lambda"),
    ("[1, 2]", "a list is not allowed"),
    ("(1, 2)", "a tuple is not allowed"),
    ("{1: 2}", "a dict is not allowed"),
    ("{1}", "a set is not allowed"),
    ("[i for i in x]", "comprehension"),
    ('"abc"', "string literal"),
    ("b'abc'", "bytes literal"),
    ("f'{x}'", "f-string"),
    ("x if y else 1", "conditional expression"),
    ("x < y", "comparison"),
    ("x and y", "boolean operator"),
    ("not x", "'not'"),
    ("x // 2", "'//'"),
    ("x % 2", "'%'"),
    ("x @ y", "'@'"),
    ("x ^ y", "'^'"),
    ("x | y", "'|'"),
    ("x & y", "'&'"),
    ("x << 1", "'<<'"),
    ("~x", "'~'"),
    ("(x := 1)", "assignment expression"),
    ("sin(*x)", "starred"),
    ("sin(x, y)", "sin takes exactly 1 argument, found 2"),
    ("sin()", "sin takes exactly 1 argument, found 0"),
    ("min(x)", "min takes 2 or more arguments, found 1"),
    ("sin", "function 'sin' used as a value"),
    ("sin + 1", "function 'sin' used as a value"),
    ("pi()", "'pi' is a constant, not a function"),
    ("sin(x=1)", "keyword arguments are not allowed"),
    ("x(1)", "call of 'x' is not allowed"),
    ("foo + 1", "undeclared name 'foo'; declared names: theta1, theta3, u, x, x1"),
    ("Symbol('x')", "call of 'Symbol' is not allowed"),
    ("__builtins__", "name '__builtins__' is not allowed"),
    ("__x", "name '__x' is not allowed"),
    ("open('f')", "call of 'open' is not allowed"),
    ("exec('1')", "call of 'exec' is not allowed"),
    ("eval('1')", "call of 'eval' is not allowed"),
    ("True", "boolean literal"),
    ("None", "None is not allowed"),
    ("...", "the literal ellipsis is not allowed"),
    ("1j", "complex number"),
    ("9**9**9", "exponent 387420489 is too large"),
    ("10**400", "exponent 400 is too large"),
    ("x**1000", "exponent 1000 is too large"),
    ("x**(2*51)", "exponent 102 is too large"),
    ("(x**100)**100", "exponent 10000 is too large"),
    ("1e10**50", "is too large; expected a value of magnitude at most 1e300"),
    ("(1e4*x)**100", "is too large; expected a value of magnitude at most 1e300"),
    ("sqrt(10**100*10**100*10**100*10**100*10**100*10**100*10**100)", "too large"),
    ("((x*1.000001)**100)**100", "too many digits"),
    ("10**100*10**100*10**100*10**100*10**100", "more than 400 digits"),
    ("1e999", "not finite"),
    ("1e-400", "out of range"),
    ("1" * 200, "has more than 100 digits"),
    ("0." + "1" * 150, "more than 100 significant digits"),
    ("1/0", "division by zero"),
    ("x/(x - x)", "division by zero"),
    ("0**-1", "division by zero"),
    ("log(0)", "infinite or undefined"),
    ("exp(-abs(log(0)))", "the value of log(...) is infinite or undefined"),
    ("sin(exp(1/tan(pi/2)))", "the value of tan(...) is infinite or undefined"),
    ("x/log(0)", "the value of log(...) is infinite"),
    ("tan(pi/2)", "infinite or undefined"),
    ("sqrt(-1)", "not real"),
    ("min(sqrt(-1), 1)", "cannot apply min"),
    ("log(-1)", "not real"),
    ("(" * 1000 + "x" + ")" * 1000, "nested"),
    ("-" * 500 + "x", "nested deeper than 100 levels"),
    ("sin(" * 150 + "x" + ")" * 150, "nested deeper than 100 levels"),
    ("x**" * 150 + "x", "nested deeper than 100 levels"),
    ("x" * 20_000, "20000 characters long; expected at most 10000"),
    ("x + " * 5000 + "x", "characters long"),
    ("", "empty expression"),
    ("   ", "empty expression"),
    ("\n", "empty expression"),
    ("x +", "invalid expression syntax at column 4"),
    ("x + * y", "invalid expression syntax at column 5"),
    ("x y", "invalid expression syntax"),
    ("x = 1", "invalid expression syntax"),
    ("x\x00", "null"),
    ("x # comment", "comments ('#') are not allowed"),
    (True, "expected an expression string or a number, found a boolean"),
    (False, "found a boolean"),
    (None, "found nothing (null)"),
    ([1], "found a list"),
    ({"a": 1}, "found a mapping"),
    (b"x", "found a bytes"),
    (1 + 2j, "found a complex"),
    (float("inf"), "not finite"),
    (float("nan"), "not finite"),
    (10**200, "has more than 100 digits"),
    (1e-320, "out of range"),
]


@pytest.mark.parametrize(("text", "fragment"), REJECTED, ids=lambda v: repr(v)[:40])
def test_rejected_expressions(text, fragment):
    with pytest.raises(ExpressionError) as info:
        parse_expression(text, NAMES)
    assert fragment in str(info.value)
    assert isinstance(info.value, DtctlError)
    assert isinstance(info.value, ValueError)


def test_rejected_power_is_not_computed():
    start = time.perf_counter()
    for text in ("9**9**9", "9**9**9**9", "(9**99)**(9**99)", "2**2**2**2**2**2"):
        with pytest.raises(ExpressionError, match="too large"):
            parse_expression(text, NAMES)
    assert time.perf_counter() - start < 1


def test_undeclared_name_lists_at_most_twenty_names():
    names = {f"a{i:02d}": sympy.Symbol(f"a{i:02d}") for i in range(25)}
    with pytest.raises(ExpressionError) as info:
        parse_expression("b + 1", names)
    message = str(info.value)
    assert "undeclared name 'b'; declared names: a00, a01, a02" in message
    assert "a19, ..." in message
    assert "a20" not in message


def test_undeclared_name_without_declarations():
    with pytest.raises(ExpressionError, match=r"declared names: \(none\)"):
        parse_expression("x", {})


def test_rejected_code_does_not_run(tmp_path):
    marker = tmp_path / "ran"
    attempts = [
        f"__import__('os').system('touch {marker}')",
        f"(lambda: open('{marker}', 'w'))()",
        f"open('{marker}', 'w')",
        f"exec(\"open('{marker}', 'w')\")",
        f"[open('{marker}', 'w') for _ in (1,)]",
        f"x.__class__.__init__.__globals__['os'].system('touch {marker}')",
    ]
    for text in attempts:
        with pytest.raises(ExpressionError):
            parse_expression(text, NAMES)
    assert not marker.exists()


def test_names_must_not_be_reserved():
    with pytest.raises(ValueError, match="'sin' is a reserved name"):
        parse_expression("1", {"sin": x})
    with pytest.raises(ValueError, match="reserved"):
        parse_expression("1", {"__x__": x})


def test_names_must_map_to_sympy_expressions():
    with pytest.raises(TypeError, match="names\\['a'\\] must be a sympy expression"):
        parse_expression("a", {"a": "x + 1"})


def test_reserved_names_and_functions():
    assert ALLOWED_FUNCTIONS == (
        "sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh",
        "abs", "sign", "min", "max",
    )
    assert set(ALLOWED_FUNCTIONS) <= RESERVED_NAMES
    assert {"pi", "lambda", "None", "True", "if"} <= RESERVED_NAMES
    assert not {"x", "e", "theta", "u"} & RESERVED_NAMES
    assert isinstance(RESERVED_NAMES, frozenset)


def test_pi_is_a_constant():
    assert parse_expression("pi", {}) is sympy.pi


# ----------------------------------------------------------------------------
# to_text
# ----------------------------------------------------------------------------

ROUND_TRIPS = [
    x**-1,
    x ** R(1, 3),
    x ** R(-1, 3),
    -x,
    1 / (x + 1),
    sympy.sqrt(x),
    x ** R(1, 2),
    1 / sympy.sqrt(x),
    x**-2,
    R(-1, 3) * x**2,
    R(2, 3),
    R(-2, 3),
    sympy.E,
    sympy.E * x,
    sympy.exp(x),
    sympy.exp(-x) * sympy.sin(y),
    sympy.pi * x,
    sympy.Abs(x - 1),
    sympy.sign(x),
    sympy.Min(x, 1, y),
    sympy.Max(x, y),
    sympy.log(x) + sympy.tanh(y) - sympy.cosh(x) * sympy.sinh(y) + sympy.tan(x),
    (-x) ** y,
    R(1, 3) ** x,
    2**x,
    x1 + theta1 * (1 + x2) * u,
    sympy.Integer(3) ** 300 * x,
    -(sympy.Integer(3) ** 300),
    R(1, 3**300),
    R(1, 10**300) * x,
    sympy.Integer(0),
]


@pytest.mark.parametrize("expr", ROUND_TRIPS, ids=str)
def test_to_text_round_trip(expr):
    text = to_text(expr)
    back = parse_expression(text, NAMES)
    assert back == expr
    assert isinstance(text, str)


@pytest.mark.parametrize(
    ("expr", "text"),
    [
        (sympy.Abs(x), "abs(x)"),
        (sympy.Min(x, y), "min(x, y)"),
        (sympy.Max(x, 2), "max(2, x)"),
        (sympy.E, "exp(1)"),
        (sympy.pi, "pi"),
        (x ** R(1, 3), "x**(1/3)"),
        (x**-1, "1/x"),
        (sympy.Float(0.1) * x, "0.1*x"),
        (sympy.Float(-0.25), "-0.25"),
        (sympy.Float(1e-5), "1e-05"),
        (sympy.Integer(10) ** 100, "(1*10**100)"),
    ],
)
def test_to_text_spelling(expr, text):
    assert to_text(expr) == text


def test_float_is_written_with_repr_precision_and_read_back_exactly():
    value = sympy.Float(0.1) * x + sympy.Float(2.5)
    assert parse_expression(to_text(value), NAMES) == x / 10 + R(5, 2)
    precise = sympy.Float("0.1234567890123456789012345", 30)
    assert parse_expression(to_text(precise), {}) == R(1234567890123456789012345, 10**25)


@pytest.mark.parametrize(
    ("expr", "fragment"),
    [
        (sympy.I, "ImaginaryUnit"),
        (x + sympy.I, "ImaginaryUnit"),
        (sympy.oo, "Infinity"),
        (-sympy.oo, "cannot write"),
        (sympy.zoo, "ComplexInfinity"),
        (sympy.nan, "NaN"),
        (sympy.Piecewise((x, x > 0), (0, True)), "Piecewise"),
        (sympy.Derivative(sympy.Function("f")(x), x), "Derivative"),
        (sympy.Function("f")(x), "cannot write f"),
        (sympy.asin(x), "asin"),
        (sympy.Dummy("x"), "Dummy symbol"),
        (sympy.Symbol("sin"), "symbol 'sin'"),
        (sympy.Symbol("a b"), "symbol 'a b'"),
        (sympy.Symbol("lambda"), "symbol 'lambda'"),
        (sympy.Symbol("__x"), "symbol '__x'"),
        (sympy.Integer(10) ** 500, "more than 400 digits"),
        (sympy.Float(1e305), "magnitude"),
        (x > 1, "cannot write"),
        ("x + 1", "cannot write a str"),
    ],
    ids=repr,
)
def test_to_text_rejects_what_case_files_cannot_say(expr, fragment):
    with pytest.raises(ExpressionError) as info:
        to_text(expr)
    assert fragment in str(info.value)


# ----------------------------------------------------------------------------
# properties
# ----------------------------------------------------------------------------

# Real symbols, as a loader should declare them: with complex symbols sympy
# rewrites abs(exp(x)) to exp(re(x)), which case files cannot spell.
xr, yr = sympy.symbols("x y", real=True)
REAL_NAMES = {"x": xr, "y": yr}

_leaves = st.one_of(
    st.integers(-5, 5).map(sympy.Integer),
    st.builds(R, st.integers(-9, 9), st.integers(1, 9)),
    st.sampled_from([xr, yr, sympy.pi]),
)


def _min(a, b):
    """Min(a, b), or nan (unwritable) when sympy refuses non-real arguments."""
    try:
        return sympy.Min(a, b)
    except ValueError:
        return sympy.nan


def _extend(children):
    return st.one_of(
        st.builds(lambda a, b: a + b, children, children),
        st.builds(lambda a, b: a * b, children, children),
        st.builds(lambda a, n: a**n, children, st.integers(-3, 3)),
        st.builds(lambda a: a ** R(1, 2), children),
        st.builds(sympy.sin, children),
        st.builds(sympy.exp, children),
        st.builds(sympy.Abs, children),
        st.builds(_min, children, children),
    )


_expressions = st.recursive(_leaves, _extend, max_leaves=8)
_UNWRITABLE = (sympy.zoo, sympy.oo, -sympy.oo, sympy.nan, sympy.I, sympy.AccumBounds)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_expressions)
def test_to_text_then_parse_gives_the_expression_back(expr):
    if expr.has(*_UNWRITABLE):
        with pytest.raises(ExpressionError):
            to_text(expr)
        return
    back = parse_expression(to_text(expr), REAL_NAMES)
    assert back == expr or sympy.simplify(back - expr) == 0


_TOKENS = st.sampled_from(
    ["x", "y", "1", "2", "0", "0.5", "1e3", "+", "-", "*", "/", "**", "(", ")", ",",
     "sin", "min", "pi", "abs", "sqrt", "log", " ", ".", "[", "]", "'", "_", "__class__",
     "lambda", ":", "=", "<", "if", "else", "%", "//", "j", "e", "9"]
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_TOKENS, max_size=25).map("".join))
def test_any_text_gives_an_expression_or_an_expression_error(text):
    try:
        result = parse_expression(text, REAL_NAMES)
    except ExpressionError as exc:
        assert str(exc)
    else:
        assert isinstance(result, sympy.Expr)
        assert not result.has(*_UNWRITABLE)
        back = parse_expression(to_text(result), REAL_NAMES)
        assert back == result or sympy.simplify(back - result) == 0
