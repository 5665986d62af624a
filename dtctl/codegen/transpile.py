"""Python AST -> C99 for the restricted scalar style of the closed-loop step functions.

The subset (the one ``docs/architecture.md`` of the one-definition issue writes down):

* arguments: arrays and scalars, typed by string annotations (``"real"``,
  ``"double"``, ``"long"``, ``"real[N]"``, ``"double[P*P]"``, sizes being
  compile-time constants) or by a ``signature`` mapping given to
  :func:`transpile_function`; the top-level step's ``s``, ``inp``, ``out``
  are pointers to the generated structs (``s.theta[j]`` -> ``s->theta[j]``);
* locals: scalars (their type inferred from the first assignment: ``long``
  for integer expressions, ``int`` for comparisons, ``double`` when a double
  operand is involved, ``dt_real`` otherwise) and arrays made by the
  allocators ``empty(n)`` (``dt_real``) and ``empty_double(n)``;
* ``for i in range(a, b[, step])``, ``if``/``else``, ``break``, ``continue``,
  ``return`` of one scalar; assignments, augmented assignments and the
  swap ``a, b = b, a``; element reads and writes, with ``P[i, j]`` on a 2-D
  argument flattened row-major;
* arithmetic, comparisons, ``and``/``or``/``not``, ``select(c, a, b)`` -> ``c ? a : b``;
* literals: ``F(0.5)`` a ``dt_real`` literal (the exact float32 or float64
  value of the Python float, printed in hexadecimal so the compiler does not
  round a decimal again), a bare float a double literal, an int a ``long``;
  ``D(x)``/``R(x)`` casts to double/``dt_real``;
* math: :data:`MATH_FUNCTIONS` (``math.`` or ``np.`` prefixes allowed), each
  printed as a ``DT_<NAME>`` macro of the header (``tanhf`` for float32);
* ``cfg.NAME``: a compile-time constant ``DT_NAME`` of the generated code;
* calls to other step functions and to the model functions by name.

Anything else (tuples, comprehensions, try, classes, strings, attributes
other than the above) raises :class:`TranspileError` naming the line.
"""

from __future__ import annotations

import ast
import functools
import inspect
import math
import textwrap
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MATH_FUNCTIONS", "CFunction", "Scope", "TranspileError", "c_literal", "transpile_function"]

MATH_FUNCTIONS = {
    "sqrt": 1, "fabs": 1, "tanh": 1, "sin": 1, "cos": 1, "tan": 1, "exp": 1, "log": 1, "sinh": 1, "cosh": 1,
    "floor": 1, "rint": 1, "isfinite": 1, "isnan": 1, "pow": 2, "fmin": 2, "fmax": 2,
}
"""The <math.h> functions the step language may call, with their arity (``abs`` is ``fabs`` on a float)."""

_ALIASES = {"abs": "fabs", "absolute": "fabs", "minimum": "fmin", "maximum": "fmax", "power": "pow"}

_REAL_TYPES = ("real", "double", "long", "int")
_C_TYPES = {"real": "dt_real", "double": "double", "long": "long", "int": "int"}


class TranspileError(ValueError):
    """A construct outside the step language (the message names the function and line)."""


def c_literal(value: float, kind: str, dtype=np.float64) -> str:
    """An exact C literal of ``value`` as the type ``kind`` holds it.

    Parameters
    ----------
    value : float
    kind : {"real", "double", "long", "int"}
    dtype : numpy dtype
        What ``dt_real`` is (float32 or float64).

    Returns
    -------
    str
        A hexadecimal floating literal (``0x1.8p-1f``) of the value rounded
        once to the type, ``INFINITY``/``NAN`` forms for the non-finite, or
        an integer literal.
    """
    if kind in ("long", "int"):
        return f"{int(value)}L" if kind == "long" else str(int(value))
    single = kind == "real" and np.dtype(dtype) == np.float32
    number = float(np.float32(value)) if single else float(value)
    cast = "(dt_real)" if kind == "real" else "(double)"
    if math.isnan(number):
        return f"{cast}NAN"
    if math.isinf(number):
        return f"{cast}({'-' if number < 0 else ''}INFINITY)"
    text = number.hex()
    if number == 0.0:
        text = "-0x0p+0" if math.copysign(1.0, number) < 0 else "0x0p+0"
    return f"({text}f)" if single else f"({text})" if text.startswith("-") else text


