"""The controller side of a scenario, written in the restricted step style and transpiled to C.

The driver of one sample (``init``, ``step``, ``estimate``) sequences the
components as the numpy engine does (``dtctl/sim/engine.py``); the
components themselves - ``linearizing_input``, ``pd_input``, ``rls_update``,
``projection_update`` and the board's sensor processing ``encoder_unwrap``,
``scaled_reading``, ``velocity_filter``, ``dac_code``, ``dac_torque`` - are the
one definition of ``dtctl/sim/step/`` (issue 12); these functions only
sequence them and keep the controller's state.

Names the transpiler resolves (:mod:`dtctl.codegen.transpile`): ``cfg.NAME``
compile-time constants of the scenario; ``s``, ``inp``, ``out`` the state,
inputs and outputs structs; ``model_<name>(x, u, xn, v, out)`` the case's
model functions; ``F(0.5)`` a ``dt_real`` literal, ``R(x)``/``D(x)`` casts.
Every operation is the one the numpy engine performs, in its order and
precision: the float32 board computes the law, the regressor and the
estimator in ``dt_real`` = float32, the D/A chain in double.
"""

from __future__ import annotations

# ruff: noqa: F821 - cfg, s, inp, out, F, R, D, select, model_* are the step language's names


def init(s):
    """Initial controller state: estimates theta0 and P0, the encoder's initial count, filters at rest."""
    s.k = 0
    for i in range(cfg.N):
        s.x_prev[i] = F(0.0)
    s.u_prev = F(0.0)
    s.u_applied_prev = 0.0
    s.error_prev = F(0.0)
    for j in range(cfg.P):
        s.theta[j] = cfg.THETA0[j]
    for j in range(cfg.P * cfg.P):
        s.Pm[j] = cfg.P0[j]
    s.reg_prev = cfg.REG0
    s.total = cfg.COUNT0
    for j in range(cfg.M):
        s.filt_prev[j] = F(0.0)
        s.filt_out[j] = F(0.0)
    s.pending = 0.0
    s.pending_code = 0.0
    s.held_steps = 0
    if cfg.LOWPASS == 1:
        for j in range(cfg.R + cfg.R * cfg.P):
            s.lp_first[j] = F(0.0)
            s.lp_second[j] = F(0.0)
    if cfg.OBSERVER != 0:
        for i in range(cfg.NA):
            s.z_pred[i] = cfg.Z0[i]
            s.z_post[i] = cfg.Z0[i]
            for j in range(cfg.NA):
                s.P_pred[i * cfg.NA + j] = cfg.PZ0[i * cfg.NA + j]
                s.P_post[i * cfg.NA + j] = F(0.0)
                s.J[i * cfg.NA + j] = select(i == j, F(1.0), F(0.0))
        for j in range(cfg.P):
            s.theta_d[j] = cfg.THETA64[j]


def measure_testbed(s, inp, xs: "real[N]"):
    """The board's state at this sample: unwrapped encoder, camera scaling, velocity filters (section 6.1).

    Parameters
    ----------
    s : dt_state
        Encoder register and running count, filter memories (updated).
    inp : dt_inputs
        ``encoder_register`` (counts) and ``camera_code`` (A/D codes).
    xs : dt_real[N]
        Written: the state the controller computes with.
    """
    reading = D(inp.encoder_register)
    total = encoder_unwrap(reading, s.reg_prev, s.total, cfg.HALF, cfg.MODULUS)
    hub = scaled_reading(total, cfg.ENC_RES)
    mode = scaled_reading(D(inp.camera_code), cfg.CAM_RES)
    xs[cfg.HUB] = hub
    xs[cfg.MODE] = mode
    for j in range(cfg.M):
        now = select(cfg.POS_IS_HUB[j] == 1, hub, mode)
        value = velocity_filter(now, s.filt_prev[j], s.filt_out[j], s.k == 0, cfg.FGAIN[j], cfg.FPOLE[j])
        xs[cfg.VEL_COL[j]] = value
        s.filt_prev[j] = now
        s.filt_out[j] = value
    s.reg_prev = reading
    s.total = total


