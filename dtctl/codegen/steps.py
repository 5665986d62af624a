"""The controller side of a scenario, written in the restricted step style and transpiled to C.

REMAINING DUPLICATION: these functions are a faithful port of today's
controller arithmetic (``dtctl/sim/controllers.py``, ``estimators.py``,
``testbed.py``'s float32 copies and sensor processing, as the numpy engine
``dtctl/sim/engine.py`` sequences them), written because the one definition
of the closed loop (``dtctl/sim/step/``, issue 12) had not landed when this
generator was written.  When it lands, :mod:`dtctl.codegen.generate`
transpiles those functions instead and this module goes.

Names the transpiler resolves (:mod:`dtctl.codegen.transpile`): ``cfg.NAME``
compile-time constants of the scenario; ``s``, ``inp``, ``out`` the state,
inputs and outputs structs; ``model_<name>(x, u, xn, v, out)`` the case's
model functions; ``F(0.5)`` a ``dt_real`` literal, ``R(x)``/``D(x)`` casts.
Every operation is the one the numpy engine performs, in its order and
precision: the float32 board computes the law, the regressor and RLS in
``dt_real`` = float32 and solves RLS's small system in double (numpy's
``linalg.solve`` of float32 arrays does), the D/A chain and the projection
estimator in double.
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
    """The board's state at this sample: unwrapped encoder, camera scaling, velocity filters (section 6.1)."""
    change = (inp.encoder_register - s.reg_prev + cfg.HALF) % cfg.MODULUS - cfg.HALF
    total = s.total + change
    hub = R(total) * cfg.ENC_RES
    mode = R(inp.camera_code) * cfg.CAM_RES
    xs[cfg.HUB] = hub
    xs[cfg.MODE] = mode
    for j in range(cfg.M):
        now = select(cfg.POS_IS_HUB[j] == 1, hub, mode)
        before = select(s.k == 0, now, s.filt_prev[j])
        last = select(s.k == 0, F(0.0), s.filt_out[j])
        value = cfg.FGAIN[j] * (now - before) + cfg.FPOLE[j] * last
        xs[cfg.VEL_COL[j]] = value
        s.filt_prev[j] = now
        s.filt_out[j] = value
    s.reg_prev = inp.encoder_register
    s.total = total


def solve_double(S: "double[R*R]", M: "double[R*C1]"):
    """S X = M in double by LU with partial pivoting, as LAPACK's dgesv: M becomes X (reciprocal pivots)."""
    for c in range(cfg.R):
        pivot = c
        best = fabs(S[c * cfg.R + c])
        for i in range(c + 1, cfg.R):
            if fabs(S[i * cfg.R + c]) > best:
                pivot = i
                best = fabs(S[i * cfg.R + c])
        if pivot != c:
            for j in range(cfg.R):
                S[c * cfg.R + j], S[pivot * cfg.R + j] = S[pivot * cfg.R + j], S[c * cfg.R + j]
            for j in range(cfg.C1):
                M[c * cfg.C1 + j], M[pivot * cfg.C1 + j] = M[pivot * cfg.C1 + j], M[c * cfg.C1 + j]
        inverse = 1.0 / S[c * cfg.R + c]
        for i in range(c + 1, cfg.R):
            factor = S[i * cfg.R + c] * inverse
            for j in range(c + 1, cfg.R):
                S[i * cfg.R + j] = S[i * cfg.R + j] - factor * S[c * cfg.R + j]
            for j in range(cfg.C1):
                M[i * cfg.C1 + j] = M[i * cfg.C1 + j] - factor * M[c * cfg.C1 + j]
    for i in range(cfg.R - 1, -1, -1):
        inverse = 1.0 / S[i * cfg.R + i]
        for j in range(cfg.C1):
            acc = M[i * cfg.C1 + j]
            for k in range(i + 1, cfg.R):
                acc = acc - S[i * cfg.R + k] * M[k * cfg.C1 + j]
            M[i * cfg.C1 + j] = acc * inverse


