"""The namespaces that make backends out of the step functions (see docs/architecture.md).

A step function is written once, in the restricted scalar style, and reads
every name that is not a local from its globals.  :func:`bind` re-creates the
functions over a namespace:

* :func:`numpy_namespace`: numpy ufuncs; arrays are batch-last, so the same
  line computes every run of a batch; ``select`` is ``np.where``;
* :func:`numba_namespace`: scalar ``math`` functions; the bound functions are
  then compiled with ``numba.njit`` and called per run;
* the C transpiler of :mod:`dtctl.codegen` maps the same names to ``<math.h>``.

:data:`MATH_NAMES` is the one list of what a step function may call besides
other step functions and the model functions (``model_*``).
"""

from __future__ import annotations

import math
import types

import numpy as np

from dtctl.sim.step import constants

__all__ = ["CONSTANT_NAMES", "MATH_NAMES", "MODEL_NAMES", "bind", "numba_namespace", "numpy_namespace"]

MATH_NAMES = (
    "F", "D", "select", "both", "either", "negate", "fabs", "sqrt", "exp", "log", "sin", "cos", "tanh", "rint", "floor",
    "isfinite", "isnan",
)
"""The namespace functions a step function may call (``F`` is the float type of the backend, ``D`` double)."""

MODEL_NAMES = (
    "model_map", "model_rhs", "model_output", "model_outputs", "model_xi", "model_law",
    "model_y_ahead", "model_observation", "model_regressor", "model_tangent",
)
"""The case's functions, each ``fn(x, u, x_next, values, out)`` writing ``out`` (``model_tangent``: an
observer model's rows f, df/dx, df/dtheta, :mod:`dtctl.observe.model`; issue 15)."""

CONSTANT_NAMES = ("SINGULAR_GAIN", "NEWTON_ITERATIONS", "NEWTON_TOLERANCE")
"""Constants a step function reads from its namespace (from :mod:`dtctl.sim.step.constants`)."""


def _constants(dtype) -> dict:
    return {
        "SINGULAR_GAIN": constants.SINGULAR_GAIN,
        "NEWTON_ITERATIONS": constants.NEWTON_ITERATIONS,
        "NEWTON_TOLERANCE": constants.newton_tolerance(dtype),
    }


def numpy_namespace(dtype=np.float64) -> dict:
    """The batch backend: numpy functions on batch-last arrays, in ``dtype`` arithmetic.

    Parameters
    ----------
    dtype : numpy float type
        ``np.float64`` or ``np.float32``.

    Returns
    -------
    dict
        Name -> object for every name of :data:`MATH_NAMES` and :data:`CONSTANT_NAMES`.
    """
    space = {
        "F": np.dtype(dtype).type,
        "D": np.float64,
        "select": np.where,
        "both": np.logical_and,
        "either": np.logical_or,
        "negate": np.logical_not,
        "fabs": np.abs,
        "sqrt": np.sqrt,
        "exp": np.exp,
        "log": np.log,
        "sin": np.sin,
        "cos": np.cos,
        "tanh": np.tanh,
        "rint": np.rint,
        "floor": np.floor,
        "isfinite": np.isfinite,
        "isnan": np.isnan,
    }
    space.update(_constants(dtype))
    return space


def _select(cond, a, b):  # pragma: no cover - compiled by numba
    return a if cond else b


def _both(a, b):  # pragma: no cover - compiled by numba
    return a and b


def _either(a, b):  # pragma: no cover - compiled by numba
    return a or b


def _negate(a):  # pragma: no cover - compiled by numba
    return not a


def numba_namespace(dtype=np.float64, jit_options=None) -> dict:
    """The scalar backend: ``math`` functions and small njit helpers, for ``numba.njit``.

    Parameters
    ----------
    dtype : numpy float type
    jit_options : dict, optional
        Options of ``numba.njit`` for the helpers.

    Returns
    -------
    dict
    """
    import numba

    jit = numba.njit(**(jit_options or {}))
    space = {
        "F": np.dtype(dtype).type,
        "D": np.float64,
        "select": jit(_select),
        "both": jit(_both),
        "either": jit(_either),
        "negate": jit(_negate),
        "fabs": math.fabs,
        "sqrt": math.sqrt,
        "exp": math.exp,
        "log": math.log,
        "sin": math.sin,
        "cos": math.cos,
        "tanh": math.tanh,
        "rint": np.rint,
        "floor": np.floor,
        "isfinite": math.isfinite,
        "isnan": math.isnan,
    }
    space.update(_constants(dtype))
    return space


def bind(functions, namespace: dict, compile=None) -> types.SimpleNamespace:
    """The step ``functions`` re-created over ``namespace`` (and each other).

    Parameters
    ----------
    functions : iterable of function
        Step functions (plain Python, in the style of docs/architecture.md).
    namespace : dict
        Globals: the backend's :data:`MATH_NAMES`, constants and model functions;
        a step function whose name is already there is taken from the namespace.
    compile : callable, optional
        Applied to every re-created function (``numba.njit(...)`` for the
        numba backend; None: plain Python for numpy).

    Returns
    -------
    types.SimpleNamespace
        Function name -> bound (and compiled) function; the functions call each
        other through the same globals.
    """
    space = dict(namespace)
    bound = {}
    for function in functions:
        if function.__name__ in namespace:  # the namespace supplies its own (a test's perturbed backend)
            bound[function.__name__] = namespace[function.__name__]
            continue
        copy = types.FunctionType(function.__code__, space, function.__name__, function.__defaults__, function.__closure__)
        copy.__doc__ = function.__doc__
        bound[function.__name__] = compile(copy) if compile is not None else copy
    space.update(bound)
    return types.SimpleNamespace(**bound)