def estimate(s, xs: "real[N]"):
    """The estimator on the transition k-1 -> k as the controller measured it: the one ``estimator_step``.

    Observation and regressor, the filtered regressor when asked, RLS with its options or the
    projection; a sample with non-finite data is skipped.
    """
    obs = empty(cfg.R)
    psi = empty(cfg.R, cfg.P)
    P_psi = empty(cfg.P, cfg.R)
    S = empty(cfg.R, cfg.R)
    M = empty(cfg.R, cfg.C1)
    applied = R(s.u_applied_prev)
    if cfg.LOWPASS == 1:
        estimator_step(cfg.ESTIMATOR, 1, cfg.RLS_OPTIONS, s.x_prev, applied, xs, cfg.NOMINAL, obs, psi, s.theta, s.Pm, cfg.RW, P_psi, S, M,
                       cfg.P0, cfg.FORGETTING, cfg.RESET_TRACE, s.lp_first, s.lp_second, cfg.POLE, cfg.GAIN_A, cfg.OFFSET_C, cfg.P, cfg.R)
    else:
        idle = empty(cfg.R + cfg.R * cfg.P)  # the low-pass sections it does not use
        for j in range(cfg.R + cfg.R * cfg.P):
            idle[j] = F(0.0)
        estimator_step(cfg.ESTIMATOR, 0, cfg.RLS_OPTIONS, s.x_prev, applied, xs, cfg.NOMINAL, obs, psi, s.theta, s.Pm, cfg.RW, P_psi, S, M,
                       cfg.P0, cfg.FORGETTING, cfg.RESET_TRACE, idle, idle, cfg.POLE, cfg.GAIN_A, cfg.OFFSET_C, cfg.P, cfg.R)


def observe(s, xs: "real[N]", xl: "real[N]", seen: "real[N]"):
    """The observer's measurement update at this sample (``observer_sample``): the state the law and the estimator read.

    Parameters
    ----------
    s : dt_state
        The observer's prediction and covariance (read), its filtered estimate (written);
        the joint EKF's parameter states become theta.
    xs : dt_real[N]
        What the sensors give (the measured states are read).
    xl, seen : dt_real[N]
        Written: the law's state (the estimate) and the estimator's (the estimate, or the
        measurement with ``source: measured``).
    """
    y = empty(cfg.RO)
    innovation = empty(cfg.RO)
    HP = empty(cfg.RO, cfg.NA)
    S = empty(cfg.RO, cfg.RO)
    Kt = empty(cfg.RO, cfg.NA)
    IKH = empty(cfg.NA, cfg.NA)
    A = empty(cfg.NA, cfg.NA)
    KR = empty(cfg.NA, cfg.RO)
    observer_sample(cfg.OBSERVER, cfg.OBS_OUTPUTS, xs, s.z_pred, s.P_pred, cfg.OBS_H, cfg.OBS_R, cfg.OBS_GAIN, cfg.MEASURED, y, innovation, s.z_post, s.P_post,
                    HP, S, Kt, IKH, A, KR, cfg.N, cfg.NA, cfg.RO, xl, seen, s.theta, cfg.SOURCE_MEASURED, cfg.JOINT, cfg.PA)
    if cfg.JOINT == 1:
        for j in range(cfg.PA):
            s.theta_d[j] = D(s.theta[j])


def predict(s, applied: "double"):
    """The observer's prediction to the next sample under the input the plant receives (``observer_predict``, float64),
    with the law's values, and the covariance's (``covariance_predict``, dt_real).

    Parameters
    ----------
    s : dt_state
        The filtered estimate and covariance (read), the prediction (written).
    applied : double
        The input the plant receives over this period (the D/A's torque on the test-bed).
    """
    vals = empty_double(cfg.V)
    for i in range(cfg.V):
        vals[i] = cfg.NOMINAL64[i]
    if cfg.CONTROLLER != 1:
        for j in range(cfg.PA):
            vals[cfg.UNKNOWN[j]] = s.theta_d[j]
    x_post = empty_double(cfg.N)
    x_next = empty_double(cfg.N)
    phi = empty_double(cfg.N, cfg.N)
    gamma = empty_double(cfg.N, cfg.P)
    xw = empty_double(cfg.N)
    kx = empty_double(cfg.N)
    ax = empty_double(cfg.N)
    ps = empty_double(cfg.N, cfg.N)
    dphi = empty_double(cfg.N, cfg.N)
    aphi = empty_double(cfg.N, cfg.N)
    gs = empty_double(cfg.N, cfg.P)
    dgamma = empty_double(cfg.N, cfg.P)
    agamma = empty_double(cfg.N, cfg.P)
    rows = empty_double(cfg.W)
    w1 = empty_double(cfg.N)
    w2 = empty_double(cfg.N)
    w3 = empty_double(cfg.N)
    w4 = empty_double(cfg.N)
    observer_predict(cfg.OBSERVER, cfg.OBS_ZOH, s.z_post, applied, vals, cfg.OBS_STEP, cfg.OBS_SUBSTEPS, cfg.N, cfg.PA, cfg.NA, x_post, x_next,
                     phi, gamma, xw, kx, ax, ps, dphi, aphi, gs, dgamma, agamma, rows, w1, w2, w3, w4, s.z_pred, s.J)
    if cfg.OBSERVER != 3:
        JP = empty(cfg.NA, cfg.NA)
        covariance_predict(s.J, s.P_post, cfg.OBS_Q, s.P_pred, JP, cfg.NA)


