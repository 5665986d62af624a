"""Controllers over a batch (batch-first arrays): adapters of the one law of :mod:`dtctl.sim.step.law`.

Certainty-equivalence feedback linearization (eqs 2.14, 3.6, 4.40, 5.6) and
PD, for callers that hold (B, n) arrays (studies, tests, the test-bed's
small-signal analysis); the engines call the step functions directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dtctl.numeric.compile import CompiledModel
from dtctl.sim.step import numpy_backend
from dtctl.sim.step.constants import NEWTON_ITERATIONS, SINGULAR_GAIN

__all__ = ["NEWTON_ITERATIONS", "SINGULAR_GAIN", "LinearizingLaw", "PDLaw"]


@dataclass(frozen=True)
class LinearizingLaw:
    """u = S^-1(x, v_hat - h o f_o^g) with v_hat = y_m(k+g) + sum alpha_i (y_m(k+g-i) - y_hat(k+g-i)).

    Attributes
    ----------
    compiled : CompiledModel
    alpha : ndarray, shape (g,)
        alpha_1, ..., alpha_g of the tracking polynomial.
    dtype : numpy float type
        The arithmetic (float32: the test-bed's board).
    """

    compiled: CompiledModel
    alpha: np.ndarray
    dtype: type = np.float64

    @cached_property
    def _step(self):
        return numpy_backend(self.compiled.functions, self.dtype)

    def _cast(self, array):
        return np.asarray(np.asarray(array, dtype=float).T, dtype=self.dtype)

    def external_input(self, x, y_m_ahead, values):
        """v_hat: shape (B,).  ``y_m_ahead`` (B, g+1) holds y_m(k), ..., y_m(k+g)."""
        g = self.compiled.g
        x, values = self._cast(x), self._cast(values)
        xi = np.empty((g, x.shape[1]), dtype=self.dtype)
        with np.errstate(all="ignore"):
            self._step.model_xi(x, self.dtype(0.0), x, values, xi)
            return self._step.external_input(xi, self._cast(y_m_ahead), self._cast(self.alpha).T, g)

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
            float64 (holding float32 numbers with ``dtype=np.float32``).
        held : ndarray of bool, shape (B,)
            Where B(x) was (numerically) zero or the inversion failed: u_previous is used.
        """
        g, B = self.compiled.g, np.shape(x)[0]
        xi, ab = np.empty((g, B), dtype=self.dtype), np.empty((2, B), dtype=self.dtype)
        held = np.zeros((1, B), dtype=bool)
        with np.errstate(all="ignore"):
            u = self._step.linearizing_input(
                self._cast(x), self._cast(y_m_ahead), self._cast(values), self._cast(self.alpha).T,
                self._cast(u_previous), g, bool(self.compiled.affine), xi, ab, held,
            )
        return np.asarray(u, dtype=float), held[0].copy()


@dataclass(frozen=True)
class PDLaw:
    """u = kp e + kd (e(k) - e(k-1))/T with e = y_m - y (the output error).

    Attributes
    ----------
    kp, kd : float or ndarray, shape (B,)
        One pair of gains for every run, or one per run (a sweep over kp and kd).
    period : ndarray, shape (B,)
    dtype : numpy float type
    """

    kp: float | np.ndarray
    kd: float | np.ndarray
    period: np.ndarray
    dtype: type = np.float64

    def input(self, error, error_previous):
        """Shape (B,), float64; array gains multiply run by run (:func:`dtctl.sim.step.law.pd_input`)."""
        cast = [np.asarray(np.asarray(a, dtype=float), dtype=self.dtype) for a in (error, error_previous, self.kp, self.kd, self.period)]
        with np.errstate(all="ignore"):
            return np.asarray(numpy_backend(None, self.dtype).pd_law(*cast), dtype=float)
