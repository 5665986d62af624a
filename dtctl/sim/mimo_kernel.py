"""The MIMO closed loop on the compiled (numba) backend (issue 17; docs/mimo.md).

The same components as :func:`dtctl.sim.mimo_batch.simulate_mimo` - the
decoupling law and PD per joint of :mod:`dtctl.sim.step.mimo_law`, the
multi-output RLS and projection, the plant steps and the divergence guard of
:mod:`dtctl.sim.step` (the list :func:`~dtctl.sim.mimo_batch.mimo_step_functions`)
- bound to numba scalars (:func:`dtctl.sim.step.lang.numba_namespace`) over the
case's model functions printed by :func:`dtctl.sim.codegen.scalar_function`
with the input vector ``u`` (m,) (``_dtu[j]`` where the SISO functions read a
scalar ``_dtu``).  The loop over runs and steps below only sequences them, updates
the metrics online (:mod:`dtctl.sim.step.mimo_metrics`) and records the signals
(every ``record_every``-th sample); it is called once per window of steps
(:func:`~dtctl.sim.mimo_batch.reference_windows`) with that window's reference
table, its state carried between calls.  The setup (checks, arrays) and the result
are :func:`~dtctl.sim.mimo_batch.prepare_mimo` and
:func:`~dtctl.sim.mimo_batch.mimo_result`, shared with the numpy driver.  So
both engines perform the same IEEE operations in the same order; they differ
only where numpy's ``sin``/``cos`` (SIMD) and libm's round differently (about
1 ulp per call).

The loop is disk-cached (:func:`dtctl.sim.jitcache.disk_cached`): a second
process loads the machine code instead of compiling.  The kernel of a case is
kept in ``MimoCompiled.built["kernel"]`` (as long as the compiled model lives).

numba is imported when a kernel is built, not with this module.

Engine choice (:func:`choose_mimo_engine`), the rule of :mod:`dtctl.sim.backend`:
``auto`` takes the kernel when it is already built for the case, or when the
numpy loop's estimated time (:func:`numpy_seconds_per_step`, a cost model in the
case's states, inputs, unknowns and model-function operations) exceeds
:data:`dtctl.sim.backend.AUTO_SECONDS`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dtctl.sim.mimo_batch import (MimoCompiled, MimoRun, MimoSetup, _Metrics, _window, mimo_result, mimo_step_functions, prepare_mimo,
                                  reference_windows)
from dtctl.sim.step.constants import DECOUPLING_RCOND, steady_state_start

__all__ = ["MIMO_NUMPY_COST", "MimoKernel", "MimoLoopSize", "choose_mimo_engine", "compile_mimo_kernel", "estimated_numpy_seconds", "generated_operations",
           "loop_size", "mimo_scalar_functions", "numpy_seconds_per_step", "simulate_mimo_compiled"]

_JIT_OPTIONS = {"error_model": "numpy", "nogil": True}  # numpy semantics: x/0 is inf or nan, no exception
_CONTROLLERS = {"adaptive": 0, "nominal": 1, "pd": 2}
_PLANTS = {"discrete": 0, "zoh": 1}
_ESTIMATORS = {"none": 0, "rls": 1, "projection": 2}

MIMO_NUMPY_COST = {
    "operation": 0.53e-6,
    "law": 98e-6,
    "law_per_input_cubed": 2.8e-6,
    "rls": 22e-6,
    "rls_per_flop": 4.2e-6,
    "pd_per_input": 25e-6,
}
"""The numpy MIMO loop's cost model at B = 1, in seconds (:func:`numpy_seconds_per_step`; docs/mimo.md).

