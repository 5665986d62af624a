"""Scalar source code of a case's numeric functions, for the compiled (numba) closed-loop kernel.

:mod:`dtctl.numeric.compile` lambdifies the sympy model into functions
vectorized over a batch; this module prints the *same* expressions, through
the same common-subexpression elimination (``sympy.cse``) and the same code
printer (``NumPyPrinter`` with lambdify's settings), as scalar Python
functions that write their rows into an output array::

    def _dt_map(_dtx, _dtu, _dtxn, _dtv, _dtout):
        x1 = _dtx[0]
        theta1 = _dtv[0]
        x0 = theta1*x1          # a common subexpression
        _dtout[0] = x0 + ...

Every function has the signature ``(x, u, x_next, values, out)`` whatever it
reads (``x``, ``x_next`` of shape (n,), ``u`` a float, ``values`` of shape
(V,) in the order of :attr:`CompiledModel.value_symbols`, ``out`` of shape
(m,)), so that one generic loop can call them all.  Rows that do not depend
on the arguments (e.g. the zeros of a regressor) are written as the float
constants :func:`dtctl.numeric.compile.lambdify_rows` fills.  Since the text
printed is the one lambdify executes, a scalar function and its batch
counterpart perform the same floating-point operations on each run; they can
differ in the last bit only where numpy and the scalar math library implement
a function differently (``x**3`` by ``pow`` or by multiplication, ``tanh``).

The functions are plain Python (testable as they are) and are compiled with
``numba.njit`` by :mod:`dtctl.sim.kernel`.  sympy is used only here, once per
case.
"""

from __future__ import annotations

import ast
import keyword
from dataclasses import dataclass, field

import numpy as np
import sympy
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.precedence import precedence

__all__ = ["FUNCTION_NAMES", "ScalarFunction", "ScalarPrinter", "generate_functions", "generate_plant_functions", "scalar_function"]

FUNCTION_NAMES = ("map", "rhs", "output", "outputs", "xi", "law", "y_ahead", "observation", "regressor")
"""The functions of a case the kernel uses (the keys of ``CompiledModel.functions`` it needs)."""

ARGUMENT_NAMES = ("_dtx", "_dtu", "_dtxn", "_dtv", "_dtout")
"""Parameter names of every generated function; case symbols may not use them."""

SUPPORTED_NUMPY_NAMES = frozenset(
    {"sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh", "sign", "minimum", "maximum", "pi", "e"}
)
"""numpy names the printed code may use: those numba compiles on scalars."""


class ScalarPrinter(NumPyPrinter):
    """lambdify's NumPyPrinter, with Min/Max printed as nested ``minimum``/``maximum`` calls.

    NumPyPrinter prints ``Min(a, b, c)`` as ``reduce(minimum, [a, b, c])``,
    which numba cannot compile; ``minimum(minimum(a, b), c)`` computes the
    same value (and propagates NaN the same way).
    """

    def __init__(self):
        super().__init__({"fully_qualified_modules": False, "inline": True, "allow_unknown_functions": True, "user_functions": {}})

    def _print_Pow(self, expr, rational=False):
        # The operation numpy performs for this power of an array, written for a scalar:
        # x**-1.0 is numpy's reciprocal (1/x), x**2 its square (numba: x*x), other integer
        # powers call pow() (numba would multiply for an int exponent, so it is printed float).
        exponent = expr.exp
        if exponent.is_Integer and not rational and expr.is_commutative:
            base = self.parenthesize(expr.base, precedence(expr), strict=False)
            if exponent == -1:
                return f"(1.0/{base})"
            if exponent == 2:
                return f"{base}**2"
            return f"{base}**({float(exponent)!r})"
        return super()._print_Pow(expr, rational=rational)

    def _nested(self, name, expr):
        self.module_imports["numpy"].add(name)
        text = self._print(expr.args[0])
        for arg in expr.args[1:]:
            text = f"{name}({text}, {self._print(arg)})"
        return text

    def _print_Min(self, expr):
        return self._nested("minimum", expr)

    def _print_Max(self, expr):
        return self._nested("maximum", expr)


@dataclass(frozen=True)
class ScalarFunction:
    """One generated scalar function ``fn(x, u, x_next, values, out)``.

    Attributes
    ----------
    name : str
        The function's key (one of :data:`FUNCTION_NAMES`).
    rows : int
        Length m of ``out``.
    source : str
        The Python source (``def _dt_<name>(...)``).
    function : callable
        The source executed (plain Python, not yet compiled).
    """

    name: str
    rows: int
    source: str
    function: object = field(repr=False, compare=False)


def _locations(states, input_symbol, next_symbols, value_symbols) -> dict:
    """Symbol -> the expression reading it from the function's arguments."""
    where = {s: f"_dtx[{i}]" for i, s in enumerate(states)}
    if input_symbol is not None:
        where[input_symbol] = "_dtu"
    where.update({s: f"_dtxn[{i}]" for i, s in enumerate(next_symbols)})
    where.update({s: f"_dtv[{i}]" for i, s in enumerate(value_symbols)})
    return where


