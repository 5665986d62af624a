"""The control laws, written once (restricted scalar style, docs/architecture.md).

Certainty-equivalence feedback linearization (thesis eqs 2.14, 3.6, 4.40,
5.6): v_hat = y_m(k+g) + sum_i alpha_i (y_m(k+g-i) - y_hat(k+g-i)) and u
solving y_hat(k+g) = v_hat, i.e. u = (v_hat - A_hat)/B_hat for an affine
model, else NEWTON_ITERATIONS Newton steps from the previous input.  Guard:
a (numerically) singular gain or a failed inversion holds the previous
input.  The PD baseline: u = kp e + kd (e(k) - e(k-1))/T, e = y_m - y.

Argument shapes are given for one run; the numpy backend adds a trailing
batch axis to every array (and makes every scalar a (B,) vector).
"""

from __future__ import annotations

# Names read from the backend namespace (dtctl.sim.step.lang): F, select, both, either,
# negate, fabs, isfinite, SINGULAR_GAIN, NEWTON_ITERATIONS, NEWTON_TOLERANCE, model_xi,
# model_law, model_y_ahead, model_output.
# ruff: noqa: F821

__all__ = ["external_input", "linearizing_input", "pd_input", "pd_law"]


def external_input(xi, ym, alpha, g):
    """v_hat = y_m(k+g) + sum_{i=1..g} alpha_i (y_m(k+g-i) - xi_{g-i}) (eq 2.14).

    Parameters
    ----------
    xi : array, shape (g,)
        y_hat(k), ..., y_hat(k+g-1) from the state.
    ym : array, shape (g + 1,)
        y_m(k), ..., y_m(k+g).
    alpha : array, shape (g,)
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
    """The linearizing input u solving y_hat(k+g) = v_hat, held at ``u_prev`` when singular.

    Parameters
    ----------
    x : array, shape (n,)
        The state the controller sees.
    ym : array, shape (g + 1,)
    cv : array, shape (V,)
        The controller's values (estimates in the unknown columns).
    alpha : array, shape (g,)
    u_prev : scalar
    g : int
    affine : bool
        y(k+g) = A + B u (else Newton on ``model_y_ahead``).
    xi, ab : array, shapes (g,) and (2,)
        Workspaces.
    held : bool array, shape (1,)
        Output: whether the input was held.

    Returns
    -------
    scalar
        u.  Affine: held when not |B| > SINGULAR_GAIN (1 + |A| + |v|) or A is
        not finite.  Newton: held unless |S - v| <= NEWTON_TOLERANCE (1 + |v|)
        and u is finite.
    """
    model_xi(x, F(0.0), x, cv, xi)
    v = external_input(xi, ym, alpha, g)
    if affine:
        model_law(x, F(0.0), x, cv, ab)
        a = ab[0]
        b = ab[1]
        hold = either(negate(fabs(b) > F(SINGULAR_GAIN) * (F(1.0) + fabs(a) + fabs(v))), negate(isfinite(a)))
        u = (v - a) / b
    else:
        u = u_prev
        for _ in range(NEWTON_ITERATIONS):
            model_y_ahead(x, u, x, cv, ab)
            u = u - (ab[0] - v) / ab[1]
        model_y_ahead(x, u, x, cv, ab)
        hold = either(negate(fabs(ab[0] - v) <= F(NEWTON_TOLERANCE) * (F(1.0) + fabs(v))), negate(isfinite(u)))
    held[0] = hold
    return select(hold, u_prev, u)


def pd_input(x, y_m, cv, error_prev, first, kp, kd, period, y, error):
    """u = kp e + kd (e - e_prev)/T with e = y_m - h(x) at the controller's values.

    Parameters
    ----------
    x : array, shape (n,)
        The state the controller sees.
    y_m : scalar
        y_m(k).
    cv : array, shape (V,)
    error_prev : scalar
        The previous sample's y - y_m (ignored at the first sample).
    first : bool
        The first sample (e_prev = e).
    kp, kd, period : scalar
    y : array, shape (1,)
        Workspace.
    error : array, shape (1,)
        Output: y - y_m of this sample (the next call's ``error_prev``).

    Returns
    -------
    scalar
    """
    model_output(x, F(0.0), x, cv, y)
    seen = y[0] - y_m
    e = -seen
    e_prev = -error_prev
    if first:
        e_prev = e
    error[0] = seen
    return pd_law(e, e_prev, kp, kd, period)


def pd_law(e, e_prev, kp, kd, period):
    """u = kp e + kd (e - e_prev)/T.

    Parameters
    ----------
    e, e_prev : scalar
        The output error y_m - y now and one sample before.
    kp, kd, period : scalar

    Returns
    -------
    scalar
    """
    return kp * e + kd * (e - e_prev) / period
