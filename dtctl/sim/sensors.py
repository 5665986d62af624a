"""The test-bed's converters and sensors (thesis Chapter 6), vectorized over a batch.

* :class:`Quantizer`: a bipolar ``bits`` converter over +/- ``full_scale``
  (round to the nearest code, codes clipped to [-2^(bits-1), 2^(bits-1) - 1]);
  the board's A/D and D/A (16 bits, +/-3 V).
* :class:`Actuator`: hub torque command -> D/A voltage -> amplifier current
  (2 A/V, +/-6 A) -> motor torque (0.1175 N m/A) -> hub torque (gear 50).
  The limit is 0.1175 x 6 x 50 = 35.25 N m; the thesis prints 32.25, but
  its own factors give 0.705 x 50 = 35.25 (an arithmetic slip), and the
  hardware chain emulated here is the factors, so 35.25 N m it is.
* :class:`Encoder`: the incremental encoder on the motor shaft, 2000 counts
  per motor revolution after x4 decoding, a 16-bit up/down counter that
  wraps around (HCTL-2020), decoded in software by accumulating the
  counter's change between samples taken modulo 2^16 as a signed 16-bit
  number, as the real program had to: the counter alone spans only
  2 pi (2^16 - 1)/2000/50 = 1.3107 pi rad of hub rotation.
* :class:`Camera`: the tip deflection, +/-25 cm to +/-3 V through the 16-bit
  A/D, with a measurement error of +/-0.25 cm within +/-10 cm rising to
  +/-1 cm at 25 cm, and saturation beyond.

Every function is pure; randomness comes in as an argument (a unit noise
drawn by the caller from a seeded generator).  The arithmetic is the one
definition of :mod:`dtctl.sim.step.sensors` (bound to numpy in float64:
:data:`HARDWARE`); these classes hold the converters' constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dtctl.sim.step import sensors as _steps
from dtctl.sim.step.lang import bind, numpy_namespace

__all__ = ["HARDWARE", "Actuator", "Camera", "Encoder", "Quantizer"]

HARDWARE = bind([getattr(_steps, name) for name in _steps.__all__], numpy_namespace(np.float64))
"""The sensor step functions of :mod:`dtctl.sim.step.sensors` bound to numpy in float64 (the converters' arithmetic)."""


@dataclass(frozen=True)
class Quantizer:
    """A bipolar converter of ``bits`` bits over [-full_scale, full_scale].

    Attributes
    ----------
    full_scale : float
        Volts at either end (3.0 on the TMS320C30 board).
    bits : int
    """

    full_scale: float = 3.0
    bits: int = 16

    @property
    def lsb(self) -> float:
        """One code step: 2 full_scale / 2^bits (9.1552734375e-5 V for 16 bits over +/-3 V)."""
        return 2.0 * self.full_scale / 2.0**self.bits

    @property
    def code_range(self) -> tuple[int, int]:
        """The lowest and highest codes: -2^(bits-1) and 2^(bits-1) - 1."""
        half = 2 ** (self.bits - 1)
        return -half, half - 1

    def code(self, volts) -> np.ndarray:
        """The nearest code of ``volts``, clipped to the converter's range.

        Parameters
        ----------
        volts : array_like

        Returns
        -------
        ndarray of float (integer values), same shape
        """
        low, high = self.code_range
        return HARDWARE.quantize(np.asarray(volts, dtype=float), self.lsb, float(low), float(high))

    def convert(self, volts) -> np.ndarray:
        """The converted value ``code(volts) * lsb``: quantized and saturated (same shape)."""
        return self.code(volts) * self.lsb

    def saturated(self, volts) -> np.ndarray:
        """Where ``volts`` lies beyond the last code (the converter clips): bool, same shape."""
        low, high = self.code_range
        raw = np.rint(np.asarray(volts, dtype=float) / self.lsb)
        return (raw < low) | (raw > high)


@dataclass(frozen=True)
class Actuator:
    """Hub torque command -> D/A -> transconductance amplifier -> motor -> gear.

    Attributes
    ----------
    dac : Quantizer
    amplifier_gain : float
        A/V (2).
    amplifier_limit : float
        A (6).
    motor_constant : float
        N m/A (0.1175).
    gear : float
        Hub torque / motor torque (50).
    """

    dac: Quantizer = field(default_factory=Quantizer)
    amplifier_gain: float = 2.0
    amplifier_limit: float = 6.0
    motor_constant: float = 0.1175
    gear: float = 50.0

    @property
    def newton_metres_per_volt(self) -> float:
        """Hub torque per D/A volt: gain x motor constant x gear (11.75 N m/V)."""
        return self.amplifier_gain * self.motor_constant * self.gear

    @property
    def torque_limit(self) -> float:
        """The largest hub torque magnitude: motor constant x gear x min(amplifier limit, gain x D/A full scale) (35.25 N m)."""
        current = min(self.amplifier_limit, self.amplifier_gain * self.dac.full_scale)
        return self.motor_constant * self.gear * current

    def voltage(self, torque) -> np.ndarray:
        """The D/A voltage the software asks for a hub torque (before quantization): torque / 11.75 V."""
        return np.asarray(torque, dtype=float) / self.newton_metres_per_volt

    def torque(self, command) -> np.ndarray:
        """The hub torque the plant receives for a commanded hub torque.

        Parameters
        ----------
        command : array_like
            N m at the hub.

        Returns
        -------
        ndarray, same shape
            gear x motor constant x clip(gain x D/A(command / 11.75), +/- limit).
        """
        low, high = self.dac.code_range
        code = HARDWARE.dac_code(np.asarray(command, dtype=float), self.newton_metres_per_volt, self.dac.lsb, float(low), float(high))
        return HARDWARE.dac_torque(code, self.dac.lsb, self.amplifier_gain, self.amplifier_limit, self.gear * self.motor_constant)

    def saturated(self, command) -> np.ndarray:
        """Where the command lies beyond the D/A range or the amplifier's limit: bool, same shape."""
        volts = self.voltage(command)
        return self.dac.saturated(volts) | (np.abs(self.amplifier_gain * self.dac.convert(volts)) > self.amplifier_limit)


@dataclass(frozen=True)
class Encoder:
    """Incremental encoder on the motor shaft with a wrapping up/down counter.

    Attributes
    ----------
    counts : int
        Counts per motor revolution after x4 decoding (2000).
    gear : float
        Motor angle / hub angle (50).
    bits : int
        Counter width (16).
    """

    counts: int = 2000
    gear: float = 50.0
    bits: int = 16

    @property
    def resolution(self) -> float:
        """Hub angle of one count: 2 pi / (counts x gear) rad (6.2832e-5 rad)."""
        return 2.0 * math.pi / (self.counts * self.gear)

    @property
    def modulus(self) -> int:
        """2^bits: the counter wraps to 0 after modulus - 1."""
        return 2**self.bits

    @property
    def span(self) -> float:
        """Hub rotation the bare counter covers before it overflows: (2^bits - 1) x resolution (1.3107 pi rad)."""
        return (self.modulus - 1) * self.resolution

    def count(self, hub_angle) -> np.ndarray:
        """The decoder's absolute count of edges: floor(hub angle / resolution), as float (same shape)."""
        return HARDWARE.encoder_count(np.asarray(hub_angle, dtype=float), float(self.counts * self.gear), 2.0 * math.pi)

    def register(self, count) -> np.ndarray:
        """What the counter chip shows: count modulo 2^bits, in [0, 2^bits) (same shape)."""
        return HARDWARE.wrap(np.asarray(count, dtype=float), float(self.modulus))

    def unwrap(self, register, register_previous, total_previous) -> np.ndarray:
        """The software's running count: the previous total plus the counter's change as a signed number.

        The change between two readings, taken modulo 2^bits in
        [-2^(bits-1), 2^(bits-1)), is the true change as long as the motor
        turns less than half the counter (16 motor revolutions) per sample.

        Parameters
        ----------
        register : array_like
            This sample's counter reading.
        register_previous : array_like
            The previous reading.
        total_previous : array_like
            The previous running count.

        Returns
        -------
        ndarray
            The running count (float with integer values).
        """
        register, register_previous, total_previous = (np.asarray(a, dtype=float) for a in (register, register_previous, total_previous))
        return HARDWARE.encoder_unwrap(register, register_previous, total_previous, float(self.modulus // 2), float(self.modulus))


@dataclass(frozen=True)
class Camera:
    """The tip-deflection camera, its signal conditioning and its A/D channel.

    Attributes
    ----------
    range : float
        Deflection at full scale, m (0.25); beyond it the reading saturates.
    adc : Quantizer
        The A/D channel (+/-3 V, 16 bits); +/- range maps to +/- adc.full_scale.
    noise_near : float
        Error bound within +/- noise_knee, m (0.0025).
    noise_knee : float
        m (0.10).
    noise_far : float
        Error bound at +/- range, m (0.01); the bound rises linearly from the knee.
    """

    range: float = 0.25
    adc: Quantizer = field(default_factory=Quantizer)
    noise_near: float = 0.0025
    noise_knee: float = 0.10
    noise_far: float = 0.01

    @property
    def resolution(self) -> float:
        """Deflection of one A/D code: range x lsb / full_scale, m (7.63e-6 m)."""
        return self.range * self.adc.lsb / self.adc.full_scale

    def noise_bound(self, deflection) -> np.ndarray:
        """The error bound at a deflection: noise_near up to the knee, linear to noise_far at the range, flat beyond.

        Parameters
        ----------
        deflection : array_like
            m.

        Returns
        -------
        ndarray, same shape, m
        """
        return HARDWARE.camera_error_bound(np.asarray(deflection, dtype=float), self.noise_near, self.noise_knee, self.span, self.noise_far)

    @property
    def span(self) -> float:
        """Deflections over which the error bound rises: max(range - knee, 1e-300), m."""
        return max(self.range - self.noise_knee, 1e-300)

    def code(self, deflection, unit_noise) -> np.ndarray:
        """The A/D code of a reading: the error added, then the signal's saturation and the conversion.

        Parameters
        ----------
        deflection : array_like
            The true tip deflection, m.
        unit_noise : array_like
            Uniform in [-1, 1] (0 for a noise-free reading), broadcast with ``deflection``.

        Returns
        -------
        ndarray of float (integer values)
        """
        low, high = self.adc.code_range
        return HARDWARE.camera_code(np.asarray(deflection, dtype=float), np.asarray(unit_noise, dtype=float), self.noise_near, self.noise_knee,
                                    self.span, self.noise_far, self.adc.full_scale / self.range, self.adc.lsb, float(low), float(high))

    def read(self, deflection, unit_noise) -> np.ndarray:
        """The measured deflection, m: :meth:`code` x :attr:`resolution` (within about +/- range).

        Parameters
        ----------
        deflection : array_like
            The true tip deflection, m.
        unit_noise : array_like
            Uniform in [-1, 1] (0 for a noise-free reading).

        Returns
        -------
        ndarray
        """
        return self.code(deflection, unit_noise) * self.resolution

    def saturated(self, deflection) -> np.ndarray:
        """Where the true deflection lies beyond the camera's range: bool, same shape."""
        return HARDWARE.camera_beyond_range(np.asarray(deflection, dtype=float), self.range)