class _Float32Literals(ast.NodeTransformer):
    """Every number of the printed code as a float32 global (what numpy does with a Python scalar and a float32 array).

    numpy 2 converts a Python number to the array's float32 before operating
    (NEP 50); numba would promote float32 with a float64 or int64 literal to
    float64.  So each literal becomes a global ``_dtc<i>`` = ``np.float32(value)``
    (a compile-time constant for numba), except array indices and the integer
    exponent 2 (numpy's square, numba's x*x); ``pi`` and ``e`` likewise.
    """

    def __init__(self):
        self.constants = {}

    def _name(self, value):
        key = f"_dtc{len(self.constants)}"
        self.constants[key] = np.float32(value)
        return ast.Name(id=key, ctx=ast.Load())

    def visit_Subscript(self, node):
        node.value = self.visit(node.value)
        return node  # indices stay integers

    def visit_BinOp(self, node):
        if isinstance(node.op, ast.Pow) and isinstance(node.right, ast.Constant) and node.right.value == 2 and isinstance(node.right.value, int):
            node.left = self.visit(node.left)
            return node
        return self.generic_visit(node)

    def visit_Constant(self, node):
        if isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return self._name(node.value)
        return node

    def visit_Name(self, node):
        if node.id in ("pi", "e") and isinstance(node.ctx, ast.Load):
            return self._name(getattr(np, node.id))
        return node


def _as_float32(source: str, namespace: dict) -> str:
    """The printed function with its literals as float32 globals (added to ``namespace``); the new source."""
    tree = ast.parse(source)
    function = tree.body[0]
    transformer = _Float32Literals()
    function.body = [stmt if isinstance(stmt, ast.Return) else transformer.visit(stmt) for stmt in function.body]
    namespace.update(transformer.constants)
    return ast.unparse(ast.fix_missing_locations(tree)) + "\n"


def scalar_function(name: str, args, exprs, locations: dict, dtype=np.float64) -> ScalarFunction:
    """Print ``exprs`` (functions of ``args``) as the scalar function ``_dt_<name>``.

    Parameters
    ----------
    name : str
        Key of the function.
    args : sequence of sympy.Symbol
        The arguments, as :func:`dtctl.numeric.compile.lambdify_rows` receives
        them: rows with no free symbol among them are constants.
    exprs : sequence of sympy.Expr, length m
        The rows.
    locations : dict
        Symbol -> source text reading it (``"_dtx[0]"``, ``"_dtu"``, ...).
    dtype : numpy float type
        float32: every literal is a float32 constant (:class:`_Float32Literals`),
        so that numba computes in float32 as numpy does on float32 arrays.

    Returns
    -------
    ScalarFunction

    Raises
    ------
    NotImplementedError
        When a symbol's name cannot be a Python local name of the generated
        code, or an expression needs a function numba cannot compile on
        scalars (the numpy engine is then the one to use).
    """
    exprs = [sympy.sympify(e, strict=True) for e in exprs]  # safe: sympy objects built by dtctl
    arguments = set(args)
    varying = [i for i, e in enumerate(exprs) if e.free_symbols & arguments]
    lines = [f"def _dt_{name.replace('-', '_')}({', '.join(ARGUMENT_NAMES)}):"]
    namespace = {}
    if varying:
        # the same calls as lambdify(args, [varying rows], modules="numpy", cse=True)
        cses, reduced = sympy.cse([exprs[i] for i in varying], list=False)
        used = set()
        for e in [*(sub for _, sub in cses), *reduced]:
            used |= e.free_symbols
        temporaries = {s for s, _ in cses}
        for symbol in sorted(used - temporaries, key=lambda s: s.name):
            text = symbol.name
            if not (text.isidentifier() and not keyword.iskeyword(text)) or text in ARGUMENT_NAMES or text in SUPPORTED_NUMPY_NAMES:
                raise NotImplementedError(f"symbol name {text!r} cannot be a local name of the compiled kernel; use the numpy engine")
            if symbol not in locations:
                raise NotImplementedError(f"{name}: symbol {text!r} is not an argument of the compiled function")
            lines.append(f"    {text} = {locations[symbol]}")
        printer = ScalarPrinter()
        for symbol, sub in cses:
            lines.append(f"    {printer.doprint(symbol)} = {printer.doprint(sub)}")
        for i, e in zip(varying, reduced):
            lines.append(f"    _dtout[{i}] = {printer.doprint(e)}")
        for module, names in printer.module_imports.items():
            unsupported = set(names) - SUPPORTED_NUMPY_NAMES if module == "numpy" else set(names)
            if unsupported:
                raise NotImplementedError(
                    f"{name}: {', '.join(sorted(unsupported))} ({module}) cannot be compiled on scalars; use the numpy engine"
                )
            namespace.update({n: getattr(np, n) for n in names})
    for i, e in enumerate(exprs):
        if i not in varying:
            lines.append(f"    _dtout[{i}] = {float(e)!r}")
    lines.append("    return None")
    source = "\n".join(lines) + "\n"
    if np.dtype(dtype) == np.float32:
        source = _as_float32(source, namespace)
    exec(compile(source, f"<dtctl-kernel {name}>", "exec"), namespace)  # noqa: S102 - code printed by sympy from dtctl's own model
    function = namespace[f"_dt_{name.replace('-', '_')}"]
    function.dtctl_source = source  # for the disk cache of the kernels (dtctl.sim.jitcache)
    return ScalarFunction(name=name, rows=len(exprs), source=source, function=function)


