"""Tracking-error design: companion matrix, discrete Lyapunov solution, bounds.

The tracking error of order ``g`` obeys ``e(k+1) = A e(k)`` with the
companion matrix ``A = A_g`` of the polynomial (thesis eq 2.18)::

    z^g + alpha_1 z^{g-1} + ... + alpha_g = prod_i (z - p_i)

The Lyapunov matrix ``Lambda`` solves (thesis eq 2.25)::

    A' Lambda A - Lambda + I = -Q          (Q symmetric positive definite)

and yields the constants of the steady-state bound (thesis eqs 2.38–2.40).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dtctl.errors import SolverError
from dtctl.numeric.polynomial import readonly_copy as _frozen
from dtctl.tolerances import DEFAULT, Tolerances

__all__ = [
    "SteadyStateBound",
    "TrackingDesign",
    "companion_matrix",
    "design_tracking",
    "solve_discrete_lyapunov",
    "steady_state_bound",
    "tracking_alpha",
]

_IMAGINARY_TOLERANCE = 1e-9  # relative size of an imaginary part that is "negligible"


def tracking_alpha(poles: Sequence[complex]) -> np.ndarray:
    """Coefficients ``alpha`` of the monic polynomial with the given roots.

    Parameters
    ----------
    poles : sequence of float (or complex in conjugate pairs), length g
        Roots of ``z^g + alpha_1 z^{g-1} + ... + alpha_g``; ``g >= 1``.

    Returns
    -------
    ndarray, shape (g,)
        ``[alpha_1, ..., alpha_g]`` (``numpy.poly`` without the leading 1,
        real part).

    Raises
    ------
    ValueError
        If ``poles`` is empty or not finite, or the coefficients have a
        non-negligible imaginary part (complex poles not in conjugate pairs).
    """
    roots = np.asarray(poles, dtype=complex).ravel()
    if roots.size == 0:
        raise ValueError("at least one pole is required")
    if not np.all(np.isfinite(roots)):
        raise ValueError(f"poles must be finite, got {list(poles)!r}")
    coefficients = np.atleast_1d(np.poly(roots))[1:].astype(complex)
    scale = max(1.0, float(np.max(np.abs(coefficients))))
    if np.max(np.abs(coefficients.imag)) > _IMAGINARY_TOLERANCE * scale:
        raise ValueError(f"poles {list(poles)!r} give complex coefficients (not conjugate pairs)")
    return coefficients.real.copy()


def companion_matrix(alpha: Sequence[float]) -> np.ndarray:
    """Companion matrix ``A_g`` of thesis eq 2.18.

    Parameters
    ----------
    alpha : sequence of float, length g
        ``[alpha_1, ..., alpha_g]``, ``g >= 1``.

    Returns
    -------
    ndarray, shape (g, g)
        Ones on the superdiagonal, last row ``[-alpha_g, ..., -alpha_1]``,
        zeros elsewhere; ``[[-alpha_1]]`` for ``g = 1``.  Its characteristic
        polynomial is ``z^g + alpha_1 z^{g-1} + ... + alpha_g``.

    Raises
    ------
    ValueError
        If ``alpha`` is empty.
    """
    coefficients = np.asarray(alpha, dtype=float).ravel()
    order = coefficients.size
    if order == 0:
        raise ValueError("alpha must have at least one entry")
    matrix = np.eye(order, k=1)
    matrix[-1, :] = -coefficients[::-1]
    return matrix




@dataclass(frozen=True, eq=False)
class TrackingDesign:
    """A tracking-error design and its Lyapunov certificate.

    With ``W = Q + I`` and ``V(e) = e' Lambda e``, the Lyapunov equation gives
    ``V(A e) - V(e) = -e' W e <= -lambda_min(W) |e|^2
    <= -(lambda_min(W) / lambda_max(Lambda)) V(e)``, hence
    ``V(A^k e) <= rho^k V(e)`` with ``rho = 1 - lambda_min(W)/lambda_max(Lambda)``
    (``0 <= rho < 1`` since ``Lambda >= W``).  From
    ``lambda_min(Lambda) |x|^2 <= V(x) <= lambda_max(Lambda) |x|^2``::

        ||A^k||_2 <= alpha1 * alpha2^k,   alpha1 = sqrt(lambda_max(Lambda)/lambda_min(Lambda)),
                                          alpha2 = sqrt(rho)

    for all ``k >= 0``.  Equality compares identity (fields hold arrays).

    Attributes
    ----------
    poles : tuple of float, length g
        Desired tracking-error poles.
    alpha : tuple of float, length g
        ``[alpha_1, ..., alpha_g]`` of the monic polynomial with those roots.
    A : ndarray, shape (g, g)
        Companion matrix (thesis eq 2.18).
    Q : ndarray, shape (g, g)
        Symmetric positive definite weight of the Lyapunov equation.
    schur_stable : bool
        Spectral radius of ``A`` below 1.
    Lambda : ndarray, shape (g, g)
        Symmetric solution of ``A' Lambda A - Lambda + I = -Q``.
    residual : float
        ``max |A' Lambda A - Lambda + I + Q|``.
    K2 : float
        ``lambda_max(A' Lambda A)``.
    c2 : float
        ``K2 + 1``.
    alpha1, alpha2 : float
        Constants with ``||A^k||_2 <= alpha1 * alpha2^k`` (see above).
    bound_factor : float
        ``alpha1 / (1 - alpha2)`` (the factor of thesis eqs 2.39–2.40).
    """

    poles: tuple
    alpha: tuple
    A: np.ndarray
    Q: np.ndarray
    schur_stable: bool
    Lambda: np.ndarray
    residual: float
    K2: float
    c2: float
    alpha1: float
    alpha2: float
    bound_factor: float

    def to_dict(self) -> dict:
        """Plain JSON-able dictionary (floats, lists, bools)."""
        return {
            "poles": [float(p) for p in self.poles],
            "alpha": [float(a) for a in self.alpha],
            "A": self.A.tolist(),
            "Q": self.Q.tolist(),
            "schur_stable": bool(self.schur_stable),
            "Lambda": self.Lambda.tolist(),
            "residual": float(self.residual),
            "K2": float(self.K2),
            "c2": float(self.c2),
            "alpha1": float(self.alpha1),
            "alpha2": float(self.alpha2),
            "bound_factor": float(self.bound_factor),
        }


def _weight_matrix(Q, order: int) -> np.ndarray:
    """Validate ``Q`` (a positive number or an SPD matrix) and return it as (g, g).

    Parameters
    ----------
    Q : float or array_like, shape (g, g)
        Weight: a number means ``Q * I``.
    order : int
        ``g``.

    Returns
    -------
    ndarray, shape (g, g)
        The symmetric positive definite weight.

    Raises
    ------
    ValueError
        If ``Q`` has the wrong shape, is not finite, not symmetric, or not
        positive definite.
    """
    weight = np.asarray(Q, dtype=float)
    if weight.ndim == 0:
        weight = float(weight) * np.eye(order)
    if weight.shape != (order, order):
        raise ValueError(f"Q must be a number or a {order}x{order} matrix, got shape {weight.shape}")
    if not np.all(np.isfinite(weight)):
        raise ValueError("Q must be finite")
    scale = max(1.0, float(np.max(np.abs(weight))))
    if np.max(np.abs(weight - weight.T)) > 1e-12 * scale:
        raise ValueError("Q must be symmetric")
    weight = 0.5 * (weight + weight.T)
    smallest = float(np.min(np.linalg.eigvalsh(weight)))
    if smallest <= 0.0:
        raise ValueError(f"Q must be positive definite (smallest eigenvalue {smallest:.3g})")
    return weight


def _real_poles(poles: Sequence[float]) -> tuple:
    """Validate the poles (non-empty, real, finite) and return them as floats."""
    values = np.asarray(poles)
    if values.size == 0:
        raise ValueError("at least one pole is required")
    if np.iscomplexobj(values):
        raise ValueError("design_tracking needs real poles")
    values = values.astype(float).ravel()
    if not np.all(np.isfinite(values)):
        raise ValueError(f"poles must be finite, got {values.tolist()!r}")
    return tuple(float(v) for v in values)


def _decay_constants(Lambda: np.ndarray, weight_plus_identity: np.ndarray) -> tuple[float, float]:
    """``alpha1, alpha2`` of ``||A^k|| <= alpha1 alpha2^k`` (see TrackingDesign)."""
    lambda_eigs = np.linalg.eigvalsh(Lambda)
    w_min = float(np.min(np.linalg.eigvalsh(weight_plus_identity)))
    rho = min(1.0, max(0.0, 1.0 - w_min / float(lambda_eigs[-1])))
    return float(np.sqrt(lambda_eigs[-1] / lambda_eigs[0])), float(np.sqrt(rho))


def solve_discrete_lyapunov(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Solve ``a X a' - X + q = 0`` for real ``X`` with scipy (python-control's ``dlyap`` is the test cross-check).

    ``scipy.linalg`` is imported here, on first use, so that ``dtctl --help`` and
    the commands that never solve a Lyapunov equation do not pay for it.

    Parameters
    ----------
    a : ndarray, shape (g, g)
        Real square matrix with spectral radius below 1.
    q : ndarray, shape (g, g)
        Real symmetric right-hand side.

    Returns
    -------
    ndarray, shape (g, g)
        The solution ``X`` (float).
    """
    import scipy.linalg

    return np.asarray(scipy.linalg.solve_discrete_lyapunov(np.asarray(a, dtype=float), np.asarray(q, dtype=float)), dtype=float)


def design_tracking(poles: Sequence[float], Q=1.0, *, tolerances: Tolerances = DEFAULT) -> TrackingDesign:
    """Design the tracking error dynamics and solve its Lyapunov equation.

    Solves ``A' Lambda A - Lambda + I = -Q`` with
    ``solve_discrete_lyapunov(A.T, Q + I)`` (scipy's solver; it solves
    ``A X A' - X + Q = 0``, so passing ``A.T`` gives
    ``A' X A - X + (Q + I) = 0``; python-control's ``dlyap`` uses the same
    convention and is the cross-check in the tests), symmetrizes ``Lambda``
    and checks the residual.

    Parameters
    ----------
    poles : sequence of float, length g
        Real tracking-error poles, all strictly inside the unit circle.
    Q : float or array_like, shape (g, g), optional
        Weight: a positive number (times the identity) or a symmetric
        positive definite matrix (default 1.0).
    tolerances : Tolerances, optional
        ``tolerances.lyapunov_residual`` bounds the accepted residual,
        relative to ``max(1, max |Lambda|)``.

    Returns
    -------
    TrackingDesign
        The design (``schur_stable`` is always True for a returned design).

    Raises
    ------
    ValueError
        If the poles are empty, complex or not finite, if ``Q`` is not
        symmetric positive definite, or if a pole lies on or outside the unit
        circle (no Lyapunov solution exists).
    SolverError
        If the Lyapunov residual exceeds the tolerance.
    """
    real_poles = _real_poles(poles)
    alpha = tracking_alpha(real_poles)
    A = companion_matrix(alpha)
    weight = _weight_matrix(Q, A.shape[0])
    spectral_radius = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not spectral_radius < 1.0:
        raise ValueError(
            f"poles {list(real_poles)} are not inside the unit circle (spectral radius "
            f"{spectral_radius:.6g}): the Lyapunov equation has no positive definite solution"
        )
    weight_plus_identity = weight + np.eye(A.shape[0])
    Lambda = solve_discrete_lyapunov(A.T, weight_plus_identity)
    Lambda = 0.5 * (Lambda + Lambda.T)
    residual = float(np.max(np.abs(A.T @ Lambda @ A - Lambda + weight_plus_identity)))
    if not residual <= tolerances.lyapunov_residual * max(1.0, float(np.max(np.abs(Lambda)))):
        raise SolverError(f"discrete Lyapunov residual {residual:.3g} exceeds the tolerance")
    K2 = float(np.max(np.linalg.eigvalsh(A.T @ Lambda @ A)))
    alpha1, alpha2 = _decay_constants(Lambda, weight_plus_identity)
    return TrackingDesign(
        poles=real_poles,
        alpha=tuple(float(a) for a in alpha),
        A=_frozen(A),
        Q=_frozen(weight),
        schur_stable=True,
        Lambda=_frozen(Lambda),
        residual=residual,
        K2=K2,
        c2=K2 + 1.0,
        alpha1=alpha1,
        alpha2=alpha2,
        bound_factor=alpha1 / (1.0 - alpha2),
    )


@dataclass(frozen=True)
class SteadyStateBound:
    """The steady-state tracking bound of thesis eq 2.40.

    Attributes
    ----------
    mu : float
        The adaptation/gain parameter ``mu`` (> 0).
    beta : float
        ``alpha1 / (c (1 - alpha2)) * sqrt(mu lambda_min(Q) / ||Lambda||)``.
    bound : float
        ``sqrt((beta^2 - 1) / (mu ||Lambda||))`` when ``beta > 1``, else 0.0.
    """

    mu: float
    beta: float
    bound: float

    def to_dict(self) -> dict:
        """Plain JSON-able dictionary of floats."""
        return {"mu": float(self.mu), "beta": float(self.beta), "bound": float(self.bound)}


def steady_state_bound(design: TrackingDesign, mu: float, lambda_min_Q: float | None = None) -> SteadyStateBound:
    """Evaluate ``beta`` and the steady-state bound of thesis eq 2.40.

    ``beta = alpha1 / (c (1 - alpha2)) * sqrt(mu lambda_min(Q) / ||Lambda||)``
    with ``c = sqrt(c2)`` and ``||Lambda||`` the spectral norm; the bound is
    ``sqrt((beta^2 - 1) / (mu ||Lambda||))`` when ``beta > 1`` and 0.0
    otherwise.

    Parameters
    ----------
    design : TrackingDesign
        Result of :func:`design_tracking`.
    mu : float
        Positive parameter ``mu``.
    lambda_min_Q : float, optional
        Smallest eigenvalue of ``Q`` to use; defaults to that of ``design.Q``.

    Returns
    -------
    SteadyStateBound

    Raises
    ------
    ValueError
        If ``mu`` or ``lambda_min_Q`` is not a positive finite number.
    """
    mu = float(mu)
    if not (np.isfinite(mu) and mu > 0.0):
        raise ValueError(f"mu must be a positive number, got {mu!r}")
    if lambda_min_Q is None:
        lambda_min_Q = float(np.min(np.linalg.eigvalsh(design.Q)))
    lambda_min_Q = float(lambda_min_Q)
    if not (np.isfinite(lambda_min_Q) and lambda_min_Q > 0.0):
        raise ValueError(f"lambda_min_Q must be a positive number, got {lambda_min_Q!r}")
    lambda_norm = float(np.linalg.norm(design.Lambda, 2))
    c = float(np.sqrt(design.c2))
    beta = design.alpha1 / (c * (1.0 - design.alpha2)) * float(np.sqrt(mu * lambda_min_Q / lambda_norm))
    bound = float(np.sqrt((beta**2 - 1.0) / (mu * lambda_norm))) if beta > 1.0 else 0.0
    return SteadyStateBound(mu=mu, beta=beta, bound=bound)
