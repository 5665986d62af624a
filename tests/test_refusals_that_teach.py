"""Refusals that teach, equilibria in expressions, an input at rest, sines in seconds (issue 11 item 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.case.schema import ReferenceSpec
from dtctl.errors import CaseError
from dtctl.sim.reference import make_reference
from dtctl.sim.scenario import simulate


def _write(tmp_path, name, text):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


PENDULUM = """
name: pendulum
kind: continuous
states: [q, v]
input: u
parameters:
  m: {value: 1.2, unknown: true}
constants: {l: 0.5, g0: 9.81}
design: {T: 0.01}
dynamics:
  q: v
  v: (u - m*g0*l*sin(q))/(m*l**2)
discretization: {method: euler, period: T}
output: q
tracking: {poles: [0.9, 0.8]}
reference:
  type: sines
  terms: [{amplitude: 0.1, period: 200}]
estimator: {type: rls, P0: 100, R: 1}
scenarios:
  adaptive: {controller: adaptive, plant: discrete, steps: 50}
"""


def test_a_non_affine_unknown_is_named_with_its_equation_and_what_to_do(tmp_path):
    path = _write(tmp_path, "pendulum", PENDULUM)
    result = analyze(load_case(path))
    data = result.to_dict()
    assert data["regressor"] is None
    reason = data["regressor_reason"]
    assert "unknown parameter m" in reason and "dv/dt" in reason and "dynamics.v" in reason
    assert "mechanics" in reason and "p = 1/m" in reason
    assert any(note.startswith("regressor:") for note in data["notes"])
    with pytest.raises(CaseError) as caught:  # simulate refuses with the same explanation
        simulate(result.case, result, "adaptive")
    assert "p = 1/m" in caught.value.render() and "scenarios.adaptive" in caught.value.render()


def test_the_same_pendulum_written_with_mechanics_has_a_regressor(tmp_path):
    text = PENDULUM.replace("""dynamics:
  q: v
  v: (u - m*g0*l*sin(q))/(m*l**2)
""", """mechanics:
  positions: [q]
  velocities: [v]
  mass: [[m*l**2]]
  forces: [m*g0*l*sin(q)]
  input_map: [1]
""")
    data = analyze(load_case(_write(tmp_path, "pendulum", text))).to_dict()
    assert data["regressor"] is not None and data["regressor"]["source"] == "mechanics"
    assert "regressor_reason" not in data


FULL = """
name: full
kind: discrete
states: [x1, x2]
input: u
design: {c: 0.5}
dynamics:
  x1: x2
  x2: c*x1 + u
output: x1
tracking: {poles: [0.2, 0.3]}
"""


def test_free_without_zero_dynamics_says_there_is_nothing_to_compute_and_what_would(tmp_path):
    data = analyze(load_case(_write(tmp_path, "full", FULL)), free=("c",)).to_dict()
    assert data["jury"] is None
    (note,) = data["notes"]
    assert "--free c" in note and "no zero dynamics" in note and "dtctl sweep" in note and "--grid c=" in note


def test_attraction_without_zero_dynamics_points_to_the_tracking_map(tmp_path):
    data = analyze(load_case(_write(tmp_path, "full", FULL)), attraction=True).to_dict()
    assert data["attraction"]["certified"] is False
    assert any("--attraction-map tracking" in note for note in data["notes"])


HENON = """
name: henon
kind: discrete
states: [x1, x2]
input: u
parameters:
  a: {value: 1.4}
  b: {value: 0.3}
dynamics:
  x1: 1 - a*x1**2 + x2 + u
  x2: b*x1
output: x2
equilibrium:
  x1: ((b - 1) + sqrt((1 - b)**2 + 4*a))/(2*a)
  x2: b*((b - 1) + sqrt((1 - b)**2 + 4*a))/(2*a)
