"""The closed loop's components, each written once, and the backends made from them.

See docs/architecture.md for the style the functions are written in and the
backends.  :data:`STEP_FUNCTIONS` is every component; :func:`numpy_backend`
and :func:`numba_backend` bind them (with a case's model functions) to numpy
on batch-last arrays and to numba scalars.
"""

from __future__ import annotations

import numpy as np

from dtctl.sim.step import estimators, law, metrics, observers, plants, sensors
from dtctl.sim.step.lang import MODEL_NAMES, bind, numba_namespace, numpy_namespace

__all__ = ["STEP_FUNCTIONS", "TRACED_FUNCTIONS", "numba_backend", "numpy_backend", "numpy_model_functions", "traced_numpy_backend", "unreachable"]

STEP_FUNCTIONS = (
    law.external_input,
    law.linearizing_input,
    law.pd_input,
    law.pd_law,
    estimators.rls_update,
    estimators.spd_solve,
    estimators.projection_update,
    estimators.rls_options,
    estimators.estimator_step,
    observers.matrix_product,
    observers.symmetrize,
    observers.covariance_predict,
    observers.measured_innovation,
    observers.output_innovation,
    observers.kalman_update,
    observers.luenberger_update,
    observers.regressor_lowpass,
    observers.map_tangent_step,
    observers.tangent_stage,
    observers.rk4_tangent_step,
    observers.observer_correct,
    observers.observer_update,
    observers.observer_sample,
    observers.observer_predict,
    plants.discrete_step,
    plants.rk4_step,
    metrics.running_max,
    metrics.within_bound,
    metrics.output_metrics,
    metrics.record_sample,
    sensors.clip,
    sensors.wrap,
    sensors.quantize,
    sensors.encoder_count,
    sensors.encoder_register,
    sensors.encoder_unwrap,
    sensors.scaled_reading,
    sensors.camera_error_bound,
    sensors.camera_code,
    sensors.camera_beyond_range,
    sensors.velocity_filter,
    sensors.dac_code,
    sensors.dac_torque,
    sensors.dac_at_limit,
)
"""Every closed-loop component (the functions the backends are made of)."""

_ARGUMENTS = {
    "model_map": "with_input",
    "model_rhs": "with_input",
    "model_y_ahead": "with_input",
    "model_output": "state",
    "model_outputs": "state",
    "model_xi": "state",
    "model_law": "state",
    "model_observation": "transition",
    "model_regressor": "transition",
    "model_tangent": "with_input",
}


def _missing(name):
    def missing(x, u, x_next, values, out):
        raise ValueError(f"this case has no {name[len('model_'):]} function")

    return missing


def _batch_function(evaluate, kind):
    into = evaluate.into
    if kind == "with_input":
        return lambda x, u, x_next, values, out: into(out, *x, u, *values)
    if kind == "state":
        return lambda x, u, x_next, values, out: into(out, *x, *values)
    return lambda x, u, x_next, values, out: into(out, *x, u, *x_next, *values)


def numpy_model_functions(functions: dict) -> dict:
    """The model functions ``model_*(x, u, x_next, values, out)`` on batch-last arrays.

    Parameters
    ----------
    functions : dict
        ``CompiledModel.functions`` (or a plant model's): name -> lambdified rows
        (:func:`dtctl.numeric.compile.lambdify_rows`).

    Returns
    -------
    dict
        ``model_<name>`` -> function writing ``out`` (m, B) from x (n, B), u (B,),
        x_next (n, B), values (V, B); a function the case lacks raises ValueError.
    """
    out = {}
    for name in MODEL_NAMES:
        key = name[len("model_"):]
        out[name] = _batch_function(functions[key], _ARGUMENTS[name]) if key in functions else _missing(name)
    return out


