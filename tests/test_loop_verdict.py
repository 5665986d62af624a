"""The closed-loop verdict (issue 11 item 3) against closed forms and hand linearizations.

The two examples of the issue are checked here too: ``x1: u`` analyzes (A = 0,
zero dynamics x+ = 0.8 x - x^3, a certified region close to the basin
|x| < sqrt(1.8)), and the sweep of x(k+1) = 2 x + b u has its analytic
frontier at s = 2/3 and s = 2 with ``loop_radius`` = |2 - 1.5 s|.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.signal
import yaml

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.numeric.compile import compile_model
from dtctl.numeric.loop import closed_loop_jacobian, loop_verdict, spectral_radius
from dtctl.sim.scenario import build_run, simulate
from dtctl.testing.spectra import assert_same_spectrum

FD_TOLERANCE = 1e-7
"""Central differences of a linear or quadratic map are exact up to rounding: eps/h ~ 1e-10 per entry."""


def _write(tmp_path, name, text):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


SCALAR = """
name: scalar
kind: discrete
states: [x]
input: u
parameters:
  b: {value: 1.0, unknown: true}
dynamics:
  x: 2*x + b*u
output: x
tracking: {poles: [0.5]}
reference:
  type: sines
  terms: [{amplitude: 0.1, period: 50}]
estimator: {type: rls, P0: 100, R: 1, initial: {b: 0.8}}
scenarios:
  nominal: {controller: nominal, plant: discrete, steps: 200}
  adaptive: {controller: adaptive, plant: discrete, steps: 200, truth: {b: 2.5}}
"""


def _prepared(path):
    case = load_case(path)
    result = analyze(case)
    return case, result, compile_model(result)


def test_loop_radius_is_the_closed_form_two_minus_one_and_a_half_s(tmp_path):
    # x+ = 2x + s u, u = (0.5 x - 2 x)/1 (nominal law of b = 1, pole 0.5, y_m = 0): x+ = (2 - 1.5 s) x
    case, result, compiled = _prepared(_write(tmp_path, "scalar", SCALAR))
    s = np.linspace(0.1, 3.0, 30)
    spec = build_run(case, result, compiled, "nominal", batch=s.size)
    plant = spec.plant_values.copy()
    plant[:, compiled.unknown_index[0]] = s
    verdict = loop_verdict(replace(spec, plant_values=plant), compiled, np.zeros(1))
    np.testing.assert_allclose(verdict.radius, np.abs(2 - 1.5 * s), atol=FD_TOLERANCE)
    np.testing.assert_allclose(verdict.radius_true, 0.5, atol=FD_TOLERANCE)  # the law at the truth places the pole
    assert np.array_equal(verdict.stable, np.abs(2 - 1.5 * s) < 1)
    np.testing.assert_array_equal(verdict.zero_dynamics_radius, 0.0)


def test_adaptive_reports_the_initial_and_the_true_loop(tmp_path):
    # adaptive: initial estimate 0.8, truth 2.5: start loop 2 - 2.5 (2 - 0.5)/0.8 = -2.6875, true loop 0.5
    case, result, compiled = _prepared(_write(tmp_path, "scalar", SCALAR))
    run = simulate(case, result, "adaptive", compiled=compiled).run_dict()
    assert run["loop_radius"] == pytest.approx(abs(2 - 2.5 * 1.5 / 0.8), abs=FD_TOLERANCE)
    assert run["loop_radius_true"] == pytest.approx(0.5, abs=FD_TOLERANCE)
    assert run["loop_stable"] is False  # both must be stable for an estimating loop


TWO_STATE = """
name: two-state
kind: discrete
states: [x1, x2]
input: u
parameters:
  p: {value: 0.5, unknown: true}
  q: {value: 1.0, unknown: true}
dynamics:
  x1: 0.9*x1 + x2
  x2: p*x1 - 0.3*x2 + q*u
