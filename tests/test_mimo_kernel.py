"""The MIMO loop on the numba kernel (dtctl/sim/mimo_kernel.py) against the numpy loop (issue 17).

Both engines bind the same step functions (dtctl.sim.step: decoupling law, PD per joint,
multi-output RLS and projection, Euler map and RK4, divergence guard) over the same printed model
expressions (lambdify's text for numpy, the same cse and printer for numba), so they perform the
same IEEE operations in the same order.  The one allowed difference is the elementary functions:
numpy's sin/cos may be SIMD implementations that differ from libm's by about 1 ulp (1.1e-16
relative) per call.  The rigid arm's loop is contracting (tracking poles 0.8, the RLS converging),
so such a difference is not amplified beyond the conditioning of one step's solve: D^-1 through the
normal equations (cond(D) about 29, cond(D'D) about 850) turns 1 ulp into about 1e-13 relative; we
allow 1e-11 of each signal's largest magnitude (measured on this machine: 0, bit for bit).  A
semantic difference (a guard, a layout, a step off by one) shows at 1e-4 or more, and the mutation
test shows that 1e-10 relative in one backend fails the comparison.

One kernel for the module (arm2-rigid: its numba compilation costs 10-30 s cold, about 1 s once
in the disk cache, dtctl.sim.jitcache); runs are short (400 steps, under a second on numpy each).
The elbow-flexible arm's comparison compiles a second, larger kernel (about 40 s cold and 10 s of
loading the case): it runs with DTCTL_MIMO_KERNEL_ALL=1.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES, analysis, loaded

import dtctl.sim.mimo_batch as mimo_batch
from dtctl.sim.mimo_batch import compile_mimo, simulate_mimo
from dtctl.sim.mimo_kernel import choose_mimo_engine, compile_mimo_kernel, simulate_mimo_compiled

STEPS = 400
TOLERANCE = 1e-11
"""Of each signal's largest magnitude (module docstring)."""


@pytest.fixture(scope="module")
def arm():
    case, result = loaded("arm2-rigid"), analysis("arm2-rigid")
    compiled = compile_mimo(result)
    kernel = compile_mimo_kernel(result, compiled)
    alpha = [channel.alpha for channel in result.tracking.channels]
    truth = compiled.nominal_values.copy()
    truth[compiled.unknown_index[0]] = 1.0  # the payload the adaptive runs must find
    return case, result, compiled, kernel, alpha, truth


def compare(a, b, tolerance=TOLERANCE, what=""):
    """Trajectories, fates and metrics of two MimoRuns agree to ``tolerance`` of each signal's size."""
    for name in ("y", "x", "u", "theta", "max_error", "steady_state_error", "max_input"):
        left, right = getattr(a, name), getattr(b, name)
        assert left.shape == right.shape, (what, name)
        np.testing.assert_array_equal(np.isnan(left), np.isnan(right), err_msg=f"{what} {name}: NaN pattern")
        scale = max(1.0, float(np.nanmax(np.abs(left)))) if np.isfinite(left).any() else 1.0
        diff = float(np.nanmax(np.abs(left - right))) if np.isfinite(left).any() else 0.0
        assert diff <= tolerance * scale, f"{what} {name}: {diff:.3g} > {tolerance:.0e} x {scale:.3g}"
    np.testing.assert_array_equal(a.held, b.held)
    np.testing.assert_array_equal(a.stable, b.stable)
    np.testing.assert_array_equal(a.unstable_at, b.unstable_at)


SCENARIOS = {
    "nominal": {"controller": "nominal"},
    "nominal-heavy": {"controller": "nominal", "truth": "heavy"},
    "adaptive-rls": {"controller": "adaptive", "truth": "heavy", "initial": [0.15]},
    "adaptive-weighted": {"controller": "adaptive", "truth": "heavy", "initial": [0.15], "P0": [[0.01]], "R": [[1.0, 0.0], [0.0, 4.0]]},
    "adaptive-projection": {"controller": "adaptive", "truth": "heavy", "initial": [0.15], "estimator": "projection", "offset": 1e-3},
    "pd": {"controller": "pd", "truth": "heavy", "kp": [20.0, 10.0], "kd": [2.0, 1.0]},
    "adaptive-zoh": {"controller": "adaptive", "plant": "zoh", "truth": "heavy", "initial": [0.15]},
    "pd-zoh": {"controller": "pd", "plant": "zoh", "kp": [20.0, 10.0], "kd": [2.0, 1.0]},
}