@dataclass
class Scope:
    """What a function body may name besides its arguments and locals.

    Attributes
    ----------
    constants : dict
        ``cfg.NAME`` -> (kind, value): compile-time constants, printed ``DT_NAME``.
    structs : dict
        Argument name (``s``, ``inp``, ``out``) -> {field: (kind, length or None)}.
    functions : dict
        Callable name -> {"params": [(name, kind, length or None, const)], "returns": kind or None, "c_name": str}.
    dtype : numpy dtype
        What ``dt_real`` is.
    runtime : frozenset of str
        Constants whose values the code must not depend on at generation time (the C loop sets
        them per run, :mod:`dtctl.codegen.cloop`): never resolved as a structural branch.
    """

    constants: dict = field(default_factory=dict)
    structs: dict = field(default_factory=dict)
    functions: dict = field(default_factory=dict)
    dtype: object = np.float64
    runtime: frozenset = frozenset()

    def size(self, text: str) -> int:
        """A size annotation (``"N"``, ``"P*P"``, ``"3"``) evaluated on the integer constants."""
        names = {k: int(v) for k, (kind, v) in self.constants.items() if kind == "long" and np.ndim(v) == 0}
        try:
            return int(eval(compile(text, "<size>", "eval"), {"__builtins__": {}}, names))  # noqa: S307 - safe: sizes of our own annotations, never user text
        except Exception as exc:  # noqa: BLE001 - reported as a transpile error
            raise TranspileError(f"size {text!r} is not an integer expression of the constants ({exc})") from None


@dataclass
class CFunction:
    """One transpiled function.

    Attributes
    ----------
    name : str
        The Python name.
    c_name : str
    source : str
        The C definition.
    prototype : str
        Its declaration (without the semicolon).
    calls : set of str
        Names of the functions it calls (step and model functions).
    params : list
        (name, kind, length or None, const) of each parameter.
    returns : str or None
    c_calls : set of str
        The C names of the step functions it calls.
    """

    name: str
    c_name: str
    source: str
    prototype: str
    calls: set
    params: list
    returns: str | None
    c_calls: set = field(default_factory=set)


def _parse_annotation(text, scope: Scope):
    """``"real[N]"`` -> ("real", N); ``"long"`` -> ("long", None)."""
    if not isinstance(text, str):
        raise TranspileError(f"annotation {text!r} must be a string such as 'real' or 'real[N]'")
    text = text.strip()
    if "[" in text:
        kind, _, rest = text.partition("[")
        size_text = rest.rstrip("]")
        kind = kind.strip()
        shape = tuple(scope.size(part) for part in size_text.split(","))
    else:
        kind, shape = text, None
    if kind not in _REAL_TYPES:
        raise TranspileError(f"unknown type {kind!r}; expected one of {', '.join(_REAL_TYPES)}")
    return kind, shape


def _join(a: str, b: str) -> str:
    """The arithmetic type of an operation on kinds ``a`` and ``b`` (C's usual conversions)."""
    for kind in ("double", "real"):
        if kind in (a, b):
            return kind
    return "long"