Fitted (relative least squares, non-negative) to the CPU time per step of 24 runs of
benchmarks/bench_mimo_cost.py: generated chains (m = 2..6 inputs, n = 2..12 states, p = 1..4
unknowns) and the three arms (n = 4, 6, 8), nominal, adaptive and PD, Euler and ZOH plants; every
run within 0.80-1.11 of the model.  ``operation``: one numpy operation of a model function
(:func:`loop_size`); ``law``, ``law_per_input_cubed``: the decoupling law's bookkeeping and its
m x m normal equations; ``rls``, ``rls_per_flop``: the multi-output RLS step, per
p r^2 + r^3/3 + p^2 r; ``pd_per_input``: the PD law per joint."""


@dataclass(frozen=True)
class MimoLoopSize:
    """What the numpy MIMO loop's cost depends on (:func:`numpy_seconds_per_step`).

    Attributes
    ----------
    n, m, p, r : int
        States, inputs, unknowns, regressor rows.
    operations : dict
        Model function name (``map``, ``rhs``, ``xi``, ``law``, ``output``, ``observation``,
        ``regressor``) -> the numpy operations of one evaluation (0 for a missing one).
    """

    n: int
    m: int
    p: int
    r: int
    operations: dict


def generated_operations(function) -> int:
    """The operations one evaluation of a compiled model function performs: the arithmetic operators
    and calls of its generated (common-subexpression-eliminated) source.

    Parameters
    ----------
    function : callable
        From :func:`dtctl.numeric.compile.lambdify_rows` (its ``generated`` function; None when
        every row is constant).

    Returns
    -------
    int
    """
    import ast
    import inspect

    generated = getattr(function, "generated", None)
    if generated is None:
        return 0
    tree = ast.parse(inspect.getsource(generated))
    return sum(isinstance(node, (ast.BinOp, ast.UnaryOp, ast.Call)) for node in ast.walk(tree))


def loop_size(compiled: MimoCompiled) -> MimoLoopSize:
    """The sizes of a compiled MIMO case for the cost model, counted once (kept in ``compiled.built["size"]``).

    Parameters
    ----------
    compiled : MimoCompiled

    Returns
    -------
    MimoLoopSize
    """
    size = compiled.built.get("size")
    if size is None:
        names = ("map", "rhs", "xi", "law", "output", "observation", "regressor")
        operations = {name: generated_operations(compiled.functions[name]) if name in compiled.functions else 0 for name in names}
        size = compiled.built["size"] = MimoLoopSize(compiled.n, compiled.m, int(compiled.unknown_index.size), compiled.regressor_rows, operations)
    return size


def numpy_seconds_per_step(size: MimoLoopSize, controller: str, plant: str, substeps: int) -> float:
    """The numpy MIMO loop's time per step at B = 1 (:data:`MIMO_NUMPY_COST`).

    The model functions a step evaluates (the output, the plant: ``map`` or 4 ``substeps`` ``rhs``
    behind the ZOH; the decoupling law's ``xi`` and ``law``, the estimator's ``regressor`` and
    ``observation``; PD: the output twice), at ``operation`` each, plus the loop's own bookkeeping:
    ``law + law_per_input_cubed m^3`` for the decoupling law, ``pd_per_input m`` for PD, and for the
    adaptive controller ``rls + rls_per_flop (p r^2 + r^3/3 + p^2 r)``.

    Parameters
    ----------
    size : MimoLoopSize
    controller : {"nominal", "adaptive", "pd"}
    plant : {"discrete", "zoh"}
    substeps : int
        RK4 substeps per sample (``zoh``).

    Returns
    -------
    float
        Seconds.
    """
    ops, cost = size.operations, MIMO_NUMPY_COST
    plant_ops = ops["map"] if plant == "discrete" else 4 * int(substeps) * ops["rhs"]
    if controller == "pd":
        return cost["operation"] * (2 * ops["output"] + plant_ops) + cost["pd_per_input"] * size.m
    model_ops = ops["output"] + ops["xi"] + ops["law"] + plant_ops
    seconds = cost["law"] + cost["law_per_input_cubed"] * size.m ** 3
    if controller == "adaptive":
        p, r = size.p, size.r
        model_ops += ops["regressor"] + ops["observation"]
        seconds += cost["rls"] + cost["rls_per_flop"] * (p * r * r + r ** 3 / 3 + p * p * r)
    return seconds + cost["operation"] * model_ops


def mimo_scalar_functions(analysis, compiled: MimoCompiled) -> dict:
    """The case's model functions printed as scalar code, ``u`` a vector (m,).

    Parameters
    ----------
    analysis : MimoAnalysisResult
    compiled : MimoCompiled
        ``compile_mimo(analysis)``: the expressions and the value order.

    Returns
    -------
    dict
        ``map``, ``rhs``, ``xi``, ``law``, ``output``, ``observation``, ``regressor`` ->
        :class:`dtctl.sim.codegen.ScalarFunction`; one the case lacks (``rhs`` of a discrete
        case, the regressor without unknowns) writes zeros and is never called.

    Raises
    ------
    NotImplementedError
        When numba cannot compile the printed code (see :func:`dtctl.sim.codegen.scalar_function`).
    """
    from dtctl.sim.codegen import scalar_function

    model = analysis.model
    values = tuple(compiled.value_symbols)
    states, inputs = tuple(model.states), tuple(model.inputs)
    nxt = tuple(analysis.regressor.next_symbols) if analysis.regressor is not None else ()
    where = {s: f"_dtx[{i}]" for i, s in enumerate(states)}
    where.update({s: f"_dtu[{j}]" for j, s in enumerate(inputs)})
    where.update({s: f"_dtxn[{i}]" for i, s in enumerate(nxt)})
    where.update({s: f"_dtv[{i}]" for i, s in enumerate(values)})
    arguments = {
        "map": (*states, *inputs, *values), "rhs": (*states, *inputs, *values),
        "xi": (*states, *values), "law": (*states, *values), "output": (*states, *values),
        "observation": (*states, *inputs, *nxt, *values), "regressor": (*states, *inputs, *nxt, *values),
    }
    rows = {"rhs": compiled.n, "observation": max(compiled.regressor_rows, 1),
            "regressor": max(compiled.regressor_rows, 1) * max(compiled.unknown_index.size, 1)}
    out = {}
    for name, args in arguments.items():
        if name in compiled.functions:
            out[name] = scalar_function(name, args, list(compiled.functions[name].expressions), where)
        else:
            out[name] = scalar_function(name, (), [0.0] * rows[name], {})
    return out


@dataclass(frozen=True)
class MimoKernel:
    """The compiled MIMO loop of one case.

    Attributes
    ----------
    loop : numba dispatcher
        Disk-cached when the cache is usable (``loop.dtctl_cache_path``).
    sources : dict
        Name -> the printed Python source of each model function.
    codegen_seconds : float
        Printing the functions (sympy cse and printer).
    jit_seconds : float
        Compiling the loop, or loading it from the disk cache (a warm-up call).
    """

    loop: object = field(repr=False)
    sources: dict = field(repr=False)
    codegen_seconds: float
    jit_seconds: float


def _make_loop(dispatchers: dict, n: int, m: int, p: int, r: int, total_g: int):
    """The njit loop over runs and the steps k_start..k_stop-1 of one window, closing over the bound step functions and the case's sizes.

    ``table`` holds y_m,i(ym_start), y_m,i(ym_start + 1), ... per output; the runs' state and online
    metrics are carried in the ``*_state`` arrays from one call to the next
    (:func:`simulate_mimo_compiled` calls it once per window of :func:`dtctl.sim.mimo_batch.reference_windows`).
    """
    import numba

    from dtctl.sim.step.lang import bind, numba_namespace

    space = {**numba_namespace(np.float64, _JIT_OPTIONS), "DECOUPLING_RCOND": DECOUPLING_RCOND,
             **{f"model_{name}": dispatcher for name, dispatcher in dispatchers.items()}}
    step = bind(mimo_step_functions(), space, compile=numba.njit(**_JIT_OPTIONS))
    decoupling_input, joint_pd_input = step.decoupling_input, step.joint_pd_input
    rls_update, projection_update = step.rls_update, step.mimo_projection_update
    discrete_step, rk4_step, within_bound = step.discrete_step, step.rk4_step, step.within_bound
    tracking_errors, input_maxima = step.tracking_errors, step.input_maxima
    f_output, f_obs, f_reg = dispatchers["output"], dispatchers["observation"], dispatchers["regressor"]
    r_rows = max(r, 1)
    p_cols = max(p, 1)
    g_cols = max(total_g, 1)

    def loop(k_start, k_stop, ym_start, table, steps, controller, plant, estimator, substeps, h, period, bound, gain, offset, degrees, alpha,
             kp, kd, R, unknown, plant_values, controller_values, steady_from, record,
             x_state, theta_state, P_state, u_prev_state, err_state, alive, unstable_at, held_steps, max_error, steady_error, max_input,
             tr_y, tr_x, tr_u, tr_theta, tr_held):  # pragma: no cover - compiled
        B = x_state.shape[0]
        every = max(record, 1)
        for b in range(B):  # serial: one run per scenario (a global numba.prange would need the module in the loop's globals)
            x = x_state[b].copy()
            theta = theta_state[b].copy()
            P = P_state[b].copy()
            u_prev = u_prev_state[b].copy()
            err = err_state[b].copy()
            errors = max_error[b].copy()
            steady_errors = steady_error[b].copy()
            maxima = max_input[b].copy()
            run_alive = alive[b]
            run_held = held_steps[b]
            pv = plant_values[b]
            cv = controller_values[b].copy()
            kp_b = kp[b]
            kd_b = kd[b]
            xn = np.empty(n)
            xs = np.empty(n)
            k1 = np.empty(n)
            k2 = np.empty(n)
            k3 = np.empty(n)
            k4 = np.empty(n)
            xi = np.empty(g_cols)
            ad = np.empty(m + m * m)
            v = np.empty(m)
            N = np.empty((m, m))
            w = np.empty((m, 1))
            held = np.zeros(1, dtype=np.bool_)
            y = np.empty(m)
            u = np.zeros(m)
            ym_flat = np.empty(total_g + m)
            ym_now = np.empty(m)
            psi = np.empty(r_rows * p_cols)
            Y = np.empty(r_rows)
            P_psi = np.empty((p_cols, r_rows))
            S = np.empty((r_rows, r_rows))
            M = np.empty((r_rows, 1 + p_cols))
            scaled = np.empty(r_rows)
            for k in range(k_start, k_stop):
                c = k - ym_start  # the window's column of y_m(k)
                for j in range(p):
                    cv[unknown[j]] = theta[j]
                f_output(x, u, x, pv, y)  # a stopped run: its last state, as the numpy driver keeps it
                for i in range(m):
                    ym_now[i] = table[i, c]
                tracking_errors(y, ym_now, m, k >= steady_from, errors, steady_errors)
                recording = k % every == 0
                at = k // every
                if recording:
                    for i in range(m):
                        tr_y[b, at, i] = y[i]
                    for i in range(n):
                        tr_x[b, at, i] = x[i]
                    for j in range(p):
                        tr_theta[b, at, j] = theta[j]
                if k == steps or not run_alive:
                    continue
                at_ym = 0
                for i in range(m):
                    g = degrees[i]
                    for s in range(g + 1):
                        ym_flat[at_ym + s] = table[i, c + s]
                    at_ym = at_ym + g + 1
                if controller == 2:
                    joint_pd_input(x, ym_now, cv, err, k == 0, kp_b, kd_b, period, m, y, err, u)
                    held[0] = False
                else:
                    decoupling_input(x, ym_flat, cv, alpha, u_prev, degrees, m, xi, ad, v, N, w, u, held)
                if plant == 0:
                    discrete_step(x, u, pv, xn)
                else:
                    rk4_step(x, u, pv, h, substeps, n, xn, xs, k1, k2, k3, k4)
                ok = True
                for j in range(m):
                    if not within_bound(xn, n, u[j], bound):
                        ok = False
                if not ok:  # the run stops: x, theta and y stay as they are, the inputs NaN (as the numpy driver)
                    run_alive = False
                    unstable_at[b] = k
                    continue
                if estimator == 1:
                    f_reg(x, u, xn, cv, psi)
                    f_obs(x, u, xn, cv, Y)
                    rls_update(theta, P, psi, Y, R, p, r, P_psi, S, M, True)
                elif estimator == 2:
                    f_reg(x, u, xn, cv, psi)
                    f_obs(x, u, xn, cv, Y)
                    projection_update(theta, psi, Y, gain, offset, p, r, scaled, True)
                input_maxima(u, m, True, maxima)
                if held[0]:
                    run_held += 1
                if recording:
                    for j in range(m):
                        tr_u[b, at, j] = u[j]
                    tr_held[b, at] = held[0]
                for j in range(m):
                    u_prev[j] = u[j]
                for i in range(n):
                    x[i] = xn[i]
            # element by element (a slice assignment compiles numba's shape-mismatch message for every rank)
            for i in range(n):
                x_state[b, i] = x[i]
            for i in range(theta.shape[0]):
                theta_state[b, i] = theta[i]
            for i in range(P.shape[0]):
                for j in range(P.shape[1]):
                    P_state[b, i, j] = P[i, j]
            for i in range(m):
                u_prev_state[b, i] = u_prev[i]
                err_state[b, i] = err[i]
                max_error[b, i] = errors[i]
                steady_error[b, i] = steady_errors[i]
                max_input[b, i] = maxima[i]
            alive[b] = run_alive
            held_steps[b] = run_held

    from dtctl.sim.jitcache import disk_cached

    return disk_cached(numba.njit(**_JIT_OPTIONS)(loop))


def _own(a, dtype=np.float64) -> np.ndarray:
    """A fresh writable C-contiguous copy: numba compiles one version per array type (a read-only view is another type)."""
    return np.array(a, dtype=dtype, order="C", copy=True)


def _arguments(setup: MimoSetup) -> tuple:
    """The loop's constant arguments, its carried state and its record arrays (batch-first, the types the warm-up compiled)."""
    B, K, n, m, p = setup.B, setup.steps, setup.n, setup.m, setup.p
    r, pc = max(setup.r, 1), max(p, 1)

    def rows(a):
        return _own(np.moveaxis(a, -1, 0))

    R = np.eye(r) if setup.r == 0 else _own(setup.R)
    P0 = np.broadcast_to(np.eye(pc), (B, pc, pc)).copy() if p == 0 else rows(setup.P0)
    estimator = _ESTIMATORS[setup.estimator] if setup.controller == "adaptive" else 0
    fixed = (int(K), _CONTROLLERS[setup.controller], _PLANTS[setup.plant], estimator, int(setup.substeps), float(setup.h),
             float(setup.period), float(setup.bound), float(setup.gain), float(setup.offset),
             _own(setup.degrees, np.int64), _own(setup.alpha), rows(setup.kp), rows(setup.kd), R,
             _own(setup.unknown, np.int64), rows(setup.plant_values), rows(setup.controller_values), int(steady_state_start(K)),
             int(setup.record_every))
    nan = np.full((B, m), np.nan)
    state = (rows(setup.x0), rows(setup.theta0).reshape(B, p), P0, np.zeros((B, m)), np.zeros((B, m)), np.ones(B, dtype=np.bool_),
             np.full(B, -1, dtype=np.int64), np.zeros(B, dtype=np.int64), nan, nan.copy(), nan.copy())
    samples, inputs = setup.recorded_rows()
    record = (np.full((B, samples, m), np.nan), np.full((B, samples, n), np.nan), np.full((B, inputs, m), np.nan),
              np.full((B, samples, p), np.nan), np.zeros((B, inputs), dtype=np.bool_))
    return fixed, state, record


