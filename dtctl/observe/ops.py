"""Operations per sample of each observer / estimator option, against the board's budget.

The step functions' counts come from their one definition
(:func:`count_operations`: the functions of :mod:`dtctl.sim.step` bound to a
namespace of counting scalars; every arithmetic operation, comparison,
select and square root counts one); the model functions' from
sympy ``count_ops`` after common-subexpression elimination (as
:func:`dtctl.sim.testbed.operation_count` counts the law; a call such as
tanh counts one).  The prediction with its Jacobians (``map_tangent_step``,
``rk4_tangent_step``: the RK4 tangent recursion of a ``zoh`` model) is counted
on its one definition too, each call of the model function ``model_tangent``
costing its CSE count (:func:`model_operations`).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import sympy

from dtctl.sim.step import STEP_FUNCTIONS
from dtctl.sim.step.lang import bind

__all__ = ["count_operations", "kalman_operations", "model_operations", "option_operations", "rls_operations", "typed_operations"]


def _typed_scalar(tally: Counter):
    class Counted:
        """A number that tallies the operations done on it by type."""

        __slots__ = ("value",)

        def __init__(self, value=0.0):
            self.value = value.value if isinstance(value, Counted) else float(value)

        def _op(self, other, kind, op, reflected=False):
            tally[kind] += 1
            other = other.value if isinstance(other, Counted) else other
            a, b = (other, self.value) if reflected else (self.value, other)
            return op(a, b)

        def __add__(self, o): return Counted(self._op(o, "add", lambda a, b: a + b))  # noqa: E704
        def __radd__(self, o): return Counted(self._op(o, "add", lambda a, b: a + b, True))  # noqa: E704
        def __sub__(self, o): return Counted(self._op(o, "add", lambda a, b: a - b))  # noqa: E704
        def __rsub__(self, o): return Counted(self._op(o, "add", lambda a, b: a - b, True))  # noqa: E704
        def __mul__(self, o): return Counted(self._op(o, "mul", lambda a, b: a * b))  # noqa: E704
        def __rmul__(self, o): return Counted(self._op(o, "mul", lambda a, b: a * b, True))  # noqa: E704
        def __truediv__(self, o): return Counted(self._op(o, "div", lambda a, b: a / b if b != 0 else math.nan))  # noqa: E704
        def __rtruediv__(self, o): return Counted(self._op(o, "div", lambda a, b: a / b if b != 0 else math.nan, True))  # noqa: E704
        def __lt__(self, o): return self._op(o, "compare", lambda a, b: a < b)  # noqa: E704
        def __gt__(self, o): return self._op(o, "compare", lambda a, b: a > b)  # noqa: E704
        def __le__(self, o): return self._op(o, "compare", lambda a, b: a <= b)  # noqa: E704
        def __ge__(self, o): return self._op(o, "compare", lambda a, b: a >= b)  # noqa: E704

        def __neg__(self):
            tally["add"] += 1
            return Counted(-self.value)

    return Counted


def typed_operations(function_name: str, *shapes_and_scalars, structural=(), model_costs=None) -> Counter:
    """Operations of one call of a step function, by type (the arguments as :func:`count_operations`').

    Parameters
    ----------
    function_name : str
        A function of :data:`dtctl.sim.step.STEP_FUNCTIONS`.
    *shapes_and_scalars : tuple or float or bool or int or ndarray
        An array argument's shape (filled with 2 on the diagonal of square blocks,
        0.1 elsewhere), a float (a counted scalar), or a structural value passed as is.
    structural : tuple
        Trailing structural arguments.
    model_costs : dict, optional
        Model function name (``model_tangent``...) -> Counter of one call's operations.

    Returns
    -------
    collections.Counter
    """
    tally = Counter()
    Counted = _typed_scalar(tally)

    def make(shape):
        array = np.empty(shape, dtype=object)
        for index in np.ndindex(*shape):
            array[index] = Counted(2.0 if len(index) >= 2 and index[-1] == index[-2] else 0.1)
        return array

    def counted(kind, function):
        def call(*args):
            tally[kind] += 1
            return function(*args)

        return call

    def model(cost):
        def call(x, u, x_next, values, out):
            tally.update(cost)
            for index in np.ndindex(*out.shape):
                out[index] = Counted(0.1)

        return call

    space = {
        "F": Counted,
        "select": counted("select", lambda c, a, b: a if c else b),
        "both": counted("select", lambda a, b: a and b),
        "either": counted("select", lambda a, b: a or b),
        "negate": counted("select", lambda a: not a),
        "isfinite": counted("select", lambda a: math.isfinite(a.value if isinstance(a, Counted) else a)),
        "sqrt": counted("sqrt", lambda a: Counted(math.sqrt(max(a.value, 0.0)))),
        "fabs": counted("fabs", lambda a: Counted(abs(a.value))),
    }
    space.update({name: model(Counter(cost)) for name, cost in (model_costs or {}).items()})
    bound = bind(STEP_FUNCTIONS, space)
    arguments = []
    for item in shapes_and_scalars:
        if isinstance(item, tuple):
            arguments.append(make(item))
        elif isinstance(item, (bool, int, np.ndarray)):
            arguments.append(item)
        else:
            arguments.append(Counted(item))
    getattr(bound, function_name)(*arguments, *structural)
    return tally


def count_operations(function_name: str, *shapes_and_scalars, structural=(), model_costs=None) -> int:
    """Operations of one call of a step function of :mod:`dtctl.sim.step`, counted on its one definition.

    Parameters
    ----------
    function_name : str
        A function of :data:`dtctl.sim.step.STEP_FUNCTIONS`.
    *shapes_and_scalars : tuple or float or bool
        For each array argument (workspaces included) its shape without the batch
        axis (filled with 2 on the diagonal of square blocks and 0.1 elsewhere, so
        every division is defined); a float becomes a counting scalar; an int, a
        bool or an int array (``measured``) is passed as is.
    structural : tuple of int
        The trailing structural arguments (n, r, p, ...).
    model_costs : dict, optional
        Model function name (``model_tangent``, ...) -> operations per call (its CSE count);
        a call writes counting scalars (0.1) into its output.

    Returns
    -------
    int
        Arithmetic operations, comparisons, selects and math calls: the sum of
        :func:`typed_operations`' types.
    """
    costs = {name: Counter({"model": int(cost)}) for name, cost in (model_costs or {}).items()}
    return int(sum(typed_operations(function_name, *shapes_and_scalars, structural=structural, model_costs=costs).values()))


def _cse_operations(expressions) -> int:
    expressions = [sympy.sympify(e, strict=True) for e in expressions]  # safe: sympy objects built by dtctl
    if not expressions:
        return 0
    replacements, reduced = sympy.cse(expressions)
    return int(sum(sympy.count_ops(e) for _, e in replacements) + sum(sympy.count_ops(e) for e in reduced))


def model_operations(model) -> dict:
    """Operations of one prediction with its Jacobians, counted on the one definition.

    ``map``: ``map_tangent_step`` (f, df/dx, df/dtheta once).  ``zoh``:
    ``rk4_tangent_step`` (per RK4 substep, 4 stages of (f, df/dx, df/dtheta)
    evaluated together, the tangent products A Phi and A Gamma + B, the stage
    arguments and the weighted sums), the model function costing its CSE count.

    Parameters
    ----------
    model : dtctl.observe.model.ObserverModel

    Returns
    -------
    dict
        ``evaluation`` (f and Jacobians once), ``total``.
    """
    evaluation = _cse_operations(list(model.functions["tangent"].expressions))
    n, p = model.n, model.p
    width = n + n * n + n * p
    costs = {"model_tangent": evaluation}
    if model.kind == "map":
        total = count_operations("map_tangent_step", (n,), 0.5, (1,), n, p, (n,), (n, n), (n, p), (width,), model_costs=costs)
        return {"evaluation": evaluation, "total": total}
    shapes = ((n,), (n, n), (n, p), (n,), (n,), (n,), (n, n), (n, n), (n, n), (n, p), (n, p), (n, p), (width,))
    total = count_operations("rk4_tangent_step", (n,), 0.5, (1,), 0.001, int(model.substeps), n, p, *shapes, model_costs=costs)
    return {"evaluation": evaluation, "total": total}


def kalman_operations(na: int, r: int) -> int:
    """One measurement update plus one covariance prediction, counted on the step functions.

    Parameters
    ----------
    na, r : int

    Returns
    -------
    int
    """
    update = count_operations("kalman_update", (na,), (na, na), (r, na), (r,), (r, r), (na,), (na, na), (r, na), (r, r), (r, na), (na, na), (na, na), (na, r), structural=(na, r))
    predict = count_operations("covariance_predict", (na, na), (na, na), (na, na), (na, na), (na, na), structural=(na,))
    innovation = count_operations("measured_innovation", (r,), (na,), np.arange(r), (r,), structural=(r,))
    return update + predict + innovation


def rls_operations(p: int, r: int, filtered: bool, options: bool = True) -> int:
    """One RLS step (``rls_update``), its options' step (forgetting, reset test) and the regressor's low-pass when filtered.

    Parameters
    ----------
    p, r : int
    filtered : bool
    options : bool
        Whether the options' step runs (a forgetting factor or covariance resetting is set).

    Returns
    -------
    int
    """
    ops = count_operations("rls_update", (p,), (p, p), (r * p,), (r,), (r, r), p, r, (p, r), (r, r), (r, 1 + p), True)
    if options:
        ops += count_operations("rls_options", (p, p), (p, p), 1.0, 0.0, p, True)
    if filtered:
        ops += count_operations("regressor_lowpass", (r,), (r * p,), (r + r * p,), (r + r * p,), 0.9, structural=(r, r * p))
    return ops


def option_operations(base: dict, compiled, model, observer, estimator) -> dict:
    """Operations per sample of one option on the board.

    Parameters
    ----------
    base : dict
        :func:`dtctl.sim.testbed.operation_count` of the scenario (law, estimator, sensors).
    compiled : dtctl.numeric.compile.CompiledModel
    model : dtctl.observe.model.ObserverModel or None
    observer : dtctl.observe.spec.ObserverOptions
    estimator : dtctl.observe.spec.EstimatorOptions

    Returns
    -------
    dict
        ``law``, ``sensors``, ``observer``, ``estimator``, ``total``, ``capacity_per_sample``, ``utilization``.
    """
    breakdown = base["breakdown"]
    law, sensors = breakdown["law"], breakdown["sensors"]
    p = len(compiled.unknown_index)
    r_reg = max(compiled.regressor_rows, 1)
    regressor = _cse_operations(list(compiled.functions["observation"].expressions) + list(compiled.functions["regressor"].expressions)) if p else 0
    observer_ops = 0
    if observer.type != "filter":
        na = model.n + (p if observer.type == "joint-ekf" else 0)
        prediction = model_operations(model)["total"]
        if observer.type == "luenberger":
            # a fixed gain needs the model's prediction only, no Jacobian: RK4 of f (or f once)
            f_ops = _cse_operations(list(model.functions["f"].expressions))
            prediction = f_ops if model.kind == "map" else model.substeps * (4 * f_ops + 10 * model.n)
            observer_ops = prediction + 2 * model.n * model.r + model.r
        else:
            observer_ops = prediction + kalman_operations(na, model.r)
    if observer.type != "filter" and (observer.type == "joint-ekf" or estimator.source == "observer"):
        sensors = sensors - 4 * ((sensors - 3) // 4)  # no derivative filters: positions and the D/A only
    estimator_ops = 0
    if observer.type != "joint-ekf" and estimator.type != "none" and p:
        options = estimator.forgetting != 1.0 or estimator.reset_trace > 0
        estimator_ops = regressor + rls_operations(p, r_reg, estimator.type == "filtered-rls", options)
    total = law + sensors + observer_ops + estimator_ops
    capacity = base["capacity_per_sample"]
    return {
        "law": int(law), "sensors": int(sensors), "observer": int(observer_ops), "estimator": int(estimator_ops),
        "total": int(total), "capacity_per_sample": capacity, "utilization": total / capacity,
    }
