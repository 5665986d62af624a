"""An observer with a ``plant_case`` plant on the compiled kernel against the numpy engine (issue 13 item 2).

The kernel's loop for a plant from another case file (``Kernel.loop(plant_model=..,
observer_model=..)``) steps the plant case's printed functions and shows the controller its
states through ``view_index``; the observer predicts with the controller case's own model (its
``model_tangent``) and the law's values, and measures the controller's states (or y = C x of
them) as the numpy engine's ``ModelPlant.measure`` gives them.  Same step functions
(dtctl/sim/step/), same order, float64 on both sides and no elementary function in either
model (v (1 + v^2): products and sums only; ``tanh`` would differ by an ulp between numba and
numpy, tests/test_observer_kernel.py), so every run is expected **bit for bit**: trajectories
(x, u, theta, x_hat, y, y_m, outputs), metrics and counts, as the plain kernel's observer
tests on the lin2nl case (``assert_array_equal``, no tolerance to justify).  Measured: every
scenario below, also at 600 samples, max |numba - numpy| = 0 over every trajectory.

The plant case has a third, unmodelled state w listed first (the view is [1, 2], not the
identity) that feeds back into v: a kernel reading the plant's first n states, stepping the
controller's model, or measuring anything but the view would part from numpy (the plant case
does change the runs: ``test_the_plant_case_changes_the_runs``).

CI cost: two loops, the case's kernel without an observer (``compile_kernel``) and one
observer loop for the plant case (the ``zoh`` prediction model, the default of a continuous
case: every observer kind and both plants run on it), compiled once per machine (disk cache);
measured cold (an empty cache directory) 34-36 CPU s on the shared 2-core machine (35 s wall at
load 1.5, 54 s at load 3.5), 9 s warm (the analysis, the numpy runs and the CLI's).  The ``map`` prediction model and
the ``filter`` kind (two more loops) run with ``DTCTL_OBSERVER_KERNEL_ALL=1``.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

numba = pytest.importorskip("numba")

CONTROLLER_CASE = """\
name: obs-controller
title: a 2-state continuous case (cubic damping, c unknown), observers on a plant from another case file
kind: continuous
states: [q, v]
input: u
parameters:
  c: {value: 0.8, unknown: true}
dynamics:
  q: v
  v: -2*q - c*v*(1 + v**2) + u
output: q
outputs:
  s: q + 0.5*v
discretization:
  method: euler
  period: 0.05
tracking:
  poles: [0.5, 0.5]
lyapunov:
  Q: 1
reference:
  type: sines
  terms:
    - {amplitude: 0.3, period: 60}
estimator:
  type: rls
  P0: 5
  R: 1
  initial: {c: 0.2}
observer:
  type: ekf
  measured: [q]
  Q: [1.0e-4, 1.0e-3]
  R: 1.0e-4
  P0: [1.0e-3, 1.0e-2]
scenarios:
  ekf-discrete: {controller: adaptive, plant: discrete, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}}
  joint-discrete: {controller: adaptive, plant: discrete, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {type: joint-ekf, parameter_Q: 1.0e-6}}
  ekf-zoh: {controller: adaptive, plant: zoh, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {estimation: {type: filtered-rls, bandwidth: 2.0}}}
  ekf-forgetting-zoh: {controller: adaptive, plant: zoh, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {estimation: {type: rls, forgetting: 0.98, reset: 0.5, source: observer}}}
  joint-zoh: {controller: adaptive, plant: zoh, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {type: joint-ekf, parameter_Q: 1.0e-6}}
  luenberger-zoh: {controller: adaptive, plant: zoh, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {type: luenberger, poles: [0.3, 0.4]}}
  output-zoh: {controller: adaptive, plant: zoh, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {measured: [s]}}
  nominal-ekf-zoh: {controller: nominal, plant: zoh, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {estimation: {type: none}}}
  own-plant-ekf-zoh: {controller: adaptive, plant: zoh, steps: 120, x0: {q: 0.1, v: -0.2}, observer: {estimation: {type: filtered-rls, bandwidth: 2.0}}}
  map-discrete: {controller: adaptive, plant: discrete, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {model: map}}
  joint-map-discrete: {controller: adaptive, plant: discrete, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {type: joint-ekf, model: map, parameter_Q: 1.0e-6}}
  filter-zoh: {controller: adaptive, plant: zoh, steps: 120, plant_case: plant.yaml, x0: {q: 0.1, v: -0.2}, observer: {type: filter, estimation: {type: filtered-rls, bandwidth: 2.0}}}
"""
"""The controller's case: the EKF on q with the ``zoh`` prediction model (a continuous case's default) unless a scenario says otherwise."""

PLANT_CASE = """\
name: obs-plant
title: the controller case with one more (unmodelled) state w, listed first, feeding back into v
kind: continuous
states: [w, q, v]
input: u
parameters:
  c: {value: 0.8, unknown: true}
