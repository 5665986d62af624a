"""A scenario's ``plant_case`` (a plant from another case file) and its own ``reference``.

The strongest check of the model-plant path is that a plant case which *is* the controller's
case reproduces the ordinary plant bit for bit (same compiled expressions, same RK4); a
different plant (two modes) must then differ, and mismatches must be refused clearly.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.errors import CaseError
from dtctl.numeric.compile import compile_model
from dtctl.sim.scenario import simulate

ROOT = Path(__file__).resolve().parent.parent


def _variant(tmp_path, scenarios, extra_files=()):
    """A copy of cases/flexlink.yaml with the given scenarios (and sibling files copied)."""
    data = yaml.safe_load((ROOT / "cases" / "flexlink.yaml").read_text())
    data["scenarios"] = scenarios
    for source, target in extra_files:
        (tmp_path / target).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / source, tmp_path / target)
    path = tmp_path / "flexlink-variant.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _run(path, name):
    case = load_case(path)
    analysis = analyze(case)
    return simulate(case, analysis, name, compiled=compile_model(analysis))


def test_a_plant_case_equal_to_the_controller_case_reproduces_the_ordinary_plant(tmp_path):
    steps = 150
    path = _variant(
        tmp_path,
        {
            "own": {"controller": "adaptive", "plant": "zoh", "steps": steps},
            "same": {"controller": "adaptive", "plant": "zoh", "steps": steps, "plant_case": "copy.yaml"},
        },
        extra_files=[("cases/flexlink.yaml", "copy.yaml")],
    )
    own, same = _run(path, "own"), _run(path, "same")
    a, b = own.batch.trajectories, same.batch.trajectories
    # Identical expressions compiled twice, the same RK4 sequence of operations: bitwise equal.
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.outputs, b.outputs)


def test_a_two_mode_plant_differs_and_keeps_its_own_constants(tmp_path):
    steps = 200
    path = _variant(
        tmp_path,
        {
            "one": {"controller": "adaptive", "plant": "zoh", "steps": steps},
            "two": {"controller": "adaptive", "plant": "zoh", "steps": steps, "plant_case": "multimode/flexlink-m2.yaml"},
        },
        extra_files=[("cases/flexlink-m2.yaml", "multimode/flexlink-m2.yaml")],
    )
    one, two = _run(path, "one"), _run(path, "two")
    assert two.spec.plant_model is not None and two.spec.plant_model.n == 6
    assert one.batch.stable[0] and two.batch.stable[0]
    # The second mode (and the builder's constants: phi1(L) = 1.826, not the printed 2.00)
    # change the response: the tip trajectories differ well beyond rounding.
    diff = np.nanmax(np.abs(one.batch.trajectories.outputs - two.batch.trajectories.outputs))
    assert diff > 1e-4
    # The plant keeps its own constant phi1L (1.8257), not the controller case's printed 2.00.
    model = two.spec.plant_model
    names = [s.name for s in load_case(tmp_path / "multimode" / "flexlink-m2.yaml").model.values]
    assert model.nominal_values[names.index("phi1L")] == pytest.approx(2.0 / np.sqrt(1.2), rel=1e-9)
    # ... but shares the run's truth and design values (M_L, T, beta1).
    shared = {names[j] for j in model.shared[1]}
    assert {"ML", "T", "beta1"} <= shared and "phi1L" not in shared


def test_plant_case_errors_are_case_errors_with_the_path(tmp_path):
    path = _variant(tmp_path, {"bad": {"controller": "adaptive", "plant": "zoh", "steps": 10, "plant_case": "nowhere.yaml"}})
    with pytest.raises(CaseError) as info:  # a missing plant case is refused when the case is loaded (issue 18)
        load_case(path)
    assert "scenarios.bad.plant_case" in info.value.render() and "nowhere.yaml" in info.value.render()
    mapped = _variant(
        tmp_path,
        {"bad": {"controller": "adaptive", "plant": "zoh", "steps": 10, "plant_case": "copy.yaml", "plant_states": {"x1": "q"}}},
        extra_files=[("cases/flexlink.yaml", "copy.yaml")],
    )
    case = load_case(mapped)
    with pytest.raises(CaseError) as info:
        simulate(case, analyze(case), "bad")
    assert "no plant state 'q'" in info.value.render()


def test_plant_states_without_plant_case_is_refused(tmp_path):
    path = _variant(tmp_path, {"bad": {"controller": "adaptive", "steps": 10, "plant_states": {"x1": "x1"}}})
    with pytest.raises(CaseError) as info:
        load_case(path)
    assert "plant_case" in info.value.render()


def test_a_scenario_reference_replaces_the_case_reference(tmp_path):
    steps = 300
    path = _variant(
        tmp_path,
        {
            "case-ref": {"controller": "nominal", "plant": "discrete", "steps": steps},
            "steps-ref": {
                "controller": "nominal",
                "plant": "discrete",
                "steps": steps,
                "reference": {"type": "steps", "segments": [{"hold": 1.0}, {"to": 0.5, "duration": 1.0}, {"hold": 1.0}]},
            },
        },
    )
    case_ref, steps_ref = _run(path, "case-ref"), _run(path, "steps-ref")
    ym = steps_ref.batch.trajectories.y_m[:, 0]
    # T = 0.01: zero for the first second, 0.5 from the step on (steps hold their level).
    assert np.all(ym[:100] == 0.0) and np.all(ym[101:] == 0.5)
    assert not np.array_equal(ym, case_ref.batch.trajectories.y_m[:, 0])