tracking: {poles: [0.2, 0.3]}
"""


def test_equilibrium_values_may_be_expressions_in_the_parameters(tmp_path):
    model = load_case(_write(tmp_path, "henon", HENON)).model
    a, b = 1.4, 0.3
    x1 = ((b - 1) + math.sqrt((1 - b) ** 2 + 4 * a)) / (2 * a)  # the Henon fixed point, by hand
    assert model.equilibrium == pytest.approx((x1, b * x1), abs=1e-15)
    assert 1 - a * x1**2 + b * x1 == pytest.approx(x1, abs=1e-14)


@pytest.mark.parametrize("value, words", [("x2 + 1", "parameters, constants and design symbols only; found x2"),
                                           ("sqrt(-a)", "does not evaluate to a finite real number"),
                                           ("a +", "equilibrium.x1")])
def test_bad_equilibrium_expressions_are_refused_naming_the_key(tmp_path, value, words):
    text = HENON.replace("  x1: ((b - 1) + sqrt((1 - b)**2 + 4*a))/(2*a)\n", f"  x1: {value}\n")
    with pytest.raises(CaseError) as caught:
        load_case(_write(tmp_path, "henon", text))
    message = caught.value.render()
    assert "equilibrium.x1" in message and words in message, message


HELD = """
name: held
kind: continuous
states: [q, v]
input: u
parameters:
  m: {value: 1.0}
constants: {g0: 9.81, qe: 0.5}
design: {T: 0.01}
dynamics:
  q: v
  v: (u - m*g0*sin(q) - 0.5*v)/m
discretization: {method: euler, period: T}
output: q
equilibrium: {q: qe, u: m*g0*sin(qe)}
tracking: {poles: [0.9, 0.8]}
reference:
  type: steps
  segments: [{to: 0.5, duration: 1.0}]
scenarios:
  rest: {controller: nominal, plant: zoh, steps: 100}
"""


def test_an_equilibrium_input_is_used_by_the_law_and_the_linearizations(tmp_path):
    case = load_case(_write(tmp_path, "held", HELD))
    assert case.model.equilibrium_input == pytest.approx(9.81 * math.sin(0.5), abs=1e-14)
    result = analyze(case)
    assert result.degree.g == 2
    # the reference holds y = qe: at rest the law must give exactly u_eq and the state stay put
    run = simulate(case, result, "rest")
    u = run.batch.trajectories.u[:-1, 0]
    np.testing.assert_allclose(u, 9.81 * math.sin(0.5), atol=1e-9)
    assert run.run_dict()["max_error"] < 1e-9
    # the loop at rest (ZOH plant, Euler law) is stable, its radius near the tracking pole 0.9
    assert run.run_dict()["loop_stable"] is True and run.run_dict()["loop_radius"] == pytest.approx(0.9, abs=0.02)
    # without the input at rest the file is refused, with the hint
    with pytest.raises(CaseError) as caught:
        load_case(_write(tmp_path, "held", HELD.replace("equilibrium: {q: qe, u: m*g0*sin(qe)}", "equilibrium: {q: qe}")))
    assert "equilibrium: {u: ...}" in caught.value.render()


def test_sines_period_in_seconds_is_divided_by_the_sampling_period():
    seconds = ReferenceSpec.model_validate({"type": "sines", "period_unit": "seconds", "terms": [{"amplitude": 1.0, "period": 2.0}]})
    samples = ReferenceSpec.model_validate({"type": "sines", "terms": [{"amplitude": 1.0, "period": 200}]})
    k = np.arange(0, 1000)
    # 2 s at T = 0.01 is 200 samples; without the key the period stays in samples at any T
    np.testing.assert_array_equal(make_reference(seconds, 0.01).values(k), make_reference(samples, 0.01).values(k))
    np.testing.assert_array_equal(make_reference(samples, 0.02).values(k), make_reference(samples, 0.01).values(k))
    np.testing.assert_allclose(make_reference(seconds, 0.02).values(k), np.sin(2 * np.pi * k * 0.02 / 2.0), atol=1e-12)
    with pytest.raises(ValidationError, match="period_unit"):
        ReferenceSpec.model_validate({"type": "steps", "period_unit": "seconds", "segments": [{"to": 1.0, "duration": 1.0}]})
