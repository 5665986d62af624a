"""Independent oracles for generated cases: numbers computed without dtctl's symbolic path.

Every oracle works on a :class:`~dtctl.testing.families.GeneratedCase`'s own
numeric map (its terms evaluate with numpy, never through sympy, the case
parser or :mod:`dtctl.numeric.compile`), so an error in dtctl's composition,
normal form, zero dynamics or compilation cannot cancel in the comparison.

Derivatives are taken by the **complex step**, d f / d x = Im f(x + i h) / h
with h = 1e-30: for the analytic terms the families use (polynomials, rational
functions, sin, cos, tanh, exp) it has no subtractive cancellation, so the
Jacobians are exact to rounding (relative error ~1e-16), and a derivative that
vanishes identically comes out exactly 0.  The tolerances below follow from
that; each is stated where it is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

COMPLEX_STEP = 1e-30
"""The complex step h: far below any term's curvature scale, so the first-order formula is exact to rounding."""

ZERO_DERIVATIVE = 1e-12
"""|dy(k+i)/du| below this (relative to 1 + |y|) at every probe counts as identically zero.

Complex-step derivatives of a function that does not depend on u are exactly
0; one that does has |dy/du| >= ~1e-3 by construction of the families
(coefficients bounded away from 0), so any threshold in between decides.
"""

PROBES = 5
"""Probe points of the relative-degree oracle (near the equilibrium, fixed seed)."""


def complex_jacobian(fn, x: np.ndarray) -> np.ndarray:
    """Jacobian of ``fn`` at ``x`` by the complex step.

    Parameters
    ----------
    fn : callable
        ``fn(x) -> ndarray (m,)``, analytic, accepting complex arrays.
    x : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (m, n)
    """
    x = np.asarray(x, dtype=complex)
    columns = []
    for j in range(x.size):
        step = np.zeros(x.size, dtype=complex)
        step[j] = 1j * COMPLEX_STEP
        columns.append(np.imag(np.asarray(fn(x + step))) / COMPLEX_STEP)
    return np.array(columns).T.reshape(-1, x.size)


def y_ahead(case, x, u, i: int, values=None):
    """y(k+i) with u(k) = u and u(k+1) = ... = 0: h(f_o^(i-1)(F(x, u))), by numeric composition.

    Parameters
    ----------
    case : GeneratedCase
    x : ndarray, shape (n,)
    u : complex or float
    i : int, >= 1
    values : dict, optional
        Parameter / design values (default: the case's).

    Returns
    -------
    complex
    """
    z = case.step(np.asarray(x, dtype=complex), u, values)
    for _ in range(i - 1):
        z = case.step(z, 0.0, values)
    return complex(case.output_of(z, values))


def du(case, x, u, i: int, values=None) -> float:
    """dy(k+i)/du at (x, u), by the complex step (exact to rounding).

    Parameters
    ----------
    case : GeneratedCase
    x : ndarray, shape (n,)
    u : float
    i : int
    values : dict, optional

    Returns
    -------
    float
    """
    return float(np.imag(y_ahead(case, x, u + 1j * COMPLEX_STEP, i, values)) / COMPLEX_STEP)


def relative_degree(case, probes: int = PROBES, seed: int = 11):
    """The relative degree by numeric composition: the first i with dy(k+i)/du not identically zero.

    Parameters
    ----------
    case : GeneratedCase
    probes : int
        Random points near the equilibrium (|dx| <= 0.3, |u| <= 0.3) where
        the derivative is taken, plus the equilibrium itself.
    seed : int

    Returns
    -------
    g : int or None
        None when the input has not appeared after n steps, or appears but
        dy(k+g)/du vanishes at the equilibrium (then dtctl refuses too).
    """
    rng = np.random.default_rng(seed)
    x_e = case.equilibrium_vector()
    points = [(x_e + rng.uniform(-0.3, 0.3, case.n), rng.uniform(-0.3, 0.3)) for _ in range(probes)]
    for i in range(1, case.n + 1):
        scale = [1.0 + abs(y_ahead(case, x, u, i)) for x, u in points]
        if all(abs(du(case, x, u, i)) <= ZERO_DERIVATIVE * s for (x, u), s in zip(points, scale)):
            continue
        at_rest = du(case, x_e, case.u_rest, i)
        return i if abs(at_rest) > ZERO_DERIVATIVE * (1.0 + abs(y_ahead(case, x_e, case.u_rest, i))) else None
    return None


