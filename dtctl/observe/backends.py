"""The observer step functions on other backends: numba (per run, scalar) and an operation counter.

Both come from the same function objects as the numpy binding
(:func:`dtctl.observe.steps.bound_steps`), re-bound to another namespace:

* :func:`numba_steps`: every step function njit-compiled, arrays without the
  batch axis (``x[i]`` a scalar), ``select`` as ``a if c else b``;
* :func:`count_operations`: one call of a step function on arrays of
  counting scalars; every arithmetic operation, comparison, ``select`` and
  math-function call counts one (the operation count per sample of
  docs/observers.md).

When ``dtctl/sim/step/`` lands, its backend registry replaces this module
(the C backend of issue 16 takes the same functions).
"""

from __future__ import annotations

import math
import types

import numpy as np

from dtctl.observe import steps as _steps

__all__ = ["count_operations", "numba_steps"]


def numba_steps(dtype=np.float64):
    """The step functions njit-compiled for one run (arrays without the batch axis).

    Parameters
    ----------
    dtype : numpy dtype
        float64 or float32.

    Returns
    -------
    types.SimpleNamespace
        The functions of :data:`dtctl.observe.steps.STEP_FUNCTIONS` by name.
    """
    import numba

    kind = np.dtype(dtype).type

    @numba.njit(cache=False)
    def select(cond, a, b):
        return a if cond else b

    if kind is np.float32:
        @numba.njit(cache=False)
        def F(value):
            return np.float32(value)
    else:
        @numba.njit(cache=False)
        def F(value):
            return np.float64(value)

    scope = dict(vars(_steps))
    scope.update({"F": F, "select": select, "sqrt": np.sqrt, "fabs": np.abs, "isfinite": np.isfinite})
    compiled = {}
    for function in _steps.STEP_FUNCTIONS:
        compiled[function.__name__] = numba.njit(cache=False)(types.FunctionType(function.__code__, scope, function.__name__))
    scope.update(compiled)
    return types.SimpleNamespace(**compiled)


class _Tally:
    """The running count of one :func:`count_operations` call."""

    def __init__(self):
        self.operations = 0


def _counting_scalar(tally):
    class Counted:
        """A number that counts the operations done on it."""

        __slots__ = ("value",)

        def __init__(self, value=0.0):
            self.value = value.value if isinstance(value, Counted) else float(value)

        def _binary(self, other, op):
            tally.operations += 1
            other = other.value if isinstance(other, Counted) else other
            return Counted(op(self.value, other))

        def _reflected(self, other, op):
            tally.operations += 1
            return Counted(op(other, self.value))

        __add__ = lambda s, o: s._binary(o, lambda a, b: a + b)  # noqa: E731
        __radd__ = lambda s, o: s._reflected(o, lambda a, b: a + b)  # noqa: E731
        __sub__ = lambda s, o: s._binary(o, lambda a, b: a - b)  # noqa: E731
        __rsub__ = lambda s, o: s._reflected(o, lambda a, b: a - b)  # noqa: E731
        __mul__ = lambda s, o: s._binary(o, lambda a, b: a * b)  # noqa: E731
        __rmul__ = lambda s, o: s._reflected(o, lambda a, b: a * b)  # noqa: E731
        __truediv__ = lambda s, o: s._binary(o, lambda a, b: a / b if b != 0 else math.nan)  # noqa: E731
        __rtruediv__ = lambda s, o: s._reflected(o, lambda a, b: a / b if b != 0 else math.nan)  # noqa: E731
        __lt__ = lambda s, o: s._binary(o, lambda a, b: a < b).value  # noqa: E731
        __gt__ = lambda s, o: s._binary(o, lambda a, b: a > b).value  # noqa: E731
        __le__ = lambda s, o: s._binary(o, lambda a, b: a <= b).value  # noqa: E731
        __ge__ = lambda s, o: s._binary(o, lambda a, b: a >= b).value  # noqa: E731

        def __neg__(self):
            tally.operations += 1
            return Counted(-self.value)

    return Counted


def count_operations(function_name: str, *shapes_and_scalars, structural=()):
    """Operations of one call of a step function, counted on its one definition.

    Parameters
    ----------
    function_name : str
        A function of :data:`dtctl.observe.steps.STEP_FUNCTIONS`.
    *shapes_and_scalars : tuple or float or bool
        For each array argument (workspaces included) its shape, without the
        batch axis (filled with 2 on the diagonal of square blocks and 0.1
        elsewhere, so every division and square root is defined); a float or
        bool is passed as is.
    structural : tuple of int
        The trailing structural size arguments (n, r, p, ...).

    Returns
    -------
    int
        Arithmetic operations, comparisons, selects and math calls.
    """
    tally = _Tally()
    Counted = _counting_scalar(tally)

    def make(shape):
        array = np.empty(shape, dtype=object)
        for index in np.ndindex(*shape):
            diagonal = len(index) >= 2 and index[-1] == index[-2]
            array[index] = Counted(2.0 if diagonal else 0.1)
        return array

    def select(cond, a, b):
        tally.operations += 1
        return a if cond else b

    def sqrt(value):
        tally.operations += 1
        return Counted(math.sqrt(max(value.value, 0.0)))

    scope = dict(vars(_steps))
    scope.update({"F": Counted, "select": select, "sqrt": sqrt})
    for function in _steps.STEP_FUNCTIONS:
        scope[function.__name__] = types.FunctionType(function.__code__, scope, function.__name__)
    arguments = []
    for item in shapes_and_scalars:
        if isinstance(item, tuple):
            arguments.append(make(item))
        elif isinstance(item, bool):
            arguments.append(item)
        else:
            arguments.append(Counted(item))
    scope[function_name](*arguments, *structural)
    return tally.operations
