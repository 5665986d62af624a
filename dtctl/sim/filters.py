"""The derivative filter of thesis section 6.1: velocities from sampled positions.

Every filter here is the first-order recursion

    v(k) = b (x(k) - x(k-1)) + a v(k-1),      V(z)/X(z) = b (1 - z^-1) / (1 - a z^-1),

whose response to a ramp of slope s (x(k) = s k T) settles at
v = b T s / (1 - a): the *ramp gain* b T / (1 - a) is 1 for a velocity
estimate that is right at low frequency.

What the thesis prints, and what it says it did
------------------------------------------------
Section 6.1 says the velocities come from the bilinear (Tustin)
discretization of D(s) = s/(s + 10) at T = 1/200 s, and prints

    x2(k) = 9.09091 (x1(k) - x1(k-1)) + 0.9802 x2(k-1)

(the same for x4 from x3).  With s = (2/T)(1 - z^-1)/(1 + z^-1), a filter
c s/(s + w) becomes

    b = 2 c / (2 + w T),     a = (2 - w T) / (2 + w T).

* s/(s + 10) itself (c = 1, w = 10, T = 1/200): b = 400/410 = 0.97561,
  a = 390/410 = 0.95122.  Its ramp gain is 1/10: s/(s + 10) ~ s/10 at low
  frequency, a tenth of a derivative.
* The velocity filter it stands for, 10 s/(s + 10) (c = w = 10): b = 9.7561,
  a = 0.95122, ramp gain exactly 1.  This is the *derived* filter
  (``tustin`` with bandwidth 10; any bandwidth w gives c = w).
* The printed gain 9.09091 = 100/11 = 2 x 10/(2 + 10 x 0.02) is the Tustin
  gain of 10 s/(s + 10) at T = 0.02 s (a = 0.81818 there), and also the
  backward-Euler gain 10/(1 + 10 x 0.01) at T = 0.01 s (a = 0.90909).
* The printed pole 0.9802 = 99/101 (to 4 digits) = (2 - w T)/(2 + w T) with
  w T = 0.02: the Tustin pole of w = 4 rad/s at T = 1/200 (or of w = 10 at
  T = 1/500); e^-0.02 = 0.98020 is the same to 4 digits (the matched pole).

No single (c, w, T) gives both numbers.  Run at T = 1/200, the printed
recursion has its corner at -ln(0.9802)/T = 4.0 rad/s and a ramp gain of
9.09091 x 0.005 / 0.0198 = 2.2957: it reports slow velocities 2.3 times too
large, with a time constant of 50 samples (0.25 s).  Both are offered
(:func:`printed_filter`, :func:`tustin_filter`); which one the test-bed uses
is the ``filter`` key of the case's ``testbed:`` block.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dtctl.sim.step import sensors as _steps
from dtctl.sim.step.lang import bind, numpy_namespace

__all__ = ["PRINTED_GAIN", "PRINTED_POLE", "DerivativeFilter", "backward_difference", "printed_filter", "tustin_filter"]

PRINTED_GAIN = 9.09091
"""The gain b printed in thesis section 6.1."""

PRINTED_POLE = 0.9802
"""The pole a printed in thesis section 6.1."""

_FILTER = {np.dtype(t): bind([_steps.velocity_filter], numpy_namespace(t)).velocity_filter for t in (np.float32, np.float64)}
"""The one velocity filter (:func:`dtctl.sim.step.sensors.velocity_filter`) bound to numpy per float type."""


@dataclass(frozen=True)
class DerivativeFilter:
    """v(k) = gain (x(k) - x(k-1)) + pole v(k-1), for every run of a batch.

    Attributes
    ----------
    gain : float or ndarray, shape (B,)
        b.
    pole : float or ndarray, shape (B,)
        a, |a| < 1.
    """

    gain: float | np.ndarray
    pole: float | np.ndarray

    def step(self, x, x_previous, v_previous) -> np.ndarray:
        """One sample of the recursion.

        Parameters
        ----------
        x, x_previous : ndarray, shape (B,)
            The position now and one sample before.
        v_previous : ndarray, shape (B,)
            The previous output.

        Returns
        -------
        ndarray, shape (B,)
            In the dtype of the inputs (float32 inputs give float32 arithmetic).
        """
        dtype = np.float32 if np.result_type(x, x_previous, v_previous) == np.float32 else np.float64
        gain = np.asarray(self.gain, dtype=dtype)
        pole = np.asarray(self.pole, dtype=dtype)
        x, x_previous, v_previous = (np.asarray(a, dtype=dtype) for a in (x, x_previous, v_previous))
        return _FILTER[np.dtype(dtype)](x, x_previous, v_previous, False, gain, pole)

    def ramp_gain(self, period) -> np.ndarray:
        """The settled output for a ramp of unit slope: gain x T / (1 - pole) (1 for an unbiased velocity)."""
        return np.asarray(self.gain) * np.asarray(period) / (1.0 - np.asarray(self.pole))

    def transfer(self) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) in powers of z^-1: ([b, -b], [1, -a]) (scalar gain and pole only)."""
        return np.array([self.gain, -self.gain], dtype=float), np.array([1.0, -self.pole], dtype=float)

    def corner(self, period) -> np.ndarray:
        """The continuous corner frequency of the pole at period T: -ln(a)/T rad/s (0 < a < 1)."""
        return -np.log(np.asarray(self.pole)) / np.asarray(period)


def printed_filter(gain: float = PRINTED_GAIN, pole: float = PRINTED_POLE) -> DerivativeFilter:
    """The recursion of thesis section 6.1 with its printed coefficients (whatever the period).

    Parameters
    ----------
    gain : float
        9.09091 as printed.
    pole : float
        0.9802 as printed.

    Returns
    -------
    DerivativeFilter
    """
    return DerivativeFilter(float(gain), float(pole))


def tustin_filter(bandwidth, period) -> DerivativeFilter:
    """The Tustin discretization of w s/(s + w): b = 2w/(2 + wT), a = (2 - wT)/(2 + wT).

    Parameters
    ----------
    bandwidth : float
        w in rad/s (10 for the thesis's s/(s + 10) made a velocity).
    period : float or ndarray, shape (B,)
        T in s.

    Returns
    -------
    DerivativeFilter
        Ramp gain exactly 1.
    """
    w = float(bandwidth)
    if not (math.isfinite(w) and w > 0):
        raise ValueError(f"the filter bandwidth must be positive, got {bandwidth}")
    wT = w * np.asarray(period, dtype=float)
    return DerivativeFilter(2.0 * w / (2.0 + wT), (2.0 - wT) / (2.0 + wT))


def backward_difference(period) -> DerivativeFilter:
    """v(k) = (x(k) - x(k-1))/T: the simple difference section 6.1 set aside.

    Parameters
    ----------
    period : float or ndarray, shape (B,)

    Returns
    -------
    DerivativeFilter
    """
    return DerivativeFilter(1.0 / np.asarray(period, dtype=float), np.zeros_like(np.asarray(period, dtype=float)))
