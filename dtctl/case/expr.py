"""Safe parsing and printing of the math expressions found in case files.

Case files are data, never code.  An expression string such as
``"x1 + theta1*(1 + x2)*u"`` is parsed with :func:`ast.parse` (which only
builds a syntax tree and runs nothing) and the tree is then converted to a
sympy expression by a walker that accepts a small whitelist of constructs:

* numbers (``int`` and ``float`` literals; they become *exact* sympy numbers,
  so ``0.2*x - x/5`` cancels to 0),
* declared names and the constant ``pi``,
* the operators ``+ - * / **`` and unary ``-``/``+``,
* calls, by name and with positional arguments only, of the functions in
  :data:`ALLOWED_FUNCTIONS`.

Everything else (attribute access, subscripts, strings, comparisons,
lambdas, keyword arguments, ...) is rejected with an
:class:`~dtctl.errors.ExpressionError` that names the construct.  Neither
``eval``, ``exec``, ``compile`` nor sympy's string parsers are ever applied
to the text.

Resource limits guard against inputs that are cheap to write but expensive to
evaluate: a maximum text length, a maximum nesting depth (long chains such as
``x + x + ... + x`` are flattened and do not count as nesting), a maximum
exponent for numeric powers, and a bound on the size of every number.

:func:`to_text` is the inverse: it writes a sympy expression back in the same
syntax.
"""

from __future__ import annotations

import ast
import keyword
import math
import unicodedata
import warnings
from collections.abc import Callable, Mapping
from decimal import Decimal, InvalidOperation
from fractions import Fraction
from types import MappingProxyType
from typing import Any

import sympy
from mpmath.libmp import prec_to_dps, to_str
from sympy.printing.str import StrPrinter

from dtctl.errors import ExpressionError

__all__ = ["ALLOWED_FUNCTIONS", "RESERVED_NAMES", "parse_expression", "to_text"]

#: Functions an expression may call, as ``name(argument, ...)``.
ALLOWED_FUNCTIONS: tuple[str, ...] = (
    "sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh",
    "abs", "sign", "min", "max",
)

#: Named constants an expression may use without declaring them.
_CONSTANTS = MappingProxyType({"pi": sympy.pi})

#: Names a case file must not declare: the functions, the constants and the
#: Python keywords (which cannot appear as names in an expression anyway).
RESERVED_NAMES: frozenset[str] = frozenset(ALLOWED_FUNCTIONS) | frozenset(
    _CONSTANTS
) | frozenset(keyword.kwlist)

_MAX_LITERAL_DIGITS = 100  # digits of an integer literal / of a float's mantissa
_MAX_LITERAL_EXPONENT10 = 300  # a nonzero float literal lies within 1e-300 .. 1e300
_MAX_EXPONENT = 100  # |numeric exponent| of a power
_MAX_POWER_MAGNITUDE10 = 300  # |numeric power| <= 1e300
_MAX_NUMBER_DIGITS = 400  # digits of any numerator/denominator in a result
_MAX_NAMES_LISTED = 20  # declared names shown in an "undeclared name" message
_MAX_SHOWN_TEXT = 80  # characters of the expression shown in a syntax error

# (sympy function, minimum number of arguments, maximum or None for no limit);
# sqrt is built as a power so that the power limits apply to it.
_FUNCTIONS: Mapping[str, tuple[Callable[..., sympy.Expr], int, int | None]] = (
    MappingProxyType(
        {
            "sin": (sympy.sin, 1, 1),
            "cos": (sympy.cos, 1, 1),
            "tan": (sympy.tan, 1, 1),
            "exp": (sympy.exp, 1, 1),
            "log": (sympy.log, 1, 1),
            "sqrt": (sympy.sqrt, 1, 1),
            "tanh": (sympy.tanh, 1, 1),
            "sinh": (sympy.sinh, 1, 1),
            "cosh": (sympy.cosh, 1, 1),
            "abs": (sympy.Abs, 1, 1),
            "sign": (sympy.sign, 1, 1),
            "min": (sympy.Min, 2, None),
            "max": (sympy.Max, 2, None),
        }
    )
)

_ADDITIVE_OPS = (ast.Add, ast.Sub)
_MULTIPLICATIVE_OPS = (ast.Mult, ast.Div)

_EXPECTED = (
    "expected numbers, declared names, pi, the operators + - * / ** and calls of "
    + ", ".join(ALLOWED_FUNCTIONS)
)

