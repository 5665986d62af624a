"""dtctl sweep of cases with several inputs (issue 17; dtctl/sweep/mimo.py, docs/sweeps.md).

* The elbow-flexible arm (``cases/mimo/arm2-flexible.yaml``): the sweep's zero-dynamics
  verdicts over (T, beta2, M_L) against the closed-form frontier T* = Dm / K2_1 of docs/mimo.md
  (the held outputs leave the elbow mode M_r e'' + Dm e' + K e = 0 discretized by forward Euler,
  stable exactly for T < Dm/K whatever beta2 and M_L) and against ``euler_frontier`` (a second
  construction: the continuous zero dynamics' eigenvalues), and the bisected frontier along T.
* The rigid arm (``cases/arm2-rigid.yaml``, 1.5 s to prepare): a cell equals the scenario run by
  ``dtctl simulate`` bit for bit; the tables (with diverging cells, NaN metrics, several
  batches, a bisected frontier) are identical bit for bit in this process, on 2 processes, on a
  2-worker dask LocalCluster and after an interrupt and ``--resume``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES
from test_sweep_runners import assert_tables_identical

from dtctl.errors import CaseError
from dtctl.sweep.api import run_definition
from dtctl.sweep.execute import SweepInterrupted
from dtctl.sweep.grid import parse_grid
from dtctl.sweep.plan import SweepDefinition, make_plan

ELBOW = CASES / "mimo" / "arm2-flexible.yaml"
RIGID = CASES / "arm2-rigid.yaml"
DM, K2 = 0.4, 593.393442  # modal damping and stiffness of the elbow link in the case file (Dm, K2_1)

# kd crosses the PD loop's divergence within 120 samples (kd = 1 stable, 30 and 100 diverge),
# over two payloads and two periods; batch 3 cuts the 12 cells into 4 batches
RIGID_PD = SweepDefinition(
    case=str(RIGID), scenario="pd", axes=(parse_grid("kd=1,30,100"), parse_grid("truth.ML=0.3,1.0"), parse_grid("T=0.005,0.01")),
    steps=120, batch=3, refine=(("kd", 8.0),),
)


@pytest.fixture(scope="module")
def elbow_sweep(tmp_path_factory):
    # T* = 0.67408 ms: the T grid stays >= 2 % away from it, so "at the grid resolution" is every cell
    definition = SweepDefinition(
        case=str(ELBOW), scenario="adaptive-inside",
        axes=(parse_grid("T=0.0002,0.0005,0.00066,0.00069,0.0008,0.002"), parse_grid("beta2=-2,-0.5,1.5"), parse_grid("truth.ML=0,2")),
        steps=10, refine=(("T", 1e-7),),
    )
    return run_definition(definition, tmp_path_factory.mktemp("elbow"))


def test_elbow_verdicts_agree_with_the_closed_form_frontier(elbow_sweep):
    table = elbow_sweep.outcome.table
    frontier = DM / K2
    assert np.array_equal(table["zero_dynamics_stable"], table["T"] < frontier)
    assert table["zero_dynamics_stable"].any() and not table["zero_dynamics_stable"].all()
    # the radius is |1 + T lambda| of the continuous zero dynamics: within 1e-6 of 1 near T*, so the
    # verdict is not decided by a margin the numerics could blur (the smallest |radius - 1| is 3e-8
    # at T = 0.66 ms, 2 % below T*, against rounding of 1e-15 in J = I + N'(...))
    assert np.all(np.abs(table["zero_dynamics_radius"] - 1) > 1e-9)
    # the loop with the law at the true values has the tracking poles (0.8) and the zero dynamics' eigenvalues
    # (tests below), so its radius is the zero dynamics' (all near 1 here) to rounding
    np.testing.assert_allclose(table["loop_radius_true"], table["zero_dynamics_radius"], rtol=1e-12)


def test_elbow_verdicts_agree_with_euler_frontier_per_cell(elbow_sweep):
    from dtctl.numeric.mimo_region import euler_frontier
    from dtctl.sweep.mimo import prepared_mimo

    plan = elbow_sweep.outcome.plan
    lin = prepared_mimo(plan.case_text, plan.case_file).linearization
    table = elbow_sweep.outcome.table
    for T, beta2, ML, stable in zip(table["T"], table["beta2"], table["truth.ML"], table["zero_dynamics_stable"]):
        T_star = euler_frontier(lin, lin.values_with(beta2=beta2, ML=ML))
        assert T_star == pytest.approx(DM / K2, rel=1e-9)  # the closed form, whatever beta2 and M_L
        assert stable == (T < T_star)


def test_elbow_frontier_bisected_along_T_is_dm_over_k(elbow_sweep):
    points = elbow_sweep.boundary["axes"]["T"]["zero-dynamics"]["points"]
    assert len(points) == 3 * 2  # one frontier per (beta2, M_L)
    for point in points:
        assert point["stable_below"] and point["lower"] < DM / K2 <= point["upper"]
        assert point["upper"] - point["lower"] <= 1e-7


def test_elbow_runs_have_metrics_per_output(elbow_sweep):
    table = elbow_sweep.outcome.table
    assert table["stable"].all()  # 10 samples: no cell diverges, inside or outside
    for name in ("y1", "y2"):
        assert np.all(table[f"output.{name}.max_error"] <= table["max_error"])
    assert np.array_equal(np.maximum(table["output.y1.max_error"], table["output.y2.max_error"]), table["max_error"])


def test_a_cell_is_the_scenario_run_by_simulate(tmp_path):
    from dtctl.case.loader import load_case
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_scenario import simulate_mimo_scenario

    # the scenario's own truth (M_L = 1.0) is one cell; the other cell rides in the same engine call
    definition = SweepDefinition(case=str(RIGID), scenario="adaptive", axes=(parse_grid("truth.ML=0.5,1.0"),), steps=None)
    table = run_definition(definition, tmp_path).outcome.table
    case = load_case(RIGID)
    direct = simulate_mimo_scenario(case, analyze_mimo(case, zero_dynamics=False), "adaptive").run_dict()
    assert table["stable"][1] and direct["stable"]
    assert table["max_error"][1] == direct["max_error"] and table["steady_state_error"][1] == direct["steady_state_error"]
    assert table["max_input"][1] == direct["max_input"] and table["estimation_error"][1] == direct["estimation_error"]
    for name in ("y1", "y2"):
        assert table[f"output.{name}.max_error"][1] == direct["outputs"][name]["max_error"]
    assert table["max_error"][0] != table["max_error"][1]  # the axis did reach the plant


@pytest.fixture(scope="module")
def rigid_serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("rigid")
    return run_definition(RIGID_PD, out), out


def test_the_rigid_grid_exercises_divergence_batches_and_a_frontier(rigid_serial):
    report, _ = rigid_serial
    table = report.outcome.table
    assert report.outcome.plan.chunks == 4
    assert table["stable"][table["kd"] == 1].all() and not table["stable"][table["kd"] > 1].any()
    diverged = ~table["stable"]
    assert np.isnan(table["max_error"][diverged]).all() and np.isfinite(table["max_error_before_divergence"][diverged]).all()
    assert (table["unstable_at"][diverged] >= 0).all() and (table["unstable_at"][~diverged] == -1).all()
    assert (table["zero_dynamics_radius"] == 0).all()  # rigid joints, joint-angle outputs: no internal dynamics
    points = report.boundary["axes"]["kd"]["simulated"]["points"]
    assert len(points) == 4 and all(1 < p["estimate"] < 30 and p["stable_below"] for p in points)
    # the PD loop linearized at rest is unstable wherever a run diverged, and its frontier lies at or below the
    # simulated one (an unstable loop need not reach the 1e6 bound within 120 samples)
    assert not table["loop_stable"][diverged].any() and table["loop_stable"][table["kd"] == 1].all()
    analytic = {tuple(p["at"].values()): p for p in report.boundary["axes"]["kd"]["analytic"]["points"]}
    for p in points:
        assert analytic[tuple(p["at"].values())]["lower"] <= p["upper"]


def test_two_processes_give_the_same_mimo_table(rigid_serial, tmp_path):
    reference, out = rigid_serial
    report = run_definition(RIGID_PD, tmp_path, workers=2)
    assert report.outcome.runner == "2 processes"
    assert_tables_identical(report.outcome.table, reference.outcome.table)
    assert json.loads((tmp_path / "boundary.json").read_text()) == json.loads((out / "boundary.json").read_text())


def test_a_dask_cluster_gives_the_same_mimo_table(rigid_serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    reference, _ = rigid_serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        with distributed.Client(cluster) as client:
            report = run_definition(RIGID_PD, tmp_path, scheduler=client)
    assert_tables_identical(report.outcome.table, reference.outcome.table)


def test_an_interrupted_mimo_sweep_resumes_to_the_same_table(rigid_serial, tmp_path):
    reference, _ = rigid_serial

    def stop(chunk):
        raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted):
        run_definition(RIGID_PD, tmp_path, on_chunk=stop)
    report = run_definition(RIGID_PD, tmp_path, resume=True)
    assert report.outcome.cells_computed < report.outcome.cells_total
    assert_tables_identical(report.outcome.table, reference.outcome.table)


def test_cli_sweeps_a_mimo_case_and_refuses_what_it_cannot_run(tmp_path):
    from dtctl.cli.main import cli

    result = CliRunner().invoke(cli, ["sweep", str(RIGID), "--scenario", "nominal", "--grid", "ML=0.1:1:3", "--steps", "20", "--out", str(tmp_path / "a"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["cells"] == 3 and summary["stable"] == 3 and summary["engine"] == "numpy"
    with pytest.raises(CaseError, match="several inputs runs on numpy or numba"):  # the library's SweepDefinition takes any name
        make_plan(SweepDefinition(str(RIGID), "nominal", (parse_grid("ML=0.1:1:3"),), steps=20, engine="c"))
    axis = CliRunner().invoke(cli, ["sweep", str(RIGID), "--scenario", "nominal", "--grid", "beta7=0:1:2", "--out", str(tmp_path / "c")])
    assert axis.exit_code == 2 and "cannot sweep 'beta7'" in axis.output and "internal error" not in axis.output


MAP_CASE = """\
name: zd-map
kind: discrete
states: [x1, x2, x3]
inputs: [u1, u2]
parameters:
  a: {value: 4.0}