def options(arm, key):
    *_, truth = arm
    out = dict(SCENARIOS[key])
    if out.get("truth") == "heavy":
        out["truth"] = truth
    return out


@pytest.mark.parametrize("key", list(SCENARIOS))
def test_kernel_runs_the_numpy_loop(arm, key):
    case, _, compiled, kernel, alpha, _ = arm
    kw = options(arm, key)
    steps = 150 if kw.get("plant") == "zoh" else STEPS  # RK4 with 10 substeps: 10 times the numpy cost per step
    a = simulate_mimo(compiled, alpha, case.spec.reference, steps, **kw)
    b = simulate_mimo_compiled(compiled, kernel, alpha, case.spec.reference, steps, **kw)
    assert a.stable.all()
    compare(a, b, what=key)
    if kw["controller"] == "adaptive" and kw.get("plant") != "zoh" and "P0" not in kw:  # not vacuous: the loop did converge (P0 = 0.01 holds it back)
        assert abs(b.theta[-1, 0, 0] - 1.0) < 1e-5


def test_batch_of_runs_and_a_diverging_one(arm):
    # B = 3 runs from different states; the third starts far away with a high-gain PD and diverges:
    # its stop step, its frozen state and the NaN inputs after it must be the numpy loop's
    case, _, compiled, kernel, alpha, truth = arm
    x0 = np.zeros((4, 3))
    x0[:, 1] = [0.05, -0.02, 0.1, 0.0]
    x0[:, 2] = [2.0, -2.0, 5.0, 5.0]
    kw = {"controller": "pd", "truth": truth, "x0": x0, "kp": [3e3, 3e3], "kd": [40.0, 40.0]}
    a = simulate_mimo(compiled, alpha, case.spec.reference, 200, **kw)
    b = simulate_mimo_compiled(compiled, kernel, alpha, case.spec.reference, 200, **kw)
    assert not a.stable.all() and a.unstable_at.max() > 0
    compare(a, b, what="batch")


def test_the_comparison_fails_when_a_backend_is_perturbed(arm, monkeypatch):
    # Mutation: the numpy backend's select() returns its second branch scaled by 1 + 1e-10 (the
    # decoupling law's u = select(hold, u_prev, w)): the harness must see a 1e-10 relative change.
    case, _, compiled, kernel, alpha, truth = arm
    kw = options(arm, "adaptive-rls")
    good = simulate_mimo_compiled(compiled, kernel, alpha, case.spec.reference, 100, **kw)
    original = mimo_batch.mimo_backend

    def perturbed(compiled, dtype=np.float64):
        from dtctl.sim.step.lang import bind, numpy_namespace

        space = {**numpy_namespace(dtype), "DECOUPLING_RCOND": mimo_batch.DECOUPLING_RCOND, **mimo_batch._model_functions(compiled.functions),
                 "select": lambda c, a, b: np.where(c, a, b * (1.0 + 1e-10))}
        return bind(mimo_batch.mimo_step_functions(), space)

    compare(good, simulate_mimo(compiled, alpha, case.spec.reference, 100, **kw), what="unperturbed")
    monkeypatch.setattr(mimo_batch, "mimo_backend", perturbed)
    with pytest.raises(AssertionError):
        compare(good, simulate_mimo(compiled, alpha, case.spec.reference, 100, **kw), what="perturbed")
    monkeypatch.setattr(mimo_batch, "mimo_backend", original)


def test_kernel_is_built_once_and_loaded_from_the_disk_cache(arm):
    case, result, compiled, kernel, alpha, _ = arm
    assert compile_mimo_kernel(result, compiled) is kernel  # kept in compiled.built
    path = getattr(kernel.loop, "dtctl_cache_path", None)
    if path is None:
        pytest.skip("the disk cache is off here (DTCTL_NO_DISK_CACHE or an unwritable cache directory)")
    # a second compiled model of the same case prints the same sources: the same cached module
    again = compile_mimo_kernel(result, compile_mimo(result))
    assert again is not kernel and again.loop.dtctl_cache_path == path and again.sources == kernel.sources
    assert again.sources["law"].count("_dtu[") == 0 and "_dtu[1]" in again.sources["map"]  # u is a vector in the map, not in A, D


