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
    """The estimator on the transition k-1 -> k as the controller measured it, skipped on non-finite data."""
    obs = empty(cfg.R)
    psi = empty(cfg.R, cfg.P)
    applied = R(s.u_applied_prev)
    model_observation(s.x_prev, applied, xs, cfg.NOMINAL, obs)
    model_regressor(s.x_prev, applied, xs, cfg.NOMINAL, psi)
    usable = 1
    for i in range(cfg.R):
        if not isfinite(obs[i]):
            usable = 0
    for i in range(cfg.R * cfg.P):
        if not isfinite(psi[i]):
            usable = 0
    if cfg.ESTIMATOR == 1:
        P_psi = empty(cfg.P, cfg.R)
        S = empty(cfg.R, cfg.R)
        M = empty(cfg.R, cfg.C1)
        rls_update(s.theta, s.Pm, psi, obs, cfg.RW, cfg.P, cfg.R, P_psi, S, M, usable)
    else:
        projection_update(s.theta, psi, obs[0], cfg.GAIN_A, cfg.OFFSET_C, cfg.P, usable)


def step(s, inp, out):
    """One sample: measure, estimate, the input (law with its guards, or PD), the D/A.

    Parameters
    ----------
    s : dt_state
        The controller's state (updated).
    inp : dt_inputs
        Sensors of sample k and y_m(k), ..., y_m(k+g).
    out : dt_outputs
        Written: u(k), the held flag, the estimates, the D/A code and torque.
    """
    xs = empty(cfg.N)
    if cfg.TESTBED == 1:
        measure_testbed(s, inp, xs)
    else:
        for i in range(cfg.N):
            xs[i] = R(inp.x[i])
    if cfg.ESTIMATOR != 0:
        if s.k > 0:
            estimate(s, xs)
    ym = empty(cfg.G + 1)
    for i in range(cfg.G + 1):
        ym[i] = R(inp.y_m[i])
    held = empty_long(1)
    held[0] = 0
    if cfg.CONTROLLER == 2:
        y = empty(1)
        error = empty(1)
        u = pd_input(xs, ym[0], cfg.NOMINAL, s.error_prev, s.k == 0, cfg.KP, cfg.KD, cfg.PERIOD, y, error)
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
        u = linearizing_input(xs, ym, cv, cfg.ALPHA, s.u_prev, cfg.G, cfg.AFFINE, xi, ab, held)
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
    for i in range(cfg.N):
        s.x_prev[i] = xs[i]
        out.x_seen[i] = D(xs[i])
    for j in range(cfg.P):
        out.theta[j] = D(s.theta[j])
    s.k = s.k + 1
