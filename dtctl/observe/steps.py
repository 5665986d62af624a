"""Observer and estimator steps in the restricted scalar style (one definition for every backend).

Arrays are batch-last: a state ``x`` has shape (n, B), a covariance ``P``
(n, n, B), so ``x[i]`` is a (B,) vector under the numpy binding and a scalar
under numba or C.  Sizes (``n``, ``r``, ``p``) are structural ints; every
data-dependent choice is ``select``; literals are ``F(...)``; results are
written into output arrays.  The names ``F``, ``select``, ``sqrt``,
``fabs`` and ``isfinite`` are bound per backend
(:func:`bound_steps`, :mod:`dtctl.observe.namespace`).

The equations
-------------
* Kalman update (EKF and joint EKF; Joseph form, which keeps P symmetric
  positive semi-definite in float32)::

      S = H P H' + R,   K = P H' S^-1,   x+ = x + K (y - h),
      P+ = (I - K H) P (I - K H)' + K R K'

* Covariance prediction: P- = J P J' + Q (J the Jacobian of the discrete model).
* RLS with forgetting factor lambda (thesis eqs 2.8-2.9 for lambda = 1)::

      S = Psi' P Psi + R,   theta+ = theta + P Psi S^-1 (Y - Psi' theta),
      P+ = (P - P Psi S^-1 Psi' P) / lambda

  and covariance resetting: P+ = P0 wherever trace(P+) < reset_trace.
* Filtered regressor: every entry of Y and Psi' through the same
  second-order low-pass (two sections z <- a z + (1 - a) w, unit DC gain).
* Derivative filter (today's test-bed velocities): v = b (x - x_prev) + a v_prev.

Every small linear solve is a Cholesky solve (S is symmetric positive
definite): no pivoting, no branch.  As in the step language of
``docs/architecture.md`` (branch ``h/loop``), a function allocates nothing:
every array it writes, workspaces included, is a parameter
(:func:`kalman_workspace`, :func:`rls_workspace` make them).
"""

from __future__ import annotations

import numpy as np

from dtctl.observe.namespace import numpy_namespace

__all__ = [
    "STEP_FUNCTIONS", "bound_steps", "cholesky_solve", "covariance_predict", "derivative_filter_step",
    "kalman_update", "kalman_workspace", "lowpass_step", "matrix_product", "rls_step", "rls_workspace", "symmetrize",
]

# Defaults of the numpy float64 binding for direct calls (the step language's names).
F = np.float64
select = np.where
sqrt = np.sqrt
fabs = np.abs
isfinite = np.isfinite


def matrix_product(a, b, out, n, m, l):
    """out = a b, written into ``out``.

    Parameters
    ----------
    a : ndarray, shape (n, m, B)
    b : ndarray, shape (m, l, B)
    out : ndarray, shape (n, l, B)
    n, m, l : int
    """
    for i in range(0, n):
        for j in range(0, l):
            total = a[i, 0] * b[0, j]
            for s in range(1, m):
                total = total + a[i, s] * b[s, j]
            out[i, j] = total


def symmetrize(P, n):
    """P <- (P + P')/2 in place, P (n, n, B)."""
    for i in range(0, n):
        for j in range(0, i):
            average = F(0.5) * (P[i, j] + P[j, i])
            P[i, j] = average
            P[j, i] = average


def covariance_predict(J, P, Q, out, JP, n):
    """out = J P J' + Q: the predicted covariance of a Kalman filter.

    Parameters
    ----------
    J : ndarray, shape (n, n, B)
        The model's Jacobian.
    P : ndarray, shape (n, n, B)
        The filtered covariance.
    Q : ndarray, shape (n, n, B)
        Process covariance.
    out : ndarray, shape (n, n, B)
        Written.
    JP : ndarray, shape (n, n, B)
        Workspace.
    n : int
    """
    matrix_product(J, P, JP, n, n, n)
    for i in range(0, n):
        for j in range(0, n):
            total = JP[i, 0] * J[j, 0]
            for s in range(1, n):
                total = total + JP[i, s] * J[j, s]
            out[i, j] = total + Q[i, j]
    symmetrize(out, n)


