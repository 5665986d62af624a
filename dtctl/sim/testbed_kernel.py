"""The emulated test-bed (``plant: testbed``) on the compiled (numba) kernel.

The same step functions as the numpy engine's :class:`dtctl.sim.testbed.TestbedPlant`
and :func:`dtctl.sim.engine.run_batch` - sensors (:mod:`dtctl.sim.step.sensors`),
law, RLS / projection, RK4 - bound twice to numba: the board's side (law,
estimator, the board's sensor software) in its float type, with the case's
functions printed with float32 literals (:func:`dtctl.sim.codegen.generate_functions`
with ``dtype``), and the hardware and the link in float64.  The loop below only
sequences them, in the numpy engine's order, one run at a time::

    kernel = compile_testbed_kernel(analysis, compiled, np.float32)   # kept in compiled.built
    result = run_testbed_compiled(spec, kernel, reference_function(case, spec))

Differences from the numpy engine: the elementary functions (numba's ``tanh``
against numpy's SIMD one: 1 ulp in about 1 % of the float32 observations here)
and nothing else; the float32 RLS solve is the one definition's L D L'
(``spd_solve``), as in the numpy engine and the generated C.  ``tests/test_testbed_kernel.py`` bounds the differences.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba
import numpy as np

from dtctl.sim import registry
from dtctl.sim.codegen import _filler, generate_functions
from dtctl.sim.engine import BatchResult, RunSpec, Trajectories, recording_interval
from dtctl.sim.estimators import check_projection, rls_init, rls_weight
from dtctl.sim.jitcache import disk_cached, first_call_lock, in_memory
from dtctl.sim.kernel import _CALLEE_OPTIONS, _JIT_OPTIONS, _loop_calls, _reference_table, law_functions, unused_prediction  # the kernel's numba options and windows
from dtctl.sim.observer import kernel_observer
from dtctl.sim.step import numba_backend
from dtctl.sim.step.constants import PROGRESS_EVERY, REFERENCE_WINDOW, STEADY_STATE_FRACTION
from dtctl.sim.sensors import HARDWARE
from dtctl.sim.testbed import noise_stream, sensor_constants

__all__ = ["TestbedKernel", "compile_testbed_kernel", "run_testbed_compiled"]


_HARDWARE = ("per_turn", "two_pi", "modulus", "half", "noise_near", "noise_knee", "noise_span", "noise_far", "volts_per_metre",
             "adc_lsb", "adc_low", "adc_high", "camera_range", "nmpv", "dac_lsb", "dac_low", "dac_high", "amp_gain", "amp_limit", "gear_kt")
"""The float64 sensor constants the loop reads, in the order of its ``hw`` argument."""


def _make_loop(ctl_fns, plant_fns, n, g, p, r, q, affine, dtype, observed=True, model_kind=None):
    """The njit loop of the test-bed: runs one after another, steps k_start..k_stop-1.

    ``ym`` and ``noise`` are one window's: y_m(ym_start), ... per row and the unit camera noise of
    samples ym_start, ... (:func:`run_testbed_compiled` calls the loop window by window).

    ``observed`` False: the observer's calls sit under a constant false branch that numba
    prunes before typing (none of the observer's code is compiled); such a loop runs only
    specs without an observer (``obs_kind == 0``), as :func:`dtctl.sim.kernel._make_loop`.
    ``model_kind`` (the observer model's ``zoh`` or ``map``): the other tangent step is not
    bound (:func:`dtctl.sim.kernel.unused_prediction`).
    """
    F = np.dtype(dtype).type
    ctl = numba_backend(ctl_fns, _CALLEE_OPTIONS, dtype)
    hw = numba_backend(plant_fns, _CALLEE_OPTIONS, absent=unused_prediction(model_kind) if model_kind is not None else ())
    linearizing_input, pd_input = ctl.linearizing_input, ctl.pd_input
    estimator_step = ctl.estimator_step
    observer_sample, covariance_predict = ctl.observer_sample, ctl.covariance_predict
    observer_predict = hw.observer_predict  # the observer's model in float64, as the numpy engine's
    scaled_reading, velocity_filter = ctl.scaled_reading, ctl.velocity_filter
    rk4_step, running_max, within_bound = hw.rk4_step, hw.running_max, hw.within_bound
    output_metrics, record_sample = hw.output_metrics, hw.record_sample
    encoder_register, encoder_unwrap, camera_code = hw.encoder_register, hw.encoder_unwrap, hw.camera_code
    dac_code, dac_torque, dac_at_limit, camera_beyond_range = hw.dac_code, hw.dac_torque, hw.dac_at_limit, hw.camera_beyond_range
    r_rows, p_cols, q_cols = max(r, 1), max(p, 1), max(q, 1)
    fraction = STEADY_STATE_FRACTION

    def loop(k_start, k_stop, ym_start, ym, ym_row, noise, steps, controller, estimator, substeps, bound, gain, offset, kp, kd, period, period_c,
             plant_values, nominal_c, unknown, alpha, R, record, delay, hw_c, enc_res, cam_res,
             fgain, fpole, hub, mode, tip, vel_cols, pos_is_hub, filtered,
             obs_kind, obs_outputs, obs_zoh, obs_substeps, source_measured, record_xhat, lowpass, pole, rls_opts, forgetting, reset_trace,
             measured, H, Q, Ro, obs_gain, nominal_f64, P_reset_state,
             x_state, seen_prev_state, theta_state, theta_seen_state, P_state, u_prev_state, applied_prev_state, pending_state, error_prev_state,
             sensor_state, fprev_state, fout_state, z_state, Pz_state, lp_state, alive, unstable_at, held_steps, dac_count, camera_count,
             max_error, steady_error, max_input, out_max, out_steady, tr_x, tr_y, tr_u, tr_theta, tr_out, tr_xhat):  # pragma: no cover - compiled
        B = x_state.shape[0]
        mv = vel_cols.shape[0]
        steady_from = steps - max(1, steps // fraction)
        per_turn, two_pi, modulus, half = hw_c[0], hw_c[1], hw_c[2], hw_c[3]
        camera_args = hw_c[4:12]
        camera_range, nmpv, dac_lsb, dac_low, dac_high = hw_c[12], hw_c[13], hw_c[14], hw_c[15], hw_c[16]
        amp_gain, amp_limit, gear_kt = hw_c[17], hw_c[18], hw_c[19]
        na, ro = z_state.shape[1], measured.shape[0]
        joint = obs_kind == 2
        kalman = obs_kind == 1 or obs_kind == 2
        for b in range(B):
            if not alive[b]:
                continue
            x = x_state[b].copy()
            xn = np.empty(n)
            xs = np.empty(n)
            k1 = np.empty(n)
            k2 = np.empty(n)
            k3 = np.empty(n)
            k4 = np.empty(n)
            seen = np.empty(n, dtype=F)
            seen_prev = seen_prev_state[b].copy()
            positions = np.empty(mv, dtype=F)
            values_now = np.empty(mv, dtype=F)
            fprev = fprev_state[b].copy()
            fout = fout_state[b].copy()
            ytmp = np.empty(1)
            ytmp_c = np.empty(1, dtype=F)
            etmp = np.empty(1, dtype=F)
            held_flag = np.zeros(1, dtype=np.bool_)
            named = np.empty(q_cols)
            xi = np.empty(g, dtype=F)
            ab = np.empty(2, dtype=F)
            obs = np.empty(r_rows, dtype=F)
            psi = np.empty(r_rows * p_cols, dtype=F)
            P_psi = np.empty((p_cols, r_rows), dtype=F)
            S = np.empty((r_rows, r_rows), dtype=F)
            M = np.empty((r_rows, 1 + p_cols), dtype=F)
            ym_c = np.empty(g + 1, dtype=F)
            # the observer (dtctl.sim.observer.ObserverSlot's arrays, one run): update in the board's float type,
            # prediction with the model in float64 (the numpy engine's model_ops)
            xl = np.empty(n, dtype=F)
            if observed:  # the observer's state and workspaces: not typed nor compiled in a loop without one
                z_pred = z_state[b].copy()
                P_pred = Pz_state[b].copy()
                z_post = z_pred.copy()
                P_post = np.zeros((na, na), dtype=F)
                y_o = np.empty(ro, dtype=F)
                innovation = np.empty(ro, dtype=F)
                HP, So, Kt = np.empty((ro, na), dtype=F), np.empty((ro, ro), dtype=F), np.empty((ro, na), dtype=F)
                IKH, Aw, KR = np.empty((na, na), dtype=F), np.empty((na, na), dtype=F), np.empty((na, ro), dtype=F)
                JP = np.empty((na, na), dtype=F)
                J = np.eye(na).astype(F)
                xo, xo_next, xo_s, xo_k, xo_a = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
                phi, ps, Dw, ADw = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
                gam, gs, Ew, AEw = np.empty((n, p)), np.empty((n, p)), np.empty((n, p)), np.empty((n, p))
                rows = np.empty(n + n * n + n * p)
                vals = nominal_f64[b].copy()
            lp_first = lp_state[b, 0].copy()
            lp_second = lp_state[b, 1].copy()
            P_reset = P_reset_state[b]
            theta = theta_state[b].copy()
            theta_seen = theta_seen_state[b].copy()  # what the numpy engine shows: theta0 as given until the first update
            P = P_state[b].copy()
            pv = plant_values[b]
            nominal = nominal_c[b]
            cv = nominal_c[b].copy()
            h = period[b] / substeps
            u_prev = u_prev_state[b]
            applied_prev = applied_prev_state[b]
            pending = pending_state[b]
            error_prev = error_prev_state[b]
            reading, total = sensor_state[b, 0], sensor_state[b, 1]
            run_alive = True
            run_max_input = max_input[b]
            errors = np.empty(2)
            errors[0] = max_error[b]
            errors[1] = steady_error[b]
            run_held, run_dac, run_camera = held_steps[b], dac_count[b], camera_count[b]
            row = ym_row[b]
            for k in range(k_start, k_stop):
                # --- the board reads its sensors (dtctl.sim.step.sensors) ---------------------
                first = k == 0
                new_reading = encoder_register(x[hub], per_turn, two_pi, modulus)
                new_total = encoder_unwrap(new_reading, reading, total, half, modulus)
                hub_angle = scaled_reading(new_total, enc_res)
                unit = noise[min(k - ym_start, noise.shape[0] - 1)]  # the window's noise: samples ym_start, ym_start + 1, ...
                deflection = tip * x[mode]
                code = camera_code(deflection, unit, camera_args[0], camera_args[1], camera_args[2], camera_args[3],
                                   camera_args[4], camera_args[5], camera_args[6], camera_args[7])
                mode_value = scaled_reading(code, cam_res)
                for i in range(n):
                    seen[i] = F(x[i])
                seen[hub] = hub_angle
                seen[mode] = mode_value
                for j in range(mv):
                    now = hub_angle if pos_is_hub[j] else mode_value
                    if filtered:
                        value = velocity_filter(now, fprev[j], fout[j], first, fgain[b], fpole[b])
                    else:
                        value = F(x[vel_cols[j]])
                    seen[vel_cols[j]] = value
                    positions[j] = now
                    values_now[j] = value
                for i in range(n):
                    xl[i] = seen[i]

                # --- the observer's measurement update (dtctl.sim.step.observers) ------------
                if observed:  # a closure constant: numba prunes the branch (and the observer's code) when False
                    observer_sample(obs_kind, obs_outputs, seen, z_pred, P_pred, H, Ro, obs_gain, measured, y_o, innovation, z_post, P_post,
                                    HP, So, Kt, IKH, Aw, KR, n, na, ro, xl, seen, theta, source_measured, joint, p)
                    if obs_kind != 0 and joint:
                        for j in range(p):
                            theta_seen[j] = np.float64(z_post[n + j])

                # --- the estimator on the last transition, as the board measured it ----------
                if estimator != 0 and k > 0:
                    estimator_step(estimator, lowpass, rls_opts, seen_prev, F(applied_prev), seen, nominal, obs, psi, theta, P, R, P_psi, S, M,
                                   P_reset, forgetting, reset_trace, lp_first, lp_second, pole, gain, offset, p_cols, r_rows)
                    for j in range(p):
                        theta_seen[j] = np.float64(theta[j])

                # --- metrics and recording (the true link, float64) --------------------------
                y_m = ym[row, k - ym_start]  # the window's table holds y_m(ym_start), y_m(ym_start + 1), ...
                output_metrics(x, pv, y_m, k >= steady_from, q, ytmp, named, errors, out_max[b], out_steady[b])
                recording = record > 0 and k % max(record, 1) == 0
                at = k // max(record, 1)
                if recording:
                    record_sample(b, x, n, ytmp[0], theta_seen, p, named, q, xl, record_xhat, tr_x[at, b], tr_y[at], tr_theta[at, b], tr_out[at, b],
                                  tr_xhat[at, b])
                if k == steps:
                    if recording:
                        tr_u[at, b] = u_prev
                    break

                # --- the board's law (dtctl.sim.step.law) ------------------------------------
                for i in range(g + 1):
                    ym_c[i] = F(ym[row, k - ym_start + i])
                if controller == 2:
                    u_c = pd_input(xl, ym_c[0], nominal, error_prev, first, kp[b], kd[b], period_c[b], ytmp_c, etmp)
                    error_prev = etmp[0]
                else:
                    if controller != 1:
                        for j in range(p):
                            cv[unknown[j]] = theta[j]
                    u_c = linearizing_input(xl, ym_c, cv, alpha, F(u_prev), g, affine, xi, ab, held_flag)
                    if held_flag[0]:
                        run_held += 1
                u = np.float64(u_c)

                # --- D/A, delay, the link behind the hold -------------------------------------
                torque = dac_torque(dac_code(u, nmpv, dac_lsb, dac_low, dac_high), dac_lsb, amp_gain, amp_limit, gear_kt)
                applied = torque
                if delay:
                    applied = pending
                    pending = torque
                rk4_step(x, applied, pv, h, substeps, n, xn, xs, k1, k2, k3, k4)
                within = within_bound(xn, n, u, bound)
                if recording:
                    tr_u[at, b] = u
                if not within:
                    unstable_at[b] = k
                    run_alive = False
                    break
                run_max_input = running_max(run_max_input, abs(u))

                # --- the observer's prediction under the applied input, with the law's values ---
                if observed:
                    if obs_kind != 0:
                        if controller != 1:
                            for j in range(p):
                                vals[unknown[j]] = theta_seen[j]
                        observer_predict(obs_kind, obs_zoh, z_post, applied, vals, period[b] / obs_substeps, obs_substeps, n, p, na, xo, xo_next,
                                         phi, gam, xo_s, xo_k, xo_a, ps, Dw, ADw, gs, Ew, AEw, rows, k1, k2, k3, k4, z_pred, J)
                        if kalman:
                            covariance_predict(J, P_post, Q, P_pred, JP, na)
                if dac_at_limit(applied, nmpv, dac_lsb, dac_low, dac_high, amp_gain, amp_limit):
                    run_dac += 1
                if camera_beyond_range(deflection, camera_range):
                    run_camera += 1
                reading, total = new_reading, new_total
                for j in range(mv):
                    fprev[j] = positions[j]
                    fout[j] = values_now[j]
                for i in range(n):
                    x[i] = xn[i]
                    seen_prev[i] = seen[i]
                u_prev = u
                applied_prev = applied

            # element by element: an array slice assignment (x_state[b] = x) would compile numba's
            # shape-mismatch message (string formatting) for every rank, seconds of JIT for nothing
            for i in range(x.shape[0]):
                x_state[b, i] = x[i]
            for i in range(seen_prev.shape[0]):
                seen_prev_state[b, i] = seen_prev[i]
            for i in range(theta.shape[0]):
                theta_state[b, i] = theta[i]
            for i in range(theta_seen.shape[0]):
                theta_seen_state[b, i] = theta_seen[i]
            for i in range(P.shape[0]):
                for j in range(P.shape[1]):
                    P_state[b, i, j] = P[i, j]
            u_prev_state[b] = u_prev
            applied_prev_state[b] = applied_prev
            pending_state[b] = pending
            error_prev_state[b] = error_prev
            sensor_state[b, 0] = reading
            sensor_state[b, 1] = total
            for i in range(fprev.shape[0]):
                fprev_state[b, i] = fprev[i]
                fout_state[b, i] = fout[i]
            if observed:  # without an observer z_state and Pz_state are never changed
                for i in range(z_pred.shape[0]):
                    z_state[b, i] = z_pred[i]
                for i in range(P_pred.shape[0]):
                    for j in range(P_pred.shape[1]):
                        Pz_state[b, i, j] = P_pred[i, j]
            for i in range(lp_first.shape[0]):
                lp_state[b, 0, i] = lp_first[i]
                lp_state[b, 1, i] = lp_second[i]
            alive[b] = run_alive
            max_error[b], steady_error[b], max_input[b] = errors[0], errors[1], run_max_input
            held_steps[b], dac_count[b], camera_count[b] = run_held, run_dac, run_camera

    return disk_cached(numba.njit(**_JIT_OPTIONS)(loop))


@dataclass(frozen=True)
class TestbedKernel:
    """The compiled test-bed loop of one case and one board precision.

    Attributes
    ----------
    n, g, p, r, q : int
    unknown_index : ndarray of int64
    affine : bool
    dtype : numpy dtype
        The board's arithmetic.
    codegen_seconds : float
        Printing the functions.
    observer_key : tuple or None
        :attr:`dtctl.observe.model.ObserverModel.key` of the observer model whose ``model_tangent`` is bound (None: none).
    timings : dict
        ``"jit_seconds"``: numba compilation, or loading it from the disk cache
        (:mod:`dtctl.sim.jitcache`), measured by a call with no step before the first
        run; ``"first_call_seconds"``: the first run.
    """

    __test__ = False

    n: int
    g: int
    p: int
    r: int
    q: int
    unknown_index: np.ndarray
    affine: bool
    dtype: object
    codegen_seconds: float = 0.0
    observer_key: tuple | None = None
    timings: dict = field(default_factory=dict, compare=False)
    _loop: list = field(default_factory=list, repr=False, compare=False)
    _functions: dict = field(default_factory=dict, repr=False, compare=False)

    def loop(self):
        """The njit loop (compiled lazily by numba on its first call)."""
        if not self._loop:
            jit = numba.njit(**_CALLEE_OPTIONS)
            ctl = {name: jit(f.function) for name, f in law_functions(self._functions["board"], self.affine).items()}  # the law's branch only
            plant = ctl if np.dtype(self.dtype) == np.float64 else {name: jit(f.function) for name, f in self._functions["link"].items()}
            plant = {**plant, "tangent": jit(self._functions["tangent"].function)}  # the observer's model (float64, as numpy's)
            self._loop.append(_make_loop(ctl, plant, self.n, self.g, self.p, self.r, self.q, self.affine, self.dtype,
                                          observed=self.observer_key is not None,
                                          model_kind=None if self.observer_key is None else self.observer_key[0]))
        return self._loop[0]


def kernel_key(dtype, observer_model=None):
    """The ``compiled.built`` key of the test-bed kernel of a board precision and an observer's prediction model (or none)."""
    key = f"testbed-kernel-{np.dtype(dtype).name}"
    if observer_model is None:
        return key
    return (key, *observer_model.key)


def compile_testbed_kernel(analysis, compiled, dtype=np.float32, observer_model=None) -> TestbedKernel:
    """The test-bed kernel of an analyzed case in a board precision, built once per CompiledModel (``compiled.built``).

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    dtype : numpy float type
        The board's arithmetic (the test-bed's ``float32`` key).
    observer_model : dtctl.observe.model.ObserverModel, optional
        The prediction model of the scenario's observer (``spec.observer.model``): its
        ``model_tangent`` is printed and bound in the kernel (one kernel per model).

    Returns
    -------
    TestbedKernel

    Raises
    ------
    NotImplementedError
        When the model's code cannot be compiled by numba.
    """
    key = kernel_key(dtype, observer_model)
    kernel = compiled.built.get(key)
    if kernel is None:
        start = time.perf_counter()
        board = generate_functions(analysis, compiled, dtype)
        link = board if np.dtype(dtype) == np.float64 else generate_functions(analysis, compiled)
        kernel = TestbedKernel(
            n=compiled.n, g=compiled.g, p=len(compiled.unknown_index), r=compiled.regressor_rows, q=len(compiled.output_names),
            unknown_index=np.array(compiled.unknown_index, dtype=np.int64), affine=bool(compiled.affine), dtype=np.dtype(dtype),
            codegen_seconds=time.perf_counter() - start,
            observer_key=None if observer_model is None else key[1:],
        )
        if observer_model is not None:
            tangent = observer_model.scalar_tangent(np.float64)
        else:
            n, p = compiled.n, len(compiled.unknown_index)
            tangent = _filler("tangent", n + n * n + n * p)
        kernel._functions.update(board=board, link=link, tangent=tangent)
        compiled.built[key] = kernel
    return kernel


def _compiled_loop(kernel: TestbedKernel, window, fixed, state, rec):
    """The kernel's loop, compiled (or loaded from the disk cache) by a call with no step on copies of the state.

    A call with ``k_start == k_stop`` runs no step and writes back what it read.  If the
    disk-cached loop fails to load (:mod:`dtctl.sim.jitcache`), the in-memory one is compiled
    instead.  ``kernel.timings["jit_seconds"]`` is the time of that first call.
    """
    loop = kernel.loop()
    if "jit_seconds" in kernel.timings:
        return loop
    copies = [np.copy(a) for a in state]
    start = time.perf_counter()
    try:
        with first_call_lock(loop):  # another process compiling the same loop: wait, then load its code
            loop(0, 0, *window, *fixed, *copies, *rec)
    except Exception as error:  # noqa: BLE001 - the disk cache failed to load: compile in memory
        loop = kernel._loop[0] = in_memory(loop, error)
        loop(0, 0, *window, *fixed, *copies, *rec)
    kernel.timings["jit_seconds"] = time.perf_counter() - start
    return loop


def _f64(a, shape=None):
    array = np.array(a, dtype=np.float64, order="C", copy=True)
    return array if shape is None else array.reshape(shape)


def run_testbed_compiled(spec: RunSpec, kernel: TestbedKernel, reference_values, progress=None, compiled=None, *,
                         window: int | None = None) -> BatchResult:
    """Run a test-bed batch on the compiled kernel (what :func:`dtctl.sim.engine.run_batch` computes).

    Parameters
    ----------
    spec : RunSpec
        ``plant == "testbed"`` with its ``testbed`` configuration; the kernel's
        dtype must be the board's (``float32`` key).
    kernel : TestbedKernel
    reference_values : callable
        As for ``run_batch``.
    progress : callable, optional
        ``progress(step)`` every 250 steps.
    compiled : dtctl.numeric.compile.CompiledModel, optional
        Needed with an observer (``spec.observer``): its initial arrays and fixed gain are
        :class:`dtctl.sim.observer.ObserverSlot`'s (:func:`dtctl.sim.observer.kernel_observer`);
        the kernel must be built for the observer's model.
    window : int, optional
        Steps per call of the loop (default ``dtctl.sim.step.constants.REFERENCE_WINDOW``): each call
        gets its own reference table of ``window + g`` samples per row and the camera noise of its
        ``window`` samples, drawn from the one seeded stream (:func:`dtctl.sim.testbed.noise_stream`),
        so neither spans the horizon.  The loop's state is carried between windows: the result
        does not depend on the window (tests/test_testbed_windows.py).

    Returns
    -------
    BatchResult

    Raises
    ------
    ValueError
        For another plant, a kernel of the other precision, the estimator
        settings the numpy engine rejects, or ``window < 1``.
    """
    board = spec.testbed
    if spec.plant != "testbed" or board is None:
        raise ValueError("run_testbed_compiled runs plant: testbed scenarios (with their testbed configuration)")
    F = np.float32 if board.float32 else np.float64
    if np.dtype(F) != np.dtype(kernel.dtype):
        raise ValueError(f"the board computes in {np.dtype(F).name}; this kernel was built for {np.dtype(kernel.dtype).name}")
    if spec.controller not in registry.CONTROLLERS:
        raise ValueError(f"unknown controller {spec.controller!r}; expected one of {', '.join(registry.CONTROLLERS)}")
    B, n, g, p, q = spec.batch, kernel.n, kernel.g, kernel.p, kernel.q
    r = max(kernel.r, 1)
    steps = int(spec.steps)
    period = _f64(spec.period, (B,))
    c = sensor_constants(board, period)
    if spec.observer is not None and compiled is None:
        raise ValueError("run_testbed_compiled needs the CompiledModel (compiled=) for a spec with an observer")
    model = spec.observer.model if spec.observer is not None else None
    if model is not None and kernel.observer_key != kernel_key(kernel.dtype, model)[1:]:  # a run without one: any kernel
        raise ValueError("this test-bed kernel was built for another observer model: compile_testbed_kernel(..., observer_model=spec.observer.model)")
    obs = kernel_observer(spec, compiled, F)  # placeholders without an observer
    if obs["kind"] != 0 and kernel.observer_key is None:  # the loop without an observer prunes its code: it cannot run one
        raise ValueError(f"an observer of kind {obs['kind']} needs a kernel built for its model: compile_testbed_kernel(..., observer_model=spec.observer.model)")
    if obs["kind"] != 0 and bool(obs["zoh"]) != (kernel.observer_key[0] == "zoh"):  # the loop binds only its model's tangent step
        raise ValueError(f"the observer's zoh flag {obs['zoh']} does not match its prediction model's kind {kernel.observer_key[0]!r}")
    estimating = registry.CONTROLLERS[spec.controller].estimates and spec.estimator is not None and p > 0 and obs["estimates"]
    estimator, P0, R = 0, np.broadcast_to(np.eye(max(p, 1)), (B, max(p, 1), max(p, 1))), np.eye(r)
    if estimating and spec.estimator == "rls":
        state = rls_init(np.asarray(spec.theta0, dtype=float), spec.P0, B)
        estimator, P0, R = registry.ESTIMATORS["rls"].code, state.P, rls_weight(spec.R, r).matrix
    elif estimating:
        check_projection(float(spec.gain), float(spec.offset))
        estimator = registry.ESTIMATORS["projection"].code
    pd = spec.controller == "pd"
    gains = [np.array(np.broadcast_to(np.asarray(v if pd else 0.0, dtype=float), (B,))).astype(F) for v in (spec.kp, spec.kd)]
    window = REFERENCE_WINDOW if window is None else int(window)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    x0 = _f64(spec.x0, (B, n))
    count0 = HARDWARE.encoder_count(x0[:, board.hub], c["per_turn"], c["two_pi"])
    mv = len(board.velocities)
    theta0 = _f64(np.asarray(spec.theta0, dtype=float).reshape(B, p) if p else np.zeros((B, 1)))
    arrays = {
        "x": x0, "seen_prev": np.zeros((B, n), F),
        "theta": np.array(theta0, dtype=F, order="C"), "theta_seen": theta0,
        "P": np.array(P0, dtype=F, order="C"), "u_prev": np.zeros(B), "applied_prev": np.zeros(B), "pending": np.zeros(B),
        "error_prev": np.zeros(B, F), "sensor": np.ascontiguousarray(np.stack([HARDWARE.wrap(count0, c["modulus"]), count0], axis=1)),
        "fprev": np.zeros((B, max(mv, 1)), F), "fout": np.zeros((B, max(mv, 1)), F),
        "z": obs["z"], "Pz": obs["P"], "lowpass": np.zeros((B, 2, r + r * p), F),
        "alive": np.ones(B, dtype=np.bool_), "unstable_at": np.full(B, -1, dtype=np.int64), "held": np.zeros(B, dtype=np.int64),
        "dac": np.zeros(B, dtype=np.int64), "camera": np.zeros(B, dtype=np.int64),
        "max_error": np.zeros(B), "steady": np.zeros(B), "max_input": np.zeros(B), "out_max": np.zeros((B, q)), "out_steady": np.zeros((B, q)),
    }
    every = recording_interval(spec.record)
    rows, RB = (steps // max(every, 1) + 1, B) if every else (1, 1)
    rec = [np.full((rows, RB, n), np.nan), np.full((rows, RB), np.nan), np.full((rows, RB), np.nan), np.full((rows, RB, p), np.nan), np.full((rows, RB, q), np.nan),
           np.full((rows, RB, n), np.nan)]
    fgain = np.array(np.broadcast_to(np.asarray(c["filter_gain"], dtype=float), (B,))).astype(F)
    fpole = np.array(np.broadcast_to(np.asarray(c["filter_pole"], dtype=float), (B,))).astype(F)
    fixed = (steps, registry.CONTROLLERS[spec.controller].code, estimator, int(board.substeps), float(spec.divergence_bound),
             F(spec.gain), F(spec.offset), gains[0], gains[1], period, period.astype(F),
             _f64(spec.plant_values), np.array(spec.controller_values, dtype=F, order="C"), kernel.unknown_index,
             np.array(spec.alpha, dtype=F).reshape(g), np.array(R, dtype=F, order="C"), every, bool(board.delay),
             np.array([c[name] for name in _HARDWARE], dtype=np.float64), F(c["encoder_resolution"]), F(c["camera_resolution"]),
             fgain, fpole, int(board.hub), int(board.mode), float(board.tip_factor),
             np.array([v for v, _ in board.velocities], dtype=np.int64), np.array([pos == board.hub for _, pos in board.velocities], dtype=np.bool_),
             board.filter_type != "none",
             obs["kind"], obs["outputs"], obs["zoh"], obs["substeps"], obs["source_measured"], obs["record"] and every > 0, obs["filtered"] and estimating,
             obs["pole"], obs["options"] and estimating and estimator == registry.ESTIMATORS["rls"].code, obs["forgetting"], obs["reset_trace"],
             obs["measured"], obs["H"], obs["Q"], obs["R"], obs["gain"], _f64(spec.controller_values),
             np.array(np.broadcast_to(P0, (B, max(p, 1), max(p, 1))), dtype=F, order="C"))
    state = tuple(arrays.values())
    draw = noise_stream(board)  # the seeded sequence, drawn window by window (the same values as one draw)
    y_m = np.empty((steps // every + 1, B)) if every else None  # the recorded y_m, filled window by window
    loop = None
    start = time.perf_counter()
    for ym_start, cuts in _loop_calls(steps, window, PROGRESS_EVERY if progress is not None else 0):
        # the window's table: y_m(ym_start), ..., y_m(ym_start + window + g - 1), at most y_m(steps + g)
        ym, ym_row = _reference_table(reference_values, B, min(window + g, steps + g + 1 - ym_start), start=ym_start)
        windowed = (ym_start, ym, ym_row, draw(cuts[-1] - ym_start))
        if loop is None:
            loop = _compiled_loop(kernel, windowed, fixed, state, rec)
            start = time.perf_counter()
        if every:
            recorded = np.arange(-(-ym_start // every) * every, cuts[-1], every)
            y_m[recorded // every] = ym[ym_row[:, None], recorded - ym_start].T
        for a, b in zip(cuts[:-1], cuts[1:]):
            loop(a, b, *windowed, *fixed, *state, *rec)
            if progress is not None and b - 1 < steps and (b - 1) % PROGRESS_EVERY == 0:
                progress(b - 1)
    kernel.timings.setdefault("first_call_seconds", time.perf_counter() - start)
    alive = arrays["alive"].copy()
    theta = arrays["theta_seen"][:, :p]
    theta_true = np.asarray(spec.plant_values, dtype=float)[:, kernel.unknown_index]
    estimates = estimating or obs["kind"] == 2  # the joint EKF estimates theta itself
    estimation_error = np.where(alive, np.linalg.norm(theta - theta_true, axis=1), np.nan) if estimates else None
    trajectories = None
    if every:
        trajectories = Trajectories(rec[0], rec[1], y_m, rec[2], rec[3], rec[4], rec[5] if spec.observer is not None else None)
    dead = lambda a: np.where(alive, a, np.nan)  # noqa: E731
    return BatchResult(
        stable=alive, unstable_at=arrays["unstable_at"], max_error=dead(arrays["max_error"]), steady_state_error=dead(arrays["steady"]),
        max_input=dead(arrays["max_input"]), estimation_error=estimation_error, held_steps=arrays["held"],
        output_max_error=np.where(alive[:, None], arrays["out_max"], np.nan),
        output_steady_state_error=np.where(alive[:, None], arrays["out_steady"], np.nan),
        trajectories=trajectories,
        diagnostics={"dac_saturated_steps": arrays["dac"].astype(int), "camera_saturated_steps": arrays["camera"].astype(int)},
    )
