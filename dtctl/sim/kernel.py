"""The compiled closed-loop backend: a numba loop over runs and steps, generated once per case.

:func:`run_batch_compiled` computes what :func:`dtctl.sim.engine.run_batch`
computes - the same controllers, estimators, plants, guards, metrics and
recorded trajectories - with the case's functions printed as scalar code
(:mod:`dtctl.sim.codegen`, the expressions and the common-subexpression
elimination of :mod:`dtctl.numeric.compile`) and compiled with ``numba.njit``
together with the step functions of :mod:`dtctl.sim.step` (the one definition
of law, guards, RLS, projection, RK4 and metrics, shared with the numpy
engine) and one generic loop over runs and steps that only sequences them::

    kernel = compile_kernel(analysis, compiled)      # once per case (kept in compiled.built)
    result = run_batch_compiled(spec, kernel, reference_function(case, spec))

Semantics, step k of run b, as in ``run_batch``:

* y = h(x) with the plant's values; the errors against y_m(k) enter the metrics
  (max, and the max over k >= K - max(1, K // STEADY_STATE_FRACTION)) while the run is alive;
* the input: ``pd``: u = kp e + kd (e - e_prev)/T with e = y_m - h(x) at the
  controller's values (kp, kd one number or one per run); the other
  controllers: v_hat = y_m(k+g) + sum alpha_i (y_m(k+g-i) - xi_(g-i)) and
  u = (v_hat - A)/B with the controller's values (estimates in the unknown
  columns, the case's values for ``nominal``), held at the previous input when
  ``not |B| > SINGULAR_GAIN (1 + |A| + |v_hat|)`` or A is not finite; a
  non-affine law takes NEWTON_ITERATIONS Newton steps from the previous input
  and holds it unless ``|S - v_hat| <= NEWTON_TOLERANCE (1 + |v_hat|)`` and u is finite;
* the plant: the discrete map, or RK4 with ``substeps`` steps per period as
  :class:`~dtctl.sim.plants.ZohPlant` (same evaluation order);
* divergence: a non-finite state or input, or one beyond ``divergence_bound``,
  stops the run at k (``unstable_at``), its other runs continue;
* the estimator: RLS (eqs 2.8-2.9, weight R, P symmetrized) or the projection
  of eq 5.14 on the regressor of the transition k -> k+1 at the controller's
  nominal values, skipped on non-finite data.

Both engines perform the same operations in the same order (the same step
functions); they differ only where numpy and libm round an elementary
function differently (``tanh``: about 1 ulp per evaluation, issue 13 item 8).

An observer (``RunSpec.observer``, issue 15) runs as in the numpy engine's
:class:`~dtctl.sim.observer.ObserverSlot`: the measurement update before the
estimator and the law (which read the estimate), the prediction after the plant's
step (``rk4_tangent_step`` / ``map_tangent_step`` over the observer model's printed
``model_tangent``: one more loop per observer model); the estimator runs at the
start of sample k on the transition k-1 -> k as measured, with the filtered
regressor and forgetting / resetting when asked.

A plant from another case file (``plant_case``) runs on the kernel with one
more loop per plant (its functions printed the same way; the controller sees
the plant's states through ``view_index``), with or without an observer (one
loop per plant and observer model): as in the numpy engine's ``ModelPlant``, the
observer measures the view of the controller's states (or y = C x of them) and
predicts with the controller case's own model, while the plant steps its own
(tests/test_observer_plant_case_kernel.py: bit for bit).

Not supported (``NotImplementedError``, the caller falls back to ``run_batch``):
the ``zoh-reference`` plant (scipy's ``solve_ivp``), the ``testbed`` plant
(sensors, float32 arithmetic, delay), and models whose printed code needs a
function numba cannot compile on scalars.

Compiled once per machine: the loop and the functions it calls are written as
modules under the user cache directory and compiled with numba's ``cache=True``
(:mod:`dtctl.sim.jitcache`), so a later process loads the machine code
(``dtctl cache info|clear``; ``DTCTL_NO_DISK_CACHE=1`` compiles in memory).

Threads: ``parallel=True`` spreads the runs over numba's threads
(``NUMBA_NUM_THREADS``); each run is computed by one thread with the same
operations, so results do not depend on the number of threads.  Numba's
default ``workqueue`` threading layer must not be entered from two Python
threads at once; the serial loop has no such restriction.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from dtctl.sim.codegen import _filler, generate_functions, generate_plant_functions
from dtctl.sim.engine import BatchResult, RunSpec, Trajectories, recording_interval
from dtctl.sim.estimators import check_projection, rls_init, rls_weight
from dtctl.sim import registry
from dtctl.sim.jitcache import disk_cached, first_call_lock, in_memory
from dtctl.sim.observer import KERNEL_KINDS, kernel_observer
from dtctl.sim.step import numba_backend
from dtctl.sim.step.constants import DIVERGENCE_BOUND, PROGRESS_EVERY, REFERENCE_WINDOW, STEADY_STATE_FRACTION

__all__ = ["CONTROLLERS", "Kernel", "compile_kernel", "run_batch_compiled"]

CONTROLLERS = {name: part.code for name, part in registry.CONTROLLERS.items()}
"""Controller names -> the integer code the compiled loop reads (from :mod:`dtctl.sim.registry`)."""

_PLANTS = {name: part.code for name, part in registry.PLANTS.items() if "numba" in part.engines}
_NO_ESTIMATOR, _RLS, _PROJECTION = 0, registry.ESTIMATORS["rls"].code, registry.ESTIMATORS["projection"].code
_JIT_OPTIONS = {"error_model": "numpy", "nogil": True}  # numpy semantics: x/0 is inf or nan, no exception
_CALLEE_OPTIONS = {**_JIT_OPTIONS, "no_cpython_wrapper": True}  # what the loop calls: never called from Python, no wrapper to compile


# ---------------------------------------------------------------------------
# the generic loop
# ---------------------------------------------------------------------------


def _make_loop(fns, n: int, g: int, p: int, r: int, q: int, affine: bool, parallel: bool, plant_fns=None, n_plant: int | None = None,
               observed: bool = True, step=None):
    """The njit loop over runs and steps, closing over the case's compiled functions.

    Parameters
    ----------
    fns : dict
        Name -> numba dispatcher of the generated scalar functions.
    n, g, p, r, q : int
        States, relative degree, unknowns, regressor rows, named outputs.
    affine : bool
        Whether the law is u = (v - A)/B (else Newton on y(k+g)).
    parallel : bool
        Compile with ``parallel=True`` (runs spread over threads with ``prange``).
    plant_fns : dict, optional
        The plant's functions (``map``, ``rhs``, ``output``, ``outputs``) when it is
        another case's model (``plant_case``); default: the case's own.
    n_plant : int, optional
        The plant's states (default n); the loop reads the controller's states
        through the ``view`` argument (plant column of each controller state).
    observed : bool, optional
        Whether the loop runs an observer (``obs_kind`` != 0).  False: the observer's
        calls sit under a constant false branch that numba prunes before typing, so
        ``observer_sample``, ``observer_predict``, ``covariance_predict`` and what they
        call are not compiled (about a third of a loop's compile time,
        docs/speed.md "What a loop's compilation costs"); such a loop must only be
        called with ``obs_kind == 0``.
    step : types.SimpleNamespace, optional
        ``numba_backend(fns, ...)`` made earlier for another loop of the same functions
        (a ``plant_case`` loop, the parallel loop): its step functions are compiled once
        for all those loops (default: a new binding).

    Returns
    -------
    numba dispatcher
    """
    step = numba_backend(fns, _CALLEE_OPTIONS) if step is None else step
    plant_step = step if plant_fns is None else numba_backend({**fns, **plant_fns}, _CALLEE_OPTIONS)
    plant_fns = fns if plant_fns is None else plant_fns
    m = n if n_plant is None else n_plant
    linearizing_input, pd_input = step.linearizing_input, step.pd_input
    estimator_step = step.estimator_step
    discrete_step, rk4_step = plant_step.discrete_step, plant_step.rk4_step
    observer_sample, observer_predict = step.observer_sample, step.observer_predict
    covariance_predict = step.covariance_predict
    running_max, within_bound = step.running_max, step.within_bound
    output_metrics, record_sample = plant_step.output_metrics, step.record_sample
    r_rows = max(r, 1)
    p_cols = max(p, 1)
    q_cols = max(q, 1)
    fraction = STEADY_STATE_FRACTION

    def loop(k_start, k_stop, steps, controller, plant, estimator, substeps, bound, gain, offset, kp, kd,
             plant_values, controller_values, unknown, ym, ym_row, ym_start, period, alpha, R, record, view,
             obs_kind, obs_outputs, obs_zoh, obs_substeps, source_measured, record_xhat, lowpass, pole, rls_opts, forgetting, reset_trace,
             measured, H, Q, Ro, obs_gain, P_reset_state,
             x_state, theta_state, P_state, u_prev_state, error_prev_state, alive, unstable_at, held_steps,
             max_error, steady_error, max_input, out_max, out_steady, seen_prev_state, z_state, Pz_state, lp_state,
             tr_x, tr_y, tr_u, tr_theta, tr_out, tr_xhat):  # pragma: no cover - compiled
        B = x_state.shape[0]
        steady_from = steps - max(1, steps // fraction)
        na, ro = z_state.shape[1], measured.shape[0]
        joint = obs_kind == 2
        kalman = obs_kind == 1 or obs_kind == 2
        for b in numba.prange(B):
            if not alive[b]:
                continue
            xp = x_state[b].copy()  # the plant's state (m,); x its view in the controller's states
            x = np.empty(n)
            for i in range(n):
                x[i] = xp[view[i]]
            xn = np.empty(n)
            xpn = np.empty(m)
            xs = np.empty(m)
            k1 = np.empty(m)
            k2 = np.empty(m)
            k3 = np.empty(m)
            k4 = np.empty(m)
            ytmp = np.empty(1)
            etmp = np.empty(1)
            held_flag = np.zeros(1, dtype=np.bool_)
            named = np.empty(q_cols)
            xi = np.empty(g)
            ab = np.empty(2)
            obs = np.empty(r_rows)
            psi_flat = np.empty(r_rows * p_cols)
            P_psi = np.empty((p_cols, r_rows))
            S = np.empty((r_rows, r_rows))
            M = np.empty((r_rows, 1 + p_cols))
            theta = theta_state[b].copy()
            P = P_state[b].copy()
            pv = plant_values[b]
            nominal = controller_values[b]
            cv = controller_values[b].copy()
            h = period[b] / substeps
            u_prev = u_prev_state[b]
            error_prev = error_prev_state[b]
            run_alive = True
            errors = np.empty(2)
            errors[0] = max_error[b]
            errors[1] = steady_error[b]
            run_max_input = max_input[b]
            run_held = held_steps[b]
            row = ym_row[b]
            # what the estimator and the law read (dtctl.sim.observer.ObserverSlot's arrays, one run)
            seen = np.empty(n)
            seen_prev = seen_prev_state[b].copy()
            xl = np.empty(n)
            if observed:  # the observer's state and workspaces: not typed nor compiled in a loop without one
                z_pred = z_state[b].copy()
                P_pred = Pz_state[b].copy()
                z_post = z_pred.copy()
                P_post = np.zeros((na, na))
                y_o = np.empty(ro)
                innovation = np.empty(ro)
                HP, So, Kt = np.empty((ro, na)), np.empty((ro, ro)), np.empty((ro, na))
                IKH, Aw, KR = np.empty((na, na)), np.empty((na, na)), np.empty((na, ro))
                JP = np.empty((na, na))
                J = np.eye(na)
                xo, xo_next, xo_s, xo_k, xo_a = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
                w1, w2, w3, w4 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
                phi, ps, Dw, ADw = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
                gam, gs, Ew, AEw = np.empty((n, p)), np.empty((n, p)), np.empty((n, p)), np.empty((n, p))
                rows = np.empty(n + n * n + n * p)
            lp_first = lp_state[b, 0].copy()
            lp_second = lp_state[b, 1].copy()
            P_reset = P_reset_state[b]
            for k in range(k_start, k_stop):
                # --- the measurement, the observer's update (dtctl.sim.step.observers) -------
                for i in range(n):
                    seen[i] = x[i]
                    xl[i] = x[i]
                if observed:  # a closure constant: numba prunes the branch (and the observer's code) when False
                    observer_sample(obs_kind, obs_outputs, x, z_pred, P_pred, H, Ro, obs_gain, measured, y_o, innovation, z_post, P_post,
                                    HP, So, Kt, IKH, Aw, KR, n, na, ro, xl, seen, theta, source_measured, joint, p)

                # --- the estimator on the last transition, as measured (dtctl.sim.step.estimators)
                if estimator != 0 and k > 0:
                    estimator_step(estimator, lowpass, rls_opts, seen_prev, u_prev, seen, nominal, obs, psi_flat, theta, P, R, P_psi, S, M,
                                   P_reset, forgetting, reset_trace, lp_first, lp_second, pole, gain, offset, p_cols, r_rows)

                # --- metrics and recording (dtctl.sim.step.metrics) --------------------------
                y_m = ym[row, k - ym_start]  # the table holds y_m(ym_start), y_m(ym_start + 1), ...
                output_metrics(xp, pv, y_m, k >= steady_from, q, ytmp, named, errors, out_max[b], out_steady[b])
                recording = record > 0 and k % max(record, 1) == 0
                at = k // max(record, 1)
                if recording:
                    record_sample(b, x, n, ytmp[0], theta, p, named, q, xl, record_xhat, tr_x[at, b], tr_y[at], tr_theta[at, b], tr_out[at, b], tr_xhat[at, b])
                if k == steps:
                    if recording:
                        tr_u[at, b] = u_prev
                    break

                # --- the input (dtctl.sim.step.law) ------------------------------------------
                if controller == 2:
                    u = pd_input(xl, y_m, nominal, error_prev, k == 0, kp[b], kd[b], period[b], ytmp, etmp)
                    error_prev = etmp[0]
                else:
                    if controller != 1:  # the estimates in the unknown columns
                        for j in range(p):
                            cv[unknown[j]] = theta[j]
                    u = linearizing_input(xl, ym[row, k - ym_start:k - ym_start + g + 1], cv, alpha, u_prev, g, affine, xi, ab, held_flag)
                    if held_flag[0]:
                        run_held += 1

                # --- the plant (dtctl.sim.step.plants) ---------------------------------------
                if plant == 0:
                    discrete_step(xp, u, pv, xpn)
                else:
                    rk4_step(xp, u, pv, h, substeps, m, xpn, xs, k1, k2, k3, k4)
                within = within_bound(xpn, m, u, bound)
                for i in range(n):
                    xn[i] = xpn[view[i]]
                if recording:
                    tr_u[at, b] = u
                if not within:
                    if np.isfinite(u):  # a diverged run's max |u| includes the step that crossed the guard
                        run_max_input = running_max(run_max_input, abs(u))
                    unstable_at[b] = k
                    run_alive = False
                    break
                run_max_input = running_max(run_max_input, abs(u))

                # --- the observer's prediction under the input, with the law's values ---------
                if observed:
                    if obs_kind != 0:
                        if controller != 1:
                            for j in range(p):
                                cv[unknown[j]] = theta[j]
                        observer_predict(obs_kind, obs_zoh, z_post, u, cv, period[b] / obs_substeps, obs_substeps, n, p, na, xo, xo_next,
                                         phi, gam, xo_s, xo_k, xo_a, ps, Dw, ADw, gs, Ew, AEw, rows, w1, w2, w3, w4, z_pred, J)
                        if kalman:
                            covariance_predict(J, P_post, Q, P_pred, JP, na)
                for i in range(n):
                    seen_prev[i] = seen[i]
                for i in range(m):
                    xp[i] = xpn[i]
                for i in range(n):
                    x[i] = xn[i]
                u_prev = u

            # element by element: an array slice assignment (x_state[b] = xp) would compile numba's
            # shape-mismatch message (string formatting) for every rank, seconds of JIT for nothing
            for i in range(xp.shape[0]):
                x_state[b, i] = xp[i]
            for i in range(theta.shape[0]):
                theta_state[b, i] = theta[i]
            for i in range(P.shape[0]):
                for j in range(P.shape[1]):
                    P_state[b, i, j] = P[i, j]
            u_prev_state[b] = u_prev
            error_prev_state[b] = error_prev
            alive[b] = run_alive
            max_error[b] = errors[0]
            steady_error[b] = errors[1]
            max_input[b] = run_max_input
            held_steps[b] = run_held
            for i in range(seen_prev.shape[0]):
                seen_prev_state[b, i] = seen_prev[i]
            if observed:  # without an observer z_state and Pz_state are never changed
                for i in range(z_pred.shape[0]):
                    z_state[b, i] = z_pred[i]
                for i in range(P_pred.shape[0]):
                    for j in range(P_pred.shape[1]):
                        Pz_state[b, i, j] = P_pred[i, j]
            for i in range(lp_first.shape[0]):
                lp_state[b, 0, i] = lp_first[i]
                lp_state[b, 1, i] = lp_second[i]

    return disk_cached(numba.njit(parallel=parallel, **_JIT_OPTIONS)(loop))


# ---------------------------------------------------------------------------
# the kernel of a case
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Kernel:
    """The compiled closed loop of one case.

    Attributes
    ----------
    n, g, p, r, q : int
        States, relative degree, unknown parameters, regressor rows, named outputs.
    unknown_index : ndarray of int, shape (p,)
        Columns of the values holding theta.
    affine : bool
    has_rhs : bool
        Whether the ZOH plant is available (a continuous case).
    sources : dict
        Name -> the generated Python source of each scalar function.
    codegen_seconds : float
        Time to print the functions (sympy cse and printing).
    jit_seconds : dict
        ``"serial"`` (and ``"parallel"`` once used) -> seconds of numba
        compilation, or of loading the machine code from the disk cache
        (:mod:`dtctl.sim.jitcache`), measured by a warm-up run.
    """

    n: int
    g: int
    p: int
    r: int
    q: int
    unknown_index: np.ndarray
    affine: bool
    has_rhs: bool
    sources: dict = field(repr=False)
    codegen_seconds: float = 0.0
    jit_seconds: dict = field(default_factory=dict)
    _loops: dict = field(default_factory=dict, repr=False, compare=False)
    _dispatchers: dict = field(default_factory=dict, repr=False, compare=False)
    _bindings: dict = field(default_factory=dict, repr=False, compare=False)

    @staticmethod
    def _key(parallel: bool, plant_model, observer_model):
        key = "parallel" if parallel else "serial"
        if plant_model is not None:
            key = (key, plant_model.file, tuple(plant_model.view_index), plant_model.state_names)
        if observer_model is not None:
            key = (key, "observer", *observer_model.key)
        return key

    def has_loop(self, parallel: bool = False, plant_model=None, observer_model=None) -> bool:
        """Whether :meth:`loop` with these arguments is already compiled (or loaded) in this process: no JIT is started."""
        return self._key(parallel, plant_model, observer_model) in self._loops

    def loop(self, parallel: bool = False, plant_model=None, observer_model=None):
        """The compiled loop (serial, or with ``prange`` over the runs), compiled on first use.

        Parameters
        ----------
        parallel : bool
        plant_model : dtctl.sim.plant_model.PlantModel, optional
            A plant from another case file: one more loop, over its printed functions.
        observer_model : dtctl.observe.model.ObserverModel, optional
            An observer's prediction model: one more loop, with its ``model_tangent`` printed.
            Without one the loop carries no observer code (``_make_loop``'s ``observed``)
            and runs only specs without an observer (or with the ``filter`` kind, 0).

        Returns
        -------
        numba dispatcher
        """
        key = self._key(parallel, plant_model, observer_model)
        if key not in self._loops:
            start = time.perf_counter()
            plant_fns, m = None, self.n
            if plant_model is not None:
                plant_fns = {name: numba.njit(**_CALLEE_OPTIONS)(f.function) for name, f in generate_plant_functions(plant_model).items()}
                m = plant_model.n
            n, p = self.n, self.p
            # one binding of the controller's step functions per observer model (None: the filler tangent),
            # shared by the serial, parallel and plant_case loops: numba compiles its functions once
            binding = None if observer_model is None else observer_model.key
            if binding not in self._bindings:
                tangent = observer_model.scalar_tangent() if observer_model is not None else _filler("tangent", n + n * n + n * p)
                fns = {**self._dispatchers, "tangent": numba.njit(**_CALLEE_OPTIONS)(tangent.function)}
                absent = () if observer_model is None else unused_prediction(observer_model.kind)
                self._bindings[binding] = (fns, numba_backend(fns, _CALLEE_OPTIONS, absent=absent))
            fns, step = self._bindings[binding]
            compiled_loop = _make_loop(fns, self.n, self.g, self.p, self.r, self.q, self.affine, parallel, plant_fns, m,
                                       observed=observer_model is not None, step=step)
            plant_values = len(plant_model.nominal_values) if plant_model is not None else None
            try:
                with first_call_lock(compiled_loop):  # another process compiling the same loop: wait, then load its code
                    _warm_up(self, compiled_loop, m, plant_values)
            except Exception as error:  # noqa: BLE001 - the disk cache failed to load: compile in memory
                compiled_loop = in_memory(compiled_loop, error)
                _warm_up(self, compiled_loop, m, plant_values)
            self.jit_seconds[key if isinstance(key, str) else " ".join(str(part) for part in key)] = time.perf_counter() - start
            self._loops[key] = compiled_loop
        return self._loops[key]


def cached_kernel(compiled) -> Kernel | None:
    """The kernel already compiled for ``compiled`` (a CompiledModel), or None: no JIT is started.

    The kernel lives in ``compiled.built`` (owned by the model's owner, e.g. a
    :class:`dtctl.sim.prepared.PreparedCase`): no module-level cache.
    """
    return compiled.built.get("kernel")


def compile_kernel(analysis, compiled, *, parallel: bool = False, serial: bool = True) -> Kernel:
    """The compiled closed loop of an analyzed case, generated once per CompiledModel (kept in ``compiled.built``).

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
        ``compile_model(analysis)``: the value order and sizes.
    parallel : bool, optional
        Also compile the multi-threaded loop now (otherwise on first use).
    serial : bool, optional
        Compile the case's own serial loop now (the default: a sweep's cost model reads its
        ``jit_seconds``).  False: every loop on first use (:meth:`Kernel.loop`, as
        :func:`run_batch_compiled` asks for it), so that a run of a ``plant_case`` plant or
        with an observer compiles only its own loop (``dtctl.sim.backend.run``).

    Returns
    -------
    Kernel
        With ``codegen_seconds`` (sympy cse and printing) and, once the serial loop is
        compiled, ``jit_seconds["serial"]`` (numba compilation of the scalar functions
        and the loop, forced by a warm-up call on a dummy run) measured.

    Raises
    ------
    NotImplementedError
        When the model's code cannot be compiled by numba (see
        :func:`dtctl.sim.codegen.scalar_function`).
    """
    kernel = compiled.built.get("kernel")
    if kernel is None:
        start = time.perf_counter()
        functions = generate_functions(analysis, compiled)
        codegen = time.perf_counter() - start
        kernel = Kernel(
            n=compiled.n,
            g=compiled.g,
            p=len(compiled.unknown_index),
            r=compiled.regressor_rows,
            q=len(compiled.output_names),
            unknown_index=np.array(compiled.unknown_index, dtype=np.int64),
            affine=bool(compiled.affine),
            has_rhs=analysis.model.continuous_rhs is not None,
            sources={name: f.source for name, f in functions.items()},
            codegen_seconds=codegen,
        )
        # the scalar functions are compiled with the loop that calls them (numba compiles lazily)
        kernel._dispatchers.update({name: numba.njit(**_CALLEE_OPTIONS)(f.function) for name, f in law_functions(functions, kernel.affine).items()})
        compiled.built["kernel"] = kernel
    if serial:
        kernel.loop(parallel=False)
    if parallel:
        kernel.loop(parallel=True)
    return kernel


def law_functions(functions: dict, affine: bool) -> dict:
    """The scalar functions a loop binds: ``y_ahead`` is a NaN filler when the law is affine.

    ``linearizing_input`` (:mod:`dtctl.sim.step.law`) calls ``model_law`` when ``affine`` and
    ``model_y_ahead`` (Newton) otherwise; ``affine`` is the loop's closure constant (the case's),
    but numba compiles both branches of the callee, so the branch a loop never takes would
    compile the case's printed ``y_ahead`` (0.3-0.4 s of JIT for the flexible link).  The
    non-affine case's ``law`` is already a filler (:func:`dtctl.sim.codegen.generate_functions`).
    ``Kernel.sources`` keeps the printed text of both.

    Parameters
    ----------
    functions : dict
        Name -> :class:`dtctl.sim.codegen.ScalarFunction` (``generate_functions``).
    affine : bool
        The ``affine`` the loop is made with.

    Returns
    -------
    dict
        The same entries, ``y_ahead`` replaced when ``affine``.
    """
    if not affine:
        return functions
    return {**functions, "y_ahead": _filler("y_ahead", functions["y_ahead"].rows)}


def unused_prediction(model_kind: str) -> tuple:
    """The tangent step an observer model's loop never calls: ``observer_predict`` takes the other.

    ``observer_predict`` (:mod:`dtctl.sim.step.observers`) predicts with ``rk4_tangent_step``
    when ``zoh`` and ``map_tangent_step`` otherwise; ``zoh`` is the observer model's kind
    (``ObserverModel.kind``, part of its ``key`` and so of the loop's key), so the other step
    is bound to a stub (:func:`dtctl.sim.step.unreachable`): a ``map`` model's loop does not
    compile the RK4 tangent recursion (about 1 s of JIT).  ``run_batch_compiled`` and
    ``run_testbed_compiled`` check that the spec's ``zoh`` is the model's.

    Parameters
    ----------
    model_kind : str
        ``"zoh"`` or ``"map"``.

    Returns
    -------
    tuple of str
    """
    return ("map_tangent_step",) if model_kind == "zoh" else ("rk4_tangent_step", "tangent_stage")


def _warm_up(kernel: Kernel, loop, m: int | None = None, plant_values: int | None = None) -> None:
    """Compile ``loop`` by calling it on a dummy run with no step (argument types as run_batch_compiled passes them).

    ``m`` and ``plant_values``: the plant's states and values (a plant_case; default the case's).
    """
    n, p, r, q, g = kernel.n, kernel.p, max(kernel.r, 1), kernel.q, kernel.g
    m = n if m is None else m
    V = int(kernel.unknown_index.max()) + 1 if kernel.p else 1
    Vp = V if plant_values is None else plant_values
    state = _State.initial(1, m, max(p, 1), q, np.zeros((1, m)), np.zeros((1, max(p, 1))), np.eye(max(p, 1))[None])
    arrays = _Record.empty(0, 1, 1, n, p, q)
    fixed, carried = _observer_arguments(_no_observer(1, n), 1, n, p, r, np.zeros((1, max(p, 1), max(p, 1))), False, False)
    loop(0, 0, 1, 1, 0, 0, 1, DIVERGENCE_BOUND, 1.0, 1.0, np.zeros(1), np.zeros(1),
         np.zeros((1, Vp)), np.zeros((1, V)), kernel.unknown_index, np.zeros((1, g + 2)), np.zeros(1, dtype=np.int64), 0,
         np.ones(1), np.zeros(g),
         np.eye(r), 0, np.zeros(n, dtype=np.int64), *fixed, *state.arrays(), *carried, *arrays.arrays())


def _no_observer(B: int, n: int) -> dict:
    """:func:`dtctl.sim.observer.kernel_observer`'s placeholders (no observer), for the warm-up call."""
    from types import SimpleNamespace

    from dtctl.sim.observer import kernel_observer

    return kernel_observer(SimpleNamespace(batch=B, x0=np.zeros((B, n)), observer=None), None, np.float64)


