"""The whole closed loop of a run in C: the plant side and the driver, in the restricted step style.

:mod:`dtctl.codegen.steps` is the board's side (what ``dtctl codegen`` writes for
a DSP). With ``generate_controller(..., loop=True)`` this module's
:func:`run_loop` is transpiled beside it: per sample the emulated hardware
(``encoder_register``, ``camera_code`` with the sample's unit noise; off the
test-bed the exact state), the controller's ``step``, the metrics on the true
plant (``output_metrics``), the input (the D/A's torque on the test-bed) behind
the hold integrated by ``rk4_step`` in double (or the discrete map,
``discrete_step``), the divergence guard and the saturation counts. Every component is the one definition of
``dtctl/sim/step/``; this driver only sequences them, in the order of the
compiled kernel's loop (:func:`dtctl.sim.testbed_kernel._make_loop`), so that
a run gives what the numba kernel gives (``tests/test_codegen_loop.py``).

The driver reads the whole reference table and noise table of the run
(``cfg.YM`` = steps + g + 1 and ``cfg.NOISE`` = steps + 1 entries) and writes
the recorded rows (``cfg.ROWS`` of them: every ``cfg.EVERY`` samples; one
unused row when nothing is recorded).
"""

from __future__ import annotations

# ruff: noqa: F821 - cfg, s, sensors, out, F, D, select, empty_double, empty_long and the components are the step language's names


def run_loop(s, sensors, out, x: "double[NP]", theta_seen: "double[P]", ym: "double[YM]", noise: "double[NOISE]", errors: "double[2]",
             out_max: "double[Q1]", out_steady: "double[Q1]", counts: "long[4]", max_input: "double[1]",
             tr_x: "double[ROWS,N]", tr_y: "double[ROWS]", tr_u: "double[ROWS]", tr_theta: "double[ROWS,P]", tr_out: "double[ROWS,Q1]",
             tr_xhat: "double[ROWS,N]"):
    """Run steps 0..STEPS of one scenario (test-bed, ZOH or discrete plant); the sample it stopped at (-1: it did not).

    Parameters
    ----------
    s : dt_state
        The controller's state, initialized by ``init`` (updated).
    sensors, out : dt_inputs, dt_outputs
        Workspaces of the board's ``step``.
    x : double[NP]
        The plant's initial state (updated: the last state); a ``plant_case`` has its own
        (``cfg.NP`` states, of which ``cfg.VIEW`` are the controller's).
    theta_seen : double[P]
        theta0 (updated: the estimates shown, as the numpy engine shows them).
    ym, noise : double arrays
        y_m(0), ..., y_m(STEPS + G); the camera's unit noise of samples 0, ..., STEPS (unused off the test-bed).
    errors, out_max, out_steady, counts, max_input
        Written: max |e| and its steady-window max, the same per named output,
        [held, D/A at its limit, camera beyond its range, unused] sample counts, max |u|.
    tr_x, tr_y, tr_u, tr_theta, tr_out, tr_xhat
        Written: the recorded rows (NaN-filled by the caller).

    Returns
    -------
    long
    """
    xn = empty_double(cfg.NP)
    if cfg.ZOH == 1:  # RK4's workspaces (a structural branch: resolved when the code is generated)
        xs = empty_double(cfg.NP)
        k1 = empty_double(cfg.NP)
        k2 = empty_double(cfg.NP)
        k3 = empty_double(cfg.NP)
        k4 = empty_double(cfg.NP)
    y = empty_double(1)
    named = empty_double(cfg.Q1)
    errors[0] = 0.0
    errors[1] = 0.0
    for i in range(cfg.Q1):
        out_max[i] = 0.0
        out_steady[i] = 0.0
    for i in range(4):
        counts[i] = 0
    max_input[0] = 0.0
    u_prev = 0.0
    stopped = -1
    rows_done = 0
    until_record = 0  # samples to the next recorded one (k = 0, EVERY, 2 EVERY, ...)
    for k in range(cfg.STEPS + 1):
        # --- the hardware's readings of the link (the exact state off the test-bed), the board's step ---
        if cfg.TESTBED == 1:
            sensors.encoder_register = encoder_register(x[cfg.HUB], cfg.PER_TURN, cfg.TWO_PI, cfg.MODULUS)
            deflection = cfg.TIP * x[cfg.MODE]
            sensors.camera_code = camera_code(deflection, noise[k], cfg.NOISE_NEAR, cfg.NOISE_KNEE, cfg.NOISE_SPAN, cfg.NOISE_FAR,
                                              cfg.VOLTS_PER_METRE, cfg.ADC_LSB, cfg.ADC_LOW, cfg.ADC_HIGH)
        else:
            for i in range(cfg.N):
                sensors.x[i] = x[cfg.VIEW[i]]  # the plant states the controller knows
        for i in range(cfg.G + 1):
            sensors.y_m[i] = ym[k + i]
        step(s, sensors, out)
        if cfg.SHOW_THETA == 1:
            if cfg.JOINT == 1 or k > 0:  # theta0 as given until the first update (the joint EKF's from k = 0)
                for j in range(cfg.P):
                    theta_seen[j] = out.theta[j]
        # --- metrics and recording (the true link, double) -------------------------------------
        output_metrics(x, cfg.PV, ym[k], k >= cfg.STEADY_FROM, cfg.Q, y, named, errors, out_max, out_steady)
        recording = 0
        at = rows_done
        if cfg.EVERY > 0:
            if until_record == 0:
                recording = 1
                rows_done = rows_done + 1
                until_record = cfg.EVERY
            until_record = until_record - 1
        if recording == 1:
            for i in range(cfg.N):
                tr_x[at, i] = x[cfg.VIEW[i]]
                tr_xhat[at, i] = out.x_seen[i]
            tr_y[at] = y[0]
            for j in range(cfg.P):
                tr_theta[at, j] = theta_seen[j]
            for i in range(cfg.Q):
                tr_out[at, i] = named[i]
        if k == cfg.STEPS:
            if recording == 1:
                tr_u[at] = u_prev
            break
        # --- the board's input through the D/A (with the delay), the link behind the hold ---------
        u = out.u
        counts[0] = counts[0] + out.held
        applied = out.torque
        if cfg.ZOH == 1:
            rk4_step(x, applied, cfg.PV, cfg.H, cfg.SUBSTEPS, cfg.NP, xn, xs, k1, k2, k3, k4)
        else:
            discrete_step(x, applied, cfg.PV, xn)
        within = within_bound(xn, cfg.NP, u, cfg.BOUND)
        if recording == 1:
            tr_u[at] = u
        if not within:
            if isfinite(u):  # a diverged run's max |u| includes the step that crossed the guard (the engines' rule)
                max_input[0] = running_max(max_input[0], fabs(u))
            stopped = k
            break
        max_input[0] = running_max(max_input[0], fabs(u))
        if cfg.TESTBED == 1:
            if dac_at_limit(applied, cfg.NMPV, cfg.LSB, cfg.DAC_LOW, cfg.DAC_HIGH, cfg.AMP_GAIN, cfg.AMP_LIMIT):
                counts[1] = counts[1] + 1
            if camera_beyond_range(deflection, cfg.CAMERA_RANGE):
                counts[2] = counts[2] + 1
        for i in range(cfg.NP):
            x[i] = xn[i]
        u_prev = u
    return stopped