dynamics:
  w: -3*w + q
  q: v
  v: -2*q - c*v*(1 + v**2) + u + 0.5*w
output: q
outputs:
  s: q + 0.5*v
discretization:
  method: euler
  period: 0.05
tracking:
  poles: [0.5, 0.5]
lyapunov:
  Q: 1
"""

ON_THE_LOOP = ("ekf-discrete", "joint-discrete", "ekf-zoh", "ekf-forgetting-zoh", "joint-zoh", "luenberger-zoh", "output-zoh", "nominal-ekf-zoh")
"""The scenarios of the observer loops the CI compiles (zoh prediction model; measuring q, or s alone in output-zoh, whose loop is its own)."""
METRICS = ("max_error", "steady_state_error", "max_input", "estimation_error", "output_max_error", "output_steady_state_error")
COUNTS = ("held_steps", "unstable_at", "stable")
TRACES = ("x", "u", "theta", "x_hat", "y", "y_m", "outputs")


@pytest.fixture(scope="module")
def bed(tmp_path_factory):
    """(case, analysis, compiled, kernel) of the controller case, the plant case beside it."""
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.kernel import compile_kernel

    folder = tmp_path_factory.mktemp("cases")
    (folder / "plant.yaml").write_text(PLANT_CASE)
    path = folder / "obs-controller.yaml"
    path.write_text(CONTROLLER_CASE)
    case = load_case(path)
    analysis = analyze(case)
    compiled = compile_model(analysis)
    return case, analysis, compiled, compile_kernel(analysis, compiled)


_NUMPY_RUNS = {}  # scenario -> the numpy engine's run (made once per module)


def _spec(bed, name, steps=None):
    from dtctl.sim.scenario import build_run

    case, analysis, compiled, _kernel = bed
    spec = build_run(case, analysis, compiled, name)
    return spec if steps is None else replace(spec, steps=steps)


def _numpy(bed, name):
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import reference_function

    if name not in _NUMPY_RUNS:
        spec = _spec(bed, name)
        _NUMPY_RUNS[name] = run_batch(spec, bed[2], reference_function(bed[0], spec))
    return _NUMPY_RUNS[name]


def _kernel(bed, name):
    from dtctl.sim.kernel import run_batch_compiled
    from dtctl.sim.scenario import reference_function

    spec = _spec(bed, name)
    return run_batch_compiled(spec, bed[3], reference_function(bed[0], spec), compiled=bed[2])


def _identical(a, b, label):
    for field in (*METRICS, *COUNTS):
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None) == (y is None), f"{label}: {field}"
        if x is not None:
            np.testing.assert_array_equal(y, x, err_msg=f"{label}: {field}")
    for field in TRACES:
        x, y = getattr(a.trajectories, field), getattr(b.trajectories, field)
        assert (x is None) == (y is None), f"{label}: {field}"
        if x is not None:
            np.testing.assert_array_equal(y, x, err_msg=f"{label}: {field}")


@pytest.mark.parametrize("name", ON_THE_LOOP)
def test_every_observer_on_a_plant_case_is_bit_for_bit(bed, name):
    spec = _spec(bed, name)
    assert spec.plant_model is not None and spec.observer is not None and list(spec.plant_model.view_index) == [1, 2]
    numpy_run = _numpy(bed, name)
    assert numpy_run.stable.all()
    _identical(numpy_run, _kernel(bed, name), name)


def test_the_joint_ekf_estimates_the_plant_parameter_through_the_unmodelled_state(bed):
    # c = 0.8 in the plant; the joint EKF starts from 0.2 and reaches 0.8086 in 120 samples behind the
    # ZOH (its RK4 model matches the plant but for w).  Bound 0.03: the unmodelled state biases the
    # estimate (the RLS runs of the same loop end at 0.25-0.5).
    run = _kernel(bed, "joint-zoh")
    assert run.trajectories.theta[0, 0, 0] == 0.2
    assert run.trajectories.theta[-1, 0, 0] == pytest.approx(0.8, abs=0.03)


def test_the_plant_case_changes_the_runs(bed):
    # the same scenario with the case's own plant: the equivalence above is not that of two runs of
    # the controller's model (w, fed back as 0.5 w, moves q and the estimates well beyond rounding)
    own, other = _numpy(bed, "own-plant-ekf-zoh"), _numpy(bed, "ekf-zoh")
    assert np.nanmax(np.abs(own.trajectories.x - other.trajectories.x)) > 1e-4
    assert np.nanmax(np.abs(own.trajectories.theta - other.trajectories.theta)) > 1e-3


@pytest.mark.parametrize("what", ("Q", "gain"))
def test_the_comparison_fails_on_a_perturbed_kernel_observer(bed, monkeypatch, what):
    """The kernel's process covariance (EKF) or fixed gain (Luenberger) scaled by 1.02, on the kernel only: the comparison sees it."""
    import dtctl.sim.kernel as module

    name = "ekf-zoh" if what == "Q" else "luenberger-zoh"
    numpy_run = _numpy(bed, name)
    original = module.kernel_observer

    def perturbed(spec, compiled, dtype):
        out = original(spec, compiled, dtype)
        out[what] = out[what] * 1.02
        return out

    monkeypatch.setattr(module, "kernel_observer", perturbed)
    with pytest.raises(AssertionError):
        _identical(numpy_run, _kernel(bed, name), "perturbed")