def _observer_arguments(obs: dict, B: int, n: int, p: int, r: int, P0, estimating: bool, rls: bool, record: bool = False):
    """The loop's observer arguments: (the fixed ones, the per-run state carried between chunks)."""
    fixed = (obs["kind"], obs["outputs"], obs["zoh"], obs["substeps"], obs["source_measured"], obs["record"] and record, obs["filtered"] and estimating,
             float(obs["pole"]), obs["options"] and estimating and rls, float(obs["forgetting"]), float(obs["reset_trace"]),
             obs["measured"], obs["H"], obs["Q"], obs["R"], obs["gain"],
             np.array(np.broadcast_to(P0, (B, max(p, 1), max(p, 1))), dtype=np.float64, order="C"))
    carried = (np.zeros((B, n)), obs["z"], obs["P"], np.zeros((B, 2, r + r * p)))
    return fixed, carried


# ---------------------------------------------------------------------------
# running a spec
# ---------------------------------------------------------------------------


@dataclass
class _State:
    """The per-run state carried between chunks of steps (mutated in place by the loop)."""

    x: np.ndarray
    theta: np.ndarray
    P: np.ndarray
    u_prev: np.ndarray
    error_prev: np.ndarray
    alive: np.ndarray
    unstable_at: np.ndarray
    held_steps: np.ndarray
    max_error: np.ndarray
    steady_error: np.ndarray
    max_input: np.ndarray
    out_max: np.ndarray
    out_steady: np.ndarray

    @classmethod
    def initial(cls, B, n, p, q, x0, theta0, P0):
        """Zero metrics, alive runs, the given x0 (B, n), theta0 (B, p), P0 (B, p, p)."""
        return cls(
            x=np.array(x0, dtype=np.float64, order="C"),
            theta=np.array(theta0, dtype=np.float64, order="C"),
            P=np.array(P0, dtype=np.float64, order="C"),
            u_prev=np.zeros(B),
            error_prev=np.zeros(B),
            alive=np.ones(B, dtype=np.bool_),
            unstable_at=np.full(B, -1, dtype=np.int64),
            held_steps=np.zeros(B, dtype=np.int64),
            max_error=np.zeros(B),
            steady_error=np.zeros(B),
            max_input=np.zeros(B),
            out_max=np.zeros((B, q)),
            out_steady=np.zeros((B, q)),
        )

    def arrays(self):
        """The arrays in the loop's argument order."""
        return (self.x, self.theta, self.P, self.u_prev, self.error_prev, self.alive, self.unstable_at, self.held_steps,
                self.max_error, self.steady_error, self.max_input, self.out_max, self.out_steady)