output: x1
tracking: {poles: [0.2, -0.3]}
reference:
  type: sines
  terms: [{amplitude: 0.1, period: 50}]
scenarios:
  nominal: {controller: nominal, plant: discrete, steps: 100, truth: {p: 0.8, q: 1.6}}
"""


def test_two_state_loop_matches_python_control_poles_of_the_hand_linearization(tmp_path):
    # y(k+2) = C A^2 x + C A B u with the controller's (p, q) = (0.5, 1); u = (v - C A_c^2 x)/(C A_c B_c),
    # v = -alpha1 y(k+1) - alpha2 y(k) (y_m = 0): the closed loop is A_t - B_t K with the plant at (0.8, 1.6)
    case, result, compiled = _prepared(_write(tmp_path, "two-state", TWO_STATE))
    spec = build_run(case, result, compiled, "nominal")
    J = closed_loop_jacobian(compiled, spec.alpha, spec.plant_values, spec.controller_values, np.zeros(2))[0]

    def matrices(p, q):
        return np.array([[0.9, 1.0], [p, -0.3]]), np.array([[0.0], [q]])

    A_c, B_c = matrices(0.5, 1.0)
    A_t, B_t = matrices(0.8, 1.6)
    C = np.array([[1.0, 0.0]])
    alpha1, alpha2 = -(0.2 - 0.3), 0.2 * -0.3  # z^2 + alpha1 z + alpha2 = (z - 0.2)(z + 0.3)
    K = (C @ A_c @ A_c + alpha1 * C @ A_c + alpha2 * C) / (C @ A_c @ B_c)
    closed = A_t - B_t @ K
    np.testing.assert_allclose(J, closed, atol=FD_TOLERANCE)
    poles = control.ss(closed, np.zeros((2, 1)), C, 0, dt=True).poles()
    assert_same_spectrum(np.linalg.eigvals(J), poles, atol=1e-7)
    verdict = loop_verdict(spec, compiled, np.zeros(2))
    assert verdict.radius[0] == pytest.approx(np.max(np.abs(poles)), abs=1e-7)
    # with the true values in the law, the poles are the tracking poles
    truth_law = spectral_radius(closed_loop_jacobian(compiled, spec.alpha, spec.plant_values, spec.plant_values, np.zeros(2)))
    assert truth_law[0] == pytest.approx(0.3, abs=1e-7)


CONTINUOUS = """
name: first-order
kind: continuous
states: [x]
input: u
parameters:
  a: {value: -1.0}
  b: {value: 2.0, unknown: true}
design: {T: 0.2}
dynamics:
  x: a*x + b*u
discretization: {method: euler, period: T}
output: x
tracking: {poles: [0.5]}
reference:
  type: sines
  terms: [{amplitude: 0.1, period: 50}]
scenarios:
  zoh: {controller: nominal, plant: zoh, steps: 50, truth: {b: 3.0}}
  pd: {controller: pd, plant: discrete, steps: 50, kp: 0.4, kd: 0.05}
