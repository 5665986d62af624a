"""Tests of dtctl.sim.reference (reference trajectories y_m(k))."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest

from dtctl.case.schema import ReferenceSpec
from dtctl.sim.reference import (
    Reference,
    Segment,
    SineComponent,
    make_reference,
    quintic_blend,
)

EPS = np.finfo(float).eps


def sines_spec(*terms) -> ReferenceSpec:
    return ReferenceSpec.model_validate(
        {"type": "sines", "terms": [{"amplitude": a, "period": n, "phase": ph} for a, n, ph in terms]}
    )


def segments_spec(kind: str, segments: list[dict]) -> ReferenceSpec:
    return ReferenceSpec.model_validate({"type": kind, "segments": segments})


# ---------------------------------------------------------------- sines


SINE_TERMS = ((1.0, 50, 0.0), (0.5, 17.5, 0.3), (-0.25, 7, -1.2))


def exact_sines(k: int, terms) -> float:
    """Closed form in 40-digit arithmetic (independent of the implementation's angle reduction)."""
    with mpmath.workdps(40):
        total = mpmath.mpf(0)
        for amplitude, period, phase in terms:
            total += amplitude * mpmath.sin(2 * mpmath.pi * k / mpmath.mpf(period) + phase)
        return float(total)


def test_sines_closed_form_at_many_k():
    ref = make_reference(sines_spec(*SINE_TERMS), period=0.01)
    k = np.array([0, 1, 2, 7, 13, 49, 50, 51, 333, 1000, 123_457, 10**7 + 3])
    expected = np.array([exact_sines(int(i), SINE_TERMS) for i in k])
    # The implementation reduces k modulo N exactly (fmod), so the angle stays in
    # [-1.2, 2 pi + 0.3] and its rounding is a few ulp of ~7, i.e. ~1e-15 per term,
    # whatever k; 1e-13 absolute on a sum of amplitude 1.75 leaves a wide margin.
    np.testing.assert_allclose(ref.values(k), expected, rtol=0, atol=1e-13)
    assert ref.kind == "sines"


def test_sines_periodic_and_single_term_values():
    ref = make_reference(sines_spec((2.0, 8, 0.0)), period=1.0)
    k = np.arange(0, 8)
    # sin(2 pi k / 8) at multiples of pi/4: 0, s, 1, s, 0, -s, -1, -s with s = sqrt(2)/2.
    s = math.sqrt(2) / 2
    np.testing.assert_allclose(ref.values(k), 2.0 * np.array([0, s, 1, s, 0, -s, -1, -s]), atol=4 * EPS)
    np.testing.assert_allclose(ref.values(k + 8 * 1000), ref.values(k), atol=4 * EPS)


def test_sines_negative_k_is_value_at_zero():
    ref = make_reference(sines_spec(*SINE_TERMS), period=0.01)
    at_zero = sum(a * math.sin(ph) for a, _, ph in SINE_TERMS)
    assert at_zero != 0.0
    np.testing.assert_allclose(ref.values(np.array([-1, -5, -10**6])), at_zero, rtol=0, atol=4 * EPS)


# ---------------------------------------------------------------- quintic


T_SMALL = 1e-3  # sampling period of the derivative tests (s)
QUINTIC_SEGMENTS = [
    {"to": 1.0, "duration": 0.5},
    {"hold": 0.25},
    {"to": -0.5, "duration": 0.4},
    {"to": 2.0, "duration": 0.3},
    {"hold": 0.1},
]
# (start s, end s, from, to) of the moving segments, and the hold intervals, in seconds.
MOVES = [(0.0, 0.5, 0.0, 1.0), (0.75, 1.15, 1.0, -0.5), (1.15, 1.45, -0.5, 2.0)]
HOLDS = [(0.5, 0.75, 1.0), (1.45, 1.55, 2.0)]
P3_MAX = 60.0  # max |p'''(s)| on [0, 1]: p''' = 60 - 360 s + 360 s^2 is 60 at both ends, -30 at s = 1/2
P1_MAX = 1.875  # max |p'(s)| = p'(1/2) = 30 s^2 (1 - s)^2 at s = 1/2


@pytest.fixture
def quintic() -> Reference:
    return make_reference(segments_spec("quintic", QUINTIC_SEGMENTS), period=T_SMALL)


def sample(t: float, period: float = T_SMALL) -> int:
    k = round(t / period)
    assert abs(k * period - t) < 1e-12
    return k


def test_quintic_blend_polynomial():
    s = np.linspace(-0.5, 1.5, 41)
    clipped = np.clip(s, 0, 1)
    np.testing.assert_allclose(quintic_blend(s), 10 * clipped**3 - 15 * clipped**4 + 6 * clipped**5, atol=8 * EPS)
    assert quintic_blend(np.array(1.0)) == 1.0 and quintic_blend(np.array(0.0)) == 0.0


def test_quintic_endpoints_exact(quintic):
    for start, end, y0, y1 in MOVES:
        assert quintic.values(np.array(sample(start))) == y0
        assert quintic.values(np.array(sample(end))) == y1
    assert quintic.values(np.array(0)) == 0.0


def test_quintic_midpoint_is_halfway(quintic):
    # p(1/2) = 1/2 exactly: the value at mid-move is the mean of the two ends.
    for start, end, y0, y1 in MOVES:
        mid = quintic.values(np.array(sample((start + end) / 2)))
        assert mid == pytest.approx((y0 + y1) / 2, abs=4 * EPS * max(abs(y0), abs(y1)))


def test_quintic_continuity(quintic):
    k = np.arange(-5, sample(1.6))
    y = quintic.values(k)
    # |y(k+1) - y(k)| <= T max|y'| = T * 1.875 |delta| / duration (mean value theorem);
    # the largest rate here is 2.5 / 0.3; a jump of any segment would break it.
    bound = T_SMALL * max(P1_MAX * abs(y1 - y0) / (end - start) for start, end, y0, y1 in MOVES)
    assert np.max(np.abs(np.diff(y))) <= bound * (1 + 1e-9)
    assert np.max(np.abs(np.diff(y))) > 0.9 * bound  # the bound is attained at mid-move: not vacuous


def test_quintic_zero_first_and_second_derivative_at_segment_ends(quintic):
    # With y'(t_b) = y''(t_b) = 0 at every segment end t_b, Taylor's theorem gives
    # |y(t_b + h) - y(t_b)| <= |h|^3 / 6 * max|y'''|, with max|y'''| = 60 |delta| / D^3
    # over the adjacent moves.  Hence, with h = T:
    #   first difference  |y(k+1) - y(k)| / T          <= 10 T^2 M,
    #   second difference |y(k+1) - 2 y(k) + y(k-1)| / T^2 <= 20 T M,   M = max |delta| / D^3.
    # A move with nonzero end velocity would give a first difference of order |delta|/D.
    M = max(abs(y1 - y0) / (end - start) ** 3 for start, end, y0, y1 in MOVES)
    boundaries = sorted({t for s, e, *_ in MOVES for t in (s, e)} | {t for s, e, _ in HOLDS for t in (s, e)})
    for t_b in boundaries:
        kb = sample(t_b)
        ym, y0, yp = quintic.values(np.array([kb - 1, kb, kb + 1]))  # k = -1 gives y_m(0)
        rounding = 8 * EPS * 2.0  # rounding of values of size <= 2
        assert abs(yp - y0) / T_SMALL <= P3_MAX / 6 * T_SMALL**2 * M + rounding / T_SMALL
        assert abs(y0 - ym) / T_SMALL <= P3_MAX / 6 * T_SMALL**2 * M + rounding / T_SMALL
        assert abs(yp - 2 * y0 + ym) / T_SMALL**2 <= 2 * P3_MAX / 6 * T_SMALL * M + 2 * rounding / T_SMALL**2


def test_quintic_derivative_bounds_are_discriminating(quintic):
    # Control for the previous test: mid-move the first difference is ~1.875 |delta|/D,
    # far above the end-point bound 10 T^2 M.
    start, end, y0, y1 = MOVES[0]
    k = sample((start + end) / 2)
    y_mid, y_next = quintic.values(np.array([k, k + 1]))
    M = max(abs(b - a) / (e - s) ** 3 for s, e, a, b in MOVES)
    assert abs(y_next - y_mid) / T_SMALL > 1e3 * (P3_MAX / 6 * T_SMALL**2 * M)


def test_quintic_monotone_within_moves(quintic):
    for start, end, y0, y1 in MOVES:
        k = np.arange(sample(start), sample(end) + 1)
        steps = np.diff(quintic.values(k)) * np.sign(y1 - y0)
        # Monotone up to the rounding of y0 (1 - p) + y1 p (a few ulp of values <= 2).
        assert np.all(steps >= -8 * EPS * 2.0)
        assert np.sum(steps > 0) >= len(steps) - 2  # strictly moving except maybe at the flat ends


def test_quintic_holds_constant_and_final_value_held(quintic):
    for start, end, value in HOLDS:
        k = np.arange(sample(start), sample(end) + 1)
        assert np.all(quintic.values(k) == value)
    far = np.array([sample(1.55), sample(1.55) + 1, 10**6, 10**9])
    assert np.all(quintic.values(far) == 2.0)
    assert np.all(quintic.values(np.array([-1, -100])) == 0.0)


def test_quintic_with_coarse_decimal_period():
    # 0.3 / 0.1 = 2.9999999999999996 in floating point: the boundary must still land on k = 3.
    ref = make_reference(segments_spec("quintic", [{"to": 1.0, "duration": 0.3}, {"to": 0.0, "duration": 0.2}]), 0.1)
    y = ref.values(np.arange(0, 7))
    assert y[0] == 0.0 and y[3] == 1.0 and y[5] == 0.0 and y[6] == 0.0
    # p(1/3) and p(2/3) of the first move, computed independently.
    for k, s in ((1, 1 / 3), (2, 2 / 3)):
        assert y[k] == pytest.approx(10 * s**3 - 15 * s**4 + 6 * s**5, rel=1e-12)
    assert y[4] == pytest.approx(1 - 0.5, rel=1e-12)  # p(1/2) on the way back


def test_quintic_starting_with_hold():
    ref = make_reference(segments_spec("quintic", [{"hold": 0.5}, {"to": 3.0, "duration": 1.0}]), 0.1)
    y = ref.values(np.arange(0, 20))
    assert np.all(y[:6] == 0.0)
    assert y[15] == 3.0 and np.all(y[15:] == 3.0)
    assert y[10] == pytest.approx(1.5, rel=1e-12)


# ---------------------------------------------------------------- steps


def test_steps_values_at_boundaries():
    ref = make_reference(
        segments_spec(
            "steps",
            [{"to": 1.0, "duration": 0.3}, {"hold": 0.2}, {"to": -2.0, "duration": 0.1}, {"to": 0.5, "duration": 0.4}],
        ),
        period=0.1,
    )
    # [0, 0.3): 1 ; [0.3, 0.5): hold 1 ; [0.5, 0.6): -2 ; [0.6, 1.0): 0.5 ; then 0.5 forever.
    k = np.arange(-2, 14)
    expected = np.array([1, 1] + [1, 1, 1] + [1, 1] + [-2] + [0.5] * 4 + [0.5] * 4, dtype=float)
    np.testing.assert_array_equal(ref.values(k), expected)
    assert ref.values(np.array(10**8)) == 0.5
    assert ref.kind == "steps"


def test_steps_boundaries_despite_accumulated_rounding():
    # 0.1 + 0.1 + 0.1 = 0.30000000000000004 and 0.30000000000000004 / 0.1 = 3.0000000000000004:
    # the third boundary must still be sample 3 (boundaries within 1e-9 of an integer snap to it).
    assert (0.1 + 0.1 + 0.1) / 0.1 > 3
    ref = make_reference(segments_spec("steps", [{"to": float(v), "duration": 0.1} for v in (1, 2, 3, 4, 5)]), 0.1)
    np.testing.assert_array_equal(ref.values(np.arange(0, 7)), [1, 2, 3, 4, 5, 5, 5])


def test_steps_hold_first_is_zero():
    ref = make_reference(segments_spec("steps", [{"hold": 1.0}, {"to": 4.0, "duration": 1.0}]), period=0.25)
    np.testing.assert_array_equal(ref.values(np.arange(0, 10)), [0, 0, 0, 0, 4, 4, 4, 4, 4, 4])


def test_steps_non_commensurate_boundary():
    # A boundary at 0.35 s with T = 0.1: k = 3 is before it (0.3 < 0.35), k = 4 after.
    ref = make_reference(segments_spec("steps", [{"to": 1.0, "duration": 0.35}, {"to": 2.0, "duration": 1.0}]), 0.1)
    np.testing.assert_array_equal(ref.values(np.arange(0, 6)), [1, 1, 1, 1, 2, 2])


# ---------------------------------------------------------------- common


@pytest.mark.parametrize(
    "spec",
    [
        sines_spec(*SINE_TERMS),
        segments_spec("quintic", QUINTIC_SEGMENTS),
        segments_spec("steps", [{"to": 1.0, "duration": 0.3}, {"hold": 0.2}, {"to": -2.0, "duration": 0.1}]),
    ],
    ids=["sines", "quintic", "steps"],
)
def test_vectorized_2d_equals_elementwise(spec):
    ref = make_reference(spec, period=0.01)
    k = np.random.default_rng(0).integers(-50, 3000, size=(7, 11))
    y = ref.values(k)
    assert y.shape == k.shape and y.dtype == np.float64
    elementwise = np.array([[float(ref.values(np.array(int(v)))) for v in row] for row in k])
    np.testing.assert_array_equal(y, elementwise)
    assert ref.values(np.array(5)).shape == ()


def test_values_rejects_float_indices():
    ref = make_reference(sines_spec((1.0, 10, 0.0)), period=0.1)
    with pytest.raises(TypeError):
        ref.values(np.array([0.5, 1.0]))


def test_describe_one_line():
    refs = [
        make_reference(sines_spec(*SINE_TERMS), 0.01),
        make_reference(segments_spec("quintic", QUINTIC_SEGMENTS), 0.01),
        make_reference(segments_spec("steps", [{"to": 1.0, "duration": 0.3}, {"hold": 0.2}]), 0.01),
    ]
    texts = [r.describe() for r in refs]
    for ref, text in zip(refs, texts):
        assert "\n" not in text and text.startswith(ref.kind + ":")
    assert "sin(2 pi k/17.5 + 0.3)" in texts[0]
    assert "-> -0.5 in 0.4 s" in texts[1] and "hold 0.25 s" in texts[1]
    assert "1 for 0.3 s" in texts[2]


def test_end_time():
    assert make_reference(segments_spec("quintic", QUINTIC_SEGMENTS), 0.01).end_time == pytest.approx(1.55)
    assert make_reference(sines_spec((1.0, 10, 0.0)), 0.01).end_time is None


@pytest.mark.parametrize("period", [0.0, -0.1, math.inf, math.nan])
def test_bad_period_rejected(period):
    with pytest.raises(ValueError):
        make_reference(segments_spec("steps", [{"to": 1.0, "duration": 0.3}]), period)


def test_direct_construction_validates():
    with pytest.raises(ValueError):
        Reference("sines", 0.1)
    with pytest.raises(ValueError):
        Reference("quintic", 0.1, terms=(SineComponent(1.0, 10.0),))
    with pytest.raises(ValueError):
        Segment(0.0, 1.0)
    with pytest.raises(ValueError):
        SineComponent(1.0, -3.0)
    ref = Reference("steps", 0.5, segments=(Segment(1.0, 2.0),))
    np.testing.assert_array_equal(ref.values(np.arange(4)), [2, 2, 2, 2])


def test_scale_and_plus_combine_references_linearly():
    from dtctl.case.schema import ReferenceSpec
    from dtctl.sim.reference import make_reference

    quintic = {"type": "quintic", "segments": [{"to": 1.0, "duration": 3.0}, {"hold": 1.0}]}
    steps = {"type": "steps", "segments": [{"hold": 1.0}, {"to": 0.25, "duration": 1.0}]}
    k = np.arange(0, 500)
    a = make_reference(ReferenceSpec(**quintic), 0.01).values(k)
    b = make_reference(ReferenceSpec(**steps), 0.01).values(k)
    both = make_reference(ReferenceSpec(**quintic, scale=2.0, plus=[steps]), 0.01).values(k)
    np.testing.assert_allclose(both, 2.0 * (a + b), rtol=0, atol=1e-15)
    # the step is there (0.25 from t = 1 s, k = 100), scaled
    assert both[150] - 2.0 * a[150] == pytest.approx(0.5)