def _filler(name: str, rows: int) -> ScalarFunction:
    """A function the case does not have: it writes NaN (never called by a valid spec)."""
    lines = [f"def _dt_{name}({', '.join(ARGUMENT_NAMES)}):"]
    lines += [f"    _dtout[{i}] = np.nan" for i in range(rows)]
    lines.append("    return None")
    source = "\n".join(lines) + "\n"
    namespace = {"np": np}
    exec(compile(source, f"<dtctl-kernel {name}>", "exec"), namespace)  # noqa: S102 - fixed text
    function = namespace[f"_dt_{name}"]
    function.dtctl_source = source
    return ScalarFunction(name=name, rows=rows, source=source, function=function)


def generate_functions(analysis, compiled, dtype=np.float64) -> dict:
    """The scalar functions of an analyzed case, those of ``compile_model`` in scalar form.

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
        With a relative degree (``analysis.form`` not None).
    compiled : dtctl.numeric.compile.CompiledModel
        The batch functions of the same analysis (for the value order and the sizes).
    dtype : numpy float type
        The arithmetic (float32: the test-bed board's, see :func:`scalar_function`).

    Returns
    -------
    dict
        Name (every key of :data:`FUNCTION_NAMES`) -> :class:`ScalarFunction`.
        A function the case lacks (``rhs`` of a discrete case, ``law`` of a
        non-affine one, the regressor without unknowns, ``outputs`` without
        named outputs) is a filler that writes NaN.

    Raises
    ------
    NotImplementedError
        See :func:`scalar_function`.
    """
    model = analysis.model
    form = analysis.form
    states = list(model.states)
    u = model.input
    value_symbols = tuple(compiled.value_symbols)
    reg = analysis.regressor
    next_symbols = tuple(reg.next_symbols) if reg is not None else ()
    where = _locations(states, u, next_symbols, value_symbols)
    with_input = (*states, u, *value_symbols)
    state_only = (*states, *value_symbols)
    n, q = compiled.n, len(compiled.output_names)
    p, r = len(compiled.unknown_index), compiled.regressor_rows
    functions = {
        "map": scalar_function("map", with_input, list(model.f), where, dtype),
        "output": scalar_function("output", state_only, [model.h], where, dtype),
        "xi": scalar_function("xi", state_only, list(form.xi), where, dtype),
        "y_ahead": scalar_function("y_ahead", with_input, [form.y_ahead, sympy.diff(form.y_ahead, u)], where, dtype),
    }
    functions["rhs"] = (
        scalar_function("rhs", with_input, list(model.continuous_rhs), where, dtype) if model.continuous_rhs is not None else _filler("rhs", n)
    )
    functions["outputs"] = scalar_function("outputs", state_only, list(model.outputs.values()), where, dtype) if q else _filler("outputs", 0)
    functions["law"] = scalar_function("law", state_only, [form.A, form.B], where, dtype) if form.affine else _filler("law", 2)
    if reg is not None:
        reg_args = (*states, u, *next_symbols, *value_symbols)
        functions["observation"] = scalar_function("observation", reg_args, list(reg.observation), where, dtype)
        functions["regressor"] = scalar_function("regressor", reg_args, list(reg.matrix), where, dtype)
    else:
        functions["observation"] = _filler("observation", max(r, 1))
        functions["regressor"] = _filler("regressor", max(r, 1) * max(p, 1))
    return functions


def generate_plant_functions(plant_model) -> dict:
    """The scalar ``map``, ``rhs``, ``output`` and ``outputs`` of a plant from another case file.

    Parameters
    ----------
    plant_model : dtctl.sim.plant_model.PlantModel
        With its symbols (``states``, ``input``, ``value_symbols``).

    Returns
    -------
    dict
        Name -> :class:`ScalarFunction` over the plant's state (n_p,) and values (Vp,);
        ``rhs`` of a discrete plant and ``outputs`` without named outputs are fillers.

    Raises
    ------
    NotImplementedError
        See :func:`scalar_function`.
    """
    states, u, value_symbols = plant_model.symbols
    where = _locations(states, u, (), value_symbols)
    with_input = (*states, u, *value_symbols)
    state_only = (*states, *value_symbols)
    functions = plant_model.functions
    out = {
        "map": scalar_function("map", with_input, list(functions["map"].expressions), where),
        "output": scalar_function("output", state_only, list(functions["output"].expressions), where),
    }
    out["rhs"] = scalar_function("rhs", with_input, list(functions["rhs"].expressions), where) if "rhs" in functions else _filler("rhs", len(states))
    q = len(plant_model.output_names)
    out["outputs"] = scalar_function("outputs", state_only, list(functions["outputs"].expressions), where) if q else _filler("outputs", 0)
    return out