"""


def test_zoh_loop_is_scipys_exact_discretization_under_the_euler_law(tmp_path):
    case, result, compiled = _prepared(_write(tmp_path, "first-order", CONTINUOUS))
    spec = build_run(case, result, compiled, "zoh")
    T, a, b_true, b_law = 0.2, -1.0, 3.0, 2.0
    Ad, Bd, *_ = scipy.signal.cont2discrete((np.array([[a]]), np.array([[b_true]]), np.eye(1), np.zeros((1, 1))), T, method="zoh")
    # Euler model of the law: y(k+1) = (1 + T a) x + T b u; u = (0.5 x - (1 + T a) x)/(T b_law)
    gain = (0.5 - (1 + T * a)) / (T * b_law)
    expected = abs(Ad[0, 0] + Bd[0, 0] * gain)
    verdict = loop_verdict(spec, compiled, np.zeros(1))
    assert verdict.radius[0] == pytest.approx(expected, abs=1e-7)


def test_pd_loop_carries_the_previous_error(tmp_path):
    # Euler model x+ = 0.8 x + 0.4 u, u = -kp x - kd (x - e_prev)/T: state (x, e_prev)
    case, result, compiled = _prepared(_write(tmp_path, "first-order", CONTINUOUS))
    spec = build_run(case, result, compiled, "pd")
    kp, kd, T = 0.4, 0.05, 0.2
    closed = np.array([[0.8 + 0.4 * (-kp - kd / T), 0.4 * kd / T], [1.0, 0.0]])
    J = closed_loop_jacobian(compiled, spec.alpha, spec.plant_values, spec.controller_values, np.zeros(1), controller="pd", period=spec.period, kp=kp, kd=kd)[0]
    np.testing.assert_allclose(J, closed, atol=FD_TOLERANCE)
    assert loop_verdict(spec, compiled, np.zeros(1)).radius[0] == pytest.approx(np.max(np.abs(np.linalg.eigvals(closed))), abs=1e-7)


def test_ch2_nominal_20_loop_radius_is_the_documented_0_396():
    # cases/ch2-full.yaml: "closed-loop poles at the equilibrium 1.2 x (-0.1, -0.15, -0.33), radius 0.396"
    from conftest import analysis, loaded

    case, result = loaded("ch2-full"), analysis("ch2-full")
    run = simulate(case, result, "nominal-20").run_dict()
    assert run["loop_radius"] == pytest.approx(1.2 * 0.33, abs=1e-6)
    assert run["loop_stable"] is True and run["loop_radius_true"] == pytest.approx(0.33, abs=1e-6)


# ---------------------------------------------------------------- the examples


EXAMPLE_1 = """
name: example-one
kind: discrete
states: [x1, x2]
input: u
dynamics:
  x1: u
  x2: 0.8*x2 - x2**3 + x1
