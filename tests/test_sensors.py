"""The test-bed's converters and sensors (thesis Chapter 6) against hand values.

Hand values are computed with exact fractions where the converter's steps
are binary (6/65536 V, 0.5/65536 m), so the comparisons are exact.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from dtctl.sim.sensors import Actuator, Camera, Encoder, Quantizer

LSB = Fraction(6, 65536)  # 16 bits over +/-3 V


# --- quantizer (the board's A/D and D/A) -------------------------------------------------------

def test_quantizer_step_and_codes():
    q = Quantizer(3.0, 16)
    assert q.lsb == float(LSB) == 9.1552734375e-05
    assert q.code_range == (-32768, 32767)
    # 1 V: 1/lsb = 10922.67 -> code 10923 -> 10923 x 6/65536 V
    assert q.code(1.0) == 10923
    assert q.convert(1.0) == float(10923 * LSB) == 1.000030517578125
    # mid-tread: below half a step reads 0, just above reads one step
    assert q.code(0.49 * q.lsb) == 0 and q.code(0.51 * q.lsb) == 1
    assert q.code(-0.51 * q.lsb) == -1


def test_quantizer_saturates_at_its_codes():
    q = Quantizer(3.0, 16)
    assert q.convert(3.0) == float(32767 * LSB) == 2.999908447265625  # +3 V needs code 32768: clipped
    assert q.convert(-3.0) == -3.0  # -32768 exists
    assert q.convert(10.0) == q.convert(3.0) and q.convert(-10.0) == -3.0
    assert list(q.saturated(np.array([2.9999, 3.0, -3.0, -3.0001]))) == [False, True, False, True]


def test_quantizer_other_width():
    q = Quantizer(1.0, 12)
    assert q.lsb == 2.0 / 4096
    assert q.code_range == (-2048, 2047)
    assert q.convert(0.3) == round(0.3 * 2048) / 2048  # 614.4 -> 614


# --- actuator chain: D/A -> amplifier -> motor -> gear -------------------------------------------

def test_actuator_torque_of_a_command():
    act = Actuator()
    assert act.newton_metres_per_volt == 2.0 * 0.1175 * 50 == 11.75
    # 10 N m -> 10/11.75 V = 0.851 V -> code 655360/70.5 = 9295.9 -> 9296
    assert act.dac.code(act.voltage(10.0)) == 9296
    assert act.torque(10.0) == pytest.approx(float(9296 * LSB * Fraction(1175, 100)), abs=1e-15)
    # one D/A step is 11.75 x 6/65536 = 1.08e-3 N m at the hub
    assert act.torque(0.4 * 11.75 * float(LSB)) == 0.0


def test_hub_torque_limit_is_35_25_not_the_printed_32_25():
    # section 6: i_max = 2 A/V x 3 V = 6 A; 0.1175 x 6 = 0.705 N m at the motor; x 50 = 35.25 N m.
    # The thesis prints "0.705 x 50 = 32.25": an arithmetic slip (0.705 x 50 = 35.25).
    act = Actuator()
    assert act.torque_limit == pytest.approx(35.25, abs=1e-12)
    assert act.torque(-100.0) == pytest.approx(-35.25, abs=1e-12)  # code -32768: -3 V, -6 A
    assert act.torque(100.0) == pytest.approx(float(32767 * LSB) * 11.75, abs=1e-12)  # 35.2489 N m
    assert list(act.saturated(np.array([30.0, 35.3, -35.3]))) == [False, True, True]


def test_amplifier_limit_below_the_dac_range():
    act = Actuator(amplifier_limit=4.0)  # 4 A < 2 A/V x 3 V
    assert act.torque_limit == pytest.approx(0.1175 * 50 * 4.0)  # 23.5 N m
    assert act.torque(30.0) == pytest.approx(23.5, abs=1e-12)  # the current clips at 4 A
    assert act.saturated(np.array([30.0]))[0]
    assert not act.saturated(np.array([20.0]))[0]


# --- encoder with a 16-bit counter ---------------------------------------------------------------

def test_encoder_resolution_and_counter_span():
    enc = Encoder()
    assert enc.resolution == pytest.approx(2 * math.pi / 100_000, rel=1e-15)  # 2000 counts x 50
    # section 6: 2 pi (2^16 - 1)/2000 rad at the motor, / 50 = 1.3107 pi rad at the hub
    assert enc.span == pytest.approx(1.3107 * math.pi, rel=1e-12)


def test_encoder_counts_and_register_hand_values():
    enc = Encoder()
    r = enc.resolution
    assert list(enc.count(np.array([0.0, 2.5 * r, -0.5 * r, -2.5 * r]))) == [0, 2, -1, -3]
    assert list(enc.register(np.array([-1.0, 65536.0, 70000.0, 5.0]))) == [65535, 0, 4464, 5]


def test_unwrap_across_the_counter_end():
    enc = Encoder()
    # true count 65533 -> 65541: the register goes 65533 -> 5; the change is +8
    assert enc.unwrap(5.0, 65533.0, 65533.0) == 65541.0
    # and back down through 0: register 3 -> 65530 is a change of -9
    assert enc.unwrap(65530.0, 3.0, -65533.0) == -65542.0


def test_hub_sweep_through_several_wraps_decodes_without_a_jump():
    enc = Encoder()
    k = np.arange(4001)
    hub = 10.0 * np.sin(2 * math.pi * k / 4000) - 2.0 * k / 4000  # +/-10 rad: many counter spans (4.12 rad each)
    counts = enc.count(hub)
    registers = enc.register(counts)
    wraps = np.count_nonzero(np.abs(np.diff(registers)) > enc.modulus // 2)
    assert wraps >= 8  # the bare counter jumps by ~65536 at each of them
    total = np.empty_like(hub)
    total[0] = counts[0]
    for i in range(1, hub.size):
        total[i] = enc.unwrap(registers[i], registers[i - 1], total[i - 1])
    decoded = total * enc.resolution
    assert np.array_equal(total, counts)  # the running count is the true count, exactly
    assert np.max(np.abs(decoded - hub)) <= enc.resolution  # within one count (floor quantization)
    assert np.max(np.abs(np.diff(decoded))) < 0.02  # no jump: the largest step is the motion's (0.016 rad)


# --- camera --------------------------------------------------------------------------------------

def test_camera_resolution():
    cam = Camera()
    assert cam.resolution == float(Fraction(1, 2) / 65536) == 7.62939453125e-06  # 0.25 m over 32768 codes


def test_camera_noise_bound_hand_values():
    # +/-0.25 cm within +/-10 cm, rising (linearly) to +/-1 cm at 25 cm
    cam = Camera()
    w = np.array([0.0, 0.05, 0.10, 0.175, -0.175, 0.25, 0.4])
    expected = [0.0025, 0.0025, 0.0025, 0.00625, 0.00625, 0.01, 0.01]
    assert np.allclose(cam.noise_bound(w), expected, rtol=0, atol=1e-15)


def test_camera_reading_hand_values():
    cam = Camera()
    res = cam.resolution
    assert cam.read(0.1, 0.0) == 13107 * res  # 0.1/res = 13107.2
    assert cam.read(0.1, 1.0) == 13435 * res  # 0.1 + 0.0025 = 0.1025 -> 13434.88
    assert cam.read(0.2, -1.0) == round(0.1925 / res) * res  # bound 0.0075 at 20 cm


def test_camera_saturates_beyond_its_range():
    cam = Camera()
    assert cam.read(0.30, 0.0) == 32767 * cam.resolution  # 0.2499924 m
    assert cam.read(-0.30, 0.0) == -0.25
    assert cam.read(0.26, -1.0) == 32767 * cam.resolution  # 0.26 - 0.01 = 0.25: still the last code
    assert list(cam.saturated(np.array([0.2, 0.26, -0.26]))) == [False, True, True]