def linearization(case, values=None):
    """(A, B, C) of the discrete model at the equilibrium, by the complex step.

    Parameters
    ----------
    case : GeneratedCase
    values : dict, optional

    Returns
    -------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    C : ndarray, shape (1, n)
    """
    x_e, u_e = case.equilibrium_vector(), case.u_rest
    A = complex_jacobian(lambda x: case.step(x, u_e, values), x_e)
    B = complex_jacobian(lambda u: case.step(x_e.astype(complex), u[0], values), np.array([u_e]))
    C = complex_jacobian(lambda x: np.atleast_1d(case.output_of(x, values)), x_e)
    return A, B, C


def invariant_zeros(A, B, C) -> np.ndarray:
    """Transmission zeros of (A, B, C, 0): the finite generalized eigenvalues of the Rosenbrock pencil.

    For a plant of relative degree g at the equilibrium these are the n - g
    eigenvalues of the zero dynamics' Jacobian (the zeros of the linearization
    are the poles of its zero dynamics).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    C : ndarray, shape (1, n)

    Returns
    -------
    ndarray of complex
    """
    n = A.shape[0]
    pencil = np.block([[A, B], [C, np.zeros((1, 1))]])
    weight = np.block([[np.eye(n), np.zeros((n, 1))], [np.zeros((1, n + 1))]])
    alpha, beta = scipy.linalg.eig(pencil, weight, homogeneous_eigvals=True)[0]
    finite = np.abs(beta) > 1e-9 * np.abs(alpha)
    return alpha[finite] / beta[finite]


ZERO_TOLERANCE = 1e-7
"""Absolute tolerance on the zero-dynamics eigenvalues (matched, :mod:`dtctl.testing.spectra`).

The pencil's entries are exact to rounding (complex step), and dtctl's
Jacobian is exact rational arithmetic or sympy at 30 digits; a simple zero is
then right to ~1e-13 cond, a double one (a Jordan block) to ~sqrt(1e-16) =
1e-8.  The families draw distinct coefficients, so 1e-7 leaves a margin for
conditioning without hiding a wrong eigenvalue (errors of a wrong formula are
O(coefficient) ~ 1e-2 and up).
"""


def law_input(case, x, y_target: float, g: int, values=None, u0: float = 0.0, iterations: int = 50) -> float:
    """u with y(k+g)(x, u) = y_target, by Newton on the numeric composition (complex-step slope).

    Parameters
    ----------
    case : GeneratedCase
    x : ndarray, shape (n,)
    y_target : float
    g : int
    values : dict, optional
    u0 : float
    iterations : int

    Returns
    -------
    float
        NaN when Newton does not converge to 1e-12 (1 + |y_target|).
    """
    u = float(u0)
    for _ in range(iterations):
        value = y_ahead(case, x, u, g, values).real - y_target
        slope = du(case, x, u, g, values)
        if not np.isfinite(slope) or slope == 0.0:
            return float("nan")
        step = value / slope
        u -= step
        if abs(step) <= 1e-15 * (1.0 + abs(u)):
            break
    final = y_ahead(case, x, u, g, values).real - y_target
    return u if abs(final) <= 1e-12 * (1.0 + abs(y_target)) else float("nan")


@dataclass(frozen=True)
class TrackingRun:
    """The oracle's own closed-loop run of the nominal law.

    Attributes
    ----------
    error : ndarray, shape (K + 1,)
        y(k) - y_m(k).
    u : ndarray, shape (K,)
    stable : bool
        Every state and input finite and below 1e6.
    """

    error: np.ndarray
    u: np.ndarray
    stable: bool


