"""Which "unstable" simulation claims of the thesis dtctl reproduces, and under which conditions.

One test (or a few) per row of docs/reproduction.md.  Everything is run through the library
(build_run / run_batch / simulate, the compiled model, the linearizing law and the plants);
what the case files cannot express (a scaled reference, the quintic + step reference of
Figures 4.10-4.13, the flexible link without its centrifugal terms) is done here by editing
the RunSpec arrays or by passing a reference function of our own to run_batch.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import analysis, loaded

from dtctl.numeric.compile import compile_model
from dtctl.sim.controllers import LinearizingLaw
from dtctl.sim.engine import run_batch
from dtctl.sim.plants import ZohPlant
from dtctl.sim.reference import Reference, Segment
from dtctl.sim.scenario import build_run, reference_function, simulate

_COMPILED = {}


def _model(name):
    if name not in _COMPILED:
        _COMPILED[name] = compile_model(analysis(name))
    return loaded(name), analysis(name), _COMPILED[name]


def _column(compiled, name):
    return [s.name for s in compiled.value_symbols].index(name)


def _scaled(case, spec, amplitude):
    """The case's reference times ``amplitude`` (one factor per run)."""
    base = reference_function(case, spec)
    factor = np.broadcast_to(np.asarray(amplitude, dtype=float), (spec.batch,))[:, None]
    return lambda k: base(k) * factor


def _nominal_batch(name, scenario, scale, amplitude, steps=None, x0=None):
    """Batch of the nominal law: truth = nominal x scale (per run), reference x amplitude (per run)."""
    case, result, compiled = _model(name)
    scale = np.atleast_1d(np.asarray(scale, dtype=float))
    amplitude = np.atleast_1d(np.asarray(amplitude, dtype=float))
    B = max(len(scale), len(amplitude))
    spec = build_run(case, result, compiled, scenario, batch=B, record=False)
    truth = spec.plant_values.copy()
    truth[:, compiled.unknown_index] = compiled.nominal_values[compiled.unknown_index] * np.broadcast_to(scale, (B,))[:, None]
    spec = replace(spec, plant_values=truth, steps=steps or spec.steps)
    if x0 is not None:
        spec = replace(spec, x0=np.broadcast_to(np.asarray(x0, dtype=float), spec.x0.shape).copy())
    return run_batch(spec, compiled, _scaled(case, spec, np.broadcast_to(amplitude, (B,))))


def _closed_loop_jacobian(name, plant_values, controller_values, plant="discrete", period=None, eps=1e-7):
    """Finite-difference Jacobian at x = 0, y_m = 0 of x -> plant(x, u(x)) with the linearizing law
    evaluated with ``controller_values`` (mismatched when they differ from ``plant_values``)."""
    case, result, compiled = _model(name)
    n, g = compiled.n, compiled.g
    law = LinearizingLaw(compiled, np.asarray(result.tracking.alpha, dtype=float))
    x = np.zeros((2 * n, n))
    for i in range(n):
        x[2 * i, i], x[2 * i + 1, i] = eps, -eps
    B = len(x)
    u, held = law.input(x, np.zeros((B, g + 1)), np.tile(controller_values, (B, 1)), np.zeros(B))
    assert not held.any()
    truth = np.tile(plant_values, (B, 1))
    if plant == "discrete":
        x_next = compiled.map(x, u, truth)
    else:
        x_next = ZohPlant(compiled, np.full(B, period), 40).step(x, u, truth)
    return np.stack([(x_next[2 * i] - x_next[2 * i + 1]) / (2 * eps) for i in range(n)], axis=1)


def _radius(matrix):
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


# --------------------------------------------------------------------------------------------
# Table 2.1, non-adaptive control with 20 % uncertainty: "unstable".


def test_ch2_nominal_20_is_locally_stable_poles_scale_with_the_uncertainty():
    # Table 2.1 row 4.  Linearized at the equilibrium, the nominal law on the +s plant has its
    # poles at s x (-0.1, -0.15, -0.33): radius 0.396 at +20 %, lost only beyond s = 1/0.33 = 3.03.
    case, result, compiled = _model("ch2-full")
    nominal = compiled.nominal_values
    for s in (1.0, 1.2, 2.2):
        truth = nominal.copy()
        truth[compiled.unknown_index] *= s
        eig = np.sort(np.linalg.eigvals(_closed_loop_jacobian("ch2-full", truth, nominal)).real)
        np.testing.assert_allclose(eig, s * np.array([-0.33, -0.15, -0.1]), atol=1e-6)


