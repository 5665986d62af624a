"""The model functions of a case printed as C99, with sympy's C printer after CSE.

The same function set and argument layout as the scalar functions of
:mod:`dtctl.sim.codegen` (map, rhs, output, outputs, xi, law, y_ahead,
observation, regressor), each::

    static void dt_model_law(const dt_real *x, dt_real u, const dt_real *xn, const dt_real *v, dt_real *out)

The expressions go through the same ``sympy.cse(..., list=False)`` call as
lambdify's, and :class:`CPrinter` (sympy's ``C99CodePrinter``) prints them
with the operations numpy performs on arrays: ``b**2`` as ``b*b`` (numpy's
square), ``b**-1`` as ``1/b`` (numpy's reciprocal), other powers with
``pow``; every number as the exact value Python computes and numpy rounds
to the arrays' dtype (a float32 engine multiplies by ``float32(0.9497)``),
printed in hexadecimal.  The printed trees are those lambdify evaluates,
operation for operation, so the C function and the numpy one agree bit for
bit except where <math.h> and numpy implement an elementary function
differently (``tanh``: see :mod:`dtctl.codegen.build`, the SIL hooks).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import sympy
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import precedence

from dtctl.codegen.transpile import c_literal

__all__ = ["CPrinter", "ModelFunction", "UnsupportedModel", "count_operations", "double_model_functions", "model_functions", "plant_model_functions"]

_FUNCTIONS = {"sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh", "Abs"}
"""sympy functions printed as <math.h> calls (Abs as fabs)."""


class UnsupportedModel(ValueError):
    """The model needs something the C generator does not print (the message says what)."""


class CPrinter(C99CodePrinter):
    """sympy's C99 printer with numpy's operations and exact dtype literals.

    Parameters
    ----------
    dtype : numpy dtype
        float32 or float64: what ``dt_real`` is.
    names : dict
        Symbol -> C name (locals of the generated function).
    """

    def __init__(self, dtype=np.float64, names=None, macro="DT_"):
        super().__init__()
        self.dtype = np.dtype(dtype)
        self.names = dict(names or {})
        self.macro = macro  # DT_ (dt_real's <math.h>) or DD_ (double's, the float64 part of a float32 controller)

    def _number(self, value) -> str:
        return c_literal(float(value), "real", self.dtype)

    def _print_Symbol(self, expr):
        if expr in self.names:
            return self.names[expr]
        raise UnsupportedModel(f"symbol {expr.name!r} is not an argument of the generated function")

    def _print_Integer(self, expr):
        return self._number(int(expr))

    def _print_Rational(self, expr):
        return self._number(int(expr.p) / int(expr.q))  # Python's true division, as lambdify's text

    def _print_Float(self, expr):
        return self._number(float(expr))

    def _print_NegativeOne(self, expr):
        return self._number(-1)

    def _print_Half(self, expr):
        return self._number(0.5)

    def _print_One(self, expr):
        return self._number(1)

    def _print_Zero(self, expr):
        return self._number(0)

    def _print_Pi(self, expr):
        return self._number(np.pi)

    def _print_Exp1(self, expr):
        return self._number(np.e)

    def _print_Pow(self, expr, rational=False):
        base = self.parenthesize(expr.base, precedence(expr), strict=False)
        exponent = expr.exp
        if exponent == 2:
            return f"({base}*{base})"
        if exponent == -1:
            return f"({self._number(1)}/{base})"
        if exponent == sympy.Rational(1, 2):
            return f"{self.macro}SQRT({self._print(expr.base)})"
        if exponent == sympy.Rational(-1, 2):
            return f"({self._number(1)}/{self.macro}SQRT({self._print(expr.base)}))"
        return f"{self.macro}POW({self._print(expr.base)}, {self._number(float(exponent))})"

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name not in _FUNCTIONS:
            raise UnsupportedModel(f"{name} has no C translation here (supported: {', '.join(sorted(_FUNCTIONS))})")
        macro = "FABS" if name == "Abs" else name.upper()
        return f"{self.macro}{macro}({', '.join(self._print(a) for a in expr.args)})"

    _print_Abs = _print_Function
    _print_tanh = _print_Function
    _print_sin = _print_Function
    _print_cos = _print_Function
    _print_tan = _print_Function
    _print_exp = _print_Function
    _print_log = _print_Function
    _print_sinh = _print_Function
    _print_cosh = _print_Function

    def _print_sqrt(self, expr):
        return f"{self.macro}SQRT({self._print(expr.args[0])})"

    def _print_Piecewise(self, expr):
        raise UnsupportedModel("a Piecewise expression has no C translation here")

    def _print_Min(self, expr):
        raise UnsupportedModel("Min/Max have no C translation here (numpy's NaN-propagating minimum differs from fmin)")

    _print_Max = _print_Min


def count_operations(expressions) -> Counter:
    """Floating-point operations of the printed expressions, by type.

    ``add`` (additions and subtractions), ``mul``, ``div``, and one entry per
    function called (``tanh``, ``pow``, ``sqrt``...), as :class:`CPrinter`
    prints them: ``b**2`` one mul, ``b**-1`` one div, a coefficient -1 a free
    negation.

    Parameters
    ----------
    expressions : iterable of sympy.Expr

    Returns
    -------
    collections.Counter
    """
    counts = Counter()

    def walk(e):
        if e.is_Atom:
            return
        if e.is_Add:
            counts["add"] += len(e.args) - 1
        elif e.is_Mul:
            numer, denom = [], []
            for factor in e.args:
                if factor.is_Pow and factor.exp.is_number and factor.exp.is_negative:
                    denom.append(factor)
                elif factor != -1:
                    numer.append(factor)
            counts["mul"] += max(len(numer) - 1, 0) + max(len(denom) - 1, 0)
            counts["div"] += 1 if denom else 0
            for factor in denom:
                walk(1 / factor)
                if factor.exp == -1:
                    counts["div"] -= 0
            for factor in numer:
                walk(factor)
            return
        elif e.is_Pow:
            if e.exp == 2:
                counts["mul"] += 1
            elif e.exp == -1:
                counts["div"] += 1
            elif e.exp == sympy.Rational(1, 2):
                counts["sqrt"] += 1
            elif e.exp == sympy.Rational(-1, 2):
                counts["sqrt"] += 1
                counts["div"] += 1
            else:
                counts["pow"] += 1
            walk(e.base)
            return
        elif isinstance(e, sympy.Function):
            counts["fabs" if type(e).__name__ == "Abs" else type(e).__name__] += 1
        for arg in e.args:
            walk(arg)

    for expression in expressions:
        walk(sympy.sympify(expression, strict=True))  # safe: sympy objects built by dtctl
    return counts


@dataclass(frozen=True)
class ModelFunction:
    """One model function printed as C.

    Attributes
    ----------
    name : str
    rows : int
        Length of ``out``.
    source : str
        The C definition (``static void dt_model_<name>(...)``).
    operations : collections.Counter
        Operations of one call, by type (:func:`count_operations`).
    """

    name: str
    rows: int
    source: str
    operations: Counter = field(compare=False)


def _c_function(name, args, exprs, locations, dtype, ctype="dt_real", macro="DT_", c_name=None) -> ModelFunction:
    exprs = [sympy.sympify(e, strict=True) for e in exprs]  # safe: sympy objects built by dtctl
    arguments = set(args)
    varying = [i for i, e in enumerate(exprs) if e.free_symbols & arguments]
    lines = []
    used_args = set()
    operations = Counter()
    if varying:
        cses, reduced = sympy.cse([exprs[i] for i in varying], list=False)  # lambdify's call
        used = set()
        for e in [*(sub for _, sub in cses), *reduced]:
            used |= e.free_symbols
        temporaries = [s for s, _ in cses]
        names = {s: f"t_{s.name}" for s in temporaries}
        for symbol in sorted(used - set(temporaries), key=lambda s: s.name):
            if symbol not in locations:
                raise UnsupportedModel(f"{name}: symbol {symbol.name!r} is not an argument of the function")
            names[symbol] = f"m_{symbol.name}" if symbol.name.isidentifier() else f"m_{len(names)}"
            lines.append(f"    const {ctype} {names[symbol]} = {locations[symbol]};")
            used_args.add(locations[symbol].split("[")[0])
        printer = CPrinter(dtype, names, macro)
        for symbol, sub in cses:
            lines.append(f"    const {ctype} {names[symbol]} = {printer.doprint(sub)};")
        for i, e in zip(varying, reduced):
            lines.append(f"    out[{i}] = {printer.doprint(e)};")
        operations = count_operations([sub for _, sub in cses] + list(reduced))
    for i, e in enumerate(exprs):
        if i not in varying:
            value = float(e) if e.is_number else float("nan")
            lines.append(f"    out[{i}] = {c_literal(value, 'real', dtype)};")
    unused = [a for a in ("x", "u", "xn", "v") if a not in used_args]
    c_name = c_name or f"dt_model_{name}"
    head = f"static void {c_name}(const {ctype} *x, {ctype} u, const {ctype} *xn, const {ctype} *v, {ctype} *out)"
    body = [f"    (void){a};" for a in unused] + lines
    if not exprs:
        body.append("    (void)out;")
    return ModelFunction(name=name, rows=len(exprs), source=head + "\n{\n" + "\n".join(body) + "\n}\n", operations=operations)


def model_functions(analysis, compiled, dtype=np.float64, names=("map", "rhs", "output", "outputs", "xi", "law", "y_ahead", "observation", "regressor")) -> dict:
    """The model functions of an analyzed case as C, those of ``compile_model``.

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
        For the value order.
    dtype : numpy dtype
        float32 or float64 (``dt_real``).
    names : sequence of str
        Which functions to print (a function the case lacks is skipped).

    Returns
    -------
    dict
        Name -> :class:`ModelFunction`.

    Raises
    ------
    UnsupportedModel
        For an expression without a C translation here.
    """
    model, form, reg = analysis.model, analysis.form, analysis.regressor
    states, u = list(model.states), model.input
    values = tuple(compiled.value_symbols)
    where, with_input, state_only = _model_arguments(states, u, values)
    if reg is not None:
        where.update({s: f"xn[{i}]" for i, s in enumerate(reg.next_symbols)})
    arguments = _plant_arguments(with_input, state_only)
    table = {name: (lambda name=name, exprs=exprs: (arguments[name], exprs)) for name, exprs in _plant_expressions(model).items()}
    table["xi"] = lambda: (state_only, list(form.xi))
    table["y_ahead"] = lambda: (with_input, [form.y_ahead, sympy.diff(form.y_ahead, u)])
    if form.affine:
        table["law"] = lambda: (state_only, [form.A, form.B])
    if reg is not None:
        reg_args = (*states, u, *reg.next_symbols, *values)
        table["observation"] = lambda: (reg_args, list(reg.observation))
        table["regressor"] = lambda: (reg_args, list(reg.matrix))
    out = {}
    for name in names:
        if name in table:
            args, exprs = table[name]()
            out[name] = _c_function(name, args, exprs, where, dtype)
    return out


def plant_model_functions(analysis, compiled, plant_model=None) -> dict:
    """The plant's functions in double for the C loop: ``map``, ``rhs``, ``output`` and ``outputs``.

    Each ``static void dt_plant_<name>(const double *x, double u, const double *xn, const double *v,
    double *out)``, as the engines evaluate the plant (and the link beside a float32 board: float64,
    the ``DD_`` macros); a case without a continuous model has no ``rhs``, one without named
    outputs no ``outputs``.

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    plant_model : dtctl.sim.plant_model.PlantModel, optional
        A ``plant_case`` plant: its own functions over its states and values (the expressions
        its lambdified functions keep, as the numba kernel prints them), instead of the case's.

    Returns
    -------
    dict
        Name -> :class:`ModelFunction`.

    Raises
    ------
    UnsupportedModel
        For an expression without a C translation here.
    """
    if plant_model is not None:
        states, u, values = plant_model.symbols
        table = {name: list(function.expressions) for name, function in plant_model.functions.items()}
    else:
        model = analysis.model
        states, u, values = list(model.states), model.input, tuple(compiled.value_symbols)
        table = _plant_expressions(model)
    where, with_input, state_only = _model_arguments(states, u, values)
    arguments = _plant_arguments(with_input, state_only)
    return {name: _c_function(name, arguments[name], exprs, where, np.float64, "double", "DD_", f"dt_plant_{name}")
            for name, exprs in table.items() if name in arguments}


def _plant_expressions(model) -> dict:
    """The plant-side expressions of a symbolic model: ``map`` and ``output``, ``rhs`` with a continuous model, ``outputs`` with named outputs."""
    table = {"map": list(model.f), "output": [model.h]}
    if model.continuous_rhs is not None:
        table["rhs"] = list(model.continuous_rhs)
    if model.outputs:
        table["outputs"] = list(model.outputs.values())
    return table


def _plant_arguments(with_input, state_only) -> dict:
    """Each plant-side function's argument tuple: the map and the right-hand side take the input, the outputs do not."""
    return {"map": with_input, "rhs": with_input, "output": state_only, "outputs": state_only}