class _Emitter(ast.NodeVisitor):
    """Translates one function body; collects locals, calls and stores."""

    def __init__(self, name: str, scope: Scope, params: dict, literal_kind: str = "real"):
        self.name = name
        self.literal_kind = literal_kind  # what F() and empty() make: dt_real, or double in a float64 part of a float32 controller
        self.scope = scope
        self.params = params  # name -> (kind, shape or None)
        self.locals: dict = {}  # name -> (kind, shape or None)
        self.calls: set = set()
        self.c_calls: set = set()  # the C names called (a Python function transpiled twice has two)
        self.stored: set = set()  # array parameters written or passed on as writable
        self.lines: list = []
        self.declarations: list = []  # every local is declared at the top (C scopes are blocks, Python's the function)
        self.depth = 1
        self.returns = None
        self.temp = 0

    # -- helpers --------------------------------------------------------------------------
    def fail(self, node, message):
        line = getattr(node, "lineno", "?")
        raise TranspileError(f"{self.name}, line {line}: {message}")

    def emit(self, text: str):
        self.lines.append("    " * self.depth + text)

    def lookup(self, name, node):
        if name in self.locals:
            return self.locals[name]
        if name in self.params:
            return self.params[name]
        if name in self.scope.constants and np.ndim(self.scope.constants[name][1]) == 0:
            return self.scope.constants[name][0], None  # a namespace constant (SINGULAR_GAIN, ...)
        self.fail(node, f"unknown name {name!r} (locals must be assigned before use)")

    def literal(self, value, kind):
        return c_literal(value, kind, self.scope.dtype)

    # -- expressions: return (text, kind) ----------------------------------------------------
    def expr(self, node):
        method = getattr(self, "x_" + type(node).__name__, None)
        if method is None:
            self.fail(node, f"{type(node).__name__} is not part of the step language")
        return method(node)

    def x_Constant(self, node):
        value = node.value
        if isinstance(value, bool):
            return ("1" if value else "0"), "int"
        if isinstance(value, int):
            return self.literal(value, "long"), "long"
        if isinstance(value, float):
            return self.literal(value, "double"), "double"
        self.fail(node, f"constant {value!r} is not a number")

    def x_Name(self, node):
        kind, shape = self.lookup(node.id, node)
        if shape is not None:
            self.fail(node, f"array {node.id!r} used as a scalar")
        if node.id not in self.locals and node.id not in self.params:
            return f"DT_{node.id}", kind
        return node.id, kind

    def x_Attribute(self, node):
        base = node.value
        if isinstance(base, ast.Name) and base.id == "cfg":
            if node.attr not in self.scope.constants:
                self.fail(node, f"no constant cfg.{node.attr}")
            if np.ndim(self.scope.constants[node.attr][1]) != 0:
                self.fail(node, f"cfg.{node.attr} is an array")
            return f"DT_{node.attr}", self.scope.constants[node.attr][0]
        if isinstance(base, ast.Name) and base.id in self.scope.structs:
            fields = self.scope.structs[base.id]
            if node.attr not in fields:
                self.fail(node, f"struct {base.id} has no field {node.attr!r}")
            kind, length = fields[node.attr]
            if length is not None:
                self.fail(node, f"array field {base.id}.{node.attr} used as a scalar")
            return f"{base.id}->{node.attr}", kind
        if isinstance(base, ast.Attribute) and base.attr == "shape":
            self.fail(node, "use x.shape[i]")
        self.fail(node, "attribute access other than cfg.NAME and the step structs")

    def _array(self, node):
        """(C text of the array, kind, shape) for a Name or struct field."""
        if isinstance(node, ast.Name):
            kind, shape = self.lookup(node.id, node)
            if shape is None:
                self.fail(node, f"{node.id!r} is a scalar, not an array")
            return node.id, kind, shape, node.id
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "cfg":
            entry = self.scope.constants.get(node.attr)
            if entry is None or np.ndim(entry[1]) != 1:
                self.fail(node, f"cfg.{node.attr} is not a constant array")
            return f"DT_{node.attr}", entry[0], (len(entry[1]),), None
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in self.scope.structs:
            fields = self.scope.structs[node.value.id]
            if node.attr not in fields or fields[node.attr][1] is None:
                self.fail(node, f"{node.value.id}.{node.attr} is not an array field")
            kind, length = fields[node.attr]
            return f"{node.value.id}->{node.attr}", kind, (length,), None
        self.fail(node, "an array must be a name or a struct field")

    def _index(self, node, shape):
        parts = node.elts if isinstance(node, ast.Tuple) else [node]
        if len(parts) != len(shape):
            self.fail(node, f"{len(parts)} indices for an array of {len(shape)} dimensions")
        texts = []
        for part in parts:
            text, kind = self.expr(part)
            if kind not in ("long", "int"):
                self.fail(part, "an index must be an integer expression")
            texts.append(text)
        flat = texts[0]
        for text, size in zip(texts[1:], shape[1:]):
            flat = f"({flat}) * {size}L + ({text})"
        return flat

    def x_Subscript(self, node):
        value = node.value
        if isinstance(value, ast.Attribute) and value.attr == "shape" and isinstance(value.value, ast.Name):
            _, shape = self.lookup(value.value.id, node)
            axis = node.slice
            if shape is None or not isinstance(axis, ast.Constant) or not isinstance(axis.value, int):
                self.fail(node, "x.shape[i] needs an array and a constant i")
            return f"{shape[axis.value]}L", "long"
        text, kind, shape, _ = self._array(value)
        return f"{text}[{self._index(node.slice, shape)}]", kind

    def x_UnaryOp(self, node):
        text, kind = self.expr(node.operand)
        if isinstance(node.op, ast.USub):
            return f"(-{text})", kind
        if isinstance(node.op, ast.UAdd):
            return text, kind
        if isinstance(node.op, ast.Not):
            return f"(!{text})", "int"
        self.fail(node, "unsupported unary operator")

    _BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}

    def x_BinOp(self, node):
        left, lk = self.expr(node.left)
        right, rk = self.expr(node.right)
        if isinstance(node.op, ast.Pow):
            kind = _join(lk, rk) if _join(lk, rk) != "long" else "double"
            self.calls.add("pow")
            return f"DT_POW({left}, {right})" if kind == "real" else f"pow({left}, {right})", kind
        if isinstance(node.op, ast.Mod):
            if lk != "long" or rk != "long":
                self.fail(node, "% only on integers (use floor for floats)")
            return f"((({left}) % ({right}) + ({right})) % ({right}))", "long"  # Python's floor modulo
        if isinstance(node.op, ast.FloorDiv):
            self.fail(node, "// is not part of the step language")
        op = self._BINARY.get(type(node.op))
        if op is None:
            self.fail(node, f"operator {type(node.op).__name__} is not part of the step language")
        kind = _join(lk, rk)
        if op == "/" and kind == "long":
            self.fail(node, "/ on integers (Python's true division): write D(a) / b")
        return f"({left} {op} {right})", kind

    _COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}

    def x_Compare(self, node):
        parts = []
        left, _ = self.expr(node.left)
        for op, comparator in zip(node.ops, node.comparators):
            symbol = self._COMPARE.get(type(op))
            if symbol is None:
                self.fail(node, f"comparison {type(op).__name__} is not part of the step language")
            right, _ = self.expr(comparator)
            parts.append(f"({left} {symbol} {right})")
            left = right
        return ("(" + " && ".join(parts) + ")" if len(parts) > 1 else parts[0]), "int"

    def x_BoolOp(self, node):
        op = " && " if isinstance(node.op, ast.And) else " || "
        return "(" + op.join(self.expr(v)[0] for v in node.values) + ")", "int"

    def x_IfExp(self, node):
        cond, _ = self.expr(node.test)
        a, ak = self.expr(node.body)
        b, bk = self.expr(node.orelse)
        return f"({cond} ? {a} : {b})", _join(ak, bk) if "int" not in (ak, bk) else ak

    def _callee(self, node):
        func = node.func
        if isinstance(func, ast.Name):
            return func.id
        if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) and func.value.id in ("math", "np", "numpy"):
            return func.attr
        self.fail(node, "calls are to step, model and math functions by name")

    def x_Call(self, node):
        name = self._callee(node)
        args = node.args
        if node.keywords:
            self.fail(node, "keyword arguments are not part of the step language")
        if name in ("F", "D", "R"):
            if len(args) != 1:
                self.fail(node, f"{name}() takes one argument")
            target = {"F": self.literal_kind, "D": "double", "R": "real"}[name]
            if isinstance(args[0], ast.Constant) or (isinstance(args[0], ast.UnaryOp) and isinstance(args[0].operand, ast.Constant)):
                try:
                    value = float(ast.literal_eval(args[0]))
                except ValueError:
                    self.fail(node, f"{name}() of a literal number only")
                return self.literal(value, target), target
            text, _ = self.expr(args[0])
            return f"(({_C_TYPES[target]})({text}))", target
        if name in ("both", "either", "negate"):  # boolean algebra on data (numpy &, |, ~)
            texts = [self.expr(a)[0] for a in args]
            if name == "negate":
                return f"(!{texts[0]})", "int"
            return "(" + (" && " if name == "both" else " || ").join(texts) + ")", "int"
        if name == "select":
            if len(args) != 3:
                self.fail(node, "select(cond, a, b) takes three arguments")
            cond, _ = self.expr(args[0])
            a, ak = self.expr(args[1])
            b, bk = self.expr(args[2])
            return f"({cond} ? {a} : {b})", _join(ak, bk)
        name = _ALIASES.get(name, name)
        if name in MATH_FUNCTIONS:
            if len(args) != MATH_FUNCTIONS[name]:
                self.fail(node, f"{name}() takes {MATH_FUNCTIONS[name]} argument(s)")
            texts, kinds = zip(*(self.expr(a) for a in args))
            if name == "fabs" and all(k in ("long", "int") for k in kinds):
                return f"labs({texts[0]})", "long"
            kind = "double" if "double" in kinds else "real" if "real" in kinds else "double"
            self.calls.add(name)
            if name in ("isfinite", "isnan"):
                return f"{name}({texts[0]})", "int"
            return (f"DT_{name.upper()}({', '.join(texts)})" if kind == "real" else f"{name}({', '.join(texts)})"), kind
        if name not in self.scope.functions:
            self.fail(node, f"unknown function {name!r}")
        info = self.scope.functions[name]
        params = info["params"]
        if len(args) != len(params):
            self.fail(node, f"{name}() takes {len(params)} arguments, got {len(args)}")
        texts = []
        for arg, (pname, kind, shape, const) in zip(args, params):
            if kind == "struct":
                if not (isinstance(arg, ast.Name) and arg.id in self.scope.structs):
                    self.fail(arg, f"{name}() takes the struct {pname!r} here")
                texts.append(arg.id)
                continue
            if shape is not None:
                text, _akind, _ashape, local = self._array(arg)
                if not const and local is not None and local in self.params:
                    self.stored.add(local)
                texts.append(text)
            else:
                texts.append(self.expr(arg)[0])
        self.calls.add(name)
        self.c_calls.add(info["c_name"])
        return f"{info['c_name']}({', '.join(texts)})", info["returns"] or "int"

    # -- statements -------------------------------------------------------------------------
    def body(self, statements):
        for statement in statements:
            method = getattr(self, "s_" + type(statement).__name__, None)
            if method is None:
                self.fail(statement, f"{type(statement).__name__} statements are not part of the step language")
            method(statement)

    def s_Expr(self, node):
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return  # a docstring
        if not isinstance(node.value, ast.Call):
            self.fail(node, "an expression statement must be a call")
        text, _ = self.expr(node.value)
        self.emit(f"{text};")

    def s_Pass(self, node):
        self.emit(";")

    def s_Return(self, node):
        if node.value is None or (isinstance(node.value, ast.Constant) and node.value.value is None):
            self.emit("return;")
            return
        text, kind = self.expr(node.value)
        self.returns = kind if self.returns is None else _join(self.returns, kind)
        self.emit(f"return {text};")

    def s_Break(self, node):
        self.emit("break;")

    def s_Continue(self, node):
        self.emit("continue;")

    def _store(self, target, text, kind, node):
        if isinstance(target, ast.Name):
            name = target.id
            if name in self.params:
                pkind, shape = self.params[name]
                if shape is not None:
                    self.fail(node, f"cannot rebind the array argument {name!r}")
                self.emit(f"{name} = {text};")
                return
            if name in self.locals:
                if self.locals[name][1] is not None:
                    self.fail(node, f"cannot rebind the array {name!r}")
                self.emit(f"{name} = {text};")
                return
            self.locals[name] = (kind, None)
            self.declarations.append(f"    {_C_TYPES[kind]} {name} = 0;")
            self.emit(f"{name} = {text};")
            return
        if isinstance(target, ast.Subscript):
            array, _k, shape, local = self._array(target.value)
            if local is not None and local in self.params:
                self.stored.add(local)
            self.emit(f"{array}[{self._index(target.slice, shape)}] = {text};")
            return
        if isinstance(target, ast.Attribute):
            ctext, _ = self.x_Attribute(target)
            if ctext.startswith("DT_"):
                self.fail(node, "cannot assign a constant")
            self.emit(f"{ctext} = {text};")
            return
        self.fail(node, "assignment target must be a name, an element or a struct field")

    def s_Assign(self, node):
        if len(node.targets) != 1:
            self.fail(node, "chained assignment is not part of the step language")
        target = node.targets[0]
        value = node.value
        if isinstance(target, ast.Tuple):
            if not (isinstance(value, ast.Tuple) and len(value.elts) == 2 == len(target.elts) and ast.unparse(target.elts[0]) == ast.unparse(value.elts[1]) and ast.unparse(target.elts[1]) == ast.unparse(value.elts[0])):
                self.fail(node, "tuple assignment only as the swap a, b = b, a")
            first, kind = self.expr(value.elts[0])  # a, b = b, a: t = b; b = a; a = t
            self.temp += 1
            temp = f"dt_swap{self.temp}"
            self.emit(f"{{ {_C_TYPES[kind]} {temp} = {first};")
            self._store(target.elts[1], self.expr(value.elts[1])[0], kind, node)
            self._store(target.elts[0], temp, kind, node)
            self.emit("}")
            return
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id in ("empty", "empty_double", "empty_long"):
            if not isinstance(target, ast.Name) or target.id in self.locals or target.id in self.params:
                self.fail(node, "an array local is a new name")
            size = 1
            for arg in value.args:
                size *= self.scope.size(ast.unparse(arg).replace("cfg.", ""))
            kind = {"empty": self.literal_kind, "empty_double": "double", "empty_long": "long"}[value.func.id]
            self.locals[target.id] = (kind, (size,))  # flat, row-major: index it as a[i * cols + j]
            self.declarations.append(f"    {_C_TYPES[kind]} {target.id}[{max(size, 1)}];")
            return
        text, kind = self.expr(value)
        self._store(target, text, kind, node)

    def s_AnnAssign(self, node):
        kind, shape = _parse_annotation(ast.literal_eval(node.annotation), self.scope)
        if shape is not None or not isinstance(node.target, ast.Name) or node.value is None:
            self.fail(node, "an annotated local is a scalar with a value")
        text, _ = self.expr(node.value)
        if node.target.id not in self.locals:
            self.locals[node.target.id] = (kind, None)
            self.declarations.append(f"    {_C_TYPES[kind]} {node.target.id} = 0;")
        self.emit(f"{node.target.id} = {text};")

    def s_AugAssign(self, node):
        op = self._BINARY.get(type(node.op))
        if op is None:
            self.fail(node, "augmented assignment with + - * / only")
        text, _ = self.expr(node.value)
        if isinstance(node.target, ast.Name):
            self.lookup(node.target.id, node)
            self.emit(f"{node.target.id} {op}= {text};")
        elif isinstance(node.target, ast.Subscript):
            array, _k, shape, local = self._array(node.target.value)
            if local is not None and local in self.params:
                self.stored.add(local)
            self.emit(f"{array}[{self._index(node.target.slice, shape)}] {op}= {text};")
        elif isinstance(node.target, ast.Attribute):
            ctext, _ = self.x_Attribute(node.target)
            self.emit(f"{ctext} {op}= {text};")
        else:
            self.fail(node, "augmented assignment to a name, an element or a field")

    def s_For(self, node):
        if node.orelse:
            self.fail(node, "for ... else is not part of the step language")
        if not isinstance(node.target, ast.Name):
            self.fail(node, "the loop variable is a name")
        call = node.iter
        if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id == "range" and 1 <= len(call.args) <= 3):
            self.fail(node, "loops are for i in range(...)")
        args = [self.expr(a)[0] for a in call.args]
        start, stop, step = ("0L", args[0], 1) if len(args) == 1 else (args[0], args[1], 1)
        if len(call.args) == 3:
            try:
                step = int(ast.literal_eval(call.args[2]))
            except ValueError:
                self.fail(node, "the range step is an integer literal")
        var = node.target.id
        if var == "_":
            self.temp += 1
            var = f"dt_i{self.temp}"
        elif var in self.params or (var in self.locals and self.locals[var][0] != "long"):
            self.fail(node, f"loop variable {var!r} clashes with another name")
        declared = var in self.locals
        self.locals[var] = ("long", None)
        test = "<" if step > 0 else ">"
        increment = f"{var}++" if step == 1 else f"{var}--" if step == -1 else f"{var} += {step}L"
        head = f"{var} = {start}" if declared else f"long {var} = {start}"
        self.emit(f"for ({head}; {var} {test} {stop}; {increment}) {{")
        self.depth += 1
        self.body(node.body)
        self.depth -= 1
        self.emit("}")
        if not declared:
            del self.locals[var]  # scoped to the loop, as in C

    def static_test(self, node):
        """The value of a test on compile-time constants only (``cfg.NAME == 1``...), else None."""
        if isinstance(node, ast.Constant) and isinstance(node.value, (bool, int)):
            return int(node.value)
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "cfg":
            entry = self.scope.constants.get(node.attr)
            if entry is not None and entry[0] == "long" and np.ndim(entry[1]) == 0 and node.attr not in self.scope.runtime:
                return int(entry[1])
            return None
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            value = self.static_test(node.operand)
            return None if value is None else int(not value)
        if isinstance(node, ast.BoolOp):
            values = [self.static_test(v) for v in node.values]
            if any(v is None for v in values):
                return None
            return int(all(values) if isinstance(node.op, ast.And) else any(values))
        if isinstance(node, ast.Compare) and len(node.ops) == 1:
            left, right = self.static_test(node.left), self.static_test(node.comparators[0])
            operators = {ast.Eq: lambda a, b: a == b, ast.NotEq: lambda a, b: a != b, ast.Lt: lambda a, b: a < b,
                         ast.LtE: lambda a, b: a <= b, ast.Gt: lambda a, b: a > b, ast.GtE: lambda a, b: a >= b}
            compare = operators.get(type(node.ops[0]))
            if left is None or right is None or compare is None:
                return None
            return int(compare(left, right))
        return None

    def s_If(self, node):
        static = self.static_test(node.test)
        if static is not None:  # a structural branch (cfg constants only): resolved here, the other side not emitted
            self.body(node.body if static else node.orelse)
            return
        cond, _ = self.expr(node.test)
        self.emit(f"if ({cond}) {{")
        self.depth += 1
        self.body(node.body)
        self.depth -= 1
        if node.orelse:
            self.emit("} else {")
            self.depth += 1
            self.body(node.orelse)
            self.depth -= 1
        self.emit("}")


