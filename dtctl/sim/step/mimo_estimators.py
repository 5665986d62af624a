"""The multi-output normalized projection estimator, written once (restricted scalar style, docs/architecture.md; issue 17).

Thesis eq 5.14 (``dtctl.sim.step.estimators.projection_update``) for an
observation Y(k+1) = Psi(k)' theta of r rows:

    theta <- theta - a Psi (Psi' theta - Y) / (c + ||Psi||_F^2),

one scalar normalization by the squared Frobenius norm of Psi (p x r).  The
convergence argument of eq 5.24 carries over: with e = Psi' theta~ and
N = ||Psi||_F^2 >= lambda_max(Psi' Psi),
||theta~+||^2 - ||theta~||^2 = -2a e'e/(c + N) + a^2 e'Psi'Psi e/(c + N)^2
<= -a e'e (2 - a N/(c + N))/(c + N) < 0 for 0 < a < 2, c > 0 and e != 0.

The arithmetic is ordered so that r = 1 gives the SISO
``projection_update`` bit for bit (tested): the a-priori errors are kept in
the workspace ``w`` and scaled by a/(c + N) as the SISO function scales its
one error.
"""

from __future__ import annotations

# Names read from the backend namespace (dtctl.sim.step.lang): F, select.
# ruff: noqa: F821

__all__ = ["mimo_projection_update"]


def mimo_projection_update(theta, psi, Y, a, c, p, r, w, active):
    """theta -= a Psi (Psi' theta - Y) / (c + ||Psi||_F^2) (eq 5.14 for r outputs), in place.

    Parameters
    ----------
    theta : array, shape (p,)
    psi : array, shape (r * p,)
        Psi' row-major (row i, column j at ``i * p + j``), as ``model_regressor`` writes it.
    Y : array, shape (r,)
        The observation.
    a, c : scalar
        Gain 0 < a < 2 and offset c > 0 (eq 5.24; checked by the caller).
    p, r : int
    w : array, shape (r,)
        Workspace: the scaled a-priori errors.
    active : bool
        False: theta is left as it is (a stopped run).

    Returns
    -------
    None
    """
    norm2 = F(0.0)
    for i in range(r):
        prediction = F(0.0)
        for j in range(p):
            prediction = prediction + psi[i * p + j] * theta[j]
            norm2 = norm2 + psi[i * p + j] * psi[i * p + j]
        w[i] = prediction - Y[i]
    for i in range(r):
        w[i] = a * w[i] / (c + norm2)
    for j in range(p):
        step = w[0] * psi[j]
        for i in range(1, r):
            step = step + w[i] * psi[i * p + j]
        theta[j] = select(active, theta[j] - step, theta[j])
    return None
