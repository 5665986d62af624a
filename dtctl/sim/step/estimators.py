"""The parameter estimators, written once (restricted scalar style, docs/architecture.md).

Multi-output RLS (thesis eqs 2.8-2.9) on Y = Psi' theta, Psi' of shape (r, p)::

    S = Psi' P Psi + R,  theta += P Psi S^-1 (Y - Psi' theta),  P -= P Psi S^-1 Psi' P,  P = (P + P')/2

with S (symmetric positive definite) factored as L D L' (no pivoting, no
square root: for r = 1 the solve is one division).  The normalized projection
algorithm (eq 5.14 with d = 1): theta -= a psi (psi' theta - y) / (c + psi' psi).

Runs with ``active`` false keep theta and P bit for bit (their data may be NaN).

The options of that one RLS (issue 15) are a step after it, :func:`rls_options`:
a forgetting factor lambda (P <- P / lambda) and covariance resetting (P <- P0
where trace P < a threshold); with lambda = 1 and no threshold it is skipped.
"""

from __future__ import annotations

# Names read from the backend namespace: F, select, both, isfinite, model_observation, model_regressor,
# regressor_lowpass (dtctl.sim.step.observers) (and spd_solve: this module's, or the
# numpy float32 backend's LAPACK solve, see dtctl.sim.step.lang.numpy_namespace).
# ruff: noqa: F821

__all__ = ["estimator_step", "projection_update", "rls_options", "rls_update", "spd_solve"]


def rls_update(theta, P, psi, Y, R, p, r, P_psi, S, M, active):
    """One RLS step (eqs 2.8-2.9) in place.

    Parameters
    ----------
    theta : array, shape (p,)
        Estimates (updated).
    P : array, shape (p, p)
        Covariance (updated, symmetrized).
    psi : array, shape (r * p,)
        Psi' row-major (as ``model_regressor`` writes it).
    Y : array, shape (r,)
        Observations.
    R : array, shape (r, r)
        Output weight (symmetric positive definite; shared by the runs).
    p, r : int
    P_psi, S, M : arrays, shapes (p, r), (r, r), (r, 1 + p)
        Workspaces.
    active : bool
        Update this run (else theta and P are kept).

    Returns
    -------
    None
    """
    for i in range(p):
        for j in range(r):
            s = F(0.0)
            for k in range(p):
                s = s + P[i, k] * psi[j * p + k]
            P_psi[i, j] = s
    for i in range(r):
        for j in range(r):
            s = F(0.0)
            for k in range(p):
                s = s + psi[i * p + k] * P_psi[k, j]
            S[i, j] = s + R[i, j]
        s = F(0.0)
        for k in range(p):
            s = s + psi[i * p + k] * theta[k]
        M[i, 0] = Y[i] - s
        for j in range(p):
            M[i, 1 + j] = P_psi[j, i]
    spd_solve(S, M, r, 1 + p)
    for i in range(p):
        s = F(0.0)
        for j in range(r):
            s = s + P_psi[i, j] * M[j, 0]
        theta[i] = select(active, theta[i] + s, theta[i])
    for i in range(p):
        for j in range(p):
            s = F(0.0)
            for k in range(r):
                s = s + P_psi[i, k] * M[k, 1 + j]
            P[i, j] = select(active, P[i, j] - s, P[i, j])
    for i in range(p):
        for j in range(i, p):
            a = F(0.5) * (P[i, j] + P[j, i])
            P[i, j] = select(active, a, P[i, j])
            P[j, i] = select(active, a, P[j, i])
    return None


def rls_options(P, P0, forgetting, reset_trace, p, active):
    """The RLS options after :func:`rls_update`: P <- P / forgetting, then P <- P0 where trace P < reset_trace.

    With the update of :func:`rls_update` this is RLS with forgetting factor
    lambda = ``forgetting`` (P+ = (P - P Psi S^-1 Psi' P) / lambda) and
    covariance resetting (``reset_trace`` = 0: never).

    Parameters
    ----------
    P : array, shape (p, p)
        Covariance (updated).
    P0 : array, shape (p, p)
        The covariance a reset returns to.
    forgetting : scalar
        lambda in (0, 1] (checked by the caller).
    reset_trace : scalar
        The trace below which P is reset (0: never).
    p : int
    active : bool
        Apply to this run (else P is kept).

    Returns
    -------
    None
    """
    trace = F(0.0)
    for i in range(p):
        trace = trace + P[i, i]
    trace = trace / forgetting
    reset = both(active, trace < reset_trace)
    for i in range(p):
        for j in range(p):
            scaled = select(active, P[i, j] / forgetting, P[i, j])
            P[i, j] = select(reset, P0[i, j], scaled)
    return None