def compile_mimo_kernel(analysis, compiled: MimoCompiled) -> MimoKernel:
    """The compiled loop of a MIMO case, built once per :class:`MimoCompiled` (kept in ``compiled.built["kernel"]``).

    Parameters
    ----------
    analysis : MimoAnalysisResult
    compiled : MimoCompiled

    Returns
    -------
    MimoKernel

    Raises
    ------
    NotImplementedError
        When numba cannot compile the printed model functions.
    """
    import numba

    kernel = compiled.built.get("kernel")
    if kernel is not None:
        return kernel
    start = time.perf_counter()
    functions = mimo_scalar_functions(analysis, compiled)
    codegen = time.perf_counter() - start
    dispatchers = {name: numba.njit(**_JIT_OPTIONS)(f.function) for name, f in functions.items()}
    start = time.perf_counter()
    loop = _make_loop(dispatchers, compiled.n, compiled.m, compiled.unknown_index.size, compiled.regressor_rows, int(compiled.degrees.sum()))
    from dtctl.sim.jitcache import first_call_lock, in_memory

    try:
        with first_call_lock(loop):  # another process compiling the same loop: wait, then load its code
            _warm_up(compiled, loop)
    except Exception as error:  # noqa: BLE001 - the disk cache failed to load: compile in memory
        loop = in_memory(loop, error)
        _warm_up(compiled, loop)
    kernel = MimoKernel(loop=loop, sources={name: f.source for name, f in functions.items()}, codegen_seconds=codegen,
                        jit_seconds=time.perf_counter() - start)
    compiled.built["kernel"] = kernel
    return kernel


