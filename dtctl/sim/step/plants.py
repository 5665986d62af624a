"""The plant steps, written once (restricted scalar style, docs/architecture.md).

The discrete map x(k+1) = f(x(k), u(k)), and the continuous model
dx/dt = F(x, u) behind a zero-order hold integrated by the classical
Runge-Kutta method (RK4) with ``substeps`` steps of h = T / substeps.
"""

from __future__ import annotations

# Names read from the backend namespace: F, model_map, model_rhs.
# ruff: noqa: F821

__all__ = ["discrete_step", "rk4_step"]


def discrete_step(x, u, v, xn):
    """xn = f(x, u) with the values ``v``.

    Parameters
    ----------
    x : array, shape (n,)
    u : scalar
    v : array, shape (V,)
    xn : array, shape (n,)
        Output.

    Returns
    -------
    None
    """
    model_map(x, u, x, v, xn)
    return None


def rk4_step(x, u, v, h, substeps, n, xn, xs, k1, k2, k3, k4):
    """One sampling period of the held input: ``substeps`` RK4 steps of size h.

    Parameters
    ----------
    x : array, shape (n,)
    u : scalar
        The held input.
    v : array, shape (V,)
    h : scalar
        T / substeps.
    substeps, n : int
    xn : array, shape (n,)
        Output: the state one period later.
    xs, k1, k2, k3, k4 : arrays, shape (n,)
        Workspaces.

    Returns
    -------
    None
    """
    for i in range(n):
        xn[i] = x[i]
    for _ in range(substeps):
        model_rhs(xn, u, xn, v, k1)
        for i in range(n):
            xs[i] = xn[i] + F(0.5) * h * k1[i]
        model_rhs(xs, u, xs, v, k2)
        for i in range(n):
            xs[i] = xn[i] + F(0.5) * h * k2[i]
        model_rhs(xs, u, xs, v, k3)
        for i in range(n):
            xs[i] = xn[i] + h * k3[i]
        model_rhs(xs, u, xs, v, k4)
        for i in range(n):
            xn[i] = xn[i] + h / F(6.0) * (k1[i] + F(2.0) * k2[i] + F(2.0) * k3[i] + k4[i])
    return None
