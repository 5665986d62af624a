"""Fixed observer gains: pole placement (python-control) and the steady-state Kalman gain (scipy's DARE).

The observers of :mod:`dtctl.sim.observer` are in *filter* form:
x(k|k) = x(k|k-1) + K (y(k) - C x(k|k-1)), x(k+1|k) = f(x(k|k), u(k)), whose
linear error obeys e(k+1|k+1) = (I - K C) A e(k|k): its poles are the
eigenvalues of A - K C A.  python-control's ``dlqe`` returns the *predictor*
gain L = A K of x(k+1|k) = A x(k|k-1) + L (y - C x(k|k-1)) and the Riccati
solution P (the predicted covariance); the filter gain is
K = P C' (C P C' + R)^-1.

:func:`kalman_filter_gain` makes the calls ``control.dlqe`` makes without slycot
(``scipy.linalg.solve_discrete_are`` on the dual pair, then one ``scipy.linalg.solve``),
so its P and L are ``dlqe``'s bit for bit (``tests/test_observe_kalman.py``) without importing
python-control, which loads ``scipy.signal`` and costs about 2 CPU s: each test-bed simulate with
an observer paid it (docs/speed.md, "Session 11").
"""

from __future__ import annotations

import numpy as np

__all__ = ["kalman_filter_gain", "luenberger_gain"]


def kalman_filter_gain(A, C, Q, R):
    """The steady-state Kalman gain in filter form and the predicted covariance (``control.dlqe``'s Riccati solution).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    C : ndarray, shape (r, n)
    Q : ndarray, shape (n, n)
        Process covariance (G = I).
    R : ndarray, shape (r, r)

    Returns
    -------
    K : ndarray, shape (n, r)
    P : ndarray, shape (n, n)
        The stationary predicted covariance.
    L : ndarray, shape (n, r)
        python-control's predictor gain (A K).
    """
    import scipy.linalg

    A, C, Q, R = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (A, C, Q, R))
    G = np.eye(A.shape[0])  # the process noise enters every state (dlqe's G = I)
    P = scipy.linalg.solve_discrete_are(A.T, C.T, G @ Q @ G.T, R)  # control.dare(A', C', G Q G', R), method "scipy"
    L = scipy.linalg.solve(C @ P @ C.T + R, C @ P @ A.T).T  # dare's gain, transposed as dlqe returns it
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    return K, P, L


def luenberger_gain(A, C, *, poles=None, Q=None, R=None) -> np.ndarray:
    """A fixed filter-form observer gain K: the error poles eig(A - K C A) at ``poles``, or the Kalman gain.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        The model's Jacobian at the operating point.
    C : ndarray, shape (r, n)
    poles : sequence of float, optional
        n observer poles (``control.place`` on (A', (C A)')).
    Q, R : ndarray, optional
        Covariances for the steady-state Kalman gain when no poles are given.

    Returns
    -------
    ndarray, shape (n, r)

    Raises
    ------
    ValueError
        Without poles nor covariances, or for a pair that is not observable.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    if poles is not None:
        import control  # here: the Kalman gain below needs only scipy

        if len(poles) != A.shape[0]:
            raise ValueError(f"luenberger: {A.shape[0]} poles needed, got {len(poles)}")
        return np.asarray(control.place(A.T, (C @ A).T, list(poles))).T
    if Q is None or R is None:
        raise ValueError("luenberger: give the poles or the covariances Q and R")
    return kalman_filter_gain(A, C, Q, R)[0]
