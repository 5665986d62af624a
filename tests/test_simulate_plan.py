"""`dtctl simulate` plans its engines per compiled loop (dtctl.sim.backend.plan_engines).

``auto`` alone judges one run against a cold JIT, so each short test-bed run would stay on numpy;
``plan_engines`` judges the runs one loop covers together, for a report task and for
``dtctl simulate`` of several scenarios alike.  Nothing here compiles a kernel: the CLI test
replaces the runs by numpy runs of 5 steps and records the engine each was asked for.
"""

from __future__ import annotations

import json

from click.testing import CliRunner

from conftest import CASES, analysis, loaded


def _testbed_plan(**options):
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.backend import plan_engines

    case, result = loaded("flexlink-testbed"), analysis("flexlink-testbed")
    names = list(case.spec.scenarios)
    return case, names, plan_engines(case, result, compile_model(result), names, **options)


def test_the_test_bed_runs_go_to_their_loop_together_and_observers_keep_auto():
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.backend import AUTO_SECONDS, GROUP_SECONDS, choose_engine, estimated_numpy_seconds, loop_key
    from dtctl.sim.scenario import build_run

    case, names, (engines, loops) = _testbed_plan()
    compiled = compile_model(analysis("flexlink-testbed"))
    planned = []
    for name in names:
        spec = build_run(case, analysis("flexlink-testbed"), compiled, name, record=False)
        if spec.observer is not None:
            assert engines[name] == "auto" and loops[name] is None, name
        elif spec.plant == "testbed":
            # alone, below auto's bound: auto would take numpy for it ...
            assert estimated_numpy_seconds(spec) < AUTO_SECONDS and choose_engine(spec, compiled, "auto") == "numpy", name
            # ... together with the board's other runs it goes to the board's loop
            assert engines[name] == "numba" and loops[name] == loop_key(spec), name
            planned.append(estimated_numpy_seconds(spec))
    assert len(planned) >= 2 and sum(planned) > GROUP_SECONDS


def test_a_short_horizon_keeps_auto():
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
