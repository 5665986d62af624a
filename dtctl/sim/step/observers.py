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
* The prediction model and its Jacobians (the EKF's J): ``map_tangent_step``
  (x+ = f(x, u, theta), Phi = df/dx, Gamma = df/dtheta, one model function
  ``model_tangent`` with the rows f, df/dx, df/dtheta row-major) and
  ``rk4_tangent_step`` (the continuous model behind the zero-order hold, RK4
  with its tangent (variational) recursion: each stage's Phi and Gamma are
  propagated by the Jacobians of the right-hand side at that stage,
  dPhi/dt = A Phi, dGamma/dt = A Gamma + B; ``model_tangent`` then has the rows
  of the right-hand side and its Jacobians).
"""

from __future__ import annotations

# Names read from the backend namespace: F, select, both, isfinite, spd_solve (dtctl.sim.step.estimators
# or the backend's), discrete_step, rk4_step (dtctl.sim.step.plants),
# model_tangent (the observer model's rows f, df/dx, df/dtheta: dtctl.observe.model).
# ruff: noqa: F821

__all__ = [
    "covariance_predict", "kalman_update", "luenberger_update", "map_tangent_step", "matrix_product", "measured_innovation",
    "observer_correct", "observer_predict", "observer_sample", "observer_update", "output_innovation", "regressor_lowpass", "rk4_tangent_step", "symmetrize", "tangent_stage",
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
    C : array, shape (r, n) or wider
        The measurement matrix (its first n columns are read: ``observer_update`` passes H,
        shape (r, na), whose parameter columns are zero for the joint EKF).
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


def map_tangent_step(x, u, v, n, p, xn, phi, gamma, rows):
    """xn = f(x, u), phi = df/dx, gamma = df/dtheta: the discrete prediction model and its Jacobians.

    Parameters
    ----------
    x : array, shape (n,)
    u : scalar
    v : array, shape (V,)
        Every valued symbol (theta-hat in the unknowns' entries).
    n, p : int
        States, unknown parameters.
    xn : array, shape (n,)
        Written: the prediction.
    phi : array, shape (n, n)
        Written: df/dx.
    gamma : array, shape (n, p)
        Written: df/dtheta.
    rows : array, shape (n + n n + n p,)
        Workspace: the model function's rows.

    Returns
    -------
    None
    """
    model_tangent(x, u, x, v, rows)
    for i in range(n):
        xn[i] = rows[i]
        for j in range(n):
            phi[i, j] = rows[n + i * n + j]
        for j in range(p):
            gamma[i, j] = rows[n + n * n + i * p + j]
    return None


def tangent_stage(xs, u, v, ps, gs, kx, D, E, rows, n, p):
    """One RK4 stage of the tangent recursion: kx = F(xs), D = A ps, E = A gs + B (A, B the Jacobians at xs).

    Parameters
    ----------
    xs : array, shape (n,)
        The stage's state.
    u : scalar
    v : array, shape (V,)
    ps, gs : arrays, shapes (n, n), (n, p)
        The stage's Phi and Gamma.
    kx, D, E : arrays, shapes (n,), (n, n), (n, p)
        Written: the derivatives of x, Phi, Gamma.
    rows : array, shape (n + n n + n p,)
        Workspace.
    n, p : int

    Returns
    -------
    None
    """
    model_tangent(xs, u, xs, v, rows)
    for i in range(n):
        kx[i] = rows[i]
        for j in range(n):
            s = rows[n + i * n] * ps[0, j]
            for k in range(1, n):
                s = s + rows[n + i * n + k] * ps[k, j]
            D[i, j] = s
        for j in range(p):
            s = rows[n + i * n] * gs[0, j]
            for k in range(1, n):
                s = s + rows[n + i * n + k] * gs[k, j]
            E[i, j] = s + rows[n + n * n + i * p + j]
    return None


def rk4_tangent_step(x, u, v, h, substeps, n, p, xn, phi, gamma, xs, kx, ax, ps, D, AD, gs, E, AE, rows):
    """One period of the held input by RK4 (``rk4_step``'s stages) with the tangent recursion of Phi = dxn/dx, Gamma = dxn/dtheta.

    Parameters
    ----------
    x : array, shape (n,)
    u : scalar
        The held input.
    v : array, shape (V,)
    h : scalar
        T / substeps.
    substeps, n, p : int
    xn, phi, gamma : arrays, shapes (n,), (n, n), (n, p)
        Written: the state one period later and its Jacobians in x and theta.
    xs, kx, ax : arrays, shape (n,)
        Workspaces (stage state, stage derivative, weighted sum).
    ps, D, AD : arrays, shape (n, n)
        Workspaces (Phi's).
    gs, E, AE : arrays, shape (n, p)
        Workspaces (Gamma's).
    rows : array, shape (n + n n + n p,)
        Workspace.

    Returns
    -------
    None
    """
    for i in range(n):
        xn[i] = x[i]
        for j in range(n):
            phi[i, j] = F(0.0)
        phi[i, i] = F(1.0)
        for j in range(p):
            gamma[i, j] = F(0.0)
    for _ in range(substeps):
        for i in range(n):
            xs[i] = xn[i]
            for j in range(n):
                ps[i, j] = phi[i, j]
            for j in range(p):
                gs[i, j] = gamma[i, j]
        tangent_stage(xs, u, v, ps, gs, kx, D, E, rows, n, p)
        for i in range(n):
            ax[i] = kx[i]
            for j in range(n):
                AD[i, j] = D[i, j]
            for j in range(p):
                AE[i, j] = E[i, j]
        for stage in range(3):  # stages 2, 3 at half a step, 4 at a full step; weights 2, 2, 1
            if stage == 2:
                c = F(1.0)
                w = F(1.0)
            else:
                c = F(0.5)
                w = F(2.0)
            for i in range(n):
                xs[i] = xn[i] + c * h * kx[i]
                for j in range(n):
                    ps[i, j] = phi[i, j] + c * h * D[i, j]
                for j in range(p):
                    gs[i, j] = gamma[i, j] + c * h * E[i, j]
            tangent_stage(xs, u, v, ps, gs, kx, D, E, rows, n, p)
            for i in range(n):
                ax[i] = ax[i] + w * kx[i]
                for j in range(n):
                    AD[i, j] = AD[i, j] + w * D[i, j]
                for j in range(p):
                    AE[i, j] = AE[i, j] + w * E[i, j]
        for i in range(n):
            xn[i] = xn[i] + h / F(6.0) * ax[i]
            for j in range(n):
                phi[i, j] = phi[i, j] + h / F(6.0) * AD[i, j]
            for j in range(p):
                gamma[i, j] = gamma[i, j] + h / F(6.0) * AE[i, j]
    return None


def observer_update(kind, outputs, x_meas, z_pred, P_pred, H, R, gain, measured, y, innovation, z_post, P_post, HP, S, Kt, IKH, A, KR, n, na, r):
    """The observer's measurement update at a sample: z_post, P_post from the prediction and the measurement.

    ``kind`` (a structural int, :data:`dtctl.sim.observer.KERNEL_KINDS`): 3 the fixed gain
    (``luenberger_update``), else the (joint) EKF (``kalman_update``, Joseph form).
    ``outputs`` (a structural flag) says what is measured: False, the states
    ``measured`` (y_i = x_meas[measured_i], :func:`measured_innovation`); True, outputs
    linear in the states, y = C x_meas with C = H[:, :n] (the measurement matrix: the
    observer model's ``output_rows``; the joint EKF's parameter columns of H are zero),
    formed in the controller's float type from the sensors' state, then
    :func:`output_innovation`.

    Parameters
    ----------
    kind : int
    outputs : bool
    x_meas : array, shape (n,)
        What the sensors give (the measured states are read; every state when ``outputs``).
    z_pred, P_pred : arrays, shapes (na,), (na, na)
        The prediction.
    H, R : arrays, shapes (r, na), (r, r)
        H: the measurement matrix, C in its first n columns.
    gain : array, shape (n, r)
        The fixed gain (``kind`` 3).
    measured : int array, shape (r,)
        The measured states' indices (not read when ``outputs``).
    y, innovation : arrays, shape (r,)
        Written: the measured values and y - H z_pred.
    z_post, P_post : arrays, shapes (na,), (na, na)
        Written (P_post not with ``kind`` 3).
    HP, S, Kt, IKH, A, KR : arrays
        ``kalman_update``'s workspaces.
    n, na, r : int

    Returns
    -------
    None
    """
    if outputs:
        for i in range(r):
            s = H[i, 0] * x_meas[0]
            for j in range(1, n):
                s = s + H[i, j] * x_meas[j]
            y[i] = s
        output_innovation(y, z_pred, H, innovation, n, r)
    else:
        for i in range(r):
            y[i] = x_meas[measured[i]]
        measured_innovation(y, z_pred, measured, innovation, r)
    observer_correct(kind, z_pred, P_pred, H, R, gain, innovation, z_post, P_post, HP, S, Kt, IKH, A, KR, n, na, r)
    return None


def observer_correct(kind, z_pred, P_pred, H, R, gain, innovation, z_post, P_post, HP, S, Kt, IKH, A, KR, n, na, r):
    """The observer's correction from an innovation: the fixed gain (``kind`` 3) or the (joint) EKF's Joseph form.

    Parameters
    ----------
    kind : int
    z_pred, P_pred : arrays, shapes (na,), (na, na)
        The prediction.
    H, R : arrays, shapes (r, na), (r, r)
    gain : array, shape (n, r)
        The fixed gain (``kind`` 3).
    innovation : array, shape (r,)
        y - the predicted measurement (:func:`measured_innovation` or :func:`output_innovation`).
    z_post, P_post : arrays, shapes (na,), (na, na)
        Written (P_post not with ``kind`` 3).
    HP, S, Kt, IKH, A, KR : arrays
        ``kalman_update``'s workspaces.
    n, na, r : int

    Returns
    -------
    None
    """
    if kind == 3:
        luenberger_update(z_pred, gain, innovation, z_post, n, r)
    else:
        kalman_update(z_pred, P_pred, H, innovation, R, z_post, P_post, HP, S, Kt, IKH, A, KR, na, r)
    return None


def observer_sample(kind, outputs, x_meas, z_pred, P_pred, H, R, gain, measured, y, innovation, z_post, P_post, HP, S, Kt, IKH, A, KR,
                    n, na, r, xl, seen, theta, source_measured, joint, p):
    """A kernel's sample of the observer: :func:`observer_update`, then what the law and the estimator read.

    With an observer (``kind`` != 0) the law reads the estimate (``xl``), the
    estimator too unless its source is the measurement, and the joint EKF's
    parameter states replace theta.  Without one, nothing is written.

    Parameters
    ----------
    kind, outputs, x_meas, z_pred, P_pred, H, R, gain, measured, y, innovation, z_post, P_post, HP, S, Kt, IKH, A, KR, n, na, r
        As :func:`observer_update`.
    xl : array, shape (n,)
        The state the law reads (written).
    seen : array, shape (n,)
        The state the estimator reads (written unless ``source_measured``).
    theta : array, shape (p,)
        The estimates (written by the joint EKF).
    source_measured, joint : bool
    p : int

    Returns
    -------
    None
    """
    if kind != 0:
        observer_update(kind, outputs, x_meas, z_pred, P_pred, H, R, gain, measured, y, innovation, z_post, P_post, HP, S, Kt, IKH, A, KR, n, na, r)
        for i in range(n):
            xl[i] = z_post[i]
            if not source_measured:
                seen[i] = z_post[i]
        if joint:
            for j in range(p):
                theta[j] = z_post[n + j]
    return None


def observer_predict(kind, zoh, z_post, u, v, h, substeps, n, p, na, x_post, x_next, phi, gamma, xs, kx, ax, ps, D, AD, gs, E, AE, rows,
                     w1, w2, w3, w4, z_pred, J):
    """The observer's prediction to the next sample under the applied input, and the EKF's Jacobian J.

    The model in this binding's float type (float64 in every engine, also beside a float32
    board): the fixed gain (``kind`` 3) predicts with the plant's own ``rk4_step`` /
    ``discrete_step`` (no Jacobian), the EKFs with ``rk4_tangent_step`` / ``map_tangent_step``.
    A non-finite prediction keeps the estimate (z_pred = z_post) and J = I.  The rows n..na-1
    of J (the joint EKF's random-walk parameters) are the identity's, set once by the caller;
    ``covariance_predict`` then runs in the controller's float type.

    Parameters
    ----------
    kind : int
        :data:`dtctl.sim.observer.KERNEL_KINDS` (not 0).
    zoh : bool
        RK4 behind the hold (else the map).
    z_post : array, shape (na,)
        The filtered estimate.
    u : scalar
        The input the plant received.
    v : array, shape (V,)
        The law's values (theta-hat in the unknowns' entries).
    h : scalar
        T / substeps.
    substeps, n, p, na : int
    x_post, x_next : arrays, shape (n,)
        Workspace (z_post[:n] in this float type), the prediction.
    phi, gamma : arrays, shapes (n, n), (n, p)
        The Jacobians (written with the EKFs).
    xs, kx, ax, ps, D, AD, gs, E, AE, rows : arrays
        ``rk4_tangent_step``'s workspaces.
    w1, w2, w3, w4 : arrays, shape (n,)
        ``rk4_step``'s workspaces.
    z_pred : array, shape (na,)
        Written: the prediction (the parameters of a joint EKF carried over).
    J : array, shape (na, na)
        Written (rows 0..n-1) with the EKFs.

    Returns
    -------
    None
    """
    for i in range(n):
        x_post[i] = z_post[i]
    if kind == 3:
        if zoh:
            rk4_step(x_post, u, v, h, substeps, n, x_next, w1, w2, w3, w4, xs)
        else:
            discrete_step(x_post, u, v, x_next)
    elif zoh:
        rk4_tangent_step(x_post, u, v, h, substeps, n, p, x_next, phi, gamma, xs, kx, ax, ps, D, AD, gs, E, AE, rows)
    else:
        map_tangent_step(x_post, u, v, n, p, x_next, phi, gamma, rows)
    ok = isfinite(x_next[0])
    for i in range(1, n):
        ok = both(ok, isfinite(x_next[i]))
    for i in range(na):
        z_pred[i] = z_post[i]
    for i in range(n):
        z_pred[i] = select(ok, x_next[i], x_post[i])
    if kind != 3:
        for i in range(n):
            for j in range(n):
                if i == j:
                    e = F(1.0)
                else:
                    e = F(0.0)
                J[i, j] = select(ok, phi[i, j], e)
            for j in range(n, na):
                J[i, j] = select(ok, gamma[i, j - n], F(0.0))
    return None