def _warm_up(compiled: MimoCompiled, loop) -> None:
    """Compile (or load) ``loop`` by a call of no step, with the argument types :func:`simulate_mimo_compiled` passes."""
    alpha = [np.zeros(int(g)) for g in compiled.degrees]
    refs = [lambda k: np.zeros(np.shape(k))] * compiled.m
    setup = prepare_mimo(compiled, alpha, refs, 0)
    fixed, state, record = _arguments(setup)
    loop(0, 0, 0, setup.reference_window(0, 1), *fixed, *state, *record)


def simulate_mimo_compiled(compiled: MimoCompiled, kernel: MimoKernel, alpha, references, steps: int, progress=None, window: int | None = None,
                           **options) -> MimoRun:
    """:func:`dtctl.sim.mimo_batch.simulate_mimo` on the compiled kernel (same arguments, same result but for libm's last bits).

    Parameters
    ----------
    compiled : MimoCompiled
    kernel : MimoKernel
        ``compile_mimo_kernel(analysis, compiled)``.
    alpha, references, steps
        As :func:`~dtctl.sim.mimo_batch.simulate_mimo`.
    progress : callable, optional
        ``progress(k)`` after each window of steps (k the steps done).
    window : int, optional
        Steps per call of the loop over one reference window (default
        :data:`dtctl.sim.step.constants.REFERENCE_WINDOW`): the table holds ``window + max g``
        samples per output, not the horizon's.  The loop's state and online metrics are
        carried between windows, so the result does not depend on it (tests/test_mimo_windows.py).
    **options
        The keyword arguments of :func:`~dtctl.sim.mimo_batch.simulate_mimo` (controller, plant, truth, ...,
        ``record_every``).

    Returns
    -------
    MimoRun
    """
    setup = prepare_mimo(compiled, alpha, references, steps, **options)
    window = _window(window)
    fixed, state, record = _arguments(setup)
    ym, record_reference = setup.reference_recorder()
    for start, stop, length in reference_windows(setup.steps, window, int(setup.degrees.max(initial=0))):
        table = setup.reference_window(start, length)
        record_reference(table, start, stop)
        kernel.loop(start, stop, start, table, *fixed, *state, *record)
        if progress is not None:
            progress(min(stop, setup.steps))
    x, theta, _P, _u, _err, alive, unstable_at, held_steps, max_error, steady_error, max_input = state

    def last(a):
        return np.ascontiguousarray(np.moveaxis(a, 0, -1))

    metrics = _Metrics(last(max_error), last(steady_error), last(max_input), held_steps)
    return mimo_result(setup, *(last(a) for a in record), ym, alive, unstable_at, metrics, last(theta))