def test_ch2_nominal_20_stable_for_the_printed_reference_diverges_for_a_large_one():
    # Table 2.1 row 4 with x0 = 0: stable for y_m = A [sin(2 pi k/50) + sin(2 pi k/30)] up to
    # A = 0.498, diverges from A = 0.499 (amplitude factor 4.99 on the printed 0.1); the reference
    # has period 150, so a longer horizon does not move the threshold.
    amplitudes = np.array([1.0, 4.0, 4.98, 4.99, 5.0, 10.0])
    for steps in (300, 3000):
        res = _nominal_batch("ch2-full", "nominal-20", 1.2, amplitudes, steps=steps)
        assert list(res.stable) == [True, True, True, False, False, False]
    # at the printed amplitude the loss of stability is at +59 % (scenarios nominal-58 / nominal-59)
    res = _nominal_batch("ch2-full", "nominal-20", [1.2, 1.58, 1.59, 2.0], 1.0)
    assert list(res.stable) == [True, True, False, False]
    assert res.steady_state_error[0] > 0.1  # stable but not exact: 0.146


def test_ch2_nominal_20_diverges_from_an_initial_state_consistent_with_table_2_1():
    # Table 2.1: the nominal row (1.44, 4.6) needs a nonzero x0 (x0 = 0 gives 0.066, 0.076);
    # from x0 = (0.8, -0.9, 0) the nominal run gives 1.51 / 4.27 and the +20 % nominal run diverges,
    # while both adaptive runs are stable (Figures 2.4, 2.5).
    case, result, compiled = _model("ch2-full")
    nominal = simulate(case, result, "nominal-x0", compiled=compiled).run_dict()
    assert nominal["stable"]
    assert nominal["max_error"] == pytest.approx(1.44, rel=0.06)
    assert nominal["max_input"] == pytest.approx(4.6, rel=0.1)
    assert not simulate(case, result, "nominal-20-x0", compiled=compiled).run_dict()["stable"]
    for name in ("adaptive-x0", "adaptive-20-x0"):
        data = simulate(case, result, name, compiled=compiled).run_dict()
        assert data["stable"] and data["steady_state_error"] < 1e-3
    assert simulate(case, result, "nominal-20", compiled=compiled).run_dict()["stable"]  # x0 = 0


# --------------------------------------------------------------------------------------------
# Table 3.1, non-adaptive control: +30 % "stable, max error 0.24, steady-state error 0.17";
# +120 % "unstable".


def test_ch3_nominal_law_is_locally_stable_at_30_and_120_percent():
    # Table 3.1.  Linearized closed loop at the equilibrium: the tracking poles 0.9 move to 0.87
    # (+30 %) and 0.78 (+120 %), the zero dynamics keep 0.5 and 0.2 (eq 3.39): the instabilities of
    # Table 3.1 are not local.
    case, result, compiled = _model("ch3-partial")
    nominal = compiled.nominal_values
    for s, expected in ((1.3, [0.2, 0.5, 0.87, 0.87]), (2.2, [0.2, 0.5, 0.78, 0.78])):
        truth = nominal.copy()
        truth[compiled.unknown_index] *= s
        eig = np.sort(np.abs(np.linalg.eigvals(_closed_loop_jacobian("ch3-partial", truth, nominal))))
        np.testing.assert_allclose(eig, expected, atol=1e-4)


def test_ch3_nominal_30_is_stable_only_below_the_printed_reference_or_uncertainty():
    # Table 3.1 row 4 (thesis: stable).  dtctl: the printed reference (amplitude factor 1) diverges
    # at k = 152; the loop is stable for a factor <= 0.955 (horizon 600 or 6000), or at the printed
    # amplitude for an uncertainty <= +28.5 % (scenarios nominal-28 / nominal-29), or at -30 %.
    for steps in (600, 6000):
        res = _nominal_batch("ch3-partial", "nominal-30", 1.3, [0.5, 0.9, 0.955, 0.97, 1.0], steps=steps)
        assert list(res.stable) == [True, True, True, False, False]
    res = _nominal_batch("ch3-partial", "nominal-30", [1.28, 1.29, 1.3, 0.7], 1.0)
    assert list(res.stable) == [True, False, False, True]
    assert res.unstable_at[2] == 152
    # x0 does not rescue it: 200 random initial states in [-0.3, 0.3]^4, none stable
    rng = np.random.default_rng(0)
    x0 = rng.uniform(-0.3, 0.3, (200, 4))
    assert not _nominal_batch("ch3-partial", "nominal-30", np.full(200, 1.3), 1.0, x0=x0).stable.any()


