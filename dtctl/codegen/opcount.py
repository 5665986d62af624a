"""Operations of the generated observer by type, counted on the one definition of the step functions.

:func:`dtctl.observe.ops.count_operations` counts a step function's operations
as one total (every arithmetic operation, comparison, select and math call);
the generated C's cost table (:func:`dtctl.codegen.generate.GeneratedController`
``operations``) is by type.  :func:`typed_operations` runs the same function of
:data:`dtctl.sim.step.STEP_FUNCTIONS` on scalars that tally each operation
under its type (``add`` for additions, subtractions and negations, ``mul``,
``div``, ``compare``, ``select`` for select/both/either/negate and isfinite,
``sqrt``, ``fabs``), a model function costing the operations of its printed C
(:func:`dtctl.codegen.cprint.count_operations` of the expressions); so the
total of the types equals ``count_operations``'s for the same model costs
(``tests/test_codegen_observer.py``).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

__all__ = ["observer_operations", "typed_operations"]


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
    """Operations of one call of a step function, by type (the arguments as :func:`dtctl.observe.ops.count_operations`'s).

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
    from dtctl.sim.step import STEP_FUNCTIONS
    from dtctl.sim.step.lang import bind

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


def observer_operations(kind: int, zoh: bool, substeps: int, n: int, p: int, r: int, model_costs: dict, outputs: bool = False) -> dict:
    """The observer's operations per sample by part, as the generated ``step`` executes them.

    Parameters
    ----------
    kind : int
        :data:`dtctl.sim.observer.KERNEL_KINDS` (1 EKF, 2 joint EKF, 3 fixed gain).
    zoh : bool
        RK4 behind the hold (else the case's map).
    substeps, n, p, r : int
        RK4 steps per period, states, unknown parameters, measurements.
    model_costs : dict
        ``model_tangent``, ``model_rhs``, ``model_map`` -> Counter of one call
        (the printed double functions' operations).
    outputs : bool
        Outputs y = C x measured (else states).

    Returns
    -------
    dict
        ``update`` (innovation and correction), ``prediction`` (the model and its
        Jacobians), ``covariance`` (``covariance_predict``), each a Counter.
    """
    na = n + p if kind == 2 else n
    P = max(p, 1)
    width = n + n * n + n * p
    kalman = ((r, na), (r, r), (r, na), (na, na), (na, na), (na, r))
    update = typed_operations("observer_update", int(kind), bool(outputs), (n,), (na,), (na, na), (r, na), (r, r), (n, r), np.arange(r), (r,), (r,), (na,), (na, na),
                              *kalman, structural=(n, na, r))
    tangent = ((n, n), (n, P), (n,), (n,), (n,), (n, n), (n, n), (n, n), (n, P), (n, P), (n, P), (width,), (n,), (n,), (n,), (n,))
    prediction = typed_operations("observer_predict", int(kind), bool(zoh), (na,), 0.5, (1,), 0.001, int(substeps), n, p, na, (n,), (n,), *tangent,
                                  (na,), (na, na), model_costs=model_costs)
    covariance = Counter()
    if kind != 3:
        covariance = typed_operations("covariance_predict", (na, na), (na, na), (na, na), (na, na), (na, na), structural=(na,))
    return {"update": update, "prediction": prediction, "covariance": covariance}
