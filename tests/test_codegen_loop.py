"""The whole closed loop in C (``dtctl.codegen.cloop``) against the numpy engine and the numba kernels.

The C loop is a third binding of the one definition (``dtctl/sim/step/``): the board's step of
``dtctl codegen`` and the plant side (sensors, RK4 or the map, metrics) transpiled to C, driven by
``dtctl.codegen.loop_steps.run_loop``.  Two independent oracles:

* with numpy's elementary functions hooked in (``hooks=True``, what ``--engine c`` runs) every
  operation is the numpy engine's in its order and precision, so the trajectories and metrics are
  equal to the numpy engine's bit for bit (test-bed, ZOH and discrete plants, with observers);
* with the C library's (what ``auto`` runs) they are equal to the numba kernels' bit for bit:
  numba calls the C library's ``tanh`` too, and neither contracts a multiply-add (``-std=c99``
  turns GCC's contraction off; numba's default is no fast-math).

A difference of one ulp anywhere would show: the test-bed's D/A and camera codes turn a last-bit
difference into a code step (docs/observers.md, "Equivalence"), and the unstable runs stop at a
sample the comparison checks.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

CASES = Path(__file__).resolve().parents[1] / "cases"

pytestmark = pytest.mark.skipif(not __import__("shutil").which("cc"), reason="no C compiler")

FIELDS = ("x", "y", "y_m", "u", "theta", "outputs", "x_hat")
METRICS = ("stable", "unstable_at", "max_error", "steady_state_error", "max_input", "estimation_error", "held_steps",
           "output_max_error", "output_steady_state_error")


def _prepared(name):
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(CASES / name)
    analysis = analyze(case)
    return case, analysis, compile_model(analysis)


@pytest.fixture(scope="module")
def testbed():
    return _prepared("flexlink-testbed.yaml")


@pytest.fixture(scope="module")
def flexlink():
    return _prepared("flexlink.yaml")


@pytest.fixture(scope="module")
def ch3():
    return _prepared("ch3-partial.yaml")


def _spec(prepared, name, steps=None):
    from dtctl.sim.scenario import build_run, reference_function

    case, analysis, compiled = prepared
    spec = build_run(case, analysis, compiled, name)
    if steps is not None:
        spec = replace(spec, steps=steps)
    return spec, reference_function(case, spec)


def _c(prepared, spec, ref, hooks, directory):
    from dtctl.codegen.cloop import run_loop_c

    case, analysis, compiled = prepared
    return run_loop_c(spec, analysis, compiled, ref, case=case, hooks=hooks, directory=directory)


def _same(a, b):
    for field in FIELDS:
        left, right = getattr(a.trajectories, field), getattr(b.trajectories, field)
        assert (left is None) == (right is None), field
        if left is not None:
            np.testing.assert_array_equal(left, right, err_msg=field)
    for field in METRICS:
        left, right = getattr(a, field), getattr(b, field)
        assert (left is None) == (right is None), field
        if left is not None:
            np.testing.assert_array_equal(left, right, err_msg=field)
    for field in ("max_error_before_divergence", "max_input_before_divergence"):  # the test-bed kernel leaves them out
        left, right = getattr(a, field), getattr(b, field)
        if left is not None and right is not None:
            np.testing.assert_array_equal(left, right, err_msg=field)
    assert (a.diagnostics is None) == (b.diagnostics is None)
    for key in a.diagnostics or {}:
        np.testing.assert_array_equal(a.diagnostics[key], b.diagnostics[key], err_msg=key)


@pytest.mark.parametrize("name, steps", [
    ("fig6.5", 250),                  # nominal law, M_L = 0.1 in the controller
    ("fig6.9", 250),                  # adaptive, float32 RLS
    ("fig6.13", 250),                 # PD
    ("fig6.16", 450),                 # PD on the four quintic moves
    ("fig6.9-printed-filter", None),  # the printed filter: unstable, stopped at k = 164
    ("fig6.9-filtered-rls", 250),     # the estimator's low-pass regressor (observer type: filter)
    ("fig6.9-ekf", 120),              # EKF on the RK4 model, filtered RLS
    ("fig6.9-joint", 120),            # joint EKF: theta from the observer, shown from k = 0
    ("fig6.9-luenberger", 120),       # fixed gain
])
def test_testbed_loop_equals_numpy_engine_bit_for_bit(testbed, tmp_path, name, steps):
    from dtctl.sim.engine import run_batch

    spec, ref = _spec(testbed, name, steps)
    c_run = _c(testbed, spec, ref, True, tmp_path)
    _same(c_run, run_batch(spec, testbed[2], ref))
    if name == "fig6.9-printed-filter":
        assert not c_run.stable[0] and c_run.unstable_at[0] == 164


@pytest.mark.parametrize("case, name, steps", [
    ("flexlink", "fig4.4", 300),       # discrete map
    ("flexlink", "fig4.5", 300),       # ZOH, RK4 with 10 substeps
    ("flexlink", "fig4.14", 300),      # PD behind the hold, the true M_L
    ("ch3", "adaptive", None),         # discrete, four unknown parameters
    ("ch3", "nominal-30", None),       # diverges at k = 152 (docs/reproduction.md)
])
def test_zoh_and_discrete_loops_equal_numpy_engine(request, tmp_path, case, name, steps):
    from dtctl.sim.engine import run_batch

    prepared = request.getfixturevalue(case)
    spec, ref = _spec(prepared, name, steps)
    c_run = _c(prepared, spec, ref, True, tmp_path)
    _same(c_run, run_batch(spec, prepared[2], ref))
    if name == "nominal-30":
        assert c_run.unstable_at[0] == 152
        assert np.isfinite(c_run.max_error_before_divergence[0]) and np.isnan(c_run.max_error[0])


@pytest.fixture(scope="module")
def m1():
    return _prepared("flexlink-m1.yaml")


def test_plant_case_loops_equal_numpy_and_numba(m1, tmp_path):
    # Table 4.1: the one-mode controller on the two- and three-mode links (plant_case): the plant's own state
    # (6 and 8 states), values and output; the controller sees its view. numpy's functions: the numpy engine bit
    # for bit; the C library's: the numba kernel's plant_case loop bit for bit
    from dtctl.sim.engine import run_batch
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled

    case, analysis, compiled = m1
    for name in ("table4.1-m2", "table4.1-m3"):
        spec, ref = _spec(m1, name, 300)
        assert spec.plant_model is not None and spec.plant_model.n > compiled.n
        _same(_c(m1, spec, ref, True, tmp_path), run_batch(spec, compiled, ref))
    spec, ref = _spec(m1, "table4.1-m2", 300)
    kernel = compile_kernel(analysis, compiled, serial=False)
    _same(_c(m1, spec, ref, False, tmp_path), run_batch_compiled(spec, kernel, ref, compiled=compiled))


def test_libm_loop_equals_numba_kernels(testbed, ch3, tmp_path):
    # the code auto runs (the C library's elementary functions) against the numba loops: bit for bit
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled

    case, analysis, compiled = testbed
    kernel = compile_testbed_kernel(analysis, compiled, np.float32)
    for name in ("fig6.9", "fig6.13"):
        spec, ref = _spec(testbed, name, 250)
        _same(_c(testbed, spec, ref, False, tmp_path), run_testbed_compiled(spec, kernel, ref))
    case, analysis, compiled = ch3
    kernel = compile_kernel(analysis, compiled, serial=False)
    for name in ("adaptive", "nominal-30"):
        spec, ref = _spec(ch3, name)
        _same(_c(ch3, spec, ref, False, tmp_path), run_batch_compiled(spec, kernel, ref, compiled=compiled))


def test_runs_of_one_structure_share_one_library(testbed, tmp_path):
    # the run's numbers (M_L-hat(0), the gains, the horizon, the filter's constants) are globals set per run:
    # the nominal runs share one compiled library, the adaptive ones another, whatever their initial estimate
    from dtctl.sim.engine import run_batch

    results = {}
    for name, steps in (("fig6.5", 200), ("fig6.8", 200), ("fig6.9", 200), ("fig6.11", 260), ("fig6.5", 200)):
        spec, ref = _spec(testbed, name, steps)
        results.setdefault(name, []).append(_c(testbed, spec, ref, False, tmp_path))
    assert len([p for p in tmp_path.iterdir() if p.is_dir()]) == 2
    # fig6.5 again after three runs with other values: the values of the run, not of the last one loaded
    _same(results["fig6.5"][0], results["fig6.5"][1])
    assert results["fig6.8"][0].max_input[0] != results["fig6.5"][0].max_input[0]
    spec, ref = _spec(testbed, "fig6.11", 260)
    _same(_c(testbed, spec, ref, True, tmp_path), run_batch(spec, testbed[2], ref))


def test_refusals(testbed, flexlink, tmp_path):
    from dtctl.codegen.cloop import c_loop_supports, run_loop_c
    from dtctl.codegen.generate import Unsupported, generate_controller

    case, analysis, compiled = flexlink
    spec, ref = _spec(flexlink, "fig4.5", 20)
    with pytest.raises(ValueError, match="zoh-reference"):
        run_loop_c(replace(spec, plant="zoh-reference"), analysis, compiled, ref, directory=tmp_path)
    assert not c_loop_supports(replace(spec, plant="zoh-reference"))
    unprintable = SimpleNamespace(symbols=((), None, ()), file="x.yaml", state_names=())  # a PlantModel without its symbols
    assert not c_loop_supports(replace(spec, plant_model=unprintable))
    with pytest.raises(Unsupported, match="no symbols"):
        generate_controller(case, analysis, compiled, replace(spec, plant_model=unprintable), loop=True)
    twice = lambda a: np.repeat(np.asarray(a), 2, axis=0)  # noqa: E731
    batch = replace(spec, x0=twice(spec.x0), plant_values=twice(spec.plant_values), controller_values=twice(spec.controller_values),
                    theta0=twice(spec.theta0), period=twice(spec.period))
    assert not c_loop_supports(batch)
    with pytest.raises(ValueError, match="one run at a time"):
        run_loop_c(batch, analysis, compiled, ref, directory=tmp_path)
    spec, _ = _spec(testbed, "fig6.9", 20)
    assert c_loop_supports(spec)
    assert not c_loop_supports(replace(spec, testbed=replace(spec.testbed, filter_type="none")))


def test_auto_chooses_the_c_loop(testbed, flexlink, monkeypatch):
    from dtctl.sim import backend

    spec, _ = _spec(testbed, "fig6.9", 700)
    compiled = testbed[2]
    assert backend.choose_engine(spec, compiled, "auto") == "c"
    assert backend.choose_engine(spec, compiled, "numba") == "numba"
    assert backend.choose_engine(replace(spec, steps=backend.C_LOOP_MAX_STEPS + 1), compiled, "auto") != "c"
    zoh, _ = _spec(flexlink, "fig4.5", 1000)
    assert backend.estimated_numpy_seconds(zoh) > backend.C_LOOP_SECONDS
    assert backend.choose_engine(zoh, flexlink[2], "auto") == "c"
    short = replace(zoh, steps=50)  # cheaper on numpy than generating and compiling
    assert backend.estimated_numpy_seconds(short) < backend.C_LOOP_SECONDS
    assert backend.choose_engine(short, flexlink[2], "auto") == "numpy"
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")
    assert backend.choose_engine(spec, compiled, "auto") != "c"
    monkeypatch.delenv("DTCTL_NO_C_LOOP")
    monkeypatch.setenv("CC", "/nonexistent/cc")  # no compiler: the choice without the C loop
    assert backend.choose_engine(spec, compiled, "auto") != "c"


def test_auto_falls_back_when_the_generator_refuses(testbed, monkeypatch):
    import dtctl.codegen.cloop as cloop
    from dtctl.codegen.generate import Unsupported
    from dtctl.sim import backend
    from dtctl.sim.engine import run_batch

    def refuse(*_args, **_kwargs):
        raise Unsupported("refused for the test")

    monkeypatch.setattr(cloop, "generate_controller", refuse)
    spec, ref = _spec(testbed, "fig6.5", 40)
    case, analysis, compiled = testbed
    result, engine = backend.run(spec, analysis, compiled, ref, engine="auto")
    assert engine == backend.choose_engine(spec, compiled, "auto", c_loop=False) != "c"
    if engine == "numpy":
        _same(result, run_batch(spec, compiled, ref))
    with pytest.raises(Unsupported):
        backend.run(spec, analysis, compiled, ref, engine="c")


def test_cache_commands_count_and_clear_the_c_loops(testbed, tmp_path, monkeypatch):
    """The loops auto compiles live under the dtctl cache directory: ``dtctl cache info`` counts them, ``clear`` removes them."""
    import json

    from click.testing import CliRunner

    from dtctl.cli.main import cli
    from dtctl.codegen import cloop
    from dtctl.sim import backend

    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path))
    case, analysis, compiled = testbed
    for name in ("fig6.5", "fig6.13"):  # two structures: the nominal law and PD
        spec, ref = _spec(testbed, name, 30)
        assert backend.run(spec, analysis, compiled, ref)[1] == "c"
    runner = CliRunner()
    shown = json.loads(runner.invoke(cli, ["cache", "info", "--json"]).output)
    assert shown["c_loops"]["entries"] == 2 and shown["c_loops"]["path"] == str(tmp_path / cloop.FOLDER)
    assert shown["c_loops"]["size_bytes"] > 0
    assert "C loops: 2 (" in runner.invoke(cli, ["cache", "info"]).output
    cleared = runner.invoke(cli, ["cache", "clear"])
    assert cleared.exit_code == 0 and " and 2 C loops from" in cleared.output
    assert cloop.entries_info()["entries"] == 0
    assert not list((tmp_path / cloop.FOLDER).iterdir())
    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")  # the cache off: nothing written under it
    spec, ref = _spec(testbed, "fig6.9", 30)
    assert backend.run(spec, analysis, compiled, ref)[1] == "c"
    assert not list((tmp_path / cloop.FOLDER).iterdir())


def test_a_command_plans_every_covered_run_on_the_c_loop(testbed, monkeypatch):
    # dtctl simulate of the shipped test-bed case: the test-bed runs (with their observers) and the 700-sample ZOH run
    # stay "auto" (no numba loop to share), which sends each to the C loop with the C library's functions
    from dtctl.sim.backend import choose_engine, plan_engines

    case, analysis, compiled = testbed
    names = list(case.spec.scenarios)
    engines, loops = plan_engines(case, analysis, compiled, names)
    assert set(engines.values()) == {"auto"}
    assert set(loops.values()) == {None}
    for name in ("fig6.4", "fig6.9", "fig6.9-ekf"):
        spec, _ = _spec(testbed, name)
        assert choose_engine(spec, compiled, engines[name]) == "c"
    spec, _ = _spec(testbed, "fig6.4", 100)  # ZOH, 0.25 s on numpy: not worth a compilation
    assert choose_engine(spec, compiled, "auto") == "numpy"
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # without the C loop the test-bed runs share their numba loop again
    plain = [n for n in names if "-" not in n or n == "pd-kp1000"]
    assert plan_engines(case, analysis, compiled, plain)[0]["fig6.9"] == "numba"


def test_a_planned_run_computes_what_the_numba_loop_does(testbed, tmp_path, monkeypatch):
    # the engine a command passes on for a C-loop run ("auto") runs the C library's functions: bit for bit the numba
    # loop (what a report had before the C loop), not the numpy engine
    from dtctl.sim import backend
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled

    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path))
    case, analysis, compiled = testbed
    spec, ref = _spec(testbed, "fig6.9", 200)
    planned = backend.plan_engines(case, analysis, compiled, {"fig6.9": spec})[0]["fig6.9"]
    result, engine = backend.run(spec, analysis, compiled, ref, engine=planned)
    assert engine == "c"
    numba_run = run_testbed_compiled(spec, compile_testbed_kernel(analysis, compiled, np.float32), ref)
    _same(result, numba_run)
    from dtctl.sim.scenario import simulate  # dtctl simulate's own path: chooses, then runs as asked

    scenario = simulate(case, analysis, "fig6.9", compiled=compiled, engine=planned, spec=spec)
    assert scenario.engine == "c"
    _same(scenario.batch, numba_run)
    hooked = simulate(case, analysis, "fig6.9", compiled=compiled, engine="c", spec=spec)  # asked for: numpy's functions
    assert hooked.engine == "c" and not np.array_equal(hooked.batch.trajectories.x, numba_run.trajectories.x)
