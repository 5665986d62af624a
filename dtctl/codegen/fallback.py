"""The controller components in the step style, for a tree without ``dtctl.sim.step``.

REMAINING DUPLICATION (to remove): the one definition of the closed loop's
components is ``dtctl/sim/step/`` (issue 12, the ``loop`` branch); when it is
importable, :mod:`dtctl.codegen.generate` transpiles ITS ``law`` and
``estimators`` functions and this module is not used.  Without it, these are
the same components with the same signatures, doing the arithmetic of the
numpy engine of that tree (``dtctl/sim/controllers.py``, ``estimators.py``,
``testbed.py``): RLS's small system solved in double by LU with partial
pivoting as LAPACK's ``dgesv`` (numpy's ``linalg.solve`` of float32 arrays
solves in double), the projection in double.
"""

from __future__ import annotations

# ruff: noqa: F821 - F, D, R, select, either, negate, fabs, isfinite, model_*, the constants: the step language's names

__all__ = ["external_input", "linearizing_input", "pd_input", "pd_law", "projection_update", "rls_update"]


def external_input(xi, ym, alpha, g):
    """v_hat = y_m(k+g) + sum_i alpha_i (y_m(k+g-i) - xi_(g-i)) (eq 2.14).

    Parameters
    ----------
    xi : array (g,)
    ym : array (g + 1,)
    alpha : array (g,)
    g : int

    Returns
    -------
    scalar
    """
    v = ym[g]
    for i in range(1, g + 1):
        v = v + alpha[i - 1] * (ym[g - i] - xi[g - i])
    return v


def linearizing_input(x, ym, cv, alpha, u_prev, g, affine, xi, ab, held):
    """The linearizing input (affine law or Newton inversion), the previous input held when singular.

    Parameters
    ----------
    x : array (n,)
    ym : array (g + 1,)
    cv : array (V,)
    alpha : array (g,)
    u_prev : scalar
    g : int
    affine : int
    xi, ab : arrays (g,), (2,)
        Workspaces.
    held : array (1,)
        Output: 1 when held.

    Returns
    -------
    scalar
    """
    model_xi(x, F(0.0), x, cv, xi)
    v = external_input(xi, ym, alpha, g)
    if affine:
        model_law(x, F(0.0), x, cv, ab)
        hold = either(negate(fabs(ab[1]) > F(SINGULAR_GAIN) * (F(1.0) + fabs(ab[0]) + fabs(v))), negate(isfinite(ab[0])))
        u = (v - ab[0]) / ab[1]
    else:
        u = u_prev
        for _ in range(NEWTON_ITERATIONS):
            model_y_ahead(x, u, x, cv, ab)
            u = u - (ab[0] - v) / ab[1]
        model_y_ahead(x, u, x, cv, ab)
        hold = either(negate(fabs(ab[0] - v) <= F(NEWTON_TOLERANCE) * (F(1.0) + fabs(v))), negate(isfinite(u)))
    held[0] = hold
    return select(hold, u_prev, u)


def pd_law(e, e_prev, kp, kd, period):
    """u = kp e + kd (e - e_prev)/T.

    Parameters
    ----------
    e, e_prev, kp, kd, period : scalar

    Returns
    -------
    scalar
    """
    return kp * e + kd * (e - e_prev) / period


def pd_input(x, y_m, cv, error_prev, first, kp, kd, period, y, error):
    """PD on e = y_m - h(x) at the controller's values.

    Parameters
    ----------
    x : array (n,)
    y_m : scalar
    cv : array (V,)
    error_prev : scalar
    first : int
    kp, kd, period : scalar
    y : array (1,)
        Workspace.
    error : array (1,)
        Output: h(x) - y_m.

    Returns
    -------
    scalar
    """
    model_output(x, F(0.0), x, cv, y)
    seen = y[0] - y_m
    e = -seen
    e_prev = select(first, e, -error_prev)
    error[0] = seen
    return pd_law(e, e_prev, kp, kd, period)