def test_every_configuration_runs_on_the_one_compiled_signature(arm):
    # controller, plant and estimator are integer codes, every array a fresh C-contiguous copy of one dtype:
    # the warm-up's compilation serves every scenario (another signature would be another 10-30 s of JIT)
    case, _, compiled, kernel, alpha, _ = arm
    for key in SCENARIOS:
        simulate_mimo_compiled(compiled, kernel, alpha, case.spec.reference, 3, **options(arm, key))
    assert len(kernel.loop.signatures) == 1


def test_auto_engine_follows_the_backend_rule(arm):
    case, result, _, _, _, _ = arm
    fresh = compile_mimo(result)
    assert choose_mimo_engine(fresh, "discrete", 2000, 10) == "numpy"  # about 0.9 s estimated (the cost model): no JIT
    assert choose_mimo_engine(fresh, "zoh", 2000, 10) == "numba"  # about 6 s estimated
    assert choose_mimo_engine(fresh, "discrete", 2000, 10, engine="numba") == "numba"
    compile_mimo_kernel(result, fresh)
    assert choose_mimo_engine(fresh, "discrete", 10, 10) == "numba"  # built: used
    with pytest.raises(ValueError, match="not C yet|no C backend"):
        choose_mimo_engine(fresh, "discrete", 10, 10, engine="c")


def test_simulate_engine_numba_gives_the_numpy_metrics(tmp_path):
    out = {}
    for engine in ("numpy", "numba"):
        result = CliRunner().invoke(cli(), ["simulate", str(CASES / "arm2-rigid.yaml"), "--scenario", "adaptive", "--scenario", "pd",
                                            "--engine", engine, "--json", "--out", str(tmp_path / engine)])
        assert result.exit_code == 0, result.output
        out[engine] = json.loads(result.stdout)["scenarios"]
    assert set(out["numba"]) == {"adaptive", "pd"}
    for name, run in out["numba"].items():
        assert run["engine"] == "numba" and out["numpy"][name]["engine"] == "numpy"
        for key in ("max_error", "steady_state_error", "max_input"):
            assert run[key] == pytest.approx(out["numpy"][name][key], rel=TOLERANCE, abs=1e-15), (name, key)
        assert run["final_estimates"] == pytest.approx(out["numpy"][name]["final_estimates"], rel=TOLERANCE)
    assert (tmp_path / "numba" / "arm2-rigid-adaptive.csv").read_text().splitlines()[0] == (tmp_path / "numpy" / "arm2-rigid-adaptive.csv").read_text().splitlines()[0]


def cli():
    from dtctl.cli.main import cli as command

    return command


@pytest.mark.skipif(not os.environ.get("DTCTL_MIMO_KERNEL_ALL"), reason="compiles the elbow-flexible arm's kernel (about 40 s cold, 10 s to load the case): DTCTL_MIMO_KERNEL_ALL=1")
def test_kernel_runs_the_numpy_loop_on_the_elbow_flexible_arm():
    # cases/mimo/arm2-flexible.yaml (n = 6, sin/cos of both joints, one flexible mode): both shipped scenarios, 300 steps.
    # Inside the zero dynamics' region (radius 0.9999975) the contraction argument holds; outside (radius 1.0026,
    # the flexible mode growing) a 1-ulp difference grows by at most 1.0026^300 = 2.2 over the run: the same tolerance
    from dtctl.case.loader import load_case
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_scenario import compile_model_or_refuse, scenario_arguments

    case = load_case(CASES / "mimo" / "arm2-flexible.yaml")
    result = analyze_mimo(case, zero_dynamics=False)
    compiled = compile_model_or_refuse(case, result)
    kernel = compile_mimo_kernel(result, compiled)
    alpha = [channel.alpha for channel in result.tracking.channels]
    for name in ("adaptive-inside", "adaptive-outside"):
        kw = scenario_arguments(case, result, compiled, name)
        kw.pop("steps")
        references = kw.pop("references")
        a = simulate_mimo(compiled, alpha, references, 300, **kw)
        b = simulate_mimo_compiled(compiled, kernel, alpha, references, 300, **kw)
        assert a.stable.all()
        compare(a, b, what=name)