# What to call a rejected syntax node in an error message.
_FORBIDDEN_NODES = MappingProxyType(
    {
        ast.Attribute: "attribute access (a.b)",
        ast.Subscript: "a subscript (a[i])",
        ast.Slice: "a slice",
        ast.Lambda: "a lambda expression",
        ast.Compare: "a comparison (<, ==, ...)",
        ast.BoolOp: "a boolean operator (and, or)",
        ast.IfExp: "a conditional expression (a if c else b)",
        ast.List: "a list",
        ast.Tuple: "a tuple",
        ast.Dict: "a dict",
        ast.Set: "a set",
        ast.ListComp: "a comprehension",
        ast.SetComp: "a comprehension",
        ast.DictComp: "a comprehension",
        ast.GeneratorExp: "a generator expression",
        ast.JoinedStr: "an f-string",
        ast.FormattedValue: "an f-string",
        ast.NamedExpr: "an assignment expression (:=)",
        ast.Starred: "a starred expression (*a)",
        ast.Await: "await",
        ast.Yield: "yield",
        ast.YieldFrom: "yield",
    }
)

_FORBIDDEN_BINARY_OPS = MappingProxyType(
    {
        ast.FloorDiv: "floor division '//' is not allowed (use '/')",
        ast.Mod: "the modulo operator '%' is not allowed",
        ast.MatMult: "matrix multiplication '@' is not allowed",
        ast.BitXor: "the bitwise operator '^' is not allowed (use '**' for powers)",
        ast.BitOr: "the bitwise operator '|' is not allowed",
        ast.BitAnd: "the bitwise operator '&' is not allowed",
        ast.LShift: "the shift operator '<<' is not allowed",
        ast.RShift: "the shift operator '>>' is not allowed",
    }
)

_FORBIDDEN_UNARY_OPS = MappingProxyType(
    {
        ast.Invert: "the bitwise operator '~' is not allowed",
        ast.Not: "the boolean operator 'not' is not allowed",
    }
)


# ----------------------------------------------------------------------------
# parse_expression
# ----------------------------------------------------------------------------


def parse_expression(
    text: str | int | float,
    names: Mapping[str, sympy.Expr],
    *,
    max_length: int = 10_000,
    max_depth: int = 100,
) -> sympy.Expr:
    """Parse a case-file expression into an exact sympy expression.

    Parameters
    ----------
    text : str or int or float
        The expression as found in the case file.  YAML turns values such as
        ``0`` or ``0.5`` into numbers, so ``int`` and ``float`` are accepted
        too (a float becomes the exact rational of its shortest decimal
        representation, e.g. ``0.01`` gives ``1/100``).
    names : Mapping[str, sympy.Expr]
        The declared names and what each stands for: a ``sympy.Symbol``, or an
        expression (an earlier intermediate definition) that is substituted
        for the name.
    max_length : int, optional
        Longest accepted text, in characters.
    max_depth : int, optional
        Deepest accepted nesting of operations.  Chains of ``+``/``-`` and
        of ``*``/``/`` count as one level however long they are.

    Returns
    -------
    sympy.Expr
        The expression, with exact (Integer/Rational) numbers.

    Raises
    ------
    ExpressionError
        If the input is not an accepted expression: wrong type, syntax error,
        a construct outside the grammar, an undeclared name, a wrong number of
        function arguments, exceeded resource limits, or a result that is
        infinite, undefined (e.g. ``1/0``) or not real (e.g. ``sqrt(-1)``).
    TypeError
        If `names` maps a name to something that is not a sympy expression.
    ValueError
        If `names` declares a reserved name (see :data:`RESERVED_NAMES`) or a
        dunder name; the caller must reject such declarations itself.
    """
    lookup = _declared_names(names)
    if isinstance(text, str):
        result = _parse_text(text, lookup, max_length, max_depth)
    else:
        result = _number_input(text)
    _check_result(result)
    return result


def _declared_names(names: Mapping[str, sympy.Expr]) -> Mapping[str, sympy.Expr]:
    """Validate `names` and key it by the NFKC form Python uses for identifiers."""
    lookup: dict[str, sympy.Expr] = {}
    for name, value in names.items():
        if not isinstance(value, sympy.Expr):
            raise TypeError(
                f"names[{name!r}] must be a sympy expression, found {type(value).__name__}"
            )
        if name in RESERVED_NAMES or _is_dunder(name):
            raise ValueError(f"{name!r} is a reserved name and cannot be declared")
        lookup[unicodedata.normalize("NFKC", name)] = value
    return MappingProxyType(lookup)


def _is_dunder(name: str) -> bool:
    """Return whether `name` looks like ``__something__`` (or starts with ``__``)."""
    return name.startswith("__")


def _describe_type(value: object) -> str:
    """Name the type of a rejected non-string input for an error message."""
    if isinstance(value, bool):
        return "a boolean (true/false)"
    if value is None:
        return "nothing (null)"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    return f"a {type(value).__name__}"