def rls_update(theta, P, psi, Y, R, p, r, P_psi, S, M, active):
    """One RLS step (eqs 2.8-2.9) in place; the system S X = M solved in double (as dgesv).

    Parameters
    ----------
    theta : array (p,)
    P : array (p, p)
    psi : array (r * p,)
    Y : array (r,)
    R : array (r, r)
    p, r : int
    P_psi, S, M : arrays (p, r), (r, r), (r, 1 + p)
        Workspaces.
    active : int

    Returns
    -------
    None
    """
    for i in range(p):
        for j in range(r):
            s = P[i, 0] * psi[j * p]
            for k in range(1, p):
                s = s + P[i, k] * psi[j * p + k]
            P_psi[i, j] = s
    Sd = empty_double(cfg.R, cfg.R)
    Md = empty_double(cfg.R, cfg.C1)
    for i in range(r):
        for j in range(r):
            s = psi[i * p] * P_psi[0, j]
            for k in range(1, p):
                s = s + psi[i * p + k] * P_psi[k, j]
            S[i, j] = s + R[i, j]
            Sd[i * r + j] = D(S[i, j])
        s = psi[i * p] * theta[0]
        for k in range(1, p):
            s = s + psi[i * p + k] * theta[k]
        M[i, 0] = Y[i] - s
        Md[i * (1 + p)] = D(M[i, 0])
        for j in range(p):
            M[i, 1 + j] = P_psi[j, i]
            Md[i * (1 + p) + 1 + j] = D(M[i, 1 + j])
    for c in range(r):
        pivot = c
        best = fabs(Sd[c * r + c])
        for i in range(c + 1, r):
            if fabs(Sd[i * r + c]) > best:
                pivot = i
                best = fabs(Sd[i * r + c])
        if pivot != c:
            for j in range(r):
                Sd[c * r + j], Sd[pivot * r + j] = Sd[pivot * r + j], Sd[c * r + j]
            for j in range(1 + p):
                Md[c * (1 + p) + j], Md[pivot * (1 + p) + j] = Md[pivot * (1 + p) + j], Md[c * (1 + p) + j]
        inverse = 1.0 / Sd[c * r + c]
        for i in range(c + 1, r):
            factor = Sd[i * r + c] * inverse
            for j in range(c + 1, r):
                Sd[i * r + j] = Sd[i * r + j] - factor * Sd[c * r + j]
            for j in range(1 + p):
                Md[i * (1 + p) + j] = Md[i * (1 + p) + j] - factor * Md[c * (1 + p) + j]
    for i in range(r - 1, -1, -1):
        inverse = 1.0 / Sd[i * r + i]
        for j in range(1 + p):
            acc = Md[i * (1 + p) + j]
            for k in range(i + 1, r):
                acc = acc - Sd[i * r + k] * Md[k * (1 + p) + j]
            Md[i * (1 + p) + j] = acc * inverse
    for i in range(r):
        for j in range(1 + p):
            M[i, j] = R(Md[i * (1 + p) + j])
    for i in range(p):
        s = P_psi[i, 0] * M[0, 0]
        for j in range(1, r):
            s = s + P_psi[i, j] * M[j, 0]
        theta[i] = select(active, theta[i] + s, theta[i])
    for i in range(p):
        for j in range(p):
            s = P_psi[i, 0] * M[0, 1 + j]
            for k in range(1, r):
                s = s + P_psi[i, k] * M[k, 1 + j]
            P[i, j] = select(active, P[i, j] - s, P[i, j])
    for i in range(p):
        for j in range(i, p):
            a = F(0.5) * (P[i, j] + P[j, i])
            P[i, j] = select(active, a, P[i, j])
            P[j, i] = select(active, a, P[j, i])
    return None


def projection_update(theta, psi, y, a, c, p, active):
    """theta -= a psi (psi' theta - y) / (c + psi' psi) (eq 5.14), in double as that numpy engine.

    Parameters
    ----------
    theta : array (p,)
    psi : array (p,) or longer
    y, a, c : scalar
    p : int
    active : int

    Returns
    -------
    None
    """
    prediction = D(psi[0]) * D(theta[0])
    norm2 = D(psi[0]) * D(psi[0])
    for j in range(1, p):
        prediction = prediction + D(psi[j]) * D(theta[j])
        norm2 = norm2 + D(psi[j]) * D(psi[j])
    scale = D(a) * (prediction - D(y)) / (D(c) + norm2)
    for j in range(p):
        theta[j] = select(active, R(D(theta[j]) - scale * D(psi[j])), theta[j])
    return None