def test_ch3_reference_at_0_9_reproduces_the_inputs_of_table_3_1():
    # Amplitude factor 0.9 (y_m = 0.27 [...]): the exact nominal run has max input 19.0 (Table 3.1:
    # 18.8) and the +30 % nominal run 18.7 (19.1); it is stable with a nonzero steady-state error
    # (0.37 vs the printed 0.17), and +120 % still diverges (Figures 3.3, 3.5).
    res = _nominal_batch("ch3-partial", "nominal", [1.0, 1.3, 2.2], 0.9)
    assert list(res.stable) == [True, True, False]
    assert res.max_input[0] == pytest.approx(18.8, rel=0.03)
    assert res.max_input[1] == pytest.approx(19.1, rel=0.03)
    assert res.steady_state_error[0] < 1e-9 and 0.17 < res.steady_state_error[1] < 0.5


def test_ch3_nominal_120_diverges_unless_the_reference_is_tiny():
    # Table 3.1 row 6 (unstable): reproduced for every amplitude factor >= 0.17; stable at <= 0.165.
    res = _nominal_batch("ch3-partial", "nominal-120", 2.2, [0.1, 0.165, 0.17, 0.5, 1.0])
    assert list(res.stable) == [True, True, False, False, False]


def test_ch3_divergence_is_the_internal_state_crossing_the_saddle_of_the_zero_dynamics():
    # eta1 = x4 obeys eta1(k+1) = 0.5 eta1 - theta3 eta1^2 + y(k+1) - 0.5 y(k) (exact, true theta3);
    # its saddle is eta1 = -0.5/theta3 = -3.85 at +30 %.  The diverging run (printed amplitude)
    # crosses it and then runs away; the stable one (factor 0.95) stays far above it.
    case, result, compiled = _model("ch3-partial")
    spec = build_run(case, result, compiled, "nominal-30", batch=2, record=True)
    res = run_batch(spec, compiled, _scaled(case, spec, [1.0, 0.95]))
    x4 = res.trajectories.x[:, :, 3]
    saddle = -0.5 / (1.3 * 0.1)
    k_end = res.unstable_at[0]
    assert not res.stable[0] and res.stable[1]
    crossing = int(np.argmax(x4[:, 0] < saddle))
    assert 0 < crossing < k_end and np.all(np.diff(x4[crossing:k_end + 1, 0]) < 0)
    assert np.min(x4[: crossing - 1, 0]) > saddle
    assert np.nanmin(x4[:, 1]) > 0.5 * saddle


# --------------------------------------------------------------------------------------------
# Flexible link, Figures 4.8, 4.9 (case reference) and 4.10-4.13 (quintic + step reference).


def _flex_values(compiled, T, beta1, ML=None, centrifugal=True):
    values = compiled.nominal_values.copy()
    values[_column(compiled, "T")], values[_column(compiled, "beta1")] = T, beta1
    if ML is not None:
        values[_column(compiled, "ML")] = ML
    if not centrifugal:  # h1, h2 and the rhoA x3^2 of m11 vanish
        values[_column(compiled, "phi1L")] = values[_column(compiled, "rhoA")] = 0.0
    return values


def _flex_rho(plant, T, beta1, **extra):
    case, result, compiled = _model("flexlink")
    values = _flex_values(compiled, T, beta1)
    for key, value in extra.items():
        values[_column(compiled, key)] = value
    return _radius(_closed_loop_jacobian("flexlink", values, values, plant=plant, period=T))


