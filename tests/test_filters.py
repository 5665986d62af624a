"""The derivative filter of thesis section 6.1: the difference equation against scipy's
Tustin discretization, and what the printed coefficients 9.09091 and 0.9802 are."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from dtctl.sim.filters import (
    PRINTED_GAIN,
    PRINTED_POLE,
    backward_difference,
    printed_filter,
    tustin_filter,
)

T = 1.0 / 200.0  # section 6.3


def _bilinear(num, den, period):
    """scipy's Tustin discretization: (numerator, denominator) in powers of z^-1."""
    b, a, _ = scipy.signal.cont2discrete((num, den), period, method="bilinear")
    return np.ravel(b), np.ravel(a)


def test_tustin_filter_is_scipys_bilinear_discretization():
    for w in (4.0, 10.0, 200.0):
        b, a = _bilinear([w, 0.0], [1.0, w], T)  # w s/(s + w)
        num, den = tustin_filter(w, T).transfer()
        assert np.allclose(num, b, rtol=1e-13, atol=0) and np.allclose(den, a, rtol=1e-13, atol=0)


def test_tustin_of_10s_over_s_plus_10_at_1_200():
    filt = tustin_filter(10.0, T)
    assert filt.gain == pytest.approx(20 / 2.05, rel=1e-15)  # 2 x 10/(2 + 10/200) = 9.7561
    assert filt.pole == pytest.approx(390 / 410, rel=1e-15)  # 0.95122


def test_difference_equation_matches_the_transfer_function():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=500))
    for filt in (printed_filter(), tustin_filter(10.0, T), backward_difference(T)):
        v = np.zeros_like(x)
        for k in range(1, x.size):
            v[k] = filt.step(x[k : k + 1], x[k - 1 : k], v[k - 1 : k])[0]
        num, den = filt.transfer()
        expected = scipy.signal.lfilter(num, den, x - x[0])  # at rest before k = 0
        assert np.allclose(v, expected, rtol=1e-12, atol=1e-9)


def test_printed_coefficients_do_not_follow_from_s_over_s_plus_10_at_1_200():
    # D(s) = s/(s + 10) as printed: b = 0.97561, a = 0.95122; as a velocity, 10 s/(s + 10): b = 9.7561
    b, a = _bilinear([1.0, 0.0], [1.0, 10.0], T)
    assert b[0] == pytest.approx(0.97561, abs=1e-5) and -a[1] == pytest.approx(0.95122, abs=1e-5)
    b10, _ = _bilinear([10.0, 0.0], [1.0, 10.0], T)
    assert abs(PRINTED_GAIN - b[0]) > 8 and abs(PRINTED_GAIN - b10[0]) > 0.6
    assert abs(PRINTED_POLE + a[1]) > 0.028  # 0.9802 vs 0.95122


def test_what_the_printed_gain_is():
    # 9.09091 = 100/11: the Tustin gain of 10 s/(s + 10) at T = 0.02 s, or backward Euler's at T = 0.01 s
    b_tustin, _ = _bilinear([10.0, 0.0], [1.0, 10.0], 0.02)
    assert round(b_tustin[0], 5) == PRINTED_GAIN
    assert round(10.0 / (1.0 + 10.0 * 0.01), 5) == PRINTED_GAIN
    assert round(100 / 11, 5) == PRINTED_GAIN


def test_what_the_printed_pole_is():
    # 0.9802: the Tustin pole (2 - wT)/(2 + wT) with wT = 0.02 (w = 4 rad/s at 1/200), = 99/101;
    # e^-0.02 (the matched pole) agrees to the printed 4 digits
    _, a = _bilinear([4.0, 0.0], [1.0, 4.0], T)
    assert round(-a[1], 4) == PRINTED_POLE
    assert round(99 / 101, 4) == PRINTED_POLE
    assert round(math.exp(-0.02), 4) == PRINTED_POLE
    assert printed_filter().corner(T) == pytest.approx(4.0, abs=0.001)  # -ln(0.9802)/T = 3.9996 rad/s


def test_ramp_gains():
    # a ramp of slope 1 rad/s: the Tustin velocity filter settles at 1, the printed recursion at
    # 9.09091 x 0.005/(1 - 0.9802) = 2.2957 (slow velocities reported 2.3 times too large)
    k = np.arange(4000)
    x = k * T
    for filt, expected in ((tustin_filter(10.0, T), 1.0), (printed_filter(), PRINTED_GAIN * T / (1 - PRINTED_POLE)), (backward_difference(T), 1.0)):
        v = np.zeros(1)
        for i in range(1, k.size):
            v = filt.step(x[i : i + 1], x[i - 1 : i], v)
        assert v[0] == pytest.approx(expected, rel=1e-9)  # 4000 samples: the 0.9802 transient is 1e-35
        assert float(filt.ramp_gain(T)) == pytest.approx(expected, rel=1e-12)
    assert PRINTED_GAIN * T / (1 - PRINTED_POLE) == pytest.approx(2.2957, abs=1e-4)


def test_float32_inputs_give_float32_arithmetic():
    filt = tustin_filter(200.0, T)
    x = np.array([0.1, 0.2], dtype=np.float32)
    out = filt.step(x, np.zeros(2, dtype=np.float32), np.zeros(2, dtype=np.float32))
    assert out.dtype == np.float32
    exact = filt.step(x.astype(float), np.zeros(2), np.zeros(2))
    assert np.allclose(out, exact, rtol=2e-7, atol=0)  # a few float32 roundings (eps 1.2e-7)


def test_bad_bandwidth():
    with pytest.raises(ValueError, match="bandwidth"):
        tustin_filter(0.0, T)