def projection_update(theta, psi, y, a, c, p, active):
    """theta -= a psi (psi' theta - y) / (c + psi' psi) (eq 5.14), in place.

    Parameters
    ----------
    theta : array, shape (p,)
    psi : array, shape (p,) or longer
        The regressor (the first row of Psi').
    y : scalar
        The observation.
    a, c : scalar
        Gain 0 < a < 2 and offset c > 0 (eq 5.24; checked by the caller).
    p : int
    active : bool

    Returns
    -------
    None
    """
    prediction = F(0.0)
    norm2 = F(0.0)
    for j in range(p):
        prediction = prediction + psi[j] * theta[j]
        norm2 = norm2 + psi[j] * psi[j]
    scale = a * (prediction - y) / (c + norm2)
    for j in range(p):
        theta[j] = select(active, theta[j] - scale * psi[j], theta[j])
    return None


def spd_solve(S, M, r, c):
    """M <- S^-1 M for a symmetric positive definite S (r, r), by S = L D L' in place (no pivoting, no sqrt).

    Parameters
    ----------
    S : array, shape (r, r)
        Overwritten by D (diagonal) and L (unit lower, below it).
    M : array, shape (r, c)
        Right-hand sides, overwritten by the solution.
    r, c : int

    Returns
    -------
    None
    """
    for j in range(r):
        d = S[j, j]
        for k in range(j):
            d = d - S[j, k] * S[j, k] * S[k, k]
        S[j, j] = d
        for i in range(j + 1, r):
            s = S[i, j]
            for k in range(j):
                s = s - S[i, k] * S[j, k] * S[k, k]
            S[i, j] = s / d
    for col in range(c):
        for i in range(r):
            s = M[i, col]
            for k in range(i):
                s = s - S[i, k] * M[k, col]
            M[i, col] = s
        for i in range(r):
            M[i, col] = M[i, col] / S[i, i]
        for i in range(r - 1, -1, -1):
            s = M[i, col]
            for k in range(i + 1, r):
                s = s - S[k, i] * M[k, col]
            M[i, col] = s
    return None


def estimator_step(code, lowpass, options, x_prev, u, x, values, obs, psi, theta, P, R, P_psi, S, M, P0, forgetting, reset_trace,
                   first, second, pole, gain, offset, p, r):
    """One estimator update on the transition (x_prev, u) -> x: the observation and regressor, the
    filtered regressor when asked, RLS (with its options) or the projection; skipped on non-finite data.

    The compiled kernels' sequence (the numpy engine makes the same calls on a batch).

    Parameters
    ----------
    code : int
        1 RLS, 2 the projection (:data:`dtctl.sim.registry.ESTIMATORS`).
    lowpass, options : bool
        The filtered regressor (``regressor_lowpass``); forgetting / resetting (``rls_options``).
    x_prev, x : arrays, shape (n,)
        The measured (or estimated) states at the transition's ends.
    u : scalar
        The input the plant received over it.
    values : array, shape (V,)
        The controller's nominal values.
    obs, psi : arrays, shapes (r,), (r p,)
        Workspaces (written: the observation and Psi' row-major, filtered when asked).
    theta, P : arrays, shapes (p,), (p, p)
        Updated.
    R, P_psi, S, M : arrays
        ``rls_update``'s weight and workspaces.
    P0 : array, shape (p, p)
        The covariance resetting's matrix.
    forgetting, reset_trace : scalars
    first, second : arrays, shape (r + r p,)
        The low-pass sections' states.
    pole, gain, offset : scalars
        The low-pass pole; the projection's a and c.
    p, r : int

    Returns
    -------
    None
    """
    model_observation(x_prev, u, x, values, obs)
    model_regressor(x_prev, u, x, values, psi)
    usable = isfinite(obs[0])
    for i in range(1, r):
        usable = both(usable, isfinite(obs[i]))
    for i in range(r * p):
        usable = both(usable, isfinite(psi[i]))
    if lowpass:  # a skipped sample enters the filters as zeros
        for i in range(r):
            obs[i] = select(usable, obs[i], F(0.0))
        for i in range(r * p):
            psi[i] = select(usable, psi[i], F(0.0))
        regressor_lowpass(obs, psi, first, second, pole, r, r * p)
    if code == 1:
        rls_update(theta, P, psi, obs, R, p, r, P_psi, S, M, usable)
        if options:
            rls_options(P, P0, forgetting, reset_trace, p, usable)
    else:
        projection_update(theta, psi, obs[0], gain, offset, p, usable)
    return None