@functools.lru_cache(maxsize=None)
def _source_of(function) -> str:
    """The dedented source of a step function, read once per process (``inspect.getsource`` costs about 1 ms)."""
    return textwrap.dedent(inspect.getsource(function))


def _function_node(function):
    source = _source_of(getattr(function, "py_func", function))
    module = ast.parse(source)
    node = module.body[0]
    if not isinstance(node, ast.FunctionDef):
        raise TranspileError(f"{function!r} is not a plain function definition")
    return node


def transpile_function(function, scope: Scope, *, signature: dict | None = None, c_name: str | None = None, returns: str | None = None,
                       literal_kind: str = "real", name: str | None = None, memo: dict | None = None) -> CFunction:
    """Transpile one step-style Python function to a C99 function.

    Parameters
    ----------
    function : callable or ast.FunctionDef
        A plain Python function (a numba dispatcher's ``py_func`` is used).
    scope : Scope
        Constants, structs, already transpiled functions (callees first), dtype.
    signature : dict, optional
        Parameter name -> annotation string, for functions without annotations.
    c_name : str, optional
        Default ``dt_<name>``.
    returns : str, optional
        The return kind when it cannot be inferred (``"real"``...).
    literal_kind : {"real", "double"}
        What ``F(0.5)`` and ``empty(n)`` make: ``dt_real`` (default) or double (a function
        of the float64 part of a float32 controller, the observer's prediction).
    name : str, optional
        The name callers use (default: the Python name); one Python function may be
        transpiled twice, for two shapes of its arrays, under two names.
    memo : dict, optional
        Earlier results by (function, options, :func:`_scope_key`): the same function in the same
        scope gives the same C, so it is taken from here (the generator keeps one per compiled
        model: ``dtctl simulate`` of a test-bed case generates a controller and a C loop per run,
        each transpiling the same thirty step functions again).

    Returns
    -------
    CFunction
        Also registered in ``scope.functions`` so later functions may call it.

    Raises
    ------
    TranspileError
    """
    key = None
    if memo is not None and not isinstance(function, ast.FunctionDef):
        key = (getattr(function, "py_func", function), c_name, returns, literal_kind, name, tuple(sorted((signature or {}).items())), _scope_key(scope))
        found = memo.get(key)
        if found is not None:
            scope.functions[found.name] = {"params": found.params, "returns": found.returns, "c_name": found.c_name}
            return found
    result = _transpile(function, scope, signature=signature, c_name=c_name, returns=returns, literal_kind=literal_kind, name=name)
    if key is not None:
        memo[key] = result
    return result


