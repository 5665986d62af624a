"""Compiled numeric functions of a case: the only place where ``sympy.lambdify`` is called.

Every function is vectorized over a leading batch axis B: states ``x`` of
shape (B, n), inputs ``u`` of shape (B,), and the vector ``values`` of shape
(B, V) holding every valued symbol (parameters, constants, design symbols)
in the order of :attr:`CompiledModel.value_symbols`.  A controller passes
its estimates by replacing the unknown parameters' columns of ``values``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import sympy


FLAT_SUM_TERMS = 64
"""Sums of more terms than this are printed as one ``sum((...))`` call (Python's) when plain printing fails."""


def _flat_sum_printer():
    """A NumPy printer that writes long sums as ``sum((t1, ..., tn))``.

    Python parses ``t1 + t2 + ... + tn`` into a left-deep tree of n binary
    operations, and its compiler gives up ("maximum recursion depth exceeded
    during compilation") at a few thousand terms: the expanded y(k+g) of a
    generated n = 6, g = 4 case with rational terms has ~60 000 operations.
    A tuple of terms is flat.
    """
    from sympy.printing.numpy import NumPyPrinter

    class FlatSumPrinter(NumPyPrinter):
        def _print_Add(self, expr, order=None):
            if len(expr.args) <= FLAT_SUM_TERMS:
                return super()._print_Add(expr, order)
            return "_builtin_sum((" + ", ".join(self._print(term) for term in expr.args) + ",))"

    return FlatSumPrinter({"fully_qualified_modules": False, "inline": True, "allow_unknown_functions": True, "user_functions": {}})


def _lambdify(args, exprs):
    try:
        return sympy.lambdify(args, exprs, modules="numpy", cse=True)
    except RecursionError:  # a very long sum (see _flat_sum_printer)
        import builtins

        return sympy.lambdify(args, exprs, modules=[{"_builtin_sum": builtins.sum}, "numpy"], cse=True, printer=_flat_sum_printer())


def lambdify_rows(args, exprs) -> Callable:
    """Compile a list of expressions into ``fn(*arrays) -> ndarray (B, m)``.

    Constant rows (e.g. an exact 0) come back from lambdify as scalars; they
    are broadcast to the batch shape.  ``fn.into(out, *arrays)`` writes the rows
    into ``out`` of shape (m, B) instead (the batch-last layout of
    :mod:`dtctl.sim.step`), in the dtype of ``out``.
    """
    exprs = [sympy.sympify(e, strict=True) for e in exprs]  # safe: sympy objects built by dtctl
    arguments = set(args)
    varying = [i for i, e in enumerate(exprs) if e.free_symbols & arguments]
    constant = np.array([float(e) if i not in varying else 0.0 for i, e in enumerate(exprs)])
    raw = _lambdify(args, [exprs[i] for i in varying]) if varying else None

    def evaluate(*arrays):
        # constant rows (mostly exact zeros of regressors) are filled, not evaluated
        shape = np.broadcast(*arrays).shape if arrays else ()
        out = np.empty(shape + (len(exprs),))
        out[...] = constant
        if raw is not None:
            with np.errstate(all="ignore"):
                rows = raw(*arrays)
            for i, row in zip(varying, rows):
                out[..., i] = row
        return out

    def into_unguarded(out, *arrays):
        # batch-last: row i of ``out`` (m, ...) receives expression i (the step functions' layout);
        # for a caller already inside np.errstate(all="ignore") (the engine's loop)
        if constant_index.size:
            if out.ndim == 2:
                out[constant_index] = constant_column  # one assignment (the same cast as row by row)
            else:
                for i in constant_index:
                    out[i] = constant[i]
        if raw is not None:
            for i, row in zip(varying, raw(*arrays)):
                out[i] = row

    def into(out, *arrays):
        with np.errstate(all="ignore"):
            into_unguarded(out, *arrays)

    varying_set = frozenset(varying)
    constant_index = np.array([i for i in range(len(exprs)) if i not in varying_set], dtype=np.intp)
    constant_column = constant[constant_index][:, None]
    evaluate.expressions = exprs
    evaluate.generated = raw  # the lambdified function or None; its source is the cse'd code (dtctl.sim.mimo_kernel counts its operations)
    evaluate.into = into
    evaluate.into_unguarded = into_unguarded
    return evaluate


class _Unguarded:
    """A lambdified-rows function whose ``into`` does not enter ``np.errstate`` (see :func:`unguarded`)."""

    __slots__ = ("evaluate", "into")

    def __init__(self, evaluate):
        self.evaluate = evaluate
        self.into = getattr(evaluate, "into_unguarded", evaluate.into)

    def __call__(self, *arrays):
        return self.evaluate(*arrays)

    def __getattr__(self, name):
        return getattr(self.evaluate, name)


def unguarded(functions: dict) -> dict:
    """``functions`` with ``into`` not entering ``np.errstate``, for a caller already inside ``errstate(all="ignore")``.

    The engine's loop runs in one errstate; entering it again per model call is
    most of ``into``'s cost at B = 1.

    Parameters
    ----------
    functions : dict
        Name -> function of :func:`lambdify_rows` (``CompiledModel.functions``).

    Returns
    -------
    dict
        Name -> the same function, ``into`` unguarded (entries without ``into`` as they are).
    """
    return {name: _Unguarded(function) if hasattr(function, "into") else function for name, function in functions.items()}


@dataclass(frozen=True)
class CompiledModel:
    """Batch-vectorized numeric functions of a case.

    Attributes
    ----------
    n, g : int
        States and relative degree.
    value_symbols : tuple of sympy.Symbol, length V
        The order of the columns of ``values``.
    unknown_index : ndarray of int, shape (p,)
        Columns of ``values`` holding the unknown parameters (theta).
    nominal_values : ndarray, shape (V,)
        The case's values.
    functions : dict
        Name -> compiled function; see the ``map``, ``rhs``, ... methods.
    affine : bool
        Whether y(k+g) = A + B u.
    built : dict
        What the simulation layer builds from this model on first use (its
        compiled kernel, the plant models of its scenarios), owned by whoever
        owns the model: see :class:`dtctl.sim.prepared.PreparedCase`.
    """

    n: int
    g: int
    value_symbols: tuple
    unknown_index: np.ndarray
    nominal_values: np.ndarray
    affine: bool
    output_names: tuple
    regressor_rows: int
    functions: dict = field(repr=False)
    built: dict = field(default_factory=dict, repr=False, compare=False)

    def _call(self, name, *arrays):
        return self.functions[name](*arrays)

    @staticmethod
    def _columns(matrix):
        return [matrix[:, j] for j in range(matrix.shape[1])]

    def map(self, x, u, values):
        """x(k+1) = f(x, u): shape (B, n)."""
        return self._call("map", *self._columns(x), u, *self._columns(values))

    def rhs(self, x, u, values):
        """dx/dt of a continuous case: shape (B, n)."""
        return self._call("rhs", *self._columns(x), u, *self._columns(values))

    def output(self, x, values):
        """y = h(x): shape (B,)."""
        return self._call("output", *self._columns(x), *self._columns(values))[:, 0]

    def named_outputs(self, x, values):
        """The case's ``outputs``: shape (B, len(output_names))."""
        if not self.output_names:
            return np.zeros((x.shape[0], 0))
        return self._call("outputs", *self._columns(x), *self._columns(values))

    def xi(self, x, values):
        """y(k), ..., y(k+g-1) as functions of the state: shape (B, g)."""
        return self._call("xi", *self._columns(x), *self._columns(values))

    def eta(self, x, values):
        """The internal coordinates: shape (B, n - g)."""
        return self._call("eta", *self._columns(x), *self._columns(values))

    def law_terms(self, x, values):
        """(A, B) of y(k+g) = A(x) + B(x) u, each shape (B,) (affine models)."""
        both = self._call("law", *self._columns(x), *self._columns(values))
        return both[:, 0], both[:, 1]

    def y_ahead(self, x, u, values):
        """y(k+g) and its derivative in u, each shape (B,) (for non-affine inversion)."""
        both = self._call("y_ahead", *self._columns(x), u, *self._columns(values))
        return both[:, 0], both[:, 1]

    def regressor(self, x, u, x_next, values):
        """Observation Y (B, r) and regressor Psi' (B, r, p) of Y = Psi' theta."""
        p = len(self.unknown_index)
        obs = self._call("observation", *self._columns(x), u, *self._columns(x_next), *self._columns(values))
        mat = self._call("regressor", *self._columns(x), u, *self._columns(x_next), *self._columns(values))
        return obs, mat.reshape(x.shape[0], self.regressor_rows, p)

    def zero_dynamics_radius(self, values):
        """Spectral radius of the zero-dynamics Jacobian at each run's values: shape (B,) (0 without internal dynamics)."""
        if "zero_jacobian" not in self.functions:
            return np.zeros(values.shape[0])
        m = self.n - self.g
        flat = self._call("zero_jacobian", *self._columns(values))
        with np.errstate(all="ignore"):
            matrices = flat.reshape(values.shape[0], m, m)
            finite = np.all(np.isfinite(matrices), axis=(1, 2))
            safe = np.where(finite[:, None, None], matrices, 0.0)
            radius = np.max(np.abs(np.linalg.eigvals(safe)), axis=1)
        return np.where(finite, radius, np.inf)

    def values_with(self, base, theta):
        """``base`` values (B, V) with the unknown columns replaced by ``theta`` (B, p)."""
        out = np.array(base, dtype=float, copy=True)
        out[:, self.unknown_index] = theta
        return out


def compile_model(analysis) -> CompiledModel:
    """Compile the numeric functions of an analyzed case (once per case).

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
        With a relative degree (``analysis.form`` not None).

    Returns
    -------
    CompiledModel
    """
    model = analysis.model
    form = analysis.form
    states = list(model.states)
    u = model.input
    value_symbols = tuple(model.values)
    nominal = np.array([model.values[s] for s in value_symbols], dtype=float)
    unknown_index = np.array([value_symbols.index(s) for s in model.unknown], dtype=int)
    with_input = (*states, u, *value_symbols)
    state_only = (*states, *value_symbols)
    functions = {
        "map": lambdify_rows(with_input, list(model.f)),
        "output": lambdify_rows(state_only, [model.h]),
        "xi": lambdify_rows(state_only, list(form.xi)),
    }
    if model.continuous_rhs is not None:
        functions["rhs"] = lambdify_rows(with_input, list(model.continuous_rhs))
    if model.outputs:
        functions["outputs"] = lambdify_rows(state_only, list(model.outputs.values()))
    if analysis.internal is not None:
        functions["eta"] = lambdify_rows(state_only, list(analysis.internal.eta))
    if form.affine:
        functions["law"] = lambdify_rows(state_only, [form.A, form.B])
    functions["y_ahead"] = lambdify_rows(with_input, [form.y_ahead, sympy.diff(form.y_ahead, u)])
    if analysis.zero is not None:
        functions["zero_jacobian"] = lambdify_rows(value_symbols, list(analysis.zero.jacobian))
    rows = 0
    reg = analysis.regressor
    if reg is not None:
        reg_args = (*states, u, *reg.next_symbols, *value_symbols)
        functions["observation"] = lambdify_rows(reg_args, list(reg.observation))
        functions["regressor"] = lambdify_rows(reg_args, list(reg.matrix))
        rows = reg.matrix.shape[0]
    return CompiledModel(
        n=model.n,
        g=form.g,
        value_symbols=value_symbols,
        unknown_index=unknown_index,
        nominal_values=nominal,
        affine=form.affine,
        output_names=tuple(model.outputs),
        regressor_rows=rows,
        functions=functions,
    )
