"""`dtctl simulate` plans its engines per compiled loop (dtctl.sim.backend.plan_engines).

``auto`` alone judges one run against a cold JIT, so each short test-bed run would stay on numpy;
``plan_engines`` judges the runs one loop covers together (the observer runs of one prediction
model make a loop of their own), for a report task and for ``dtctl simulate`` of several scenarios
alike.  Nothing here compiles a kernel: the CLI test replaces the runs by numpy runs of 5 steps and
records the engine each was asked for.
"""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from conftest import CASES, analysis, loaded


@pytest.fixture
def cold(monkeypatch):
    """The planner as on an empty kernel cache: other tests of the session may have put these loops on disk."""
    import dtctl.sim.backend as backend

    monkeypatch.setattr(backend, "loop_cached", lambda spec, compiled: False)


def _testbed_plan(**options):
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.backend import plan_engines

    case, result = loaded("flexlink-testbed"), analysis("flexlink-testbed")
    names = list(case.spec.scenarios)
    return case, names, plan_engines(case, result, compile_model(result), names, **options)


def test_the_test_bed_runs_go_to_their_loop_together_and_observers_to_theirs(cold, monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.backend import (AUTO_SECONDS, GROUP_SECONDS, OBSERVER_AUTO_SECONDS, _observer_model, choose_engine,
                                   estimated_numpy_seconds, loop_key, planned_loop)
    from dtctl.sim.scenario import build_run

    case, names, (engines, loops) = _testbed_plan()
    compiled = compile_model(analysis("flexlink-testbed"))
    planned, observed = [], []
    for name in names:
        spec = build_run(case, analysis("flexlink-testbed"), compiled, name, record=False)
        if spec.plant != "testbed":
            continue
        alone = estimated_numpy_seconds(spec)
        if _observer_model(spec) is not None:
            # alone, below the observer loop's JIT: auto would take numpy for it ...
            assert alone < OBSERVER_AUTO_SECONDS and choose_engine(spec, compiled, "auto") == "numpy", name
            # ... with the other runs of the same observer model it goes to that model's loop, not the board's plain one
            assert engines[name] == "numba" and loops[name] == planned_loop(spec) != loop_key(spec), name
            observed.append((alone, loops[name]))
        else:  # no observer, or type: filter (no prediction: the plain loop runs it)
            assert alone < AUTO_SECONDS and choose_engine(spec, compiled, "auto") == "numpy", name
            assert engines[name] == "numba" and loops[name] == loop_key(spec), name
            planned.append(alone)
    assert len(planned) >= 2 and sum(planned) > GROUP_SECONDS
    # the shipped case's six observer runs (EKF, joint EKF, Luenberger) share one prediction model, hence one loop
    assert len(observed) == 6 and len({loop for _, loop in observed}) == 1
    assert sum(alone for alone, _ in observed) > OBSERVER_AUTO_SECONDS


def test_one_observer_run_alone_keeps_auto(cold, monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    # fig6.9-luenberger alone (about 3 s on numpy) is worth less than its loop's JIT: auto decides, and takes numpy
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.backend import plan_engines

    case, result = loaded("flexlink-testbed"), analysis("flexlink-testbed")
    engines, loops = plan_engines(case, result, compile_model(result), ["fig6.9-luenberger", "fig6.9-joint"])
    assert engines == {"fig6.9-luenberger": "auto", "fig6.9-joint": "auto"} and set(loops.values()) == {None}


def test_a_short_horizon_keeps_auto(monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    # --steps 5 makes every estimate tiny: nothing is worth a loop, every scenario keeps auto
    _, names, (engines, loops) = _testbed_plan(steps=5)
    assert set(engines.values()) == {"auto"} and set(loops.values()) == {None}


def test_simulate_runs_each_scenario_on_the_planned_engine(tmp_path, monkeypatch):
    import dtctl.sim.backend as backend
    import dtctl.sim.scenario as scenario

    real_simulate = scenario.simulate
    asked = {}

    def plan(case, analysis, compiled, names, *, steps=None):
        names = list(names)
        return {name: ("numba" if i % 2 == 0 else "auto") for i, name in enumerate(names)}, dict.fromkeys(names)

    def simulate(case, analysis, name, *, engine="auto", **options):
        asked[name] = engine
        return real_simulate(case, analysis, name, **{**options, "engine": "numpy"})

    monkeypatch.setattr(backend, "plan_engines", plan)
    monkeypatch.setattr(scenario, "simulate", simulate)
    from dtctl.cli.main import cli

    runner = CliRunner()
    args = ["simulate", str(CASES / "ch3-partial.yaml"), "--scenario", "adaptive", "--scenario", "nominal", "--out", str(tmp_path),
            "--steps", "5", "--json"]
    done = runner.invoke(cli, args)
    assert done.exit_code == 0, done.output
    assert asked == {"adaptive": "numba", "nominal": "auto"}
    assert set(json.loads(done.output)["scenarios"]) == {"adaptive", "nominal"}
    # an explicit engine is passed through as it is, without a plan
    asked.clear()
    done = runner.invoke(cli, [*args[:-1], "--engine", "numpy", "--json"])
    assert done.exit_code == 0, done.output
    assert asked == {"adaptive": "numpy", "nominal": "numpy"}


def test_simulate_writes_the_bytes_the_library_writes_from_its_own_specs(tmp_path):
    """`dtctl simulate` builds each RunSpec once (for the plan and the run): its files are those of
    :func:`dtctl.sim.scenario.simulate` building the spec itself, byte for byte (steps and record_every included)."""
    from dtctl.cli.main import cli
    from dtctl.sim.output import write_scenario
    from dtctl.sim.scenario import simulate

    case, result = loaded("ch3-partial"), analysis("ch3-partial")
    for every in (1, 2):
        cli_out, lib_out = tmp_path / f"cli{every}", tmp_path / f"lib{every}"
        done = CliRunner().invoke(cli, ["simulate", str(CASES / "ch3-partial.yaml"), "--scenario", "adaptive", "--scenario", "nominal",
                                        "--out", str(cli_out), "--steps", "7", "--record-every", str(every), "--engine", "numpy", "--json"])
        assert done.exit_code == 0, done.output
        for name in ("adaptive", "nominal"):
            write_scenario(simulate(case, result, name, engine="numpy", steps=7, record_every=every), lib_out, case.name)
        files = sorted(p.name for p in cli_out.iterdir())
        assert files == sorted(p.name for p in lib_out.iterdir()) and len(files) == 4
        for file in files:
            assert (cli_out / file).read_bytes() == (lib_out / file).read_bytes(), file
