"""The m-input control laws, written once (restricted scalar style, docs/architecture.md; issue 17).

The m-input generalization of :mod:`dtctl.sim.step.law`:

* external input per channel (eq 2.14 per output):
  v_i = y_m,i(k+g_i) + sum_s alpha_i,s (y_m,i(k+g_i-s) - y_hat_i(k+g_i-s));
* certainty-equivalence decoupling law u = D_hat(x)^-1 (v_hat - A_hat(x)),
  solved through the normal equations N = D' D (symmetric positive
  semidefinite) factored as L D L' without pivoting, as the RLS solve of
  :mod:`dtctl.sim.step.estimators`;
* the singular-gain guard generalized to a condition estimate: the input is
  held at u_prev when min_i d_i <= DECOUPLING_RCOND max_i N_ii (d_i the L D L'
  pivots of N) or A_hat is not finite.  For N = D'D, min d_i / max N_ii lies
  between 1/cond(N) = 1/cond(D)^2 and 1 and is 0 exactly when D is singular,
  so the guard holds every singular D and every D with cond(D) above about
  DECOUPLING_RCOND^(-1/2); it may pass a D a little worse than that;
* PD per joint: u_i = kp_i e_i + kd_i (e_i(k) - e_i(k-1))/T, e = y_m - y.

Layouts (one run; the numpy backend adds a trailing batch axis): ``xi``
flat, output by output (sum g_i); ``alpha`` flat the same way; ``ym`` flat,
output i holding y_m,i(k), ..., y_m,i(k+g_i) (sum (g_i + 1)); ``ad`` as
``model_law`` writes it for m inputs: A_1 .. A_m, then D row-major (m + m^2).
``degrees`` is an integer array shared by the runs.
"""

from __future__ import annotations

# Names read from the backend namespace (dtctl.sim.step.lang, plus DECOUPLING_RCOND of
# dtctl.sim.step.constants): F, select, either, negate, fabs, isfinite, DECOUPLING_RCOND, spd_solve (dtctl.sim.step.estimators), model_xi,
# model_law, model_output.
# ruff: noqa: F821

__all__ = ["decoupling_input", "joint_pd_input", "mimo_external_input"]


def mimo_external_input(xi, ym, alpha, degrees, m, v):
    """v_i = y_m,i(k+g_i) + sum_{s=1..g_i} alpha_i,s (y_m,i(k+g_i-s) - xi_i,(g_i-s)) for every output.

    Parameters
    ----------
    xi : array, shape (sum g,)
    ym : array, shape (sum (g + 1),)
    alpha : array, shape (sum g,)
    degrees : int array, shape (m,)
    m : int
    v : array, shape (m,)
        Output.

    Returns
    -------
    None
    """
    xo = 0
    yo = 0
    for i in range(m):
        g = degrees[i]
        s = ym[yo + g]
        for j in range(1, g + 1):
            s = s + alpha[xo + j - 1] * (ym[yo + g - j] - xi[xo + g - j])
        v[i] = s
        xo = xo + g
        yo = yo + g + 1
    return None


def decoupling_input(x, ym, cv, alpha, u_prev, degrees, m, xi, ad, v, N, w, u, held):
    """u = D_hat^-1 (v_hat - A_hat), held at ``u_prev`` when D_hat is (nearly) singular.

    Parameters
    ----------
    x : array, shape (n,)
        The state the controller sees.
    ym : array, shape (sum (g + 1),)
    cv : array, shape (V,)
        The controller's values (estimates in the unknown columns).
    alpha : array, shape (sum g,)
    u_prev : array, shape (m,)
    degrees : int array, shape (m,)
    m : int
    xi, ad, v, N, w : arrays, shapes (sum g,), (m + m^2,), (m,), (m, m), (m, 1) (w: a right-hand side column, as spd_solve takes it)
        Workspaces.
    u : array, shape (m,)
        Output: the input.
    held : bool array, shape (1,)
        Output: whether the input was held.

    Returns
    -------
    None
    """
    model_xi(x, u_prev, x, cv, xi)
    mimo_external_input(xi, ym, alpha, degrees, m, v)
    model_law(x, u_prev, x, cv, ad)
    bad = negate(isfinite(ad[0]))
    for i in range(1, m):
        bad = either(bad, negate(isfinite(ad[i])))
    # w = D' (v - A), N = D' D
    for i in range(m):
        s = F(0.0)
        for k in range(m):
            s = s + ad[m + k * m + i] * (v[k] - ad[k])
        w[i, 0] = s
        for j in range(m):
            s = F(0.0)
            for k in range(m):
                s = s + ad[m + k * m + i] * ad[m + k * m + j]
            N[i, j] = s
    top = N[0, 0]
    for i in range(1, m):
        top = select(N[i, i] > top, N[i, i], top)
    # w <- N^-1 w by the one definition's L D L' solve (N keeps D on its diagonal)
    spd_solve(N, w, m, 1)
    low = N[0, 0]
    for i in range(1, m):
        low = select(N[i, i] < low, N[i, i], low)
    hold = either(negate(low > F(DECOUPLING_RCOND) * top), bad)
    for i in range(m):
        u[i] = select(hold, u_prev[i], w[i, 0])
    held[0] = hold
    return None


def joint_pd_input(x, ym_now, cv, error_prev, first, kp, kd, period, m, y, error, u):
    """u_i = kp_i e_i + kd_i (e_i - e_prev_i)/T with e = y_m - h(x) per joint.

    Parameters
    ----------
    x : array, shape (n,)
    ym_now : array, shape (m,)
        y_m,i(k).
    cv : array, shape (V,)
    error_prev : array, shape (m,)
        The previous sample's y - y_m (ignored at the first sample).
    first : bool
        The first sample (e_prev = e).
    kp, kd : arrays, shape (m,)
    period : scalar
    m : int
    y : array, shape (m,)
        Workspace.
    error : array, shape (m,)
        Output: y - y_m of this sample.
    u : array, shape (m,)
        Output: the input.

    Returns
    -------
    None
    """
    model_output(x, u, x, cv, y)
    for i in range(m):
        seen = y[i] - ym_now[i]
        e = -seen
        e_prev = -error_prev[i]
        if first:
            e_prev = e
        error[i] = seen
        u[i] = kp[i] * e + kd[i] * (e - e_prev) / period
    return None
