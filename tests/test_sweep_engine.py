"""Sweeps on the compiled kernel (issue 13 items 4 and 8).

* The table of a kernel sweep is the same, bit for bit, in this process (serial loop, threaded
  loop on 1 and 2 numba threads), on a dask worker (another process), and cut into batches
  of another size: each run's arithmetic depends on nothing but its own values.
* Near a stability frontier the two engines may disagree, and the test says by how much: the
  numpy engine and the kernel round ``tanh`` differently (numpy's SIMD routine against the C
  library's, about 1 ulp), so a disagreement is allowed only in a cell whose own numpy result
  changes when an axis value moves by a few ulps.  Such a cell's verdict is decided by the last
  bit, not by the engine; every other cell must agree.
* The engine is chosen once per sweep and recorded in the manifest; the batch size comes from a
  measured pilot (the rule is tested on a fake clock).

Cost: the flexible link's kernel is compiled in this process (serial and threaded loops) and in
one dask worker: 74 s at load 6 (86 s with a ProcessRunner test as well, dropped for that),
nearly all of it numba's JIT (there is no disk cache of the kernel yet).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import CASES

from dtctl.errors import CaseError
from dtctl.sweep import cost
from dtctl.sweep.execute import run_sweep
from dtctl.sweep.grid import cell_values, parse_grid
from dtctl.sweep.plan import SweepDefinition, make_plan
from dtctl.sweep.runners import DaskRunner
from dtctl.sweep.worker import prepared_case, run_points

numba = pytest.importorskip("numba")

# fig4.8 (adaptive law, RLS, the continuous plant behind a ZOH) across the simulated frontier in
# beta1 (about 1.75 at these T); 1.9743589743589745 and 0.006666666666666666 are cells of the
# issue's 40 x 25 grid (numpy.linspace) where the engines disagreed: one verdict flip there.
GRID = ("beta1=1.7,1.85,1.95,1.9743589743589745,2.0", "T=0.004,0.006666666666666666,0.01")
DEFINITION = SweepDefinition(case=str(CASES / "flexlink.yaml"), scenario="fig4.8", axes=tuple(parse_grid(g) for g in GRID), steps=400, batch=4, engine="numba")

ULPS = 8
"""A cell is decided by the last bit when its numpy result changes with beta1 moved by up to this many ulps."""

METRIC_RTOL = 1e-6
"""Metrics of cells both engines keep stable: 1-ulp tanh differences, amplified by the loop over 400 steps, stay
far below this (measured: 3e-9 on the 40 x 25 grid) except in cells decided by the last bit."""


def assert_tables_identical(left: dict, right: dict):
    """Same columns, dtypes and values, bit for bit (NaN where NaN)."""
    assert list(left) == list(right)
    for name in left:
        a, b = np.asarray(left[name]), np.asarray(right[name])
        assert a.dtype == b.dtype, name
        if a.dtype.kind == "f":
            assert np.array_equal(a.view(np.int64), b.view(np.int64)), name
        else:
            assert np.array_equal(a, b), name


@pytest.fixture(scope="module")
def plan():
    """The kernel plan (the kernel is compiled here, once for the module)."""
    made = make_plan(DEFINITION)
    assert made.engine == "numba" and made.batch == 4 and made.chunks == 4
    return made


@pytest.fixture(scope="module")
def serial(plan, tmp_path_factory):
    """The reference table: this process, the serial loop."""
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(plan, out), out


def test_the_manifest_records_the_engine_and_a_resume_on_another_engine_is_refused(plan, serial, tmp_path):
    outcome, out = serial
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["definition"]["engine"] == "numba" and outcome.complete
    with pytest.raises(CaseError, match="differs in: engine"):
        run_sweep(replace(plan, engine="numpy"), out, resume=True)


def test_threads_give_the_table_of_the_serial_loop_bit_for_bit(plan, serial, tmp_path):
    threads = numba.get_num_threads()
    try:
        for count in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(count)
            table = run_sweep(replace(plan, parallel=True), tmp_path / f"threads-{count}").table
            assert_tables_identical(table, serial[0].table)
    finally:
        numba.set_num_threads(threads)


def test_batches_of_another_size_give_the_same_table(plan, serial, tmp_path):
    other = replace(plan, batch=7)  # cuts every batch differently (4 -> 7 cells, a ragged last one)
    assert other.chunks != plan.chunks
    table = run_sweep(other, tmp_path).table
    assert_tables_identical(table, serial[0].table)


def test_a_dask_worker_gives_the_same_table(plan, serial, tmp_path):
    # a worker process with its own analysis and JIT (about 20 s at load 6); ProcessRunner runs the same
    # worker function (tests/test_sweep_runners.py on the numpy engine; benchmarks/bench_sweep.py compares
    # 2 processes and 2 dask workers with this process bit for bit on the kernel)
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:  # ":0": a free port (None still takes 8787: dask/distributed#8136), so parallel test workers never collide
        with distributed.Client(cluster.scheduler_address, set_as_default=False) as client, DaskRunner(client) as runner:
            assert_tables_identical(run_sweep(plan, tmp_path / "dask", runner=runner).table, serial[0].table)


def _nudged(plan, values, ulps):
    """Every row of ``values`` with beta1 (axis 0) moved by -ulps..ulps ulps: (rows x (2 ulps + 1), A)."""
    steps = np.arange(-ulps, ulps + 1)
    rows = np.repeat(values, len(steps), axis=0)
    rows[:, 0] = rows[:, 0] + np.tile(steps, len(values)) * np.spacing(rows[:, 0])
    return rows


def test_engines_near_the_frontier_differ_only_where_the_last_bit_decides(plan, serial):
    kernel_table = serial[0].table
    values = cell_values(plan.axes, kernel_table["cell"])
    numpy_table = run_points(replace(plan, engine="numpy"), values)
    # the grid crosses the frontier: both verdicts occur (in either engine)
    assert 0 < np.sum(kernel_table["stable"]) < len(values) and 0 < np.sum(numpy_table["stable"]) < len(values)

    # the numpy engine against itself, beta1 moved by up to ULPS ulps
    nudged = run_points(replace(plan, engine="numpy"), _nudged(plan, values, ULPS))
    width = 2 * ULPS + 1
    by_cell = lambda name: np.asarray(nudged[name]).reshape(len(values), width)  # noqa: E731
    stable, unstable_at, max_error = by_cell("stable"), by_cell("unstable_at"), by_cell("max_error")
    finite = np.isfinite(max_error)  # NaN in diverged runs
    spread = np.where(finite, max_error, -np.inf).max(axis=1) - np.where(finite, max_error, np.inf).min(axis=1)
    spread = np.where(finite.any(axis=1), spread, 0.0)
    last_bit = (
        np.any(stable != stable[:, :1], axis=1)
        | np.any(unstable_at != unstable_at[:, :1], axis=1)
        | (spread > METRIC_RTOL * np.abs(np.nan_to_num(max_error[:, ULPS])))
    )
    # the detector is not vacuous: diverging cells near beta1 = 2 diverge at steps that move with the last bit
    assert np.any(last_bit)
    assert np.array_equal(by_cell("stable")[:, ULPS], numpy_table["stable"])  # the un-nudged column is the numpy run

    verdict_differs = (kernel_table["stable"] != numpy_table["stable"]) | (kernel_table["unstable_at"] != numpy_table["unstable_at"])
    both = kernel_table["stable"] & numpy_table["stable"]
    rel = np.abs(kernel_table["max_error"] - numpy_table["max_error"]) / np.abs(numpy_table["max_error"])
    metric_differs = both & (rel > METRIC_RTOL)
    differs = verdict_differs | metric_differs
    assert not np.any(differs & ~last_bit), (
        f"engines disagree at cells decided by more than the last bit: {values[differs & ~last_bit]}"
    )
    # away from the last-bit cells the metrics agree closely, and a flip of the verdict needs a neighbour
    # (in beta1, the same T) with the other verdict: it is at the frontier
    assert np.all(rel[both & ~last_bit] <= METRIC_RTOL)
    flips = np.flatnonzero(kernel_table["stable"] != numpy_table["stable"])
    grid = numpy_table["stable"].reshape(len(plan.axes[0]), len(plan.axes[1]))
    for cell in flips:
        i, j = divmod(int(cell), len(plan.axes[1]))
        column = grid[max(i - 1, 0) : i + 2, j]
        assert column.min() != column.max(), f"verdict flip away from the frontier at {values[cell]}"


# ---------------------------------------------------------------------------
# the choices (no JIT)
# ---------------------------------------------------------------------------


def test_the_batch_rule_bounds_the_fixed_share_and_the_number_of_batches():
    # fixed 0.1 s, 1 ms per cell: 5 % needs B >= 1900; 10,000 cells / MIN_BATCHES = 2500 -> 1900
    assert cost.batch_for(0.1, 1e-3, 10_000) == 1900
    # a small grid: 1000 / 4 = 250 cells would leave the fixed cost above 10 % -> B = 900 (exactly 10 %)
    assert cost.batch_for(0.1, 1e-3, 1000) == 900
    # no fixed cost: many batches, never fewer cells than 1 nor more than the grid
    assert cost.batch_for(0.0, 1e-3, 1000) == 1 and cost.batch_for(10.0, 1e-6, 50) == 50
    for fixed, cell, cells in ((0.5, 0.02, 10_000), (0.03, 4e-4, 900), (2.0, 1e-3, 100_000)):
        batch = cost.batch_for(fixed, cell, cells)
        share = fixed / (fixed + batch * cell)
        assert share <= cost.MAX_OVERHEAD_SHARE + 1e-12
        assert share <= cost.OVERHEAD_SHARE + 1e-12 or batch * cost.MIN_BATCHES >= cells - cost.MIN_BATCHES


def test_the_measured_batch_reads_the_fixed_and_per_cell_costs_off_two_pilots(monkeypatch):
    clock = [0.0]
    calls = []

    def fake_run_points(plan, values):  # 0.2 s per batch (at the pilot's 400 steps) and 2 ms per cell
        calls.append((plan.steps, len(values)))
        clock[0] += 0.2 + 2e-3 * len(values)

    monkeypatch.setattr(cost.time, "process_time", lambda: clock[0])
    plan = make_plan(SweepDefinition(case=str(CASES / "ch3-partial.yaml"), scenario="nominal", axes=(parse_grid("truth.scale=1.0:1.2:5"),), steps=4000, batch=5, engine="numpy"))
    plan = replace(plan, axes=(parse_grid("truth.scale=1.0:1.2:5000"),))
    measured = cost.measured_batch(plan, 4000.0, fake_run_points)
    assert calls == [(cost.PILOT_STEPS, 1)] * 3 + [(cost.PILOT_STEPS, cost.PILOT_CELLS)]  # warm-up, 2 x one cell, the batch
    scale = 4000 / cost.PILOT_STEPS  # both parts scale with the horizon (the numpy engine's overhead is per step)
    assert measured.cell_seconds == pytest.approx(2e-3 * scale) and measured.fixed_seconds == pytest.approx(0.2 * scale)
    assert measured.batch == cost.batch_for(0.2 * scale, 2e-3 * scale, 5000) == 1250  # 5000 / MIN_BATCHES


def test_auto_keeps_numpy_for_small_grids_and_numba_cannot_run_the_reference_plant():
    small = make_plan(SweepDefinition(case=str(CASES / "flexlink.yaml"), scenario="fig4.8", axes=(parse_grid("beta1=1.0:1.8:5"),), steps=100))
    assert small.engine == "numpy" and small.batch == 50  # no pilot below PILOT_MIN_CELLS: the grid's own rule
    with pytest.raises(CaseError, match="numba engine cannot run this sweep: the kernel does not run plant 'zoh-reference'"):
        make_plan(SweepDefinition(case=str(CASES / "flexlink.yaml"), scenario="fig4.8", axes=(parse_grid("beta1=1.0:1.8:5"),), steps=10, plant="zoh-reference", engine="numba"))
    # the estimate that decides auto: 10,000 cells x 200 ZOH steps is far above AUTO_SECONDS
    spec = _one_cell_spec(small)
    engine, why = cost.choose_engine("auto", spec, replace(small, axes=(parse_grid("beta1=1.0:1.8:10000"),)), 200.0, kernel_of=lambda: None)
    assert engine == "numba", why
    engine, why = cost.choose_engine("auto", spec, small, 100.0, kernel_of=lambda: None)
    assert engine == "numpy" and "estimate" in why


def _one_cell_spec(plan):
    from dtctl.sim.scenario import build_run

    found = prepared_case(plan.case_text, plan.case_file)
    return build_run(found.case, found.analysis, found.compiled, plan.scenario, batch=1, record=False)


def test_the_cli_refuses_the_kernel_where_it_cannot_run_and_reports_the_engine(tmp_path):
    from click.testing import CliRunner

    from dtctl.cli.main import cli

    runner = CliRunner()
    args = ["sweep", str(CASES / "flexlink.yaml"), "--scenario", "fig4.8", "--grid", "beta1=1.0,1.5", "--steps", "10", "--out", str(tmp_path / "a")]
    refused = runner.invoke(cli, [*args, "--plant", "zoh-reference", "--engine", "numba"])
    assert refused.exit_code == 2 and "--engine" in refused.output and "zoh-reference" in refused.output
    done = runner.invoke(cli, [*args, "--engine", "numpy", "--json"])
    assert done.exit_code == 0, done.output
    summary = json.loads(done.output)
    assert summary["engine"] == "numpy" and summary["batch"] == 50
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["definition"]["engine"] == "numpy"