@dataclass
class _Record:
    """Trajectory arrays, NaN-filled (the loop writes the rows of living runs)."""

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    theta: np.ndarray
    outputs: np.ndarray
    x_hat: np.ndarray

    @classmethod
    def empty(cls, record, rows, B, n, p, q):
        """(rows, B, ...) arrays when ``record`` (> 0), 1-row placeholders otherwise."""
        rows, B = (rows, B) if record else (1, 1)
        return cls(
            x=np.full((rows, B, n), np.nan),
            y=np.full((rows, B), np.nan),
            u=np.full((rows, B), np.nan),
            theta=np.full((rows, B, p), np.nan),
            outputs=np.full((rows, B, q), np.nan),
            x_hat=np.full((rows, B, n), np.nan),
        )

    def arrays(self):
        """The arrays in the loop's argument order."""
        return self.x, self.y, self.u, self.theta, self.outputs, self.x_hat


def _gains(value, B: int, name: str) -> np.ndarray:
    """A PD gain as one value per run (B,): a number for every run, or an array of shape (B,)."""
    gains = np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), (B,)), dtype=np.float64, order="C")
    if np.ndim(value) not in (0, 1):
        raise ValueError(f"{name} must be a number or an array of shape ({B},), got shape {np.shape(value)}")
    return gains


