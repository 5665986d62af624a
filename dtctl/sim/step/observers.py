"""The observers, written once (restricted scalar style, docs/architecture.md; issue 15).

Arrays are batch-last under the numpy binding (a state ``x`` (n, B), a
covariance ``P`` (n, n, B)), scalars per run under numba and C.  The small
linear solve is the one ``spd_solve`` of :mod:`dtctl.sim.step.estimators`
(L D L', or LAPACK in the float32 numpy namespace).

The equations
-------------
* Kalman measurement update (EKF and joint EKF; Joseph form, which keeps P
  symmetric positive semi-definite in float32)::

      S = H P H' + R,   K = P H' S^-1,   x+ = x + K (y - h),
      P+ = (I - K H) P (I - K H)' + K R K'

* Covariance prediction: P- = J P J' + Q (J the Jacobian of the discrete model
  in the state, augmented with theta for the joint EKF).
* Fixed-gain (Luenberger) update in filter form: x+ = x + K (y - C x).
* The innovation of measured states: nu_i = y_i - x[measured_i]; of measured
  outputs linear in the states: nu_i = y_i - sum_j C_ij x_j.
* The filtered regressor (``filtered-rls``): every entry of Y and Psi' through
  the same unit-gain second-order low-pass (two sections z <- a z + (1 - a) w),
  in place, before the one ``rls_update``.
"""

from __future__ import annotations

# Names read from the backend namespace: F, spd_solve (dtctl.sim.step.estimators or the backend's).
# ruff: noqa: F821

__all__ = [
    "covariance_predict", "kalman_update", "luenberger_update", "matrix_product", "measured_innovation",
    "output_innovation", "regressor_lowpass", "symmetrize",
]


def matrix_product(a, b, out, n, m, l):
    """out = a b (a (n, m), b (m, l), out (n, l)); the callers pass square operands (n = m = l).

    The C backend gives an array parameter one shape per function: a product of
    another shape is written out where it is needed (``kalman_update``'s H P).

    Parameters
    ----------
    a, b, out : arrays
    n, m, l : int

    Returns
    -------
    None
    """
    for i in range(n):
        for j in range(l):
            s = a[i, 0] * b[0, j]
            for k in range(1, m):
                s = s + a[i, k] * b[k, j]
            out[i, j] = s
    return None


def symmetrize(P, n):
    """P <- (P + P')/2 in place (P (n, n)).

    Parameters
    ----------
    P : array
    n : int

    Returns
    -------
    None
    """
    for i in range(n):
        for j in range(i):
            a = F(0.5) * (P[i, j] + P[j, i])
            P[i, j] = a
            P[j, i] = a
    return None


def covariance_predict(J, P, Q, out, JP, n):
    """out = J P J' + Q, symmetrized: the predicted covariance.

    Parameters
    ----------
    J : array, shape (n, n)
        The model's Jacobian.
    P : array, shape (n, n)
        The filtered covariance.
    Q : array, shape (n, n)
        Process covariance.
    out : array, shape (n, n)
        Written.
    JP : array, shape (n, n)
        Workspace.
    n : int

    Returns
    -------
    None
    """
    matrix_product(J, P, JP, n, n, n)
    for i in range(n):
        for j in range(n):
            s = JP[i, 0] * J[j, 0]
            for k in range(1, n):
                s = s + JP[i, k] * J[j, k]
            out[i, j] = s + Q[i, j]
    symmetrize(out, n)
    return None


def measured_innovation(y, x, measured, innovation, r):
    """innovation_i = y_i - x[measured_i]: the measured states' innovation.

    Parameters
    ----------
    y : array, shape (r,)
        The measured values.
    x : array, shape (n,) or longer
        The predicted (possibly augmented) state.
    measured : int array, shape (r,)
        The measured states' indices.
    innovation : array, shape (r,)
        Written.
    r : int

    Returns
    -------
    None
    """
    for i in range(r):
        innovation[i] = y[i] - x[measured[i]]
    return None


def output_innovation(y, x, C, innovation, n, r):
    """innovation_i = y_i - sum_j C_ij x_j: the innovation of outputs linear in the states (y = C x).

    Parameters
    ----------
    y : array, shape (r,)
        The measured outputs.
    x : array, shape (n,) or longer
        The predicted (possibly augmented) state; its first n entries are read.
    C : array, shape (r, n)
        The measurement matrix.
    innovation : array, shape (r,)
        Written.
    n, r : int

    Returns
    -------
    None
    """
    for i in range(r):
        s = y[i]
        for j in range(n):
            s = s - C[i, j] * x[j]
        innovation[i] = s
    return None