def _bisect(f, lo, hi, steps=14):
    assert f(lo) < 1.0 < f(hi)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 1.0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_flexlink_linearized_loops_keep_figures_4_8_and_4_9_stable():
    # Euler (discrete) loop: beta1 < 1.7528 at T = 0.005 (Jury bound 4.48 at M_L = 0.5; the printed
    # 1.51 is the bound at M_L = 0), T < D2/k2 = 0.0229.
    assert _bisect(lambda b: _flex_rho("discrete", 0.005, b), 1.5, 1.76) == pytest.approx(1.7528, abs=5e-4)
    assert _bisect(lambda T: _flex_rho("discrete", T, 1.1), 0.02, 0.025) == pytest.approx(0.4 / 17.45, abs=1e-4)
    # Sampled-data loop (ZOH, one period of the continuous model) linearized at rest, where the
    # friction slope is 4.77 * 50 = 238.5 N m s: still stable at Fig 4.8 (0.99858) and Fig 4.9 (0.99774)
    assert _flex_rho("zoh", 0.005, 1.4) == pytest.approx(0.99858, abs=2e-5)
    assert _flex_rho("zoh", 0.02, 1.1) == pytest.approx(0.99774, abs=2e-5)
    # the ZOH does tighten the bounds, but only near T = 0.02: beta1 < 1.341 at T = 0.02,
    # T < 0.0191 at beta1 = 1.4 (Table 4.1: "T >= 0.02, beta1 >= 1.4"), T < 0.0233 at beta1 = 1.1.
    assert _bisect(lambda b: _flex_rho("zoh", 0.02, b), 1.2, 1.5) == pytest.approx(1.341, abs=2e-3)
    assert _bisect(lambda T: _flex_rho("zoh", T, 1.4), 0.015, 0.022) == pytest.approx(0.0191, abs=2e-4)
    assert _bisect(lambda T: _flex_rho("zoh", T, 1.1), 0.02, 0.026) == pytest.approx(0.0233, abs=2e-4)
    # while the hub moves (friction saturated, slope ~0: Fc = 0) the ZOH loop has no T bound up to 0.025
    for T in (0.02, 0.025):
        for beta1 in (1.0, 1.1, 1.4):
            assert _flex_rho("zoh", T, beta1, Fc=0.0) < 1.0


def _quintic(T, amplitude=1.0):
    """The case's reference shape with amplitude A: 0 -> A -> 0 -> A in 3 s moves, hold 1 s."""
    moves = (Segment(3.0, amplitude), Segment(3.0, 0.0), Segment(3.0, amplitude), Segment(1.0))
    return Reference("quintic", T, segments=moves)


class _QuinticAndSteps:
    """A quintic + step reference for Figures 4.10-4.13 (the thesis prints no details): quintic
    0 -> 1 in 3 s, hold 2 s, 1 -> 0 in 3 s, hold 2 s, plus steps +S on [3.5, 4.5) s and -S on
    [8.5, 9.5) s (during the holds)."""

    def __init__(self, T, S):
        self.quintic = Reference("quintic", T, segments=(Segment(3.0, 1.0), Segment(2.0), Segment(3.0, 0.0), Segment(2.0)))
        self.steps = Reference("steps", T, segments=(Segment(3.5), Segment(1.0, S), Segment(4.0, 0.0), Segment(1.0, -S), Segment(1.0, 0.0)))

    def values(self, k):
        return self.quintic.values(k) + self.steps.values(k)


def _flex_batch(T, runs, seconds=10.0, record=False):
    """Adaptive control, ZOH plant, one run per dict {beta1, ref, ML?, centrifugal?}."""
    case, result, compiled = _model("flexlink")
    B = len(runs)
    spec = build_run(case, result, compiled, "fig4.5", batch=B, record=record)
    plant = np.array([_flex_values(compiled, T, r["beta1"], r.get("ML"), r.get("centrifugal", True)) for r in runs])
    controller = plant.copy()  # the adaptive law replaces M_L by its estimate (M_L-hat(0) = 0.1, theta0)
    spec = replace(spec, plant_values=plant, controller_values=controller, period=np.full(B, T), steps=int(round(seconds / T)))
    references = [r["ref"] for r in runs]
    return run_batch(spec, compiled, lambda k: np.stack([ref.values(np.asarray(k)) for ref in references]))


