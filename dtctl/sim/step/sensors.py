"""The test-bed's converters, sensors and filters (thesis Chapter 6), written once.

Restricted scalar style (docs/architecture.md).  Two sides, as on the board:

* the hardware (what the plant emulation computes, in double precision):
  :func:`encoder_register` (the 16-bit counter chip's reading of the hub
  angle), :func:`camera_code` (the tip deflection with its measurement
  error, saturated by the A/D), :func:`dac_torque` (D/A code -> amplifier
  with its current limit -> motor -> gear) and the saturation flags
  :func:`dac_at_limit`, :func:`camera_beyond_range`;
* the board's software (what the generated C computes too):
  :func:`encoder_unwrap` (the running count: the counter's change taken
  modulo 2^bits as a signed number), :func:`scaled_reading` (a count or an
  A/D code in the board's float type times its resolution),
  :func:`velocity_filter` (v(k) = b (x(k) - x(k-1)) + a v(k-1), section 6.1),
  :func:`dac_code` (the D/A code of a hub torque command).

The unit camera noise of a sample is an input (the driver draws the table
from ``numpy.random.default_rng(seed)``); the computation delay is the
drivers' swap of the pending torque (no arithmetic).  Every number the
functions need is a parameter: the drivers compute the converters' factors
once from :class:`dtctl.sim.sensors.Actuator`, ``Encoder``, ``Camera``.

Operation order is the one of the earlier numpy classes (so the float32
reference runs are reproduced bit for bit): e.g. ``rint(u / nmpv / lsb)``,
``floor(angle * per_turn / two_pi)``.  ``wrap`` is ``a - m floor(a / m)``,
exact for the integer-valued counts and the power-of-two modulus (equal to
``numpy.mod``, also in the sign of zero).
"""

from __future__ import annotations

# Names read from the backend namespace: F (the board's float type), D (double), select, either, fabs, rint, floor.
# ruff: noqa: F821

__all__ = [
    "camera_beyond_range", "camera_code", "camera_error_bound", "clip", "dac_at_limit", "dac_code", "dac_torque",
    "encoder_count", "encoder_register", "encoder_unwrap", "quantize", "scaled_reading", "velocity_filter", "wrap",
]


def clip(a, low, high):
    """a limited to [low, high] (NaN stays NaN, as numpy.clip).

    Parameters
    ----------
    a, low, high : scalar

    Returns
    -------
    scalar
    """
    return select(a < low, low, select(a > high, high, a))


def wrap(a, modulus):
    """a modulo ``modulus`` in [0, modulus): a - modulus floor(a / modulus).

    Parameters
    ----------
    a : scalar
        Integer-valued (a count).
    modulus : scalar
        2^bits.

    Returns
    -------
    scalar
    """
    return a - modulus * floor(a / modulus)


def quantize(volts, lsb, low, high):
    """A bipolar converter's code: clip(rint(volts / lsb), low, high).

    Parameters
    ----------
    volts : scalar
    lsb : scalar
        Volts per code (2 full scale / 2^bits).
    low, high : scalar
        -2^(bits-1) and 2^(bits-1) - 1.

    Returns
    -------
    scalar
        The code (integer-valued double).
    """
    return clip(rint(volts / lsb), low, high)


def encoder_count(angle, per_turn, two_pi):
    """The decoder's absolute count of edges: floor(angle per_turn / 2 pi).

    Parameters
    ----------
    angle : scalar
        Hub angle, rad (double).
    per_turn : scalar
        Counts per hub revolution (counts x gear: 100,000).
    two_pi : scalar
        2 pi.

    Returns
    -------
    scalar
    """
    return floor(angle * per_turn / two_pi)


def encoder_register(angle, per_turn, two_pi, modulus):
    """The counter chip's reading of a hub angle: floor(angle per_turn / 2 pi) modulo 2^bits.

    Parameters
    ----------
    angle : scalar
        Hub angle, rad (double).
    per_turn : scalar
        Counts per hub revolution (counts x gear: 100,000).
    two_pi : scalar
        2 pi.
    modulus : scalar
        2^bits (65,536).

    Returns
    -------
    scalar
        The register, an integer value in [0, modulus) (double).
    """
    return wrap(encoder_count(angle, per_turn, two_pi), modulus)


def encoder_unwrap(reading, reading_prev, total_prev, half, modulus):
    """The software's running count: total_prev + the counter's change as a signed number.

    Right while the motor turns less than half the counter (16 motor
    revolutions) per sample.

    Parameters
    ----------
    reading, reading_prev : scalar
        This sample's and the previous counter reading (counts).
    total_prev : scalar
        The previous running count.
    half, modulus : scalar
        2^(bits - 1) and 2^bits.

    Returns
    -------
    scalar
        The running count (integer-valued double).
    """
    change = wrap(reading - reading_prev + half, modulus) - half
    return total_prev + change


