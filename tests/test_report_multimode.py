"""The multi-mode cases in `cases/` (issue 13 item 5): their reports are made, and say what an independent computation says.

The full reports of every shipped case are made by ``.ci/run`` (``dtctl report cases/*.yaml``,
which fails when a published check expected to hold does not); this test makes the two
analysis-only reports (flexlink-m2, -m3: no scenarios) and flexlink-m1's with one short
``plant_case`` run, and checks the zero-dynamics radius the reports print against the
invariant zeros of the Euler model's linearization (the Rosenbrock pencil), a route that does
not go through the normal form.  About 15-25 s of CPU (three analyses, one 500-sample ZOH run).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
import sympy
from click.testing import CliRunner
from conftest import CASES

from dtctl.case.loader import load_case
from dtctl.cli.main import cli

MULTIMODE = ("flexlink-m1", "flexlink-m2", "flexlink-m3")


def invariant_zero_radius(name: str) -> float:
    """max |z| over the finite invariant zeros of the case's linearized discrete map at its equilibrium.

    A, B and C by central differences (step 1e-6) of the lambdified map and output; the zeros are
    the finite generalized eigenvalues of ([[A, B], [C, 0]], [[I, 0], [0, 0]]).  For a SISO system
    with relative degree g these are the n - g eigenvalues of the linearized zero dynamics.
    """
    model = load_case(CASES / f"{name}.yaml").model
    symbols = list(model.values)
    values = [float(model.values[s]) for s in symbols]
    step = sympy.lambdify([list(model.states), model.input, symbols], list(model.f), "numpy")
    output = sympy.lambdify([list(model.states), symbols], model.h, "numpy")
    x0 = np.array([float(v) for v in model.equilibrium])
    u0 = float(model.equilibrium_input or 0.0)
    n, eps = len(x0), 1e-6

    def f(x, u):
        return np.asarray(step(list(x), u, values), dtype=float).ravel()

    def h(x):
        return float(output(list(x), values))

    A = np.column_stack([(f(x0 + eps * e, u0) - f(x0 - eps * e, u0)) / (2 * eps) for e in np.eye(n)])
    B = ((f(x0, u0 + eps) - f(x0, u0 - eps)) / (2 * eps)).reshape(n, 1)
    C = np.array([[(h(x0 + eps * e) - h(x0 - eps * e)) / (2 * eps) for e in np.eye(n)]])
    pencil = np.block([[A, B], [C, np.zeros((1, 1))]])
    mass = np.block([[np.eye(n), np.zeros((n, 1))], [np.zeros((1, n + 1))]])
    zeros = scipy.linalg.eigvals(pencil, mass)
    return float(np.max(np.abs(zeros[np.isfinite(zeros)])))


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    out = tmp_path_factory.mktemp("multimode-reports")
    runner = CliRunner()
    analysis_only = runner.invoke(cli, ["report", str(CASES / "flexlink-m2.yaml"), str(CASES / "flexlink-m3.yaml"), "--out", str(out)])
    assert analysis_only.exit_code == 0, analysis_only.output
    one_run = runner.invoke(cli, ["report", str(CASES / "flexlink-m1.yaml"), "--scenario", "m2-T0.02", "--no-attraction", "--jobs", "1",
                                  "--out", str(out)])
    assert one_run.exit_code == 0, one_run.output
    return out


def test_the_multimode_cases_are_shipped_cases():
    shipped = {path.stem for path in CASES.glob("*.yaml")}
    assert set(MULTIMODE) <= shipped  # so .ci/run's `dtctl report cases/*.yaml` makes their reports
    assert not (CASES / "multimode").exists()
    # flexlink-m1's plant_case files are found next to it
    for scenario in load_case(CASES / "flexlink-m1.yaml").spec.scenarios.values():
        assert scenario.plant_case is None or (CASES / scenario.plant_case).is_file()


def test_reports_index_and_files(reports):
    index = (reports / "index.html").read_text()
    for name in MULTIMODE:
        assert (reports / f"{name}.html").stat().st_size > 0
        assert f'href="{name}.html"' in index
    assert "relative degree 2; NOT minimum phase" in index  # m2 and m3 at T = 0.01, beta1 = 1
    assert "relative degree 2; minimum phase; 1/1 runs stable" in index  # m1's design model at T = 0.005


@pytest.mark.parametrize("name", MULTIMODE)
def test_zero_dynamics_radius_is_the_largest_invariant_zero(reports, name):
    document = json.loads((reports / f"{name}.results.json").read_text())
    zero = document["analysis"]["zero_dynamics"]
    # central differences of step 1e-6 on smooth maps: Jacobian entries to ~1e-10, the simple zeros
    # of these pencils move by about as much; 1e-7 leaves a margin of 1000
    assert zero["spectral_radius"] == pytest.approx(invariant_zero_radius(name), rel=1e-7)
    assert zero["minimum_phase"] is (zero["spectral_radius"] < 1)
    assert len(zero["eigenvalues"]) == {"flexlink-m1": 2, "flexlink-m2": 4, "flexlink-m3": 6}[name]  # n - g


def test_large_zero_dynamics_take_the_eigenvalue_path_and_the_attraction_refusal_is_shown(reports):
    for name in ("flexlink-m2", "flexlink-m3"):
        analysis = json.loads((reports / f"{name}.results.json").read_text())["analysis"]
        assert analysis["jury"]["method"] == "eigenvalues"  # order 4 and 6 > SYMBOLIC_MAX_ORDER = 3
        region = analysis["stability_region"]
        assert set(region) == {"T", "beta1"} and not region["T"]["contains_default"]  # radius > 1 at the default
        attraction = analysis["attraction"]
        assert attraction is not None and not attraction["certified"]


def test_m1_report_has_the_table_4_1_checks_and_its_plant_case_run(reports):
    document = json.loads((reports / "flexlink-m1.results.json").read_text())
    run = document["runs"]["m2-T0.02"]
    assert run["stable"] is True  # "a bounded oscillation from T = 0.006" (the case's note): not diverged in 500 samples
    checks = {c["check"]: c for c in document["checks"]}
    assert len(checks) == 19  # every published check of the case is listed, run or not
    assert checks["minimum_phase"]["holds"] is True and checks["minimum_phase"]["value"] is True
    stable_m2 = checks["m2-T0.02: stable"]
    assert stable_m2["expect"] == "differ" and stable_m2["holds"] is False  # the thesis: unstable; here bounded
    assert checks["table4.1-m2: stable"]["holds"] is None  # not run in this report
    html = (reports / "flexlink-m1.html").read_text()
    assert "m2-T0.02: stable" in html and "a bounded oscillation from T = 0.006" in html


def test_each_plant_case_plant_is_run_by_one_task():
    """flexlink-m1 on 2 workers: the runs of each plant (own model, m = 2, m = 3) stay in one task."""
    from dtctl.report.collect import GROUPED_IMBALANCE, _cost, _tasks

    case = load_case(CASES / "flexlink-m1.yaml")
    tasks = _tasks([case], None, 2)
    assert len(tasks) == 2
    plants = [{case.spec.scenarios[name].plant_case for name in names} for _, _, names in tasks]
    assert sum(len(p) for p in plants) == 3 and set().union(*plants) == {None, "flexlink-m2.yaml", "flexlink-m3.yaml"}
    assert sorted(n for _, _, names in tasks for n in names) == sorted(case.spec.scenarios)  # each run once
    # the heaviest part: {own, m2}, 2 x (2000 + 2000 + 500 + 6000) steps x 8 (ZOH); run by run it would be
    # at least half of the total 256,000, so the grouping stays within GROUPED_IMBALANCE of it
    assert max(cost for cost, _, _ in tasks) == 168000.0
    total = sum(_cost(case, n) for n in case.spec.scenarios)
    assert total == 256000.0 and 168000.0 <= GROUPED_IMBALANCE * total / 2


def test_the_test_bed_observer_runs_are_run_by_one_task():
    """flexlink-testbed on 2 workers: the six runs of its observers' one prediction model (their own loop, about
    20 CPU s of JIT) stay in one task, so that one worker compiles that loop; the other task has every other run."""
    from dtctl.report.collect import GROUPED_IMBALANCE, _cost, _loop_group, _tasks
    from dtctl.sim.backend import OBSERVER_COST

    case = load_case(CASES / "flexlink-testbed.yaml")
    predicting = {n for n, s in case.spec.scenarios.items() if s.observer is not None and s.observer.type in OBSERVER_COST}
    assert len(predicting) == 6 and all(_loop_group(case, n) == (None, True) for n in predicting)
    tasks = _tasks([case], None, 2)
    assert len(tasks) == 2 and {frozenset(names) for _, _, names in tasks} == {frozenset(predicting),
                                                                               frozenset(case.spec.scenarios) - predicting}
    # the observer part (samples x ZOH_COST x OBSERVER_COST): within GROUPED_IMBALANCE of half the total
    heaviest = max(cost for cost, _, _ in tasks)
    assert heaviest == sum(_cost(case, n) for n in predicting)
    assert heaviest <= GROUPED_IMBALANCE * sum(_cost(case, n) for n in case.spec.scenarios) / 2


def test_test_bed_runs_share_the_kernel_and_observers_share_theirs(monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    from dtctl.report.collect import _engines
    from dtctl.sim.backend import AUTO_SECONDS, GROUP_SECONDS, OBSERVER_AUTO_SECONDS, _observer_model, estimated_numpy_seconds
    from dtctl.sim.prepared import PreparedCase
    from dtctl.sim.scenario import build_run

    prepared = PreparedCase.from_case(load_case(CASES / "flexlink-testbed.yaml"))
    names = list(prepared.case.spec.scenarios)
    engines = _engines(prepared, names)
    for name in names:
        spec = build_run(prepared.case, prepared.analysis, prepared.compiled, name, record=False)
        if _observer_model(spec) is not None:
            # an observer's model has a loop of its own: alone each run is below its JIT, the six together above
            assert estimated_numpy_seconds(spec) < OBSERVER_AUTO_SECONDS and engines[name] == "numba", name
        elif spec.plant == "testbed":
            # alone, each test-bed run is below auto's bound (numpy); together they are above the task's
            assert estimated_numpy_seconds(spec) < min(AUTO_SECONDS, GROUP_SECONDS) and engines[name] == "numba", name
    # a task with a single short test-bed run keeps auto's choice (compiling would cost more than it saves)
    short = next(n for n in names if engines[n] == "numba")
    assert _engines(prepared, [short]) == {short: "auto"}