design:
  T: 0.1
dynamics:
  x1: u1 + 0.3*x3
  x2: u2 + x3
  x3: x3 + T*(x1 - a*x3)
output: [x1, x2]
tracking:
  poles: [[0.5], [0.5]]
reference:
- {type: sines, terms: [{amplitude: 0.1, period: 50}]}
- {type: sines, terms: [{amplitude: 0.1, period: 70}]}
scenarios:
  run: {controller: nominal, steps: 30}
"""


def test_a_map_case_sweeps_on_its_own_jacobians(tmp_path):
    # no mechanics: the zero dynamics come from the map's Jacobians (MapLinearization); on y = 0 they are
    # eta(k+1) = (1 - a T) eta with a the plant's value, stable exactly for T < 2/a (0.4, 0.5, 0.667 here)
    path = tmp_path / "zd-map.yaml"
    path.write_text(MAP_CASE)
    definition = SweepDefinition(case=str(path), scenario="run", axes=(parse_grid("T=0.05:0.65:7"), parse_grid("truth.a=3,4,5")))
    table = run_definition(definition, tmp_path / "out").outcome.table
    np.testing.assert_allclose(table["zero_dynamics_radius"], np.abs(1 - table["truth.a"] * table["T"]), rtol=1e-12)
    assert np.array_equal(table["zero_dynamics_stable"], table["T"] < 2 / table["truth.a"])
    with pytest.raises(CaseError, match="plant: zoh needs a continuous case"):
        run_definition(SweepDefinition(case=str(path), scenario="run", axes=(parse_grid("T=0.1"),), plant="zoh"), tmp_path / "zoh")


@pytest.mark.parametrize("T, beta2, ML", [(0.0005, -0.5, 0.3), (0.01, -0.5, 0.3), (0.00069, -2.0, 0.0)])
def test_the_loop_at_the_true_values_has_the_tracking_poles_and_the_zero_dynamics(T, beta2, ML):
    from test_mimo_region import linearization

    from dtctl.numeric.mimo_loop import loop_matrix
    from dtctl.numeric.mimo_region import zero_dynamics_matrix
    from dtctl.testing import assert_same_spectrum

    lin = linearization("arm2-flexible")
    values = lin.values_with(T=T, beta2=beta2, ML=ML)
    alpha = [[-1.6, 0.64], [-1.6, 0.64]]  # (z - 0.8)^2 per joint, the case's poles
    eigenvalues = np.linalg.eigvals(loop_matrix(lin, values, values, "nominal", alpha=alpha))
    J, _, _ = zero_dynamics_matrix(*lin.discrete(values), lin.step_matrix(values))
    zero = np.linalg.eigvals(J)
    # a double pole per channel (a Jordan block) moves by ~sqrt(eps ||K||) ~ 1e-7; the simple ones to rounding
    assert_same_spectrum(eigenvalues, [0.8] * 4 + list(zero), atol=1e-6)
    assert np.max(np.abs(eigenvalues)) == pytest.approx(np.max(np.abs(zero)), rel=1e-12)


def test_the_pd_loop_matches_python_control_feedback():
    import control

    from dtctl.case.loader import load_case
    from dtctl.numeric.mimo_loop import loop_matrix
    from dtctl.numeric.mimo_region import linearize_model
    from dtctl.testing import assert_same_spectrum

    case = load_case(RIGID)
    lin = linearize_model(case.model)
    T, kp, kd = 0.01, np.array([20.0, 10.0]), np.array([2.0, 1.0])
    plant_values, law_values = lin.values_with(ML=1.0), lin.values_with(ML=0.3)
    Phi, Gamma, C = lin.discrete(plant_values)
    _, _, C_law = lin.discrete(law_values)
    plant = control.ss(Phi, Gamma, C_law, 0, dt=T)
    # u = -Kp y - Kd (y - y_prev)/T with the previous output as the controller's state
    pd = control.ss(np.zeros((2, 2)), np.eye(2), np.diag(kd / T), -np.diag(kp + kd / T), dt=T)
    closed = control.feedback(plant, pd, sign=1)
    ours = np.linalg.eigvals(loop_matrix(lin, plant_values, law_values, "pd", kp=kp, kd=kd, period=T))
    assert_same_spectrum(ours, control.poles(closed), atol=1e-10)


def test_a_mimo_sweep_on_the_kernel_makes_the_numpy_table(tmp_path):
    """``engine: numba``: the MIMO kernel (dtctl.sim.mimo_kernel) runs every cell; the plan and summary say so.

    The kernel performs the numpy loop's IEEE operations in the same order (the rigid arm's model
    calls sin/cos only, the C library's in both engines here), so the tables agree to 1e-11 of
    each column's size: the tolerance of tests/test_mimo_kernel.py, measured bit for bit on this
    machine.
    """
    tables = {}
    for engine in ("numpy", "numba"):
        definition = SweepDefinition(str(RIGID), "adaptive", (parse_grid("ML=0.2:1.4:4"),), steps=200, engine=engine)
        report = run_definition(definition, tmp_path / engine)
        assert report.to_dict()["engine"] == engine
        tables[engine] = report.outcome.table
    numpy_table, numba_table = tables["numpy"], tables["numba"]
    assert list(numpy_table) == list(numba_table)
    assert np.all(numpy_table["stable"]) and np.array_equal(numba_table["stable"], numpy_table["stable"])
    for name in numpy_table:
        a, b = np.asarray(numpy_table[name]), np.asarray(numba_table[name])
        if a.dtype.kind == "f":
            scale = max(1.0, float(np.nanmax(np.abs(a)))) if np.isfinite(a).any() else 1.0
            assert np.allclose(a, b, rtol=0.0, atol=1e-11 * scale, equal_nan=True), name
        else:
            assert np.array_equal(a, b), name


def grouped_and_per_cell(definition, monkeypatch):
    """The sweep's columns of every cell run in one call (run_mimo_points on all cells) and one cell per call, and the calls made."""
    import dtctl.sweep.mimo as sweep_mimo

    made = sweep_mimo.engine_function
    calls = []

    def counting(name, found=None):
        engine = made(name, found)

        def run(*arguments, **options):
            calls.append(np.shape(options["truth"])[-1])  # the runs of this call
            return engine(*arguments, **options)

        return run

    monkeypatch.setattr(sweep_mimo, "engine_function", counting)
    plan = make_plan(definition)
    values = np.vstack([plan.chunk_values(c) for c in range(plan.chunks)])
    grouped = sweep_mimo.run_mimo_points(plan, values)
    grouped_calls = list(calls)
    rows = [sweep_mimo.run_mimo_points(plan, values[i : i + 1]) for i in range(len(values))]
    return grouped, {name: np.concatenate([r[name] for r in rows]) for name in rows[0]}, grouped_calls