def cholesky_solve(S, rhs, out, L, r, c):
    """out = S^-1 rhs for a symmetric positive definite S, by Cholesky (no pivoting, no branch).

    A non-positive pivot (S not positive definite, or NaN input) gives a
    zero pivot and non-finite results, which the caller's guard sees.

    Parameters
    ----------
    S : ndarray, shape (r, r, B)
    rhs : ndarray, shape (r, c, B)
    out : ndarray, shape (r, c, B)
        Written.
    L : ndarray, shape (r, r, B)
        Workspace (the Cholesky factor).
    r, c : int
    """
    for j in range(0, r):
        diagonal = S[j, j]
        for s in range(0, j):
            diagonal = diagonal - L[j, s] * L[j, s]
        L[j, j] = sqrt(select(diagonal > F(0.0), diagonal, F(0.0)))
        for i in range(j + 1, r):
            total = S[i, j]
            for s in range(0, j):
                total = total - L[i, s] * L[j, s]
            L[i, j] = total / L[j, j]
    for col in range(0, c):
        for i in range(0, r):  # forward: L z = rhs
            total = rhs[i, col]
            for s in range(0, i):
                total = total - L[i, s] * out[s, col]
            out[i, col] = total / L[i, i]
        for i in range(r - 1, -1, -1):  # backward: L' w = z
            total = out[i, col]
            for s in range(i + 1, r):
                total = total - L[s, i] * out[s, col]
            out[i, col] = total / L[i, i]


def kalman_update(x, P, H, innovation, R, x_out, P_out, HP, S, Kt, IKH, A, KR, L, n, r):
    """Measurement update of an (extended) Kalman filter, Joseph form.

    Parameters
    ----------
    x : ndarray, shape (n, B)
        Predicted state.
    P : ndarray, shape (n, n, B)
        Predicted covariance.
    H : ndarray, shape (r, n, B)
        Measurement Jacobian.
    innovation : ndarray, shape (r, B)
        y - h(x).
    R : ndarray, shape (r, r, B)
        Measurement covariance.
    x_out, P_out : ndarray
        Filtered state (n, B) and covariance (n, n, B), written.
    HP, S, Kt, IKH, A, KR, L : ndarray
        Workspaces of shapes (r, n, B), (r, r, B), (r, n, B), (n, n, B),
        (n, n, B), (n, r, B), (r, r, B) (:func:`kalman_workspace`).
    n, r : int
    """
    matrix_product(H, P, HP, r, n, n)
    for i in range(0, r):
        for j in range(0, r):
            total = HP[i, 0] * H[j, 0]
            for s in range(1, n):
                total = total + HP[i, s] * H[j, s]
            S[i, j] = total + R[i, j]
    cholesky_solve(S, HP, Kt, L, r, n)  # K' = S^-1 H P
    for i in range(0, n):
        total = x[i]
        for s in range(0, r):
            total = total + Kt[s, i] * innovation[s]
        x_out[i] = total
    for i in range(0, n):
        for j in range(0, n):
            total = F(0.0)
            for s in range(0, r):
                total = total - Kt[s, i] * H[s, j]
            if i == j:
                total = total + F(1.0)
            IKH[i, j] = total
    matrix_product(IKH, P, A, n, n, n)
    for i in range(0, n):
        for j in range(0, r):
            total = Kt[0, i] * R[0, j]
            for s in range(1, r):
                total = total + Kt[s, i] * R[s, j]
            KR[i, j] = total
    for i in range(0, n):
        for j in range(0, n):
            total = A[i, 0] * IKH[j, 0]
            for s in range(1, n):
                total = total + A[i, s] * IKH[j, s]
            for s in range(0, r):
                total = total + KR[i, s] * Kt[s, j]
            P_out[i, j] = total
    symmetrize(P_out, n)


def rls_step(theta, P, psi, Y, R, forgetting, P0, reset_trace, active, theta_out, P_out, PPsi, S, rhs, solved, L, p, r):
    """One RLS step with forgetting and covariance resetting (eqs 2.8-2.9 for forgetting = 1).

    Parameters
    ----------
    theta : ndarray, shape (p, B)
    P : ndarray, shape (p, p, B)
    psi : ndarray, shape (r, p, B)
        Psi' (one row per observation).
    Y : ndarray, shape (r, B)
    R : ndarray, shape (r, r, B)
    forgetting : float
        lambda in (0, 1].
    P0 : ndarray, shape (p, p, B)
        The covariance a reset returns to.
    reset_trace : float
        Reset where trace(P+) falls below it (0: never).
    active : ndarray of bool, shape (B,)
        Runs to update; the others keep theta and P.
    theta_out, P_out : ndarray
        Written, shapes as theta and P.
    PPsi, S, rhs, solved, L : ndarray
        Workspaces (p, r, B), (r, r, B), (r, p + 1, B), (r, p + 1, B), (r, r, B) (:func:`rls_workspace`).
    p, r : int
    """
    for i in range(0, p):
        for j in range(0, r):
            total = P[i, 0] * psi[j, 0]
            for s in range(1, p):
                total = total + P[i, s] * psi[j, s]
            PPsi[i, j] = total
    for i in range(0, r):
        for j in range(0, r):
            total = psi[i, 0] * PPsi[0, j]
            for s in range(1, p):
                total = total + psi[i, s] * PPsi[s, j]
            S[i, j] = total + R[i, j]
    for i in range(0, r):
        total = Y[i]
        for s in range(0, p):
            total = total - psi[i, s] * theta[s]
        rhs[i, 0] = total
        for j in range(0, p):
            rhs[i, j + 1] = PPsi[j, i]
    cholesky_solve(S, rhs, solved, L, r, p + 1)
    for i in range(0, p):
        total = theta[i]
        for s in range(0, r):
            total = total + PPsi[i, s] * solved[s, 0]
        theta_out[i] = select(active, total, theta[i])
    for i in range(0, p):
        for j in range(0, p):
            total = P[i, j]
            for s in range(0, r):
                total = total - PPsi[i, s] * solved[s, j + 1]
            P_out[i, j] = total / forgetting
    symmetrize(P_out, p)
    trace = P_out[0, 0]
    for i in range(1, p):
        trace = trace + P_out[i, i]
    reset = trace < reset_trace
    for i in range(0, p):
        for j in range(0, p):
            P_out[i, j] = select(active, select(reset, P0[i, j], P_out[i, j]), P[i, j])