def _number_input(value: object) -> sympy.Expr:
    """Convert a number given directly (not as text) to an exact sympy number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ExpressionError(
            f"expected an expression string or a number, found {_describe_type(value)}"
        )
    if isinstance(value, int):
        return _integer(int(value), "the integer")
    return _float(float(value), repr(float(value)))


def _integer(value: int, description: str) -> sympy.Integer:
    """Return ``sympy.Integer(value)`` after checking its number of digits.

    `description` names the number in the error message.
    """
    if abs(value) >= 10**_MAX_LITERAL_DIGITS:
        raise ExpressionError(
            f"{description} has more than {_MAX_LITERAL_DIGITS} digits; "
            f"expected at most {_MAX_LITERAL_DIGITS} digits"
        )
    return sympy.Integer(value)


def _float(value: float, decimal_text: str) -> sympy.Rational:
    """Return the exact rational written by `decimal_text` (the text of `value`).

    `value` is the float Python read from that text; it is used to detect
    literals that overflow (``1e999``).
    """
    if not math.isfinite(value):
        raise ExpressionError(
            f"the number {_clip(decimal_text)} is not finite (too large for a float); "
            f"expected a magnitude of at most 1e{_MAX_LITERAL_EXPONENT10}"
        )
    try:
        decimal = Decimal(decimal_text)
    except InvalidOperation:  # pragma: no cover - Python literals are valid decimals
        decimal = Decimal(repr(value))
    if len(decimal.as_tuple().digits) > _MAX_LITERAL_DIGITS:
        raise ExpressionError(
            f"the number {_clip(decimal_text)} has more than {_MAX_LITERAL_DIGITS} "
            f"significant digits; expected at most {_MAX_LITERAL_DIGITS}"
        )
    smallest = Decimal(f"1e-{_MAX_LITERAL_EXPONENT10}")
    if decimal != 0 and not smallest <= abs(decimal) <= 1 / smallest:
        raise ExpressionError(
            f"the number {_clip(decimal_text)} is out of range; expected 0 or a magnitude "
            f"between 1e-{_MAX_LITERAL_EXPONENT10} and 1e{_MAX_LITERAL_EXPONENT10}"
        )
    fraction = Fraction(decimal)
    return sympy.Rational(fraction.numerator, fraction.denominator)


def _parse_text(
    text: str, lookup: Mapping[str, sympy.Expr], max_length: int, max_depth: int
) -> sympy.Expr:
    """Parse `text` with :func:`ast.parse` and convert the tree."""
    tree = _syntax_tree(text, max_length)
    converter = _Converter(_source_text(text), lookup, max_depth)
    try:
        return converter.convert(tree.body, 1)
    except ExpressionError:
        raise
    except (ArithmeticError, TypeError, ValueError) as exc:  # pragma: no cover - defensive
        raise ExpressionError(f"expression cannot be evaluated: {exc}") from exc
    except (RecursionError, MemoryError) as exc:
        raise ExpressionError(
            "expression too deeply nested or too large to evaluate; "
            "expected a simpler expression"
        ) from exc


def _syntax_tree(text: str, max_length: int) -> ast.Expression:
    """Check the raw text and return its syntax tree (``mode="eval"``)."""
    if len(text) > max_length:
        raise ExpressionError(
            f"expression is {len(text)} characters long; expected at most {max_length}"
        )
    if not text.strip():
        raise ExpressionError(f"empty expression; {_EXPECTED}")
    if "#" in text:
        raise ExpressionError("comments ('#') are not allowed in expressions")
    source = _source_text(text)
    try:
        with warnings.catch_warnings():
            # e.g. SyntaxWarning for "1 is 1"; such constructs are rejected below.
            warnings.simplefilter("ignore")
            return ast.parse(source, mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(_syntax_message(source, exc)) from exc
    except (RecursionError, MemoryError, ValueError) as exc:
        detail = f" ({exc})" if str(exc) else ""
        raise ExpressionError(
            f"expression too deeply nested or too large to parse{detail}; "
            "expected a simpler expression"
        ) from exc


def _source_text(text: str) -> str:
    """Return `text` on one line, without leading and trailing blanks.

    Python would take leading blanks for an indentation error; newlines only
    separate tokens here, so a long expression may span several YAML lines.
    """
    return " ".join(text.splitlines()).strip()


def _syntax_message(source: str, exc: SyntaxError) -> str:
    """Describe a syntax error with its column in the (whitespace-normalised) text."""
    shown = source if len(source) <= _MAX_SHOWN_TEXT else source[:_MAX_SHOWN_TEXT] + "..."
    if exc.lineno is None:  # e.g. a null character: no position
        where = ""
    elif exc.offset and exc.offset > 0:
        where = f" at column {exc.offset}"
    else:  # Python reports an unexpected end of input at offset 0
        where = f" at column {len(source) + 1} (the end)"
    reason = exc.msg or "invalid syntax"
    return f"invalid expression syntax{where} in {shown!r}: {reason}; {_EXPECTED}"


class _Converter:
    """Convert a whitelisted Python syntax tree to a sympy expression.

    Parameters
    ----------
    source : str
        The parsed text, on one line (for the exact text of float literals).
    lookup : Mapping[str, sympy.Expr]
        Declared names (NFKC-normalised) and their values.
    max_depth : int
        Deepest accepted nesting.
    """

    def __init__(self, source: str, lookup: Mapping[str, sympy.Expr], max_depth: int):
        # ast column offsets count UTF-8 bytes; slicing the bytes directly is
        # linear, unlike ast.get_source_segment, which splits lines per call.
        self._source_bytes = source.encode("utf-8")
        self._lookup = lookup
        self._max_depth = max_depth

    def convert(self, node: ast.AST, depth: int) -> sympy.Expr:
        """Convert `node`, found at nesting level `depth`."""
        if depth > self._max_depth:
            raise ExpressionError(
                f"expression nested deeper than {self._max_depth} levels; "
                "expected a flatter expression"
            )
        if isinstance(node, ast.BinOp):
            return self._binary(node, depth)
        if isinstance(node, ast.UnaryOp):
            return self._unary(node, depth)
        if isinstance(node, ast.Constant):
            return self._constant(node)
        if isinstance(node, ast.Name):
            return self._name(node)
        if isinstance(node, ast.Call):
            return self._call(node, depth)
        raise ExpressionError(f"{_construct_name(node)} is not allowed; {_EXPECTED}")

    # -- operators ---------------------------------------------------------

    def _binary(self, node: ast.BinOp, depth: int) -> sympy.Expr:
        """Convert ``a op b``; chains of + - and of * / are flattened."""
        if isinstance(node.op, _ADDITIVE_OPS):
            operands = _flatten_chain(node, _ADDITIVE_OPS)
            terms = [self._signed_term(op, operand, depth) for op, operand in operands]
            return sympy.Add(*terms)
        if isinstance(node.op, _MULTIPLICATIVE_OPS):
            operands = _flatten_chain(node, _MULTIPLICATIVE_OPS)
            factors = [self._factor(op, operand, depth) for op, operand in operands]
            return sympy.Mul(*factors)
        if isinstance(node.op, ast.Pow):
            base = self.convert(node.left, depth + 1)
            exponent = self.convert(node.right, depth + 1)
            return _power(base, exponent)
        raise ExpressionError(
            f"{_FORBIDDEN_BINARY_OPS.get(type(node.op), 'this operator is not allowed')}"
            f"; {_EXPECTED}"
        )

    def _signed_term(self, op: ast.operator | None, operand: ast.AST, depth: int) -> sympy.Expr:
        """Convert one term of a sum (negated if it follows a ``-``)."""
        term = self.convert(operand, depth + 1)
        return -term if isinstance(op, ast.Sub) else term

    def _factor(self, op: ast.operator | None, operand: ast.AST, depth: int) -> sympy.Expr:
        """Convert one factor of a product (inverted if it follows a ``/``)."""
        factor = self.convert(operand, depth + 1)
        if isinstance(op, ast.Div):
            if factor == 0:
                raise ExpressionError("division by zero; expected a nonzero divisor")
            return sympy.Pow(factor, -1)
        return factor

    def _unary(self, node: ast.UnaryOp, depth: int) -> sympy.Expr:
        """Convert ``-a`` and ``+a``."""
        if isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = self.convert(node.operand, depth + 1)
            return -operand if isinstance(node.op, ast.USub) else operand
        message = _FORBIDDEN_UNARY_OPS.get(type(node.op), "this operator is not allowed")
        raise ExpressionError(f"{message}; {_EXPECTED}")

    # -- leaves --------------------------------------------------------------

    def _constant(self, node: ast.Constant) -> sympy.Expr:
        """Convert an int or float literal to an exact number."""
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ExpressionError(f"{_constant_name(value)} is not allowed; {_EXPECTED}")
        text = self._literal_text(node) or repr(value)
        if isinstance(value, int):
            return _integer(value, f"the integer {_clip(text)}")
        return _float(value, text)

    def _literal_text(self, node: ast.Constant) -> str | None:
        """Return the source text of a literal (None if it has no position)."""
        if node.end_col_offset is None or node.lineno != 1 or node.end_lineno != 1:
            return None
        segment = self._source_bytes[node.col_offset : node.end_col_offset]
        return segment.decode("utf-8")

    def _name(self, node: ast.Name) -> sympy.Expr:
        """Look up a declared name or a constant."""
        name = node.id
        if name in _FUNCTIONS:
            raise ExpressionError(
                f"function '{name}' used as a value; expected a call such as {name}(x)"
            )
        if _is_dunder(name):
            raise ExpressionError(
                f"name '{_clip(name)}' is not allowed (names starting with '__' are reserved)"
            )
        if name in _CONSTANTS:
            return _CONSTANTS[name]
        if name in self._lookup:
            return self._lookup[name]
        raise ExpressionError(
            f"undeclared name '{_clip(name)}'; declared names: {_list_names(self._lookup)}"
        )

    def _call(self, node: ast.Call, depth: int) -> sympy.Expr:
        """Convert a call of an allowed function with positional arguments."""
        name = _called_function(node)
        if node.keywords:
            raise ExpressionError(
                f"keyword arguments are not allowed (in the call of '{name}'); "
                "expected positional arguments only"
            )
        if any(isinstance(arg, ast.Starred) for arg in node.args):
            raise ExpressionError(
                f"starred arguments (*a) are not allowed (in the call of '{name}')"
            )
        function, minimum, maximum = _FUNCTIONS[name]
        _check_argument_count(name, len(node.args), minimum, maximum)
        arguments = [self.convert(arg, depth + 1) for arg in node.args]
        if name == "sqrt":
            return _power(arguments[0], sympy.S.Half)
        if name in _GROWING_FUNCTIONS and not arguments[0].free_symbols:
            _check_growth(name, arguments[0])
        try:
            value = function(*arguments)
        except (ArithmeticError, TypeError, ValueError) as exc:
            # e.g. sympy's Min/Max refuse arguments that are not real
            raise ExpressionError(f"cannot apply {name} to these arguments: {exc}") from exc
        # Checked here, not only at the end: exp(-abs(log(0))) would become 0.
        _check_finite(value, f"the value of {name}(...)")
        return value


_GROWING_FUNCTIONS = frozenset({"exp", "sinh", "cosh"})
_MAX_GROWTH_ARGUMENT = 690.0  # e**690 ~ 1e299: the largest exponent whose value is a float


def _check_growth(name: str, argument: sympy.Expr) -> None:
    """Refuse exp/sinh/cosh of a constant whose value is not a float (exp(exp(exp(10))) ...)."""
    try:
        value = complex(argument.evalf(30))
    except (ArithmeticError, TypeError, ValueError) as exc:
        raise ExpressionError(f"the argument of {name}(...) cannot be evaluated: {exc}") from None
    if not abs(value.real) <= _MAX_GROWTH_ARGUMENT:
        raise ExpressionError(
            f"{name}(...) of a constant {value.real:.3g} overflows; expected an argument of magnitude at most "
            f"{_MAX_GROWTH_ARGUMENT:g} (a value below 1e300)"
        )


def _flatten_chain(
    node: ast.BinOp, ops: tuple[type[ast.operator], ...]
) -> list[tuple[ast.operator | None, ast.AST]]:
    """Flatten the left spine of a chain of `ops`, iteratively.

    ``a - b + c`` gives ``[(None, a), (Sub, b), (Add, c)]``.
    """
    reversed_operands: list[tuple[ast.operator | None, ast.AST]] = []
    current: ast.AST = node
    while isinstance(current, ast.BinOp) and isinstance(current.op, ops):
        reversed_operands.append((current.op, current.right))
        current = current.left
    reversed_operands.append((None, current))
    reversed_operands.reverse()
    return reversed_operands


def _called_function(node: ast.Call) -> str:
    """Return the name of the allowed function `node` calls, or raise."""
    func = node.func
    allowed = ", ".join(ALLOWED_FUNCTIONS)
    if not isinstance(func, ast.Name):
        raise ExpressionError(
            "only the allowed functions can be called, by name; found a call of "
            f"{_construct_name(func)}; allowed functions: {allowed}"
        )
    if func.id in _CONSTANTS:
        raise ExpressionError(f"'{func.id}' is a constant, not a function; write {func.id}")
    if func.id not in _FUNCTIONS:
        raise ExpressionError(
            f"call of '{_clip(func.id)}' is not allowed; allowed functions: {allowed}"
        )
    return func.id


def _check_argument_count(name: str, count: int, minimum: int, maximum: int | None) -> None:
    """Raise unless `count` arguments are acceptable for function `name`."""
    if maximum == minimum and count != minimum:
        raise ExpressionError(
            f"{name} takes exactly {minimum} argument{'s' if minimum != 1 else ''}, "
            f"found {count}"
        )
    if count < minimum or (maximum is not None and count > maximum):
        raise ExpressionError(f"{name} takes {minimum} or more arguments, found {count}")


def _construct_name(node: ast.AST) -> str:
    """Name the construct `node` is, for an error message."""
    for node_type, name in _FORBIDDEN_NODES.items():
        if isinstance(node, node_type):
            return name
    if isinstance(node, ast.Constant):
        return _constant_name(node.value)
    if isinstance(node, ast.Call):
        return "the result of a call"
    if isinstance(node, ast.BinOp):
        return "the result of an operator"
    return f"the construct {type(node).__name__}"


def _constant_name(value: Any) -> str:
    """Name the kind of literal `value` is, for an error message."""
    if isinstance(value, bool):
        return "a boolean literal (True/False)"
    if isinstance(value, complex):
        return "a complex number"
    if isinstance(value, str):
        return "a string literal"
    if isinstance(value, bytes):
        return "a bytes literal"
    if value is None:
        return "None"
    return f"the literal {type(value).__name__}"


def _clip(text: str, limit: int = 40) -> str:
    """Return `text`, shortened to `limit` characters (plus "...") for a message."""
    return text if len(text) <= limit else text[:limit] + "..."


def _list_names(lookup: Mapping[str, sympy.Expr]) -> str:
    """List declared names, sorted, at most ``_MAX_NAMES_LISTED`` of them."""
    declared = sorted(lookup)
    if not declared:
        return "(none)"
    shown = ", ".join(_clip(name) for name in declared[:_MAX_NAMES_LISTED])
    return shown + ", ..." if len(declared) > _MAX_NAMES_LISTED else shown


# -- powers and number sizes --------------------------------------------------


def _power(base: sympy.Expr, exponent: sympy.Expr) -> sympy.Expr:
    """Return ``base**exponent`` after checking it cannot blow up."""
    if isinstance(exponent, sympy.Number):
        _check_exponent(exponent)
        if isinstance(base, sympy.Number):
            _check_numeric_power(base, exponent)
        elif base.is_Mul:
            coefficient = base.as_coeff_Mul()[0]
            _check_numeric_power(coefficient, exponent)
    return sympy.Pow(base, exponent)


def _check_exponent(exponent: sympy.Number) -> None:
    """Reject a numeric exponent larger than ``_MAX_EXPONENT`` in magnitude."""
    if bool(abs(exponent) > _MAX_EXPONENT):
        raise ExpressionError(
            f"exponent {_short(exponent)} is too large; expected a numeric "
            f"exponent of magnitude at most {_MAX_EXPONENT}"
        )


def _check_numeric_power(base: sympy.Number, exponent: sympy.Number) -> None:
    """Reject ``base**exponent`` (both numbers) if it would be huge, without computing it."""
    if base == 0:
        if exponent < 0:
            raise ExpressionError("0 raised to a negative power (division by zero)")
        return
    magnitude10 = _log10_abs(base) * float(exponent)
    if magnitude10 > _MAX_POWER_MAGNITUDE10:
        raise ExpressionError(
            f"the power {_short(base)}**{_short(exponent)} is too large; expected a "
            f"value of magnitude at most 1e{_MAX_POWER_MAGNITUDE10}"
        )
    if isinstance(base, sympy.Rational):
        digits = max(_log10_abs(sympy.Integer(base.p)), _log10_abs(sympy.Integer(base.q)))
        if digits * abs(float(exponent)) > _MAX_NUMBER_DIGITS:
            raise ExpressionError(
                f"the power {_short(base)}**{_short(exponent)} has too many digits; "
                f"expected numbers of at most {_MAX_NUMBER_DIGITS} digits"
            )


def _log10_abs(number: sympy.Number) -> float:
    """Return ``log10(|number|)`` for a nonzero number, also for huge rationals."""
    if isinstance(number, sympy.Rational):
        return math.log10(abs(int(number.p))) - math.log10(int(number.q))
    magnitude = abs(float(number))
    return math.inf if magnitude == math.inf else math.log10(magnitude)


def _short(number: sympy.Expr) -> str:
    """Print a number for a message, shortened if long."""
    if isinstance(number, sympy.Rational) and max(abs(number.p), number.q) >= 10**40:
        return "(a number with more than 40 digits)"
    text = str(number)
    return f"({text})" if not isinstance(number, sympy.Integer) or number < 0 else text


def _check_finite(value: sympy.Expr, what: str) -> None:
    """Reject `value` if it contains an infinity, nan or an interval (sin(oo))."""
    if value.has(sympy.zoo, sympy.oo, -sympy.oo, sympy.nan, sympy.AccumBounds):
        raise ExpressionError(
            f"{what} is infinite or undefined (for example a division by zero, "
            "log(0) or tan(pi/2)); expected a finite expression"
        )


def _check_result(result: sympy.Expr) -> None:
    """Reject results that are infinite, undefined, not real, or too large.

    Too large: a numeric exponent above ``_MAX_EXPONENT`` (sympy combines
    ``(x**100)**100`` into ``x**10000``) or a number with more than
    ``_MAX_NUMBER_DIGITS`` digits.
    """
    _check_finite(result, "expression")
    if result.has(sympy.I):
        raise ExpressionError(
            "expression is not real (it contains the imaginary unit, e.g. from "
            "sqrt(-1)); expected a real-valued expression"
        )
    for power in result.atoms(sympy.Pow):
        # powers of powers and products of powers combine, e.g. (x**100)**100
        if isinstance(power.exp, sympy.Number):
            _check_exponent(power.exp)
    limit = 10**_MAX_NUMBER_DIGITS
    for number in result.atoms(sympy.Rational):
        if abs(number.p) >= limit or number.q >= limit:
            raise ExpressionError(
                f"expression contains a number with more than {_MAX_NUMBER_DIGITS} "
                "digits; expected smaller numbers"
            )


# ----------------------------------------------------------------------------
# to_text
# ----------------------------------------------------------------------------


_WRITABLE_FUNCTIONS = (
    sympy.sin, sympy.cos, sympy.tan, sympy.exp, sympy.log, sympy.tanh,
    sympy.sinh, sympy.cosh, sympy.Abs, sympy.sign, sympy.Min, sympy.Max,
)
_WRITABLE_OPERATIONS = (sympy.Add, sympy.Mul, sympy.Pow)


def to_text(expr: sympy.Expr) -> str:
    """Write a sympy expression in case-file syntax.

    ``parse_expression(to_text(e), names)`` gives back an expression equal
    to `e` when `names` maps every symbol name of `e` to that symbol (exactly
    so for expressions with exact numbers; a ``sympy.Float`` is written with
    the shortest decimal that identifies it and is read back as that exact
    decimal).

    Parameters
    ----------
    expr : sympy.Expr
        The expression.  It may use symbols whose names are valid,
        non-reserved identifiers, exact numbers, finite floats, ``pi``,
        ``E``, ``+ - * / **`` and the functions of :data:`ALLOWED_FUNCTIONS`.

    Returns
    -------
    str
        The text, e.g. ``"x1 + theta1*u*(x2 + 1)"``.

    Raises
    ------
    ExpressionError
        If `expr` contains something the case-file syntax cannot express
        (``I``, ``oo``, ``zoo``, ``nan``, ``Piecewise``, derivatives, unknown
        functions, dummy symbols, symbols with unusable names, numbers with
        more than 400 digits, ...).
    """
    if not isinstance(expr, sympy.Expr):
        raise ExpressionError(
            f"cannot write {_describe_type(expr)} in case-file syntax; "
            "expected a sympy expression"
        )
    for node in _distinct_preorder(expr):
        _check_writable(node)
    return _CaseFilePrinter().doprint(expr)


def _distinct_preorder(expr: sympy.Basic):
    """The nodes of ``preorder_traversal(expr)`` in the order of their first occurrence, each once.

    A model with M(x)^-1 inside (``LUsolve``) is a DAG of a few hundred
    distinct nodes whose tree has millions (docs/mimo.md, "Load and analysis time").
    """
    seen, stack = set(), [expr]
    while stack:
        node = stack.pop()
        if node in seen:
            continue
        seen.add(node)
        yield node
        stack.extend(reversed(node.args))


def _check_writable(node: sympy.Basic) -> None:
    """Raise unless `node` (one node of an expression) has a case-file spelling."""
    if isinstance(node, sympy.Symbol):
        _check_symbol_name(node)
        return
    if isinstance(node, (sympy.Rational, sympy.Float)) or node in (sympy.pi, sympy.E):
        return
    if type(node) in _WRITABLE_OPERATIONS or type(node) in _WRITABLE_FUNCTIONS:
        return
    raise ExpressionError(
        f"cannot write {type(node).__name__} ({_node_text(node)}) in case-file syntax; "
        f"{_EXPECTED}"
    )


def _node_text(node: sympy.Basic) -> str:
    """Print `node` for an error message, shortened to 60 characters."""
    try:
        return _clip(str(node), 60)
    except ValueError:  # e.g. an integer too long for str()
        return "..."


def _check_symbol_name(symbol: sympy.Symbol) -> None:
    """Raise unless `symbol` is a plain Symbol whose name can be declared."""
    name = symbol.name
    if type(symbol) is not sympy.Symbol:
        raise ExpressionError(
            f"cannot write the {type(symbol).__name__} symbol '{name}' in case-file "
            "syntax; expected ordinary symbols"
        )
    usable = (
        name.isidentifier()
        and unicodedata.normalize("NFKC", name) == name
        and name not in RESERVED_NAMES
        and not _is_dunder(name)
    )
    if not usable:
        raise ExpressionError(
            f"cannot write the symbol {name!r} in case-file syntax; expected a name "
            "that is an identifier and not reserved"
        )


class _CaseFilePrinter(StrPrinter):
    """StrPrinter that spells functions and numbers as case files do.

    One printer prints one expression; the text of each distinct
    subexpression is kept (``_print`` without options is a pure function of
    the node here: the one level-dependent method of StrPrinter,
    ``_print_Float``, is replaced below), so a shared node is printed once,
    not once per occurrence in the tree (7.3 s -> 0.2 s for the 1.9 MB of
    ``analyze --json`` of the arm with two flexible links, same text).
    """

    def __init__(self, settings=None):
        super().__init__(settings)
        self._texts = {}

    def _print(self, expr, **kwargs) -> str:
        if kwargs or not isinstance(expr, sympy.Basic):
            return super()._print(expr, **kwargs)
        text = self._texts.get(expr)
        if text is None:
            text = self._texts[expr] = super()._print(expr)
        return text

    def _print_Abs(self, expr: sympy.Abs) -> str:
        return f"abs({self._print(expr.args[0])})"

    def _print_Min(self, expr: sympy.Min) -> str:
        return f"min({', '.join(self._print(arg) for arg in expr.args)})"

    def _print_Max(self, expr: sympy.Max) -> str:
        return f"max({', '.join(self._print(arg) for arg in expr.args)})"

    def _print_Exp1(self, expr: sympy.Expr) -> str:
        return "exp(1)"

    def _print_Pi(self, expr: sympy.Expr) -> str:
        return "pi"

    def _print_Integer(self, expr: sympy.Integer) -> str:
        return _integer_text(int(expr.p))

    def _print_Zero(self, expr: sympy.Integer) -> str:
        return "0"

    def _print_Rational(self, expr: sympy.Rational) -> str:
        if expr.q == 1:
            return _integer_text(int(expr.p))
        return f"{_integer_text(int(expr.p))}/{_integer_text(int(expr.q))}"

    def _print_Float(self, expr: sympy.Float) -> str:
        return _float_text(expr)


def _integer_text(value: int) -> str:
    """Write an integer; one of more than 100 digits as a sum of 100-digit chunks.

    The parser rejects integer literals longer than 100 digits, so e.g.
    ``c1*10**100 + c0`` is written instead, in parentheses.
    """
    if abs(value) >= 10**_MAX_NUMBER_DIGITS:
        raise ExpressionError(
            f"cannot write a number with more than {_MAX_NUMBER_DIGITS} digits in "
            "case-file syntax"
        )
    if abs(value) < 10**_MAX_LITERAL_DIGITS:
        return str(value)
    chunk = 10**_MAX_LITERAL_DIGITS
    remaining, terms, position = abs(value), [], 0
    while remaining:
        remaining, digits = divmod(remaining, chunk)
        if digits:
            terms.append(str(digits) + f"*10**{_MAX_LITERAL_DIGITS}" * position)
        position += 1
    body = " + ".join(reversed(terms))
    return f"(-({body}))" if value < 0 else f"({body})"


def _float_text(expr: sympy.Float) -> str:
    """Write a finite Float with repr-like (shortest round-trip) precision."""
    value = float(expr)
    if not math.isfinite(value):
        raise ExpressionError(f"cannot write the non-finite number {expr} in case-file syntax")
    if value != 0 and abs(math.log10(abs(value))) > _MAX_LITERAL_EXPONENT10:
        raise ExpressionError(
            f"cannot write the number {value!r} in case-file syntax; expected a "
            f"magnitude between 1e-{_MAX_LITERAL_EXPONENT10} and 1e{_MAX_LITERAL_EXPONENT10}"
        )
    if expr._prec <= 53:
        return repr(value)
    dps = min(prec_to_dps(expr._prec), _MAX_LITERAL_DIGITS)
    return to_str(expr._mpf_, dps, strip_zeros=True).removeprefix("+")