output: x1
tracking: {poles: [0.5]}
"""


def test_example_one_analyzes_with_a_zero_A_and_the_cubic_zero_dynamics(tmp_path):
    result = analyze(load_case(_write(tmp_path, "example-one", EXAMPLE_1)), attraction=True)
    data = result.to_dict()
    assert data["relative_degree"] == 1 and data["A"] == "0" and data["B"] == "1"
    zd = data["zero_dynamics"]
    assert zd["spectral_radius"] == pytest.approx(0.8, abs=1e-15) and zd["minimum_phase"]
    # the map: eta+ = 0.8 eta - eta^3, checked by value (its text form is dtctl's own)
    (eta,), (text,) = zd["map"]["eta"], zd["map"]["next"]
    from dtctl.case.expr import parse_expression

    import sympy

    symbol = sympy.Symbol(eta, real=True)
    expr = parse_expression(text, {eta: symbol})
    for v in (-1.2, -0.3, 0.0, 0.7, 1.3):
        assert float(expr.subs(symbol, v)) == pytest.approx(0.8 * v - v**3, abs=1e-14)
    # the basin: the only real fixed point is 0 (x^2 = -0.2 has no real root); the period-2 orbit
    # f(a) = -a gives a^2 = 1.8: |x| < sqrt(1.8) converges, |x| > sqrt(1.8) diverges
    edge = math.sqrt(1.8)

    def orbit_end(x, steps=3000):
        for _ in range(steps):
            x = 0.8 * x - x**3
            if abs(x) > 1e6:
                return math.inf
        return abs(x)

    assert orbit_end(0.99 * edge) < 1e-6 and orbit_end(-0.99 * edge) < 1e-6
    assert orbit_end(1.01 * edge) == math.inf and orbit_end(-1.01 * edge) == math.inf
    # the certified region: inside the basin and close to it (the SOS level is within 1 % of 1.8)
    region = data["attraction"]
    assert region["certified"] and region["ball_radius"] <= edge
    assert region["ball_radius"] >= 0.99 * edge, region["ball_radius"]


EXAMPLE_2 = SCALAR.replace("name: scalar", "name: example-two")


def test_example_two_sweep_frontiers_and_loop_radius_column(tmp_path):
    from dtctl.sweep.api import run_definition
    from dtctl.sweep.grid import parse_grid
    from dtctl.sweep.plan import SweepDefinition

    path = _write(tmp_path, "example-two", EXAMPLE_2)
    definition = SweepDefinition(str(path), "nominal", (parse_grid("truth.scale=0.2:2.6:13"),), refine=(("truth.scale", 1e-3),))
    report = run_definition(definition, str(tmp_path / "sweep"))
    table = report.outcome.table
    s = np.asarray(table["truth.scale"], dtype=float)
    np.testing.assert_allclose(table["loop_radius"], np.abs(2 - 1.5 * s), atol=FD_TOLERANCE)
    analytic = report.boundary["axes"]["truth.scale"]["analytic"]["points"]
    estimates = sorted(p["estimate"] for p in analytic)
    assert len(estimates) == 2
    assert estimates[0] == pytest.approx(2 / 3, abs=1e-3) and estimates[1] == pytest.approx(2.0, abs=1e-3)
    # no zero dynamics: the old verdict saw nothing, and no cell is a "large signal" divergence any more
    assert report.boundary["axes"]["truth.scale"]["zero-dynamics"]["points"] == []
    counts = report.to_dict()["categories"]
    assert counts["diverged; loop at rest stable (large signal)"] == 0
    assert counts["diverged; loop at rest unstable"] == int(np.sum(~np.asarray(table["stable"], dtype=bool)))
    # the simulated frontier lies on the unstable side, within the horizon's reach: the error (seeded at
    # >= 1e-3 by the reference through the mismatch (s - 1) u) reaches the guard 1e6 in 200 steps only
    # when r^200 >= 1e9, i.e. r >= 10^(9/200) = 1.109, so the flip sits where 1 <= |2 - 1.5 s| <= 1.109
    # a diverged cell keeps its max |e| and max |u| up to the divergence (they were NaN); the plain loop agrees
    from dtctl.sim.reference import make_reference

    ym = make_reference(load_case(path).spec.reference, 1.0).values(np.arange(202))
    for row in np.flatnonzero(~np.asarray(table["stable"], dtype=bool)):
        stop, max_e, max_u = _scalar_until_divergence(s[row], ym, 200)
        assert stop is not None and math.isnan(table["max_error"][row])
        assert table["max_error_before_divergence"][row] == pytest.approx(max_e, rel=1e-9)
        assert table["max_input_before_divergence"][row] == pytest.approx(max_u, rel=1e-9)
    assert np.isnan(np.asarray(table["max_error_before_divergence"])[np.asarray(table["stable"], dtype=bool)]).all()
    assert "diverged (value up to the divergence)" in Path(report.files["heatmap"]).read_text()
    reach = 10 ** (9 / 200)
    simulated = sorted(p["estimate"] for p in report.boundary["axes"]["truth.scale"]["simulated"]["points"])
    assert len(simulated) == 2
    assert (2 - reach) / 1.5 - 1e-3 <= simulated[0] <= 2 / 3 + 1e-3
    assert 2 - 1e-3 <= simulated[1] <= (2 + reach) / 1.5 + 1e-3


def _scalar_until_divergence(s, reference, steps, bound=1e6):
    """The example-two loop in plain Python: max |e| and max |u| of x+ = 2x + s u up to its divergence.

    The law of b = 1 with pole 0.5: u = y_m(k+1) + 0.5 (x - y_m(k)) - 2 x.  The run stops at the first
    step k whose x(k+1) or u(k) leaves |.| <= bound (dtctl's guard); e is measured at k = 0..that k,
    u at the same steps (the crossing step's u included, when finite).
    """
    x, max_e, max_u = 0.0, 0.0, 0.0
    for k in range(steps):
        max_e = max(max_e, abs(x - reference[k]))
        u = reference[k + 1] + 0.5 * (x - reference[k]) - 2 * x
        x = 2 * x + s * u
        if math.isfinite(u):
            max_u = max(max_u, abs(u))
        if not (abs(x) <= bound and abs(u) <= bound):
            return k, max_e, max_u
    return None, max_e, max_u


def test_a_diverged_run_reports_its_max_error_and_input_up_to_divergence(tmp_path):
    # issue 11: a diverged sweep cell reported NaN max|e| / max|u|.  The maxima up to the divergence are
    # checked against the plain-Python loop above; the scalar loop's arithmetic is the same up to rounding
    # of a sum of three terms (~1e-16 relative) grown by the loop's gain |2 - 1.5 s| <= 2.5 over <= 200
    # steps: rel=1e-9 is far above that (2.5^200 rounding amplification concerns x, but the maxima are
    # read up to the step where |x| reaches 1e6 only, from a start of ~1e-3: ~25 steps of growth).
    from dtctl.sim.engine import run_batch
    from dtctl.sim.reference import make_reference
    from dtctl.sim.scenario import reference_function

    case, result, compiled = _prepared(_write(tmp_path, "example-two", EXAMPLE_2))
    s = np.array([0.3, 0.6, 1.0, 2.2, 2.6])
    spec = build_run(case, result, compiled, "nominal", batch=s.size)
    plant = spec.plant_values.copy()
    plant[:, compiled.unknown_index[0]] = s
    spec = replace(spec, plant_values=plant)
    ym = make_reference(case.spec.reference, 1.0).values(np.arange(spec.steps + 2))
    batches = {"numpy": run_batch(spec, compiled, reference_function(case, spec))}
    try:
        from dtctl.sim.kernel import compile_kernel, run_batch_compiled

        batches["kernel"] = run_batch_compiled(spec, compile_kernel(result, compiled), reference_function(case, spec))
    except ImportError:  # numba is optional
        pass
    for engine, batch in batches.items():
        for b, scale in enumerate(s):
            stop, max_e, max_u = _scalar_until_divergence(scale, ym, spec.steps)
            if stop is None:  # |2 - 1.5 s| = 0.5 for s = 1: stable; the old columns carry the maxima
                assert batch.stable[b] and math.isnan(batch.max_error_before_divergence[b]), engine
                assert batch.max_error[b] == pytest.approx(max_e, rel=1e-9)
                continue
            assert not batch.stable[b] and batch.unstable_at[b] == stop, (engine, scale, batch.unstable_at[b], stop)
            assert math.isnan(batch.max_error[b])  # unchanged: an unstable run has no max_error
            assert batch.max_error_before_divergence[b] == pytest.approx(max_e, rel=1e-9), (engine, scale)
            assert batch.max_input_before_divergence[b] == pytest.approx(max_u, rel=1e-9), (engine, scale)
            assert 1e-3 < max_e < 1e6 and math.isfinite(max_u)  # |u| at the crossing step may pass the guard
    # simulate --json (its numbers come from the recorded trajectories) agrees for a diverged run
    text = EXAMPLE_2.replace("nominal: {controller: nominal, plant: discrete, steps: 200}",
                             "nominal: {controller: nominal, plant: discrete, steps: 200, truth: {b: 2.6}}")
    case, result, compiled = _prepared(_write(tmp_path, "example-two-b26", text))
    run = simulate(case, result, "nominal", compiled=compiled).run_dict()
    stop, max_e, max_u = _scalar_until_divergence(2.6, ym, 200)
    assert run["stable"] is False and run["unstable_at"] == stop and run["max_error"] is None
    assert run["max_error_before_divergence"] == pytest.approx(max_e, rel=1e-9)
    assert run["max_input_before_divergence"] == pytest.approx(max_u, rel=1e-9)