def numpy_backend(functions: dict | None, dtype=np.float64, overrides: dict | None = None):
    """The step functions bound to numpy (batch-last arrays) and a case's batch functions.

    Parameters
    ----------
    functions : dict or None
        ``CompiledModel.functions`` (None: no model; the model functions raise).
    dtype : numpy float type
    overrides : dict, optional
        Namespace entries to replace (a test's perturbed backend).

    Returns
    -------
    types.SimpleNamespace
        Name -> bound step function, and the ``model_*`` functions.
    """
    models = numpy_model_functions(functions or {})
    bound = bind(STEP_FUNCTIONS, {**numpy_namespace(dtype), **models, **(overrides or {})})
    for name, function in models.items():
        setattr(bound, name, function)
    return bound


TRACED_FUNCTIONS = ("rls_update", "rls_options", "projection_update", "spd_solve", "regressor_lowpass")
"""The step functions the engine runs as traced numpy programs (:mod:`dtctl.sim.step.trace`)."""


def traced_numpy_backend(functions: dict | None, dtype=np.float64, programs: dict | None = None, names=TRACED_FUNCTIONS, base=None):
    """:func:`numpy_backend` with ``names`` called through their traced programs (bit for bit the same results).

    Parameters
    ----------
    functions : dict or None
        ``CompiledModel.functions``.
    dtype : numpy float type
    programs : dict, optional
        Where the programs are kept, ``(name, dtype) -> {signature: program}``
        (a ``CompiledModel.built`` entry: one trace per case and call signature);
        None: a new dict (kept by the returned backend only).
    names : tuple of str
        The step functions to trace.
    base : types.SimpleNamespace, optional
        The plain backend to wrap (default ``numpy_backend(functions, dtype)``):
        its functions are the fallbacks, and the untraced names are its.

    Returns
    -------
    types.SimpleNamespace
    """
    from dtctl.sim.step.trace import TracedFunction

    bound = numpy_backend(functions, dtype) if base is None else base
    programs = {} if programs is None else programs
    by_name = {f.__name__: f for f in STEP_FUNCTIONS}
    for name in names:
        store = programs.setdefault((name, np.dtype(dtype).name), {})
        setattr(bound, name, TracedFunction(getattr(bound, name), by_name[name], STEP_FUNCTIONS, dtype, store))
    return bound


def unreachable(function):
    """A function of ``function``'s parameters that raises ValueError: a step function a binding never calls.

    Bound in place of a step function behind a branch its loop never takes (a callee's
    runtime flag that the loop fixes when it is made, e.g. ``observer_predict``'s ``zoh``
    for the observer model the loop is built for), so that numba compiles the raise
    instead of the function and what it calls.

    Parameters
    ----------
    function : function
        A step function (its name and parameters are copied).

    Returns
    -------
    function
        Plain Python, to be compiled by the caller.
    """
    import inspect

    parameters = ", ".join(inspect.signature(function).parameters)
    message = f"{function.__name__} is not bound in this loop (dtctl.sim.step.unreachable)"
    source = f"def {function.__name__}({parameters}):\n    raise ValueError({message!r})\n"
    namespace = {}
    exec(compile(source, f"<dtctl-unreachable {function.__name__}>", "exec"), namespace)  # noqa: S102 - fixed text
    stub = namespace[function.__name__]
    stub.dtctl_source = source
    return stub


def numba_backend(dispatchers: dict, jit_options: dict, dtype=np.float64, absent=()):
    """The step functions compiled by numba over a case's scalar model functions.

    Parameters
    ----------
    dispatchers : dict
        Name (``map``, ``rhs``, ...) -> numba dispatcher of the generated scalar function.
    jit_options : dict
        Options of ``numba.njit``.
    dtype : numpy float type
    absent : iterable of str, optional
        Step functions this binding never calls: bound to :func:`unreachable` stubs (a
        call raises ValueError), so that they and their callees are not compiled.

    Returns
    -------
    types.SimpleNamespace
    """
    import numba

    models = {f"model_{name}": dispatcher for name, dispatcher in dispatchers.items() if f"model_{name}" in MODEL_NAMES}
    jit = numba.njit(**jit_options)
    stubs = {function.__name__: jit(unreachable(function)) for function in STEP_FUNCTIONS if function.__name__ in set(absent)}
    return bind(STEP_FUNCTIONS, {**numba_namespace(dtype, jit_options), **models, **stubs}, compile=jit)
