"""Controllers: certainty-equivalence feedback linearization (eqs 2.14, 3.6, 4.40, 5.6) and PD."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dtctl.numeric.compile import CompiledModel

SINGULAR_GAIN = 1e-12
"""|B(x)| below this (relative to 1 + |A| + |v|) counts as singular: the previous input is held."""

NEWTON_ITERATIONS = 30
"""Newton steps of the numerical inversion of y(k+g) = S(x, u) when it is not affine in u."""


@dataclass(frozen=True)
class LinearizingLaw:
    """u = S^-1(x, v_hat - h o f_o^g) with v_hat = y_m(k+g) + sum alpha_i (y_m(k+g-i) - y_hat(k+g-i)).

    Attributes
    ----------
    compiled : CompiledModel
    alpha : ndarray, shape (g,)
        alpha_1, ..., alpha_g of the tracking polynomial.
    """

    compiled: CompiledModel
    alpha: np.ndarray

    def external_input(self, x, y_m_ahead, values):
        """v_hat: shape (B,).  ``y_m_ahead`` (B, g+1) holds y_m(k), ..., y_m(k+g)."""
        g = self.compiled.g
        xi = self.compiled.xi(x, values)
        v = y_m_ahead[:, g].copy()
        for i in range(1, g + 1):
            v += self.alpha[i - 1] * (y_m_ahead[:, g - i] - xi[:, g - i])
        return v

    def input(self, x, y_m_ahead, values, u_previous):
        """The linearizing input and a mask of the runs whose input was held.

        Parameters
        ----------
        x : ndarray, shape (B, n)
        y_m_ahead : ndarray, shape (B, g + 1)
        values : ndarray, shape (B, V)
            The controller's values (estimates in the unknown columns).
        u_previous : ndarray, shape (B,)

        Returns
        -------
        u : ndarray, shape (B,)
        held : ndarray of bool, shape (B,)
            Where B(x) was (numerically) zero or the inversion failed: u_previous is used.
        """
        v = self.external_input(x, y_m_ahead, values)
        if self.compiled.affine:
            a, b = self.compiled.law_terms(x, values)
            held = ~(np.abs(b) > SINGULAR_GAIN * (1.0 + np.abs(a) + np.abs(v))) | ~np.isfinite(a)
            with np.errstate(all="ignore"):
                u = (v - a) / b
        else:
            u = np.array(u_previous, dtype=float, copy=True)
            for _ in range(NEWTON_ITERATIONS):
                s, ds = self.compiled.y_ahead(x, u, values)
                with np.errstate(all="ignore"):
                    u = u - (s - v) / ds
            s, _ = self.compiled.y_ahead(x, u, values)
            held = ~(np.abs(s - v) <= 1e-9 * (1.0 + np.abs(v))) | ~np.isfinite(u)
        u = np.where(held, u_previous, u)
        return u, held


@dataclass(frozen=True)
class PDLaw:
    """u = kp e + kd (e(k) - e(k-1))/T with e = y_m - y (the output error).

    Attributes
    ----------
    kp, kd : float or ndarray, shape (B,)
        One pair of gains for every run, or one per run (a sweep over kp and kd).
    period : ndarray, shape (B,)
    """

    kp: float | np.ndarray
    kd: float | np.ndarray
    period: np.ndarray

    def input(self, error, error_previous):
        """Shape (B,); array gains multiply run by run."""
        return self.kp * error + self.kd * (error - error_previous) / self.period
