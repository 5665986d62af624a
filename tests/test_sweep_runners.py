"""dtctl sweep: the same table whichever way it ran (this process, 2 processes, a 2-worker dask
LocalCluster), and an interrupted sweep resumed to the table of an uninterrupted one (issue 7).

The grid crosses the analytic frontier T = D2/k2 and the simulated one in beta1 (diverging
cells, NaN metrics), and is cut into several batches, so that ordering, merging and the
NaN handling are all exercised.  "Identical" is bitwise, NaN included.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CASES

from dtctl.sweep.api import run_definition
from dtctl.sweep.execute import SweepInterrupted, run_sweep
from dtctl.sweep.grid import parse_grid
from dtctl.sweep.plan import SweepDefinition, make_plan
from dtctl.sweep.runners import DaskRunner, ProcessRunner, SerialRunner
from dtctl.sweep.store import SweepStore, read_table

GRID = ("T=0.016:0.028:4", "beta1=1.0,1.6,1.85")
DEFINITION = SweepDefinition(
    case=str(CASES / "flexlink.yaml"), scenario="fig4.4", axes=tuple(parse_grid(g) for g in GRID), steps=100, batch=3,
    refine=(("beta1", 0.1), ("T", 0.002)),  # coarse: a few bisection steps, each through the runner
)


def assert_tables_identical(left: dict, right: dict):
    """Same columns, dtypes and values, bit for bit (NaN where NaN)."""
    assert list(left) == list(right)
    for name in left:
        a, b = np.asarray(left[name]), np.asarray(right[name])
        assert a.dtype == b.dtype, name
        if a.dtype.kind == "f":
            assert np.array_equal(a.view(np.int64), b.view(np.int64)), name  # bitwise, NaN payloads too
        else:
            assert np.array_equal(a, b), name


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The reference run, in this process."""
    out = tmp_path_factory.mktemp("serial")
    report = run_definition(DEFINITION, out)
    return report, out


@pytest.fixture(scope="module")
def cluster():
    """A 2-worker dask LocalCluster (worker processes), shared by the dask tests."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as local:  # ":0": a free port (None still takes 8787: dask/distributed#8136)
        yield local


def test_the_reference_grid_exercises_frontiers_and_batches(serial):
    report, out = serial
    table = report.outcome.table
    assert report.outcome.plan.chunks == 4 and report.outcome.complete
    assert table["zero_dynamics_stable"].any() and not table["zero_dynamics_stable"].all()
    assert not table["stable"].all() and np.isnan(table["max_error"][~table["stable"]]).all()
    frontiers = report.boundary["axes"]  # so that comparing boundary.json files compares something
    assert frontiers["beta1"]["simulated"]["points"] and frontiers["T"]["analytic"]["points"]
    assert frontiers["beta1"]["simulated"]["bisection_steps"] >= 2 and frontiers["T"]["analytic"]["bisection_steps"] >= 1
    assert_tables_identical(read_table(out / "sweep.parquet"), table)


def test_two_processes_give_the_same_table_and_boundary(serial, tmp_path):
    reference, out = serial
    report = run_definition(DEFINITION, tmp_path, workers=2)
    assert report.outcome.runner == "2 processes"
    assert_tables_identical(report.outcome.table, reference.outcome.table)
    assert json.loads((tmp_path / "boundary.json").read_text()) == json.loads((out / "boundary.json").read_text())


def test_a_dask_local_cluster_gives_the_same_table_and_boundary(serial, cluster, tmp_path):
    reference, out = serial
    report = run_definition(DEFINITION, tmp_path, scheduler=cluster.scheduler_address)
    assert report.outcome.runner.startswith("dask, 2 workers")
    assert_tables_identical(report.outcome.table, reference.outcome.table)
    assert json.loads((tmp_path / "boundary.json").read_text()) == json.loads((out / "boundary.json").read_text())


def _interrupt_after_first_chunk():
    seen = []

    def callback(chunk):
        seen.append(chunk)
        raise KeyboardInterrupt  # what Ctrl-C does between two batches

    return callback, seen


@pytest.mark.parametrize("runner_kind", ["serial", "processes"])
def test_interrupt_then_resume_gives_the_uninterrupted_table(serial, tmp_path, runner_kind):
    reference, _ = serial
    plan = make_plan(DEFINITION)
    callback, seen = _interrupt_after_first_chunk()
    runner = SerialRunner() if runner_kind == "serial" else ProcessRunner(2)
    with pytest.raises(SweepInterrupted) as info, runner:
        run_sweep(plan, tmp_path, runner=runner, on_chunk=callback)
    partial = info.value.outcome
    assert not partial.complete and partial.cells_done == len(plan.chunk_cells(seen[0])) == 3
    store = SweepStore(tmp_path)
    assert store.stored_chunks() == {seen[0]}
    assert store.read_manifest()["complete"] is False
    on_disk = read_table(tmp_path / "sweep.parquet")  # the partial table is a whole file
    assert list(on_disk["cell"]) == list(plan.chunk_cells(seen[0]))
    assert not list(tmp_path.glob(".*.tmp")) and not list((tmp_path / "chunks").glob(".*.tmp"))

    with SerialRunner() as again:
        resumed = run_sweep(plan, tmp_path, runner=again, resume=True)
    assert resumed.complete and resumed.cells_computed == plan.cells - 3
    assert store.read_manifest()["complete"] is True
    assert_tables_identical(resumed.table, reference.outcome.table)
    assert_tables_identical(read_table(tmp_path / "sweep.parquet"), reference.outcome.table)


def test_resume_of_a_complete_sweep_runs_nothing(serial, tmp_path):
    reference, _ = serial
    plan = make_plan(DEFINITION)
    with SerialRunner() as runner:
        run_sweep(plan, tmp_path, runner=runner)
        again = run_sweep(plan, tmp_path, runner=runner, resume=True)
    assert again.cells_computed == 0 and again.complete
    assert_tables_identical(again.table, reference.outcome.table)


def test_interrupted_dask_runner_cancels_and_resumes(serial, cluster, tmp_path):
    reference, _ = serial
    plan = make_plan(DEFINITION)
    callback, seen = _interrupt_after_first_chunk()
    runner = DaskRunner(cluster.scheduler_address)
    with pytest.raises(SweepInterrupted), runner:
        run_sweep(plan, tmp_path, runner=runner, on_chunk=callback)
    assert SweepStore(tmp_path).stored_chunks() == set(seen)
    with DaskRunner(cluster.scheduler_address) as again:
        resumed = run_sweep(plan, tmp_path, runner=again, resume=True)
    assert_tables_identical(resumed.table, reference.outcome.table)