def test_flexlink_instability_is_large_signal_and_needs_a_bigger_reference():
    # Figures 4.6 / 4.8 (T = 1/200, beta1 = 1.35 stable / 1.4 unstable) and 4.9 (T = 0.02, beta1 = 1.1):
    # with the case's reference (A = 1) every run is stable.  With A = 1.8 (same 3 s moves) dtctl
    # gives 1.35 stable and 1.4 unstable - but also 1.0 and 1.1 unstable and 1.2, 1.3 stable, at
    # T = 0.005 and T = 0.02 alike: a window in beta1, independent of T, not the thesis's threshold.
    # Without the centrifugal terms (phi1(L) = rhoA = 0) the same runs are all stable: the divergence
    # starts when the hub speed exceeds sqrt(k2/(phi1^2 M_L + rhoA)) = 2.34 rad/s, where the term
    # -(phi1^2 M_L + rhoA) x2^2 x3 cancels the link stiffness k2 x3.
    T = 0.005
    betas = (1.0, 1.1, 1.2, 1.3, 1.35, 1.4)
    runs = [dict(beta1=1.4, ref=_quintic(T)), dict(beta1=1.35, ref=_quintic(T))]
    runs += [dict(beta1=b, ref=_quintic(T, 1.8)) for b in betas]
    runs += [dict(beta1=b, ref=_quintic(T, 2.5), centrifugal=False) for b in (1.0, 1.4)]
    # quintic + step reference, M_L = 0.55: Fig 4.10 (beta1 = 1.333) stable, Fig 4.11 (1.4) unstable
    runs += [dict(beta1=b, ML=0.55, ref=_QuinticAndSteps(T, 0.03)) for b in (1.333, 1.4)]
    runs += [dict(beta1=1.4, ML=0.55, ref=_QuinticAndSteps(T, 0.1), centrifugal=False)]
    res = _flex_batch(T, runs)
    expected = [True, True] + [False, False, True, True, True, False] + [True, True] + [True, False] + [True]
    assert list(res.stable) == expected
    # the same window at T = 0.02 (Fig 4.9's period): the sampling period does not matter
    T = 0.02
    runs = [dict(beta1=1.1, ref=_quintic(T))] + [dict(beta1=b, ref=_quintic(T, 1.8)) for b in betas]
    runs += [dict(beta1=1.0, ML=0.55, ref=_QuinticAndSteps(T, S)) for S in (0.03, 0.0625)]
    res = _flex_batch(T, runs)
    assert list(res.stable) == [True] + [False, False, True, True, True, False] + [True, True]


def test_flexlink_quintic_and_step_reference_reverses_figures_4_12_and_4_13():
    # Fig 4.12 (T = 0.02, beta1 = 1, unstable) vs Fig 4.13 (T = 0.01, beta1 = 1, stable): with the
    # step S = 0.0625 dtctl diverges at T = 0.01 and not at T = 0.02 (above: stable); with S = 0.03
    # both are stable.  The longer period tolerates larger steps (S < 0.0575 at T = 0.01, < 0.075
    # at T = 0.02).
    T = 0.01
    res = _flex_batch(T, [dict(beta1=1.0, ML=0.55, ref=_QuinticAndSteps(T, S)) for S in (0.03, 0.0625)])
    assert list(res.stable) == [True, False]


def test_flexlink_zoh_at_t_0_02_and_large_beta1_is_a_bounded_oscillation():
    # Table 4.1 "T >= 0.02, beta1 >= 1.4": the ZOH loop at rest is unstable for beta1 > 1.341 at
    # T = 0.02, but the friction saturates it into a stick-slip oscillation: with the case reference
    # (scenario zoh-T0.02-beta1-1.5) the error settles at ~2.4e-4 in the final hold instead of
    # decaying (beta1 = 1.1: 6e-4 over 20-40 s, 8e-5 over 40-60 s); nothing diverges.
    T = 0.02
    res = _flex_batch(T, [dict(beta1=b, ref=_quintic(T)) for b in (1.1, 1.5)], seconds=60.0, record=True)
    assert res.stable.all()
    error = np.abs(res.trajectories.y - res.trajectories.y_m)
    window = lambda t0, t1: np.max(error[int(t0 / T):int(t1 / T)], axis=0)  # noqa: E731
    middle, last = window(20, 40), window(40, 60)
    assert last[0] < 0.3 * middle[0] and last[0] < 1e-4
    assert last[1] > 0.8 * middle[1] and last[1] > 1.5e-4


def test_flexlink_added_scenarios():
    # fig4.8 / fig4.9 settings on the Euler plant: stable; beta1 = 1.76 (past the bound 1.7528 at
    # M_L = 0.5, zero-dynamics radius 1.27): diverges within 0.1 s.
    case, result, compiled = _model("flexlink")
    for name in ("fig4.8-discrete", "fig4.9-discrete"):
        data = simulate(case, result, name, compiled=compiled).run_dict()
        assert data["stable"] and data["zero_dynamics_stable"]
    spec = replace(build_run(case, result, compiled, "beta1-1.76", record=False), steps=100)
    res = run_batch(spec, compiled, reference_function(case, spec))
    assert not res.stable[0] and res.unstable_at[0] < 20
    assert compiled.zero_dynamics_radius(spec.plant_values)[0] > 1.2