def _scope_key(scope: Scope) -> tuple:
    """What a transpiled function can depend on in ``scope``: the integer constants' values (structural branches,
    sizes; the run-time ones by name only), the other constants' kinds and shapes, the structs, the callable
    signatures, the dtype."""
    constants = tuple(
        (name, kind, int(value) if kind == "long" and np.ndim(value) == 0 and name not in scope.runtime else np.shape(value))
        for name, (kind, value) in scope.constants.items()
    )
    structs = tuple((label, tuple(fields.items())) for label, fields in scope.structs.items())
    functions = tuple((name, tuple(tuple(p) for p in info["params"]), info["returns"], info["c_name"]) for name, info in scope.functions.items())
    return constants, structs, functions, np.dtype(scope.dtype).str, scope.runtime


def _transpile(function, scope: Scope, *, signature, c_name, returns, literal_kind, name) -> CFunction:
    """:func:`transpile_function` without its memo."""
    node = function if isinstance(function, ast.FunctionDef) else _function_node(function)
    name = name or node.name
    c_name = c_name or f"dt_{name.lstrip('_')}"
    signature = dict(signature or {})
    params = {}
    order = []
    for arg in node.args.args:
        if arg.arg in scope.structs and arg.arg not in signature:  # a typed parameter may share a struct's name (``out``)
            params[arg.arg] = ("struct", None)
            order.append(arg.arg)
            continue
        text = signature.get(arg.arg)
        if text is None and arg.annotation is not None:
            text = ast.literal_eval(arg.annotation)
        if text is None:
            raise TranspileError(f"{name}: parameter {arg.arg!r} has no type (annotate it or pass signature=)")
        params[arg.arg] = _parse_annotation(text, scope)
        order.append(arg.arg)
    emitter = _Emitter(name, scope, {k: v for k, v in params.items() if v[0] != "struct"}, literal_kind)
    emitter.body(node.body)
    kind = returns or emitter.returns
    header_params = []
    records = []
    for pname in order:
        pkind, shape = params[pname]
        if pkind == "struct":
            ctype = {"s": "dt_state *", "inp": "const dt_inputs *", "sensors": "dt_inputs *", "out": "dt_outputs *"}[pname]  # sensors: the loop driver writes the inputs
            header_params.append(f"{ctype}{pname}")
            records.append((pname, "struct", None, True))
            continue
        if shape is None:
            header_params.append(f"{_C_TYPES[pkind]} {pname}")
            records.append((pname, pkind, None, True))
        else:
            const = pname not in emitter.stored
            header_params.append(f"{'const ' if const else ''}{_C_TYPES[pkind]} *{pname}")
            records.append((pname, pkind, shape, const))
    used = set()
    for line in emitter.lines:
        used.update(_identifiers(line))
    unused = [p for p in order if p not in used and params[p][0] != "struct"] + [p for p in order if params[p][0] == "struct" and p not in used]
    result = _C_TYPES.get(kind, "int") if kind else "void"
    prototype = f"static {result} {c_name}({', '.join(header_params) or 'void'})"
    body = [f"    (void){p};" for p in unused] + emitter.declarations + emitter.lines
    source = prototype + "\n{\n" + "\n".join(body) + "\n}\n"
    info = {"params": records, "returns": kind, "c_name": c_name}
    scope.functions[name] = info
    return CFunction(name=name, c_name=c_name, source=source, prototype=prototype, calls=set(emitter.calls), params=records, returns=kind,
                     c_calls=set(emitter.c_calls))


def _identifiers(line: str) -> set:
    """The C identifiers of a line (for the unused-parameter casts)."""
    out, word = set(), []
    for ch in line + " ":
        if ch.isalnum() or ch == "_":
            word.append(ch)
        else:
            if word:
                out.add("".join(word))
            word = []
    return out