def kalman_update(x, P, H, innovation, R, x_out, P_out, HP, S, Kt, IKH, A, KR, n, r):
    """Measurement update of an (extended) Kalman filter, Joseph form.

    Parameters
    ----------
    x : array, shape (n,)
        Predicted state.
    P : array, shape (n, n)
        Predicted covariance.
    H : array, shape (r, n)
        Measurement Jacobian.
    innovation : array, shape (r,)
        y - h(x).
    R : array, shape (r, r)
        Measurement covariance.
    x_out, P_out : arrays, shapes (n,), (n, n)
        Filtered state and covariance, written.
    HP, S, Kt, IKH, A, KR : arrays
        Workspaces, shapes (r, n), (r, r), (r, n), (n, n), (n, n), (n, r).
    n, r : int

    Returns
    -------
    None
    """
    for i in range(r):  # H P, written out: matrix_product takes square operands only (fixed C shapes)
        for j in range(n):
            s = H[i, 0] * P[0, j]
            for k in range(1, n):
                s = s + H[i, k] * P[k, j]
            HP[i, j] = s
    for i in range(r):
        for j in range(r):
            s = HP[i, 0] * H[j, 0]
            for k in range(1, n):
                s = s + HP[i, k] * H[j, k]
            S[i, j] = s + R[i, j]
        for j in range(n):
            Kt[i, j] = HP[i, j]
    spd_solve(S, Kt, r, n)  # K' = S^-1 H P
    for i in range(n):
        s = x[i]
        for k in range(r):
            s = s + Kt[k, i] * innovation[k]
        x_out[i] = s
    for i in range(n):
        for j in range(n):
            s = F(0.0)
            for k in range(r):
                s = s - Kt[k, i] * H[k, j]
            if i == j:
                s = s + F(1.0)
            IKH[i, j] = s
    matrix_product(IKH, P, A, n, n, n)
    for i in range(n):
        for j in range(r):
            s = Kt[0, i] * R[0, j]
            for k in range(1, r):
                s = s + Kt[k, i] * R[k, j]
            KR[i, j] = s
    for i in range(n):
        for j in range(n):
            s = A[i, 0] * IKH[j, 0]
            for k in range(1, n):
                s = s + A[i, k] * IKH[j, k]
            for k in range(r):
                s = s + KR[i, k] * Kt[k, j]
            P_out[i, j] = s
    symmetrize(P_out, n)
    return None


def luenberger_update(x, K, innovation, x_out, n, r):
    """x_out = x + K innovation: a fixed-gain observer's update (filter form).

    Parameters
    ----------
    x : array, shape (n,)
        Predicted state.
    K : array, shape (n, r)
        The gain (pole placement or the steady-state Kalman gain).
    innovation : array, shape (r,)
    x_out : array, shape (n,)
        Written.
    n, r : int

    Returns
    -------
    None
    """
    for i in range(n):
        s = x[i]
        for k in range(r):
            s = s + K[i, k] * innovation[k]
        x_out[i] = s
    return None


def regressor_lowpass(Y, psi, first, second, pole, r, rp):
    """Y and Psi' through the same second-order low-pass, in place (the filtered regressor).

    Two first-order sections z <- pole z + (1 - pole) w per signal (unit DC gain):
    both sides of Y = Psi' theta are filtered alike, so the relation holds for
    the filtered signals while the differentiated measurement noise is attenuated.

    Parameters
    ----------
    Y : array, shape (r,)
        Observations, replaced by their filtered values.
    psi : array, shape (rp,)
        Psi' row-major (r * p entries), replaced by its filtered values.
    first, second : arrays, shape (r + rp,)
        The sections' states (Y's first, then Psi''s).
    pole : scalar
        e^(-w T) for a corner w (0 <= pole < 1).
    r, rp : int

    Returns
    -------
    None
    """
    gain = F(1.0) - pole
    for i in range(r):
        a = pole * first[i] + gain * Y[i]
        b = pole * second[i] + gain * a
        first[i] = a
        second[i] = b
        Y[i] = b
    for j in range(rp):
        a = pole * first[r + j] + gain * psi[j]
        b = pole * second[r + j] + gain * a
        first[r + j] = a
        second[r + j] = b
        psi[j] = b
    return None