def rls_update(theta: "double[P]", Pm: "double[P*P]", psi: "real[R*P]", obs: "real[R]"):
    """One RLS step (eqs 2.8-2.9) in dt_real: S = Psi' P Psi + R, theta += P Psi S^-1 e, P -= P Psi S^-1 Psi' P, symmetrized."""
    th = empty(cfg.P)
    Pr = empty(cfg.P, cfg.P)
    for i in range(cfg.P):
        th[i] = R(theta[i])
        for j in range(cfg.P):
            Pr[i * cfg.P + j] = R(Pm[i * cfg.P + j])
    P_psi = empty(cfg.P, cfg.R)
    for i in range(cfg.P):
        for j in range(cfg.R):
            acc = Pr[i * cfg.P] * psi[j * cfg.P]
            for k in range(1, cfg.P):
                acc = acc + Pr[i * cfg.P + k] * psi[j * cfg.P + k]
            P_psi[i * cfg.R + j] = acc
    S = empty_double(cfg.R, cfg.R)
    M = empty_double(cfg.R, cfg.C1)
    for i in range(cfg.R):
        for j in range(cfg.R):
            acc = psi[i * cfg.P] * P_psi[j]
            for k in range(1, cfg.P):
                acc = acc + psi[i * cfg.P + k] * P_psi[k * cfg.R + j]
            S[i * cfg.R + j] = D(acc + cfg.RW[i * cfg.R + j])
        prediction = psi[i * cfg.P] * th[0]
        for k in range(1, cfg.P):
            prediction = prediction + psi[i * cfg.P + k] * th[k]
        M[i * cfg.C1] = D(obs[i] - prediction)
        for j in range(cfg.P):
            M[i * cfg.C1 + 1 + j] = D(P_psi[j * cfg.R + i])
    solve_double(S, M)
    for i in range(cfg.P):
        acc = P_psi[i * cfg.R] * R(M[0])
        for j in range(1, cfg.R):
            acc = acc + P_psi[i * cfg.R + j] * R(M[j * cfg.C1])
        theta[i] = D(th[i] + acc)
    Pn = empty(cfg.P, cfg.P)
    for i in range(cfg.P):
        for j in range(cfg.P):
            acc = P_psi[i * cfg.R] * R(M[1 + j])
            for k in range(1, cfg.R):
                acc = acc + P_psi[i * cfg.R + k] * R(M[k * cfg.C1 + 1 + j])
            Pn[i * cfg.P + j] = Pr[i * cfg.P + j] - acc
    for i in range(cfg.P):
        for j in range(cfg.P):
            Pm[i * cfg.P + j] = D(F(0.5) * (Pn[i * cfg.P + j] + Pn[j * cfg.P + i]))


def projection_update(theta: "double[P]", psi: "real[R*P]", y: "real"):
    """theta -= a psi (psi' theta - y) / (c + psi' psi) (eq 5.14), in double as the numpy engine."""
    prediction = D(psi[0]) * theta[0]
    norm = D(psi[0]) * D(psi[0])
    for j in range(1, cfg.P):
        prediction = prediction + D(psi[j]) * theta[j]
        norm = norm + D(psi[j]) * D(psi[j])
    scale = cfg.GAIN_A * (prediction - D(y)) / (cfg.OFFSET_C + norm)
    for j in range(cfg.P):
        theta[j] = theta[j] - scale * D(psi[j])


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
    if usable == 1:
        if cfg.ESTIMATOR == 1:
            rls_update(s.theta, s.Pm, psi, obs)
        else:
            projection_update(s.theta, psi, obs[0])


def step(s, inp, out):
    """One sample: measure, estimate, the input (law with its guards, or PD), the D/A."""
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
    held = 0
    if cfg.CONTROLLER == 2:
        seen = empty(1)
        model_output(xs, F(0.0), xs, cfg.NOMINAL, seen)
        error = seen[0] - ym[0]
        e = -error
        e_previous = select(s.k > 0, -s.error_prev, e)
        u = cfg.KP * e + cfg.KD * (e - e_previous) / cfg.PERIOD
        s.error_prev = error
    else:
        cv = empty(cfg.V)
        for i in range(cfg.V):
            cv[i] = cfg.NOMINAL[i]
        if cfg.CONTROLLER != 1:
            for j in range(cfg.P):
                cv[cfg.UNKNOWN[j]] = R(s.theta[j])
        xi = empty(cfg.G)
        model_xi(xs, F(0.0), xs, cv, xi)
        v = ym[cfg.G]
        for i in range(1, cfg.G + 1):
            v = v + cfg.ALPHA[i - 1] * (ym[cfg.G - i] - xi[cfg.G - i])
        ab = empty(2)
        if cfg.AFFINE == 1:
            model_law(xs, F(0.0), xs, cv, ab)
            bad = not (fabs(ab[1]) > cfg.SINGULAR * (F(1.0) + fabs(ab[0]) + fabs(v))) or not isfinite(ab[0])
            u = (v - ab[0]) / ab[1]
        else:
            u = s.u_prev
            for _ in range(cfg.NEWTON_ITERATIONS):
                model_y_ahead(xs, u, xs, cv, ab)
                u = u - (ab[0] - v) / ab[1]
            model_y_ahead(xs, u, xs, cv, ab)
            bad = not (fabs(ab[0] - v) <= cfg.NEWTON_TOL * (F(1.0) + fabs(v))) or not isfinite(u)
        if bad:
            u = s.u_prev
            held = 1
    out.u = D(u)
    out.held = held
    s.held_steps = s.held_steps + held
    if cfg.TESTBED == 1:
        code = rint(D(u) / cfg.NMPV / cfg.LSB)
        code = select(code < cfg.DAC_LOW, cfg.DAC_LOW, select(code > cfg.DAC_HIGH, cfg.DAC_HIGH, code))
        current = cfg.AMP_GAIN * (code * cfg.LSB)
        current = select(current < -cfg.AMP_LIMIT, -cfg.AMP_LIMIT, select(current > cfg.AMP_LIMIT, cfg.AMP_LIMIT, current))
        torque = cfg.GEAR_KT * current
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
        out.theta[j] = s.theta[j]
    s.k = s.k + 1