def estimated_numpy_seconds(plant: str, steps: int, substeps: int, batch: int = 1, *, size: MimoLoopSize, controller: str = "adaptive") -> float:
    """The numpy MIMO loop's estimated time: :func:`numpy_seconds_per_step` times the horizon, growing slowly with B.

    Parameters
    ----------
    plant : {"discrete", "zoh"}
    steps : int
        Horizon in samples.
    substeps : int
        RK4 substeps per sample (``zoh``).
    batch : int
        Runs simulated together (the numpy operations are over the batch: 1 + B/100).
    size : MimoLoopSize
        :func:`loop_size` of the case.
    controller : {"nominal", "adaptive", "pd"}

    Returns
    -------
    float
        Seconds.
    """
    return steps * numpy_seconds_per_step(size, controller, plant, substeps) * (1.0 + batch / 100.0)


def choose_mimo_engine(compiled: MimoCompiled, plant: str, steps: int, substeps: int, engine: str = "auto", batch: int = 1,
                       controller: str = "adaptive") -> str:
    """``"numpy"`` or ``"numba"`` for a MIMO run (the rule of :func:`dtctl.sim.backend.choose_engine`).

    Parameters
    ----------
    compiled : MimoCompiled
    plant : str
    steps, substeps, batch : int
    engine : {"auto", "numpy", "numba"}
    controller : {"nominal", "adaptive", "pd"}
        The run's controller (:func:`estimated_numpy_seconds`).

    Returns
    -------
    str

    Raises
    ------
    ValueError
        For another engine (``c``: the MIMO controller has no C backend yet).
    """
    from dtctl.sim.backend import AUTO_SECONDS

    if engine not in ("auto", "numpy", "numba"):
        raise ValueError(f"{engine}: the loop of several inputs runs on the numpy or numba engine (no C backend yet; docs/mimo.md)")
    if engine != "auto":
        return engine
    if "kernel" in compiled.built:
        return "numba"
    seconds = estimated_numpy_seconds(plant, steps, substeps, batch, size=loop_size(compiled), controller=controller)
    return "numba" if seconds > AUTO_SECONDS else "numpy"