def nominal_tracking(case, alpha, reference, steps: int, values=None) -> TrackingRun:
    """Run the nominal linearizing law with exact parameters on the oracle's own map.

    u(k) solves y(k+g) = v with v = y_m(k+g) + sum_i alpha_i (y_m(k+g-i) - y(k+g-i)),
    the predictions y(k+j) by composition of the map (u = 0 ahead): the
    tracking error then obeys e(k+g) + alpha_1 e(k+g-1) + ... + alpha_g e(k) = 0
    exactly, so it decays to rounding when the tracking poles are inside the
    unit circle and the internal states stay bounded.

    Parameters
    ----------
    case : GeneratedCase
    alpha : sequence of float, length g
    reference : callable
        ``reference(k) -> float`` (y_m).
    steps : int
    values : dict, optional

    Returns
    -------
    TrackingRun
    """
    g = len(alpha)
    x = case.equilibrium_vector().astype(float)
    errors, inputs = [], []
    u = case.u_rest
    for k in range(steps):
        predicted = [case.output_of(x, values).real if j == 0 else None for j in range(g)]
        z = x.astype(complex)
        for j in range(1, g):
            z = case.step(z, 0.0, values)
            predicted[j] = complex(case.output_of(z, values)).real
        errors.append(predicted[0] - reference(k))
        v = reference(k + g) + sum(alpha[i - 1] * (reference(k + g - i) - predicted[g - i]) for i in range(1, g + 1))
        u = law_input(case, x, v, g, values, u0=u)
        if not np.isfinite(u):
            return TrackingRun(np.array(errors), np.array(inputs), False)
        inputs.append(u)
        x = case.step(x.astype(complex), u, values).real
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > 1e6 or abs(u) > 1e6:
            return TrackingRun(np.array(errors), np.array(inputs), False)
    errors.append(case.output_of(x, values).real - reference(steps))
    return TrackingRun(np.array(errors), np.array(inputs), True)


TRACKING_TOLERANCE = 1e-9
"""Steady-state |e| of the oracle's nominal run and of dtctl's, when both stay bounded.

e obeys the tracking polynomial exactly, so after K = 300 steps with poles
of modulus <= 0.6 the initial error is scaled by <= 0.6^270 ~ 1e-60; what is
left is the rounding of each step's Newton solve and composition, ~1e-15
(1 + |x|) per step, accumulated through a stable filter: < 1e-12 for the
families' signal sizes.  1e-9 leaves three orders of margin.
"""


def rls_identification(case, estimator_update, rng_seed: int = 5, steps: int = 400, amplitude: float = 0.2):
    """Identify the unknown parameters from persistently exciting data on the oracle's map.

    The plant is driven by white noise u ~ U(-a, a) around its rest input
    (persistently exciting of every order for a linearly parametrized model
    whose regressor columns are independent functions of the data); a
    closed-loop-free open run of a stable plant is needed, so the state is
    reset to the equilibrium whenever it leaves |x - x_e| <= 1.

    Parameters
    ----------
    case : GeneratedCase
    estimator_update : callable
        ``estimator_update(x, u, x_next) -> None``: feeds one transition to
        the estimator under test.
    rng_seed : int
    steps : int
    amplitude : float

    Returns
    -------
    int
        The number of transitions fed.
    """
    rng = np.random.default_rng(rng_seed)
    x_e = case.equilibrium_vector().astype(float)
    x = x_e.copy()
    for _ in range(steps):
        u = case.u_rest + rng.uniform(-amplitude, amplitude)
        x_next = case.step(x.astype(complex), u).real
        estimator_update(x, u, x_next)
        x = x_next if np.all(np.isfinite(x_next)) and np.max(np.abs(x_next - x_e)) <= 1.0 else x_e + rng.uniform(-0.1, 0.1, x.size)
    return steps


RLS_TOLERANCE = 1e-6
"""|theta_hat - theta| / (1 + |theta|) after 400 noise-free, persistently exciting transitions.

Noise-free data make the least-squares solution exact; RLS with P0 = 1e6 I
starts from a prior whose weight decays like 1/(P0 sum |psi|^2) ~ 1e-6 / 400
and otherwise accumulates only rounding, ~1e-13.  A regressor that is
not the model (a wrong column) leaves an error of the order of the
parameters themselves.
"""