def scaled_reading(code, resolution):
    """A count or an A/D code as the board computes with it: F(code) x resolution.

    Parameters
    ----------
    code : scalar
        Integer-valued double.
    resolution : scalar
        Of the board's float type F (rad or m per code, divided by the tip factor for delta_1).

    Returns
    -------
    scalar
    """
    return F(code) * resolution


def camera_error_bound(deflection, near, knee, span, far):
    """The camera's error bound at a deflection: ``near`` up to the knee, linear to ``far`` at the range, flat beyond.

    Parameters
    ----------
    deflection : scalar
        m.
    near, knee, far : scalar
        m.
    span : scalar
        max(range - knee, 1e-300).

    Returns
    -------
    scalar
        m.
    """
    slope = clip((fabs(deflection) - knee) / span, D(0.0), D(1.0))
    return near + (far - near) * slope


def camera_code(deflection, unit, near, knee, span, far, volts_per_metre, lsb, low, high):
    """The A/D code of the camera's reading: the error added, then the A/D's rounding and saturation.

    The error bound is ``near`` within +/- knee, rising linearly to ``far``
    at the range, flat beyond; the error is bound x unit.

    Parameters
    ----------
    deflection : scalar
        True tip deflection w(L), m.
    unit : scalar
        Unit noise of the sample, in [-1, 1] (0 without noise).
    near, knee, far : scalar
        Error bound within the knee, the knee, the bound at the range (m).
    span : scalar
        max(range - knee, 1e-300).
    volts_per_metre : scalar
        A/D full scale / range.
    lsb : scalar
        Volts per code.
    low, high : scalar
        The lowest and highest codes.

    Returns
    -------
    scalar
        The code (integer-valued double).
    """
    noisy = deflection + camera_error_bound(deflection, near, knee, span, far) * unit
    return quantize(noisy * volts_per_metre, lsb, low, high)


def camera_beyond_range(deflection, camera_range):
    """Whether the tip lies beyond the camera's range.

    Parameters
    ----------
    deflection, camera_range : scalar

    Returns
    -------
    bool
    """
    return fabs(deflection) > camera_range


def velocity_filter(now, previous, output, first, gain, pole):
    """v(k) = gain (x(k) - x(k-1)) + pole v(k-1), at rest at the first sample (section 6.1).

    Parameters
    ----------
    now : scalar
        The measured position x(k).
    previous, output : scalar
        x(k-1) and v(k-1) (ignored at the first sample: x(k-1) = x(k), v(k-1) = 0).
    first : bool
    gain, pole : scalar
        b and a of :mod:`dtctl.sim.filters`, in the board's float type.

    Returns
    -------
    scalar
    """
    before = select(first, now, previous)
    last = select(first, F(0.0), output)
    return gain * (now - before) + pole * last


def dac_code(u, nmpv, lsb, low, high):
    """The D/A code the software writes for a hub torque command: clip(rint(u / nmpv / lsb), low, high).

    Parameters
    ----------
    u : scalar
        Hub torque command, N m (double).
    nmpv : scalar
        Hub torque per D/A volt (amplifier gain x motor constant x gear: 11.75 N m/V).
    lsb : scalar
        Volts per code.
    low, high : scalar
        The lowest and highest codes.

    Returns
    -------
    scalar
        The code (integer-valued double).
    """
    return quantize(u / nmpv, lsb, low, high)


def dac_torque(code, lsb, amp_gain, amp_limit, gear_kt):
    """The hub torque of a D/A code: gear_kt x clip(amp_gain x code lsb, +/- amp_limit).

    Parameters
    ----------
    code : scalar
        D/A code.
    lsb : scalar
        Volts per code.
    amp_gain, amp_limit : scalar
        A/V and A.
    gear_kt : scalar
        Gear x motor constant (N m/A at the hub).

    Returns
    -------
    scalar
        N m.
    """
    current = clip(amp_gain * (code * lsb), -amp_limit, amp_limit)
    return gear_kt * current


def dac_at_limit(torque, nmpv, lsb, low, high, amp_gain, amp_limit):
    """Whether an applied hub torque is at the D/A's last code or the amplifier's current limit.

    Parameters
    ----------
    torque : scalar
        The torque the plant received (a D/A output: its code is recovered exactly).
    nmpv, lsb, low, high, amp_gain, amp_limit : scalar
        As for :func:`dac_code` and :func:`dac_torque`.

    Returns
    -------
    bool
    """
    code = dac_code(torque, nmpv, lsb, low, high)
    at_end = either(code <= low, code >= high)
    return either(at_end, fabs(amp_gain * code * lsb) >= amp_limit)