def test_the_engine_choice_takes_the_kernel(bed):
    from dtctl.sim import registry
    from dtctl.sim.backend import choose_engine, kernel_supports, run
    from dtctl.sim.scenario import reference_function

    case, analysis, compiled, _kernel_ = bed
    _kernel(bed, "joint-zoh")  # the plant case's observer loop is built in this process (loaded from disk after the first time)
    _kernel(bed, "output-zoh")  # its observer measures s only: a loop of its own (an earlier test builds it when the module runs whole)
    for name in ON_THE_LOOP:
        spec = _spec(bed, name)
        assert kernel_supports(spec), name
        assert choose_engine(spec, compiled, "numba") == "numba"
        assert choose_engine(spec, compiled, "auto") == "numba"  # every one of them runs on that loop
        assert choose_engine(spec, compiled, "numpy") == "numpy"
    assert all("numba" in part.engines for part in registry.OBSERVERS.values())
    spec = _spec(bed, "joint-zoh")
    result, engine = run(spec, analysis, compiled, reference_function(case, spec), engine="numba")
    assert engine == "numba"
    _identical(_numpy(bed, "joint-zoh"), result, "backend.run")


@pytest.mark.skipif(os.environ.get("DTCTL_OBSERVER_KERNEL_ALL") != "1",
                    reason="two more loops of the small case (the map prediction model, the filter kind without observer code): DTCTL_OBSERVER_KERNEL_ALL=1 runs it")
@pytest.mark.parametrize("name", ("map-discrete", "joint-map-discrete", "filter-zoh"))
def test_the_map_model_and_the_filter_kind_on_a_plant_case_are_bit_for_bit(bed, name):
    numpy_run = _numpy(bed, name)
    assert numpy_run.stable.all()
    _identical(numpy_run, _kernel(bed, name), name)


def test_simulate_with_the_numba_engine_writes_the_numpy_engines_signals(bed, tmp_path):
    # the CLI path (PreparedCase, plan_engines, backend.run): --engine numba was exit 2 for these
    # scenarios; the CSV is now the numpy engine's byte for byte and the metrics JSON differs only in
    # its "engine" (the loops load from the disk cache the fixture's compilation wrote)
    import json

    from click.testing import CliRunner

    from dtctl.cli.main import cli

    case = bed[0]
    stem = case.spec.name
    out = {}
    for engine in ("numpy", "numba"):
        out[engine] = tmp_path / engine
        result = CliRunner().invoke(cli, ["simulate", str(case.file), "--scenario", "joint-discrete", "--scenario", "output-zoh", "--engine", engine,
                                          "--out", str(out[engine])])
        assert result.exit_code == 0, result.output
    for name in ("joint-discrete", "output-zoh"):
        assert (out["numba"] / f"{stem}-{name}.csv").read_bytes() == (out["numpy"] / f"{stem}-{name}.csv").read_bytes(), name
        numpy_json, numba_json = (json.loads((out[engine] / f"{stem}-{name}.json").read_text()) for engine in ("numpy", "numba"))
        assert (numpy_json.pop("engine"), numba_json.pop("engine")) == ("numpy", "numba")
        assert numba_json == numpy_json, name


def test_a_run_compiles_only_its_own_loop(bed):
    """``backend.run`` of a plant-case observer run on a fresh model builds that one loop, not the case's own plain
    loop as well (``compile_kernel(serial=False)``): a cold ``simulate --scenario`` of such a run paid both JITs before."""
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.backend import run
    from dtctl.sim.kernel import cached_kernel
    from dtctl.sim.scenario import build_run, reference_function

    case, analysis, _compiled, _kernel_ = bed
    compiled = compile_model(analysis)  # nothing built in it yet
    spec = replace(build_run(case, analysis, compiled, "joint-zoh"), steps=30)
    result, engine = run(spec, analysis, compiled, reference_function(case, spec), engine="numba")
    kernel = cached_kernel(compiled)
    assert engine == "numba" and result.trajectories.x_hat is not None
    assert kernel.has_loop(plant_model=spec.plant_model, observer_model=spec.observer.model)
    assert not kernel.has_loop() and not kernel.has_loop(plant_model=spec.plant_model)
    assert len(kernel.jit_seconds) == 1  # one loop compiled (or loaded from the disk cache)
