"""Parameter estimators, vectorized over a leading batch axis ``B`` of independent runs.

Multi-output recursive least squares (thesis eqs 2.8-2.9), for the regressor
form ``Y = Psi' theta`` (eq 2.7) with ``Y`` in R^r and ``Psi'`` of shape (r, p)::

    S         = Psi' P Psi + R
    theta_new = theta + P Psi S^{-1} (Y - Psi' theta)            (2.8)
    P_new     = P - P Psi S^{-1} Psi' P                          (2.9)

It minimizes ``J_N`` of section 2.3.1, and ``V = theta_tilde' P^{-1} theta_tilde``
is non-increasing on noise-free data (eq 2.12).

Normalized projection algorithm (thesis eq 5.14, here with ``d = 1``, so the
regressor of the current step is used)::

    theta_new = theta - a psi (psi' theta - y) / (c + psi' psi),   0 < a < 2, c > 0

for which ``||theta_tilde||`` is non-increasing on noise-free data (eq 5.24).

Every function is pure: states are frozen and read-only; updates return new
arrays.  Runs flagged inactive (``active[b] = False``) keep their rows bit for
bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dtctl.numeric.polynomial import readonly_copy as _frozen
from dtctl.sim.step import numpy_backend

__all__ = ["RLSState", "check_projection", "projection_update", "rls_init", "rls_lyapunov", "rls_step", "rls_update"]




@dataclass(frozen=True, eq=False)
class RLSState:
    """State of ``B`` independent RLS estimators.

    After ``k`` updates, ``theta`` is ``theta_hat_k`` and ``P`` is ``P_{k-1}`` in
    the thesis' indexing (``P_{-1} = P_0``).  Equality compares identity
    (fields hold arrays).

    Attributes
    ----------
    theta : ndarray, shape (B, p)
        Parameter estimates (read-only).
    P : ndarray, shape (B, p, p)
        Symmetric positive definite covariance matrices (read-only).
    """

    theta: np.ndarray
    P: np.ndarray

    def __post_init__(self) -> None:
        theta, P = _frozen(self.theta), _frozen(self.P)
        if theta.ndim != 2 or P.shape != theta.shape + theta.shape[-1:]:
            raise ValueError(f"RLSState needs theta (B, p) and P (B, p, p), got {theta.shape} and {P.shape}")
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "P", P)

    @property
    def batch(self) -> int:
        """Number of runs ``B``."""
        return self.theta.shape[0]

    @property
    def n_params(self) -> int:
        """Number of parameters ``p``."""
        return self.theta.shape[1]


def _check_spd(matrix: np.ndarray, name: str) -> None:
    """Raise ValueError unless every (.., n, n) matrix is finite, symmetric and positive definite.

    Parameters
    ----------
    matrix : ndarray, shape (..., n, n)
    name : str
        Used in the message.
    """
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite")
    scale = max(1.0, float(np.max(np.abs(matrix), initial=0.0)))
    if np.max(np.abs(matrix - np.swapaxes(matrix, -1, -2)), initial=0.0) > 1e-12 * scale:
        raise ValueError(f"{name} must be symmetric")
    try:
        np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None


def _square(value, size: int, name: str) -> np.ndarray:
    """A positive number ``x`` as ``x * I``, or a validated SPD (size, size) matrix.

    Parameters
    ----------
    value : float or array_like, shape (size, size)
    size : int
    name : str
        Used in messages.

    Returns
    -------
    ndarray, shape (size, size)
    """
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        if not math.isfinite(float(array)) or float(array) <= 0:
            raise ValueError(f"{name} must be a positive number or an SPD matrix, got {float(array)}")
        return float(array) * np.eye(size)
    if array.shape != (size, size):
        raise ValueError(f"{name} must be a number or a {size}x{size} matrix, got shape {array.shape}")
    _check_spd(array, name)
    return array


@dataclass(frozen=True)
class RLSWeight:
    """An output weight R validated once (symmetric positive definite), for a loop of updates.

    Attributes
    ----------
    matrix : ndarray, shape (r, r)
    """

    matrix: np.ndarray


def rls_weight(R, r: int) -> RLSWeight:
    """Validate ``R`` (a positive number meaning ``R * I``, or an SPD (r, r) matrix) once.

    Parameters
    ----------
    R : float or array_like, shape (r, r)
    r : int
        Number of outputs.

    Returns
    -------
    RLSWeight
    """
    return RLSWeight(_square(R, r, "R"))


def _active_mask(active, batch: int) -> np.ndarray:
    """``active`` as a (B,) bool array (all ``True`` for ``None``)."""
    if active is None:
        return np.ones(batch, dtype=bool)
    mask = np.asarray(active)
    if mask.shape != (batch,) or mask.dtype != bool:
        raise ValueError(f"active must be a bool array of shape ({batch},), got {mask.dtype} {mask.shape}")
    return mask


def rls_init(theta0, P0, batch: int) -> RLSState:
    """Initial state of ``batch`` RLS estimators.

    Parameters
    ----------
    theta0 : array_like, shape (p,) or (B, p)
        Initial estimates; a (p,) vector is shared by every run.
    P0 : float or array_like, shape (p, p)
        Initial covariance ``P_{-1} = P_0 > 0``: a positive number means
        ``P0 * I``.
    batch : int
        Number of runs ``B >= 1``.

    Returns
    -------
    RLSState
        ``theta`` of shape (B, p), ``P`` of shape (B, p, p).

    Raises
    ------
    ValueError
        If ``batch < 1``, ``theta0`` has the wrong shape or is not finite, or
        ``P0`` is not a positive number or an SPD (p, p) matrix.
    """
    if int(batch) != batch or batch < 1:
        raise ValueError(f"batch must be a positive integer, got {batch}")
    batch = int(batch)
    theta = np.asarray(theta0, dtype=float)
    if theta.ndim == 1:
        theta = np.broadcast_to(theta, (batch, theta.size))
    if theta.ndim != 2 or theta.shape[0] != batch or theta.shape[1] < 1:
        raise ValueError(f"theta0 must have shape (p,) or ({batch}, p), got {np.shape(theta0)}")
    if not np.all(np.isfinite(theta)):
        raise ValueError("theta0 must be finite")
    P = _square(P0, theta.shape[1], "P0")
    return RLSState(theta, np.broadcast_to(P, (batch,) + P.shape))


def rls_update(state: RLSState, psi_t, Y, R, active=None) -> RLSState:
    """One multi-output RLS step (thesis eqs 2.8-2.9) for every run.

    Parameters
    ----------
    state : RLSState
        ``theta`` (B, p) and ``P`` (B, p, p).
    psi_t : array_like, shape (B, r, p)
        ``Psi'``, the regressor matrix of the observation ``Y = Psi' theta``.
    Y : array_like, shape (B, r)
        Observations.
    R : float or array_like, shape (r, r), or RLSWeight
        Output weight ``R = R' > 0``; a positive number means ``R * I``; an
        :class:`RLSWeight` (from :func:`rls_weight`) skips the re-validation.
    active : array_like of bool, shape (B,), optional
        Runs to update; the rows of the others are returned unchanged, bit for
        bit, and their data are not used (they may be NaN).  ``None``: all.

    Returns
    -------
    RLSState
        ``theta_new = theta + P Psi S^{-1} (Y - Psi' theta)`` and
        ``P_new = sym(P - P Psi S^{-1} Psi' P)`` with ``S = Psi' P Psi + R``
        (an L D L' solve of the SPD S, ``P`` never inverted; ``sym(X) = (X + X')/2``):
        the arithmetic of :func:`dtctl.sim.step.estimators.rls_update`.

    Raises
    ------
    ValueError
        On inconsistent shapes, a bad ``R`` or a bad ``active``.
    """
    batch, p = state.theta.shape
    psi_t = np.asarray(psi_t, dtype=float)
    if psi_t.ndim != 3 or psi_t.shape[0] != batch or psi_t.shape[2] != p:
        raise ValueError(f"psi_t must have shape ({batch}, r, {p}), got {psi_t.shape}")
    r = psi_t.shape[1]
    Y = np.asarray(Y, dtype=float)
    if Y.shape != (batch, r):
        raise ValueError(f"Y must have shape ({batch}, {r}), got {Y.shape}")
    if isinstance(R, RLSWeight):
        if R.matrix.shape != (r, r):
            raise ValueError(f"R must be {r}x{r}, got {R.matrix.shape}")
        weight = R.matrix
    else:
        weight = _square(R, r, "R")
    mask = _active_mask(active, batch)

    return rls_step(state, psi_t, Y, weight, mask, np.float64)


def rls_step(state: RLSState, psi_t, Y, weight, mask, dtype) -> RLSState:
    """:func:`dtctl.sim.step.estimators.rls_update` on batch-first arrays, in ``dtype`` arithmetic.

    Parameters
    ----------
    state : RLSState
    psi_t : ndarray, shape (B, r, p)
    Y : ndarray, shape (B, r)
    weight : ndarray, shape (r, r)
        A validated R.
    mask : ndarray of bool, shape (B,)
        Runs to update.
    dtype : numpy float type

    Returns
    -------
    RLSState
        float64 arrays (holding float32 numbers for ``dtype=np.float32``).
    """
    batch, p = state.theta.shape
    r = psi_t.shape[1]
    theta = np.array(state.theta.T, dtype=dtype)
    P = np.array(np.transpose(state.P, (1, 2, 0)), dtype=dtype)
    psi = np.asarray(np.reshape(psi_t, (batch, r * p)).T, dtype=dtype)
    work = (np.empty((p, r, batch), dtype), np.empty((r, r, batch), dtype), np.empty((r, 1 + p, batch), dtype))
    with np.errstate(all="ignore"):
        numpy_backend(None, dtype).rls_update(theta, P, psi, np.asarray(Y.T, dtype=dtype), np.asarray(weight, dtype=dtype), p, r, *work, mask)
    return RLSState(
        np.where(mask[:, None], theta.T.astype(float), state.theta),
        np.where(mask[:, None, None], np.transpose(P, (2, 0, 1)).astype(float), state.P),
    )


def rls_lyapunov(state: RLSState, theta_true) -> np.ndarray:
    """Lyapunov function ``V = theta_tilde' P^{-1} theta_tilde`` of eq 2.12.

    Parameters
    ----------
    state : RLSState
        ``theta`` (B, p), ``P`` (B, p, p).
    theta_true : array_like, shape (p,) or (B, p)
        The true parameters.

    Returns
    -------
    ndarray, shape (B,)
        ``V`` per run, with ``theta_tilde = theta - theta_true`` and
        ``P^{-1} theta_tilde`` from a solve (no inverse).
    """
    error = state.theta - np.broadcast_to(np.asarray(theta_true, dtype=float), state.theta.shape)
    weighted = np.linalg.solve(state.P, error[:, :, None])[:, :, 0]
    return np.einsum("bp,bp->b", error, weighted)


def check_projection(a: float, c: float) -> None:
    """Raise ValueError unless the projection's gain and offset satisfy eq 5.24 (0 < a < 2, c > 0).

    Parameters
    ----------
    a, c : float
    """
    if not (math.isfinite(a) and 0.0 < a < 2.0):
        raise ValueError(f"the projection gain a must satisfy 0 < a < 2 (eq 5.24), got {a}")
    if not (math.isfinite(c) and c > 0.0):
        raise ValueError(f"the projection offset c must be positive (eq 5.24), got {c}")


def projection_update(theta, psi, y, a: float, c: float, active=None) -> np.ndarray:
    """One step of the normalized projection algorithm (thesis eq 5.14, ``d = 1``).

    Parameters
    ----------
    theta : array_like, shape (B, p)
        Current estimates.
    psi : array_like, shape (B, p)
        Regressors, with observation ``y = psi' theta``.
    y : array_like, shape (B,)
        Observations.
    a : float
        Gain, ``0 < a < 2``.
    c : float
        Offset, ``c > 0``.
    active : array_like of bool, shape (B,), optional
        Runs to update; the others keep their rows bit for bit (their data
        are not used).  ``None``: all.

    Returns
    -------
    ndarray, shape (B, p)
        ``theta - a psi (psi' theta - y) / (c + psi' psi)``.

    Raises
    ------
    ValueError
        If ``a`` is not in (0, 2), ``c`` is not positive, or shapes disagree.
    """
    check_projection(a, c)
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 2:
        raise ValueError(f"theta must have shape (B, p), got {theta.shape}")
    psi = np.asarray(psi, dtype=float)
    y = np.asarray(y, dtype=float)
    if psi.shape != theta.shape or y.shape != theta.shape[:1]:
        raise ValueError(
            f"psi must have shape {theta.shape} and y shape {theta.shape[:1]}, got {psi.shape} and {y.shape}"
        )
    mask = _active_mask(active, theta.shape[0])
    new = np.array(theta.T, dtype=float)
    with np.errstate(all="ignore"):
        numpy_backend(None).projection_update(new, psi.T, y, a, c, theta.shape[1], mask)
    return np.where(mask[:, None], new.T, theta)