def _estimator_setup(spec: RunSpec, kernel: Kernel):
    """(estimator code, P0 (B, p, p), R (r, r)) with the validations of the numpy engine."""
    B, p = spec.batch, kernel.p
    estimating = registry.CONTROLLERS[spec.controller].estimates and spec.estimator is not None and p > 0
    r = max(kernel.r, 1)
    P0 = np.broadcast_to(np.eye(max(p, 1)), (B, max(p, 1), max(p, 1)))
    R = np.eye(r)
    if not estimating:
        return _NO_ESTIMATOR, P0, R
    if spec.estimator == "rls":
        state = rls_init(spec.theta0, spec.P0, B)
        R = rls_weight(spec.R, r).matrix
        if R.shape != (r, r):
            raise ValueError(f"R must be {r}x{r}, got {R.shape}")
        return _RLS, state.P, R
    if spec.estimator == "projection":
        check_projection(float(spec.gain), float(spec.offset))
        return _PROJECTION, P0, R
    raise ValueError(f"unknown estimator {spec.estimator!r}; expected rls or projection")


def run_batch_compiled(spec: RunSpec, kernel: Kernel, reference_values, progress=None, *, parallel: bool = False, compiled=None,
                       window: int | None = None) -> BatchResult:
    """Run B closed loops for ``spec.steps`` samples with the compiled kernel (same result as ``run_batch``).

    Parameters
    ----------
    spec : RunSpec
    kernel : Kernel
        ``compile_kernel(analysis, compiled)`` of the case ``spec`` was built for.
    reference_values : callable
        ``reference_values(k) -> ndarray (B, len(k))``: y_m at the sample indices
        ``k``; called once per window of steps, with ``k = start, ..., start +
        window + g - 1`` (consecutive windows overlap by g samples; at most
        ``steps + g``).  It must be elementwise in ``k`` (the shipped references
        are): the result is then the same bit for bit whatever the window.
    progress : callable, optional
        Called as ``progress(done_steps)`` every 250 steps (the loop then runs
        in chunks of 250 steps).
    parallel : bool, optional
        Spread the runs over numba's threads (``prange``).  Each run is
        computed by one thread with the same operations, so the result does
        not depend on the number of threads.
    compiled : dtctl.numeric.compile.CompiledModel, optional
        Needed with an observer (``spec.observer``, issue 15): its initial arrays and
        fixed gain are :class:`dtctl.sim.observer.ObserverSlot`'s
        (:func:`dtctl.sim.observer.kernel_observer`).
    window : int, optional
        Steps per call of the loop over one reference table (default
        ``REFERENCE_WINDOW``): the table holds ``window + g`` samples per row, not
        the horizon's ``steps + g + 1`` (8 bytes a sample: 80 MB at 10,000,000
        steps).  The loop's state is carried between windows, so the result does
        not depend on it (tests/test_kernel_windows.py).

    Returns
    -------
    BatchResult

    Raises
    ------
    NotImplementedError
        For the ``zoh-reference`` plant (use ``run_batch``).
    ValueError
        For an unknown controller, plant or estimator, a ZOH plant on a
        discrete case, inconsistent array shapes, or the estimator settings
        the numpy engine rejects (P0, R, gain, offset), or ``window < 1``.
    """
    if spec.plant == "zoh-reference":
        raise NotImplementedError("the zoh-reference plant (scipy solve_ivp) is not compiled; use run_batch")
    if spec.plant == "testbed" or getattr(spec, "testbed", None) is not None:
        raise NotImplementedError("the test-bed plant has its own compiled loop (sensors, float32, delay): dtctl.sim.testbed_kernel.run_testbed_compiled")
    plant_model = getattr(spec, "plant_model", None)
    if spec.plant not in _PLANTS:
        raise ValueError(f"unknown plant {spec.plant!r}; expected discrete, zoh, zoh-reference or testbed")
    if plant_model is not None:
        if not getattr(plant_model, "symbols", ((), None, ()))[0]:
            raise NotImplementedError("this plant_case model carries no symbols to print (build it with compile_plant_model); use run_batch")
        if spec.plant == "zoh" and "rhs" not in plant_model.functions:
            raise ValueError(f"plant 'zoh' needs a continuous plant case; {plant_model.file} is discrete")
    elif spec.plant == "zoh" and not kernel.has_rhs:
        raise ValueError("plant 'zoh' needs a continuous model (dx/dt); this case is discrete")
    if spec.controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {spec.controller!r}; expected one of {', '.join(CONTROLLERS)}")
    B, n, g, p, q = spec.batch, kernel.n, kernel.g, kernel.p, kernel.q
    steps = int(spec.steps)
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    pd = spec.controller == "pd"
    if pd and (spec.kp is None or spec.kd is None):
        raise ValueError("the pd controller needs kp and kd")
    x0 = _as_array(spec.x0, (B, n), "x0")
    theta0 = _as_array(spec.theta0, (B, p), "theta0")
    plant_values = _as_array(spec.plant_values, (B, None), "plant_values")
    controller_values = _as_array(spec.controller_values, plant_values.shape, "controller_values")
    period = _as_array(spec.period, (B,), "period")
    alpha = _as_array(spec.alpha, (g,), "alpha")
    observer = getattr(spec, "observer", None)
    if observer is not None and compiled is None:
        raise ValueError("run_batch_compiled needs the CompiledModel (compiled=) for a spec with an observer")
    obs = kernel_observer(spec, compiled, np.float64)  # placeholders without an observer
    estimator, P0, R = _estimator_setup(spec, kernel)
    if not obs["estimates"]:  # the joint EKF estimates theta itself; estimation: none
        estimator = _NO_ESTIMATOR

    view = np.arange(n, dtype=np.int64)
    xp0 = x0
    if plant_model is not None:  # the plant's own state and values (as ModelPlant.initial and _values)
        view = np.array(plant_model.view_index, dtype=np.int64)
        xp0 = np.tile(plant_model.equilibrium, (B, 1))
        xp0[:, view] = x0
        source, target = plant_model.shared
        plant_side = np.tile(plant_model.nominal_values, (B, 1))
        plant_side[:, target] = plant_values[:, source]
        plant_values = np.array(plant_side, dtype=np.float64, order="C")
    state = _State.initial(B, xp0.shape[1], max(p, 1), q, xp0, theta0 if p else np.zeros((B, 1)), P0)
    every = recording_interval(spec.record)
    record = _Record.empty(every, steps // max(every, 1) + 1, B, n, p, q)
    observer_model = observer.model if observer is not None else None
    if obs["kind"] != 0 and observer_model is None:  # the loop without an observer prunes its code: it cannot run one
        raise ValueError(f"an observer of kind {obs['kind']} needs its prediction model (spec.observer.model) on the kernel")
    if obs["kind"] != 0 and bool(obs["zoh"]) != (observer_model.kind == "zoh"):  # the loop binds only its model's tangent step
        raise ValueError(f"the observer's zoh flag {obs['zoh']} does not match its prediction model's kind {observer_model.kind!r}")
    y_m = np.empty((steps // every + 1, B)) if every else None  # the recorded y_m, filled window by window
    loop = kernel.loop(parallel=parallel, plant_model=plant_model, observer_model=observer_model)
    obs_fixed, obs_carried = _observer_arguments(obs, B, n, p, max(kernel.r, 1), P0, estimator != _NO_ESTIMATOR, estimator == _RLS, every > 0)
    fixed = (steps, CONTROLLERS[spec.controller], _PLANTS[spec.plant], estimator, int(spec.substeps),
             float(spec.divergence_bound), float(spec.gain), float(spec.offset),
             _gains(spec.kp if pd else 0.0, B, "kp"), _gains(spec.kd if pd else 0.0, B, "kd"),
             plant_values, controller_values, kernel.unknown_index)
    fixed_after = (period, alpha, np.ascontiguousarray(R, dtype=np.float64), every, view, *obs_fixed)
    carried = (*state.arrays(), *obs_carried)
    window = REFERENCE_WINDOW if window is None else int(window)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    for ym_start, cuts in _loop_calls(steps, window, PROGRESS_EVERY if progress is not None else 0):
        # the window's table: y_m(ym_start), ..., y_m(ym_start + window + g - 1), at most y_m(steps + g)
        ym, ym_row = _reference_table(reference_values, B, min(window + g, steps + g + 1 - ym_start), start=ym_start)
        if every:
            recorded = np.arange(-(-ym_start // every) * every, cuts[-1], every)
            y_m[recorded // every] = ym[ym_row[:, None], recorded - ym_start].T
        for start, stop in itertools.pairwise(cuts):
            loop(start, stop, *fixed, ym, ym_row, ym_start, *fixed_after, *carried, *record.arrays())
            if progress is not None and stop - 1 < steps and (stop - 1) % PROGRESS_EVERY == 0:
                progress(stop - 1)
    return _result(spec, kernel, state, record, y_m, estimator != _NO_ESTIMATOR or obs["kind"] == KERNEL_KINDS["joint-ekf"])


def _loop_calls(steps: int, window: int, report_every: int = 0):
    """The windows of steps of :func:`run_batch_compiled` and the loop's calls in each, in order.

    Parameters
    ----------
    steps : int
        The horizon: the loop runs k = 0, ..., steps.
    window : int
        Steps per window (one reference table each).
    report_every : int, optional
        With progress: also cut at k = 1, 1 + report_every, 1 + 2 report_every, ... (the engine
        reports after steps 0, report_every, ...); 0 for none.

    Yields
    ------
    start : int
        The window's first step (``ym_start``).
    cuts : list of int
        ``[start, ..., stop]``: the loop runs over each consecutive pair; ``stop`` is
        ``min(start + window, steps + 1)``.  Generated window by window: nothing of the
        horizon's size is held (a set of every cut was 3 MiB at 10,000,000 steps).
    """
    for start in range(0, steps + 1, window):
        stop = min(start + window, steps + 1)
        first = 1 + ((start - 1) // report_every + 1) * report_every if report_every else stop  # the first cut after start
        yield start, [start, *range(first, stop, report_every or 1), stop]


REFERENCE_CHUNK = 1 << 16  # samples per call of reference_values in _reference_table (4 MB of temporaries)


def _reference_table(reference_values, B: int, length: int, chunk: int | None = None, *, start: int = 0):
    """y_m(start), ..., y_m(start + length - 1) of every run as (table (R, length), row of each run (B,)).

    A reference shared by every run (``reference_function`` broadcasts it when the runs share a
    period) is kept once: R = 1 instead of B copies (80 MB for B = 1000 and 10,000 steps).

    The table is filled ``chunk`` samples at a time, so the temporaries of the evaluation
    (about 64 bytes a sample for the quintic reference) are bounded: at 10,000,000 steps the
    table is 80 MB and the evaluation adds 4 MB, where one call over every sample added
    610 MB (docs/speed.md, "Long runs in bounded memory").  The values are those of one
    call over ``k = 0, ..., length - 1`` bit for bit (elementwise arithmetic;
    tests/test_reference_table.py).  ``chunk`` defaults to ``REFERENCE_CHUNK``.

    :func:`run_batch_compiled` builds one such table per window of ``REFERENCE_WINDOW`` steps
    (``start`` the window's first step), so that the table no longer spans the horizon either.
    """
    chunk = REFERENCE_CHUNK if chunk is None else int(chunk)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    table = None
    shared = False
    for first in range(0, length, chunk):
        stop = min(first + chunk, length)
        values = np.asarray(reference_values(np.arange(start + first, start + stop)), dtype=np.float64)
        if values.shape != (B, stop - first):
            raise ValueError(f"reference_values must return shape ({B}, {stop - first}) for samples {start + first}..{start + stop - 1}, got {values.shape}")
        broadcast = B > 1 and values.strides[0] == 0
        if table is None:
            shared = broadcast
            table = np.empty((1 if shared else B, length))
        elif shared and not broadcast:  # a later chunk with a row per run: keep B rows from here on
            table, shared = np.array(np.broadcast_to(table, (B, length)), order="C"), False
        table[:, first:stop] = values[:1] if shared else values
    return table, (np.zeros(B, dtype=np.int64) if shared else np.arange(B, dtype=np.int64))


def _as_array(value, shape, name):
    """A writable C-contiguous float64 copy of ``value`` with the expected shape (None: any length).

    Always a fresh array: numba compiles one version per array type, and a
    read-only or broadcast view would be a different type from the warm-up's.
    """
    array = np.array(value, dtype=np.float64, order="C", copy=True)
    if array.ndim != len(shape) or any(want is not None and got != want for got, want in zip(array.shape, shape)):
        expected = "(" + ", ".join("V" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    return array


def _result(spec, kernel, state, record, y_m, estimating) -> BatchResult:
    """The BatchResult of the final state, as run_batch assembles it."""
    alive = state.alive.copy()
    theta_true = np.asarray(spec.plant_values, dtype=float)[:, kernel.unknown_index]
    theta = state.theta[:, : kernel.p]
    estimation_error = np.linalg.norm(theta - theta_true, axis=1) if estimating else None
    if estimation_error is not None:
        estimation_error = np.where(alive, estimation_error, np.nan)

    def nan_if_dead(a):
        return np.where(alive, a, np.nan)

    trajectories = None
    every = recording_interval(spec.record)
    if every:
        x_hat = record.x_hat if getattr(spec, "observer", None) is not None else None
        trajectories = Trajectories(record.x, record.y, y_m, record.u, record.theta, record.outputs, x_hat)
    return BatchResult(
        stable=alive,
        unstable_at=state.unstable_at,
        max_error=nan_if_dead(state.max_error),
        steady_state_error=nan_if_dead(state.steady_error),
        max_input=nan_if_dead(state.max_input),
        estimation_error=estimation_error,
        held_steps=state.held_steps,
        output_max_error=np.where(alive[:, None], state.out_max, np.nan),
        output_steady_state_error=np.where(alive[:, None], state.out_steady, np.nan),
        trajectories=trajectories,
        max_error_before_divergence=np.where(alive, np.nan, state.max_error),
        max_input_before_divergence=np.where(alive, np.nan, state.max_input),
    )
