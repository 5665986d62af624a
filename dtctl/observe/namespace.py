"""The numpy namespace the observer step functions are bound to (to be folded into ``dtctl.sim.step``).

The step functions of :mod:`dtctl.observe.steps` are written in the restricted
scalar style of the ``loop`` helper's ``dtctl/sim/step/`` (issue 12): arrays
are batch-last (``x`` of shape (n, B), ``P`` of shape (n, n, B)), so that
``x[i]`` is a (B,) vector here and a scalar in a numba or C backend;
data-dependent choices are ``select(cond, a, b)``; literals are wrapped in
``F(...)``; step functions allocate nothing (workspaces are parameters);
math functions come from this namespace.  :func:`bind` re-binds a step function to another
namespace (``types.FunctionType`` on the same code object), which is how the
numba and C backends get the same definition.

When ``dtctl/sim/step/`` lands, this module is replaced by its namespace
registry (same names: ``select``, ``F``, ``sqrt``, ``fabs``, ``isfinite``).
"""

from __future__ import annotations

import types

import numpy as np

__all__ = ["NUMPY_FLOAT32", "NUMPY_FLOAT64", "bind", "numpy_namespace"]


def numpy_namespace(dtype=np.float64, batch: int = 1) -> dict:
    """The numpy bindings of the step language for arrays of ``dtype`` with ``batch`` runs.

    Parameters
    ----------
    dtype : numpy dtype
        float64 or float32 (literals ``F(0.5)`` are made in it).
    batch : int
        B, the last axis of every array ``empty`` makes.

    Returns
    -------
    dict
        Names of the step language: ``F``, ``select``, ``sqrt``,
        ``fabs``, ``isfinite``, ``tanh``, ``exp``, ``B``.
    """
    kind = np.dtype(dtype).type
    return {
        "F": kind,
        "select": np.where,
        "sqrt": np.sqrt,
        "fabs": np.abs,
        "isfinite": np.isfinite,
        "tanh": np.tanh,
        "exp": np.exp,
        "B": batch,
    }


NUMPY_FLOAT64 = np.float64
"""dtype of the default numpy binding."""

NUMPY_FLOAT32 = np.float32
"""dtype of the test-bed's single-precision binding."""


def bind(function, namespace: dict):
    """``function`` with its global names looked up in ``namespace`` first (same code object).

    Parameters
    ----------
    function : function
        A step function of :mod:`dtctl.observe.steps`.
    namespace : dict
        From :func:`numpy_namespace` (or another backend's).

    Returns
    -------
    function
    """
    scope = dict(function.__globals__)
    scope.update(namespace)
    return types.FunctionType(function.__code__, scope, function.__name__, function.__defaults__, function.__closure__)