def step(s, inp, out):
    """One sample: measure, estimate, the input (law with its guards, or PD), the D/A.

    Parameters
    ----------
    s : dt_state
        The controller's state (updated).
    inp : dt_inputs
        Sensors of sample k and y_m(k), ..., y_m(k+g).
    out : dt_outputs
        Written: u(k), the held flag, the estimates, the D/A code and torque, the state the law read.
    """
    xs = empty(cfg.N)
    if cfg.TESTBED == 1:
        measure_testbed(s, inp, xs)
    else:
        for i in range(cfg.N):
            xs[i] = R(inp.x[i])
    xl = empty(cfg.N)  # the state the law reads: the measurement, or the observer's estimate
    seen = empty(cfg.N)  # the state the estimator reads
    for i in range(cfg.N):
        xl[i] = xs[i]
        seen[i] = xs[i]
    if cfg.OBSERVER != 0:
        observe(s, xs, xl, seen)
    if cfg.ESTIMATOR != 0:
        if s.k > 0:
            estimate(s, seen)
            if cfg.OBSERVER != 0:
                for j in range(cfg.P):
                    s.theta_d[j] = D(s.theta[j])
    ym = empty(cfg.G + 1)
    for i in range(cfg.G + 1):
        ym[i] = R(inp.y_m[i])
    held = empty_long(1)
    held[0] = 0
    if cfg.CONTROLLER == 2:
        y = empty(1)
        error = empty(1)
        u = pd_input(xl, ym[0], cfg.NOMINAL, s.error_prev, s.k == 0, cfg.KP, cfg.KD, cfg.PERIOD, y, error)
        s.error_prev = error[0]
    else:
        cv = empty(cfg.V)
        for i in range(cfg.V):
            cv[i] = cfg.NOMINAL[i]
        if cfg.CONTROLLER != 1:
            for j in range(cfg.P):
                cv[cfg.UNKNOWN[j]] = s.theta[j]
        xi = empty(cfg.G)
        ab = empty(2)
        u = linearizing_input(xl, ym, cv, cfg.ALPHA, s.u_prev, cfg.G, cfg.AFFINE, xi, ab, held)
    out.u = D(u)
    out.held = held[0]
    s.held_steps = s.held_steps + held[0]
    if cfg.TESTBED == 1:
        code = dac_code(D(u), cfg.NMPV, cfg.LSB, cfg.DAC_LOW, cfg.DAC_HIGH)
        torque = dac_torque(code, cfg.LSB, cfg.AMP_GAIN, cfg.AMP_LIMIT, cfg.GEAR_KT)
        if cfg.DELAY == 1:
            out.dac_code = s.pending_code
            out.torque = s.pending
            s.pending_code = code
            s.pending = torque
        else:
            out.dac_code = code
            out.torque = torque
    else:
        out.dac_code = 0.0
        out.torque = D(u)
    s.u_applied_prev = out.torque
    s.u_prev = u
    if cfg.OBSERVER != 0:
        predict(s, out.torque)
    for i in range(cfg.N):
        s.x_prev[i] = seen[i]
        out.x_seen[i] = D(xl[i])
    for j in range(cfg.P):
        out.theta[j] = D(s.theta[j])
    s.k = s.k + 1
