"""The test-bed's sensor chain written once (dtctl.sim.step.sensors): each function against an independent computation.

The numpy classes of dtctl.sim.sensors now call these functions, so their tests
(tests/test_sensors.py) check them too; here the functions themselves are compared
with numpy's own operations (numpy.mod, numpy.clip, the encoder's count by integer
arithmetic) and the numba backend with the numpy one, bit for bit: the operations are
the same IEEE operations on integer-valued doubles or in the same order.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dtctl.sim.step import numpy_backend
from dtctl.sim.step import sensors as steps
from dtctl.sim.step.lang import bind

HW = numpy_backend(None)


def test_wrap_equals_numpy_mod_on_counts_including_the_sign_of_zero():
    # every integer count in a window around the counter's ends and far beyond (|a| < 2^53: exact)
    a = np.concatenate([np.arange(-200_000.0, 200_000.0, 7.0), [-65536.0, -0.0, 0.0, 65535.0, 65536.0, 2.0**52], -np.arange(0.0, 5.0)])
    got = HW.wrap(a, 65536.0)
    want = np.mod(a, 65536.0)
    np.testing.assert_array_equal(got, want)
    assert not np.any(np.signbit(got)), "numpy.mod gives +0 for -0 and -65536: so must wrap"
    with np.errstate(invalid="ignore"):  # as in the engines: inf - inf is nan, no exception
        assert np.isnan(HW.wrap(np.array([np.nan, np.inf]), 65536.0)).all()
        assert np.isnan(np.mod(np.array([np.nan, np.inf]), 65536.0)).all()


def test_unwrap_recovers_the_true_count_across_the_counter_ends():
    # a count walking up and down by up to 30,000 counts per sample (< 2^15), across many wraps
    rng = np.random.default_rng(3)
    true = np.cumsum(rng.integers(-30_000, 30_000, size=2000)).astype(float)
    register = np.mod(true, 65536.0)
    total = true[0]
    for k in range(1, true.size):
        total = HW.encoder_unwrap(register[k], register[k - 1], total, 32768.0, 65536.0)
        assert total == true[k]


def test_encoder_count_against_integer_arithmetic():
    # one count = 2 pi / 100000 rad; an angle a little above j counts must give j (floor), below gives j - 1
    j = np.arange(-300_000, 300_000, 997)
    resolution = 2.0 * math.pi / 100_000.0
    above = (j + 0.25) * resolution
    below = (j - 0.25) * resolution
    np.testing.assert_array_equal(HW.encoder_count(above, 100_000.0, 2.0 * math.pi), j)
    np.testing.assert_array_equal(HW.encoder_count(below, 100_000.0, 2.0 * math.pi), j - 1)
    np.testing.assert_array_equal(HW.encoder_register(above, 100_000.0, 2.0 * math.pi, 65536.0), np.mod(j, 65536))


def test_dac_chain_against_numpy_clip_and_the_torque_limit():
    u = np.linspace(-60.0, 60.0, 100_001)
    nmpv, lsb = 2.0 * 0.1175 * 50.0, 6.0 / 65536.0
    code = HW.dac_code(u, nmpv, lsb, -32768.0, 32767.0)
    np.testing.assert_array_equal(code, np.clip(np.rint(u / nmpv / lsb), -32768, 32767))
    torque = HW.dac_torque(code, lsb, 2.0, 6.0, 50.0 * 0.1175)
    np.testing.assert_array_equal(torque, 50.0 * 0.1175 * np.clip(2.0 * (code * lsb), -6.0, 6.0))
    # the hub limit 0.1175 x 6 x 50 = 35.25 N m (the thesis prints 32.25: its own factors give 35.25)
    assert torque.max() == pytest.approx(35.25, rel=1e-4) and torque.min() == pytest.approx(-35.25, rel=1e-4)
    # within the range the D/A is off by at most half a code: 0.5 x 11.75 x lsb N m
    inside = np.abs(u) < 35.0
    assert np.max(np.abs(torque[inside] - u[inside])) <= 0.5 * nmpv * lsb * (1 + 1e-12)
    limit = HW.dac_at_limit(torque, nmpv, lsb, -32768.0, 32767.0, 2.0, 6.0)
    # at the last codes: 32767 codes are 5.99982 A (below the amplifier's 6 A), -32768 codes exactly -6 A
    np.testing.assert_array_equal(limit, (code == 32767) | (code == -32768))
    assert limit[0] and limit[-1] and not limit[u.size // 2]


def test_camera_error_bound_and_code():
    d = np.linspace(-0.4, 0.4, 8001)
    bound = HW.camera_error_bound(d, 0.0025, 0.10, 0.15, 0.01)
    expected = np.where(np.abs(d) <= 0.10, 0.0025, np.where(np.abs(d) >= 0.25, 0.01, 0.0025 + 0.0075 * (np.abs(d) - 0.10) / 0.15))
    np.testing.assert_allclose(bound, expected, rtol=1e-14, atol=1e-17)
    # noise-free: the code is the nearest of the 7.63e-6 m steps, clipped at the range
    code = HW.camera_code(d, np.zeros_like(d), 0.0025, 0.10, 0.15, 0.01, 3.0 / 0.25, 6.0 / 65536.0, -32768.0, 32767.0)
    step = 0.25 * (6.0 / 65536.0) / 3.0
    inside = np.abs(d) < 0.2499
    assert np.max(np.abs(code[inside] * step - d[inside])) <= 0.5 * step * (1 + 1e-9)
    assert code.max() == 32767.0 and code.min() == -32768.0


def test_velocity_filter_is_the_recursion_and_float32_stays_float32():
    board = numpy_backend(None, np.float32)
    now, prev, out = (np.float32(v) for v in (0.3, 0.1, 2.0))
    value = board.velocity_filter(np.array([now]), np.array([prev]), np.array([out]), np.array([False]), np.float32(9.09091), np.float32(0.9802))
    assert value.dtype == np.float32
    assert value[0] == np.float32(9.09091) * (now - prev) + np.float32(0.9802) * out
    first = board.velocity_filter(np.array([now]), np.array([prev]), np.array([out]), np.array([True]), np.float32(9.0), np.float32(0.9))
    assert first[0] == 0.0  # at rest at the first sample


def test_numba_backend_equals_numpy_backend_bit_for_bit():
    numba = pytest.importorskip("numba")
    from dtctl.sim.step.lang import numba_namespace

    jit = bind([getattr(steps, name) for name in steps.__all__], numba_namespace(np.float64), compile=numba.njit)
    rng = np.random.default_rng(7)
    for angle in rng.uniform(-30.0, 30.0, 50):
        assert jit.encoder_register(angle, 100_000.0, 2.0 * math.pi, 65536.0) == HW.encoder_register(np.array([angle]), 100_000.0, 2.0 * math.pi, 65536.0)[0]
    for u in rng.uniform(-50.0, 50.0, 50):
        code = jit.dac_code(u, 11.75, 6.0 / 65536.0, -32768.0, 32767.0)
        assert code == HW.dac_code(np.array([u]), 11.75, 6.0 / 65536.0, -32768.0, 32767.0)[0]
        assert jit.dac_torque(code, 6.0 / 65536.0, 2.0, 6.0, 5.875) == HW.dac_torque(np.array([code]), 6.0 / 65536.0, 2.0, 6.0, 5.875)[0]
    for d, unit in zip(rng.uniform(-0.3, 0.3, 50), rng.uniform(-1, 1, 50)):
        args = (0.0025, 0.10, 0.15, 0.01, 12.0, 6.0 / 65536.0, -32768.0, 32767.0)
        assert jit.camera_code(d, unit, *args) == HW.camera_code(np.array([d]), np.array([unit]), *args)[0]
    assert jit.encoder_unwrap(3.0, 65530.0, 10.0, 32768.0, 65536.0) == 19.0


@pytest.mark.skipif(not __import__("shutil").which("cc"), reason="no C compiler")
def test_board_side_in_c_equals_numpy_including_the_forward_wrap():
    """The transpiled encoder_unwrap, dac_code, dac_torque and velocity_filter (float32 board) against numpy, bit for bit.

    Including the counter's wrap in both directions (65535 -> 0 is +1 count, 0 -> 65535 is -1).
    """
    import ctypes

    from dtctl.codegen.build import compile_shared
    from dtctl.codegen.generate import COMPONENTS, _PRELUDE, _math_block
    from dtctl.codegen.transpile import Scope, transpile_function

    scope = Scope(dtype=np.float32)
    names = ("clip", "wrap", "quantize", "encoder_unwrap", "scaled_reading", "velocity_filter", "dac_code", "dac_torque")
    sources = [transpile_function(getattr(steps, name), scope, signature=COMPONENTS[name]).source for name in names]
    wrappers = ("double unwrap(double a, double b, double t) { return dt_encoder_unwrap(a, b, t, 32768.0, 65536.0); }\n"
                "double torque(double u) { return dt_dac_torque(dt_dac_code(u, 11.75, 6.0 / 65536.0, -32768.0, 32767.0), 6.0 / 65536.0, 2.0, 6.0, 5.875); }\n"
                "float filt(float n, float p, float o, long f) { return dt_velocity_filter(n, p, o, f, 9.09091f, 0.9802f); }\n"
                "float scaled(double c) { return dt_scaled_reading(c, 6.2831852e-5f); }\n")
    source = '#include "unit.h"\n' + _math_block("float32") + "\n".join(sources) + "\n" + wrappers
    lib = ctypes.CDLL(str(compile_shared(source, "#define DT_FLOAT32 1\n" + _PRELUDE, "unit")))
    lib.unwrap.restype = lib.torque.restype = ctypes.c_double
    lib.unwrap.argtypes = [ctypes.c_double] * 3
    lib.torque.argtypes = [ctypes.c_double]
    lib.filt.restype = ctypes.c_float
    lib.filt.argtypes = [ctypes.c_float] * 3 + [ctypes.c_long]
    assert lib.unwrap(0.0, 65535.0, 100.0) == 101.0  # forward across the end
    assert lib.unwrap(65535.0, 0.0, 100.0) == 99.0
    rng = np.random.default_rng(5)
    for a, b, t in zip(rng.integers(0, 65536, 200), rng.integers(0, 65536, 200), rng.integers(-10**6, 10**6, 200)):
        assert lib.unwrap(float(a), float(b), float(t)) == HW.encoder_unwrap(np.array([float(a)]), float(b), float(t), 32768.0, 65536.0)[0]
    for u in rng.uniform(-50.0, 50.0, 200):
        want = HW.dac_torque(HW.dac_code(np.array([u]), 11.75, 6.0 / 65536.0, -32768.0, 32767.0), 6.0 / 65536.0, 2.0, 6.0, 5.875)[0]
        assert lib.torque(u) == want
    board = numpy_backend(None, np.float32)
    for n, p, o in rng.uniform(-1.0, 1.0, (100, 3)).astype(np.float32):
        want = board.velocity_filter(np.array([n]), np.array([p]), np.array([o]), np.array([False]), np.float32(9.09091), np.float32(0.9802))[0]
        assert lib.filt(n, p, o, 0) == want
    lib.scaled.restype = ctypes.c_float
    lib.scaled.argtypes = [ctypes.c_double]
    assert lib.scaled(123457.0) == board.scaled_reading(np.array([123457.0]), np.float32(6.2831852e-5))[0]