def assert_bitwise_equal(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for name in a:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert np.array_equal(x.view(np.int64), y.view(np.int64)) if x.dtype.kind == "f" else np.array_equal(x, y), name


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_gains_and_truths_of_a_batch_run_in_one_call_bit_for_bit(engine, monkeypatch):
    # kd x kp x M_L: PD gains per run (issue 17: before, one engine call per gain pair), with diverging cells;
    # the numba kernel is the rigid arm's of test_a_mimo_sweep_on_the_kernel_makes_the_numpy_table (disk cache)
    definition = SweepDefinition(str(RIGID), "pd", (parse_grid("kd=1,30,100"), parse_grid("kp=5,20"), parse_grid("truth.ML=0.3,1.0")),
                                 steps=120, engine=engine)
    grouped, per_cell, calls = grouped_and_per_cell(definition, monkeypatch)
    assert calls == [12]  # one call for the 12 cells
    assert grouped["stable"].any() and not grouped["stable"].all()
    assert_bitwise_equal(grouped, per_cell)


def test_design_symbols_other_than_the_period_run_in_one_call_bit_for_bit(monkeypatch):
    # beta2 x M_L on the elbow arm (adaptive, RLS): beta2 is a design symbol (the law's values and the plant's
    # output y2 = q2 + beta2 e2_1) - one call of the 6 cells; T in the grid would split them by period
    definition = SweepDefinition(str(ELBOW), "adaptive-inside", (parse_grid("beta2=-2,-0.5,1.5"), parse_grid("truth.ML=0,2")), steps=10)
    grouped, per_cell, calls = grouped_and_per_cell(definition, monkeypatch)
    assert calls == [6]
    assert len(set(grouped["max_error"])) == 6  # every cell its own run
    assert_bitwise_equal(grouped, per_cell)
    with_period = SweepDefinition(str(ELBOW), "adaptive-inside", (parse_grid("T=0.0002,0.0005"), parse_grid("beta2=-2,1.5")), steps=10)
    _, _, calls = grouped_and_per_cell(with_period, monkeypatch)
    assert calls == [2, 2]  # one call per period