def lowpass_step(first, second, value, pole, count):
    """Two first-order sections z <- pole z + (1 - pole) w in place, for ``count`` signals.

    Parameters
    ----------
    first, second : ndarray, shape (count, B)
        The sections' states (updated; ``second`` is the filtered signal).
    value : ndarray, shape (count, B)
        This sample's raw signals.
    pole : float
        In [0, 1): e^(-w T) for a corner w.
    count : int
    """
    gain = F(1.0) - pole
    for i in range(0, count):
        first[i] = pole * first[i] + gain * value[i]
        second[i] = pole * second[i] + gain * first[i]


def derivative_filter_step(position, position_previous, velocity_previous, gain, pole):
    """v = gain (x - x_prev) + pole v_prev: the test-bed's velocity filter (``observer: filter``).

    Parameters
    ----------
    position, position_previous : ndarray, shape (B,)
    velocity_previous : ndarray, shape (B,)
    gain, pole : float

    Returns
    -------
    ndarray, shape (B,)
    """
    return gain * (position - position_previous) + pole * velocity_previous


STEP_FUNCTIONS = (
    matrix_product, symmetrize, covariance_predict, cholesky_solve, kalman_update, rls_step, lowpass_step,
    derivative_filter_step,
)
"""Every step function of this module (bound together by :func:`bound_steps`)."""


class BoundSteps:
    """The step functions bound to one namespace, calling each other through it.

    Attributes are the functions of :data:`STEP_FUNCTIONS` by name, and
    ``namespace``.
    """

    def __init__(self, namespace: dict):
        scope = dict(globals())
        scope.update(namespace)
        import types

        for function in STEP_FUNCTIONS:
            scope[function.__name__] = types.FunctionType(function.__code__, scope, function.__name__)
        for function in STEP_FUNCTIONS:
            setattr(self, function.__name__, scope[function.__name__])
        self.namespace = namespace


def kalman_workspace(n: int, r: int, batch: int, dtype=np.float64) -> tuple:
    """The workspaces of :func:`kalman_update`: (HP, S, Kt, IKH, A, KR, L).

    Parameters
    ----------
    n, r : int
    batch : int
        B (0 for the per-run numba backend: no batch axis).
    dtype : numpy dtype

    Returns
    -------
    tuple of ndarray
    """
    tail = (batch,) if batch else ()
    shapes = ((r, n), (r, r), (r, n), (n, n), (n, n), (n, r), (r, r))
    return tuple(np.zeros(shape + tail, dtype=dtype) for shape in shapes)


def rls_workspace(p: int, r: int, batch: int, dtype=np.float64) -> tuple:
    """The workspaces of :func:`rls_step`: (PPsi, S, rhs, solved, L).

    Parameters
    ----------
    p, r : int
    batch : int
        B (0: no batch axis).
    dtype : numpy dtype

    Returns
    -------
    tuple of ndarray
    """
    tail = (batch,) if batch else ()
    shapes = ((p, r), (r, r), (r, p + 1), (r, p + 1), (r, r))
    return tuple(np.zeros(shape + tail, dtype=dtype) for shape in shapes)


def bound_steps(dtype=np.float64, batch: int = 1) -> BoundSteps:
    """The step functions on numpy arrays of ``dtype`` with ``batch`` runs (batch-last).

    Parameters
    ----------
    dtype : numpy dtype
    batch : int

    Returns
    -------
    BoundSteps
    """
    return BoundSteps(numpy_namespace(dtype, batch))