def _model_arguments(states, u, values) -> tuple:
    """Where a model function reads each symbol (``x[i]``, ``u``, ``v[i]``), and its argument tuples
    (states, input, values) and (states, values); a model without an input has no ``u``."""
    where = {s: f"x[{i}]" for i, s in enumerate(states)}
    if u is not None:
        where[u] = "u"
    where.update({s: f"v[{i}]" for i, s in enumerate(values)})
    return where, (*states, u, *values), (*states, *values)


def double_model_functions(analysis, compiled, observer_model) -> dict:
    """The observer's prediction model in double, as the engines evaluate it (float64 beside a float32 board).

    ``tangent`` (the observer model's rows f, df/dx, df/dtheta: ``model_tangent`` of
    :mod:`dtctl.sim.step.observers`), ``rhs`` and ``map`` (``rk4_step`` / ``discrete_step``
    of the fixed-gain observer), each ``static void dt_model64_<name>(const double *x, double u,
    const double *xn, const double *v, double *out)`` calling <math.h> in double (the ``DD_``
    macros).

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    observer_model : dtctl.observe.model.ObserverModel

    Returns
    -------
    dict
        Name -> :class:`ModelFunction`.
    """
    model = analysis.model
    where, args, _ = _model_arguments(list(model.states), model.input, tuple(compiled.value_symbols))
    table = {"map": list(model.f)}
    if model.continuous_rhs is not None:
        table["rhs"] = list(model.continuous_rhs)
    out = {name: _c_function(name, args, exprs, where, np.float64, "double", "DD_", f"dt_model64_{name}") for name, exprs in table.items()}
    t_where, t_args, _ = _model_arguments(*observer_model.symbols)  # the observer model's own argument order
    out["tangent"] = _c_function("tangent", t_args, list(observer_model.functions["tangent"].expressions), t_where,
                                 np.float64, "double", "DD_", "dt_model64_tangent")
    return out
