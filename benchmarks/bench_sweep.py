"""Sweep benchmark: cells per second of a 10,000-cell flexible-link sweep, four ways, in one run.

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_sweep.py                 # ~3 min on 2 idle cores
    PYTHONPATH=. python benchmarks/bench_sweep.py --side 30 --naive 20   # a quick look

The sweep: ``cases/flexlink.yaml`` scenario ``fig4.8`` (adaptive law, RLS, the continuous
plant behind a ZOH: RK4 with 10 substeps per period), a ``--side`` x ``--side`` grid
(100 x 100 = 10,000 cells) of beta1 in [1.0, 1.8] and T in [0.004, 0.02], a short horizon of
``--steps`` (200) samples per cell (0.8 to 4 s of simulated time), batches of ``--batch`` (1000).

Ways, every ratio against the naive baseline of the same run:

* ``naive``: the loop a user would write without the sweep machinery: one cell at a time,
  ``build_run(batch=1)``, the cell's values put in, ``run_batch``.  Only the first
  ``--naive`` (100) cells are timed and the time is extrapolated linearly to the whole grid
  (every cell costs the same: same horizon, same model);
* ``1 process``: ``run_sweep`` with ``SerialRunner`` (batches of B cells, this process);
* ``2 processes``: ``ProcessRunner(2)``; the time includes starting the processes and their
  analysis and compilation of the case (each about 3 s of CPU);
* ``dask``: a ``distributed.LocalCluster(n_workers=2, threads_per_worker=1)`` started before
  the clock (its start is reported apart); the time includes the workers' analysis.

Checks: the three sweep tables are compared bit for bit (every column), and the naive cells
against the same cells of the tables; a mismatch exits with status 1.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dtctl.sim.engine import run_batch  # noqa: E402
from dtctl.sim.scenario import build_run, reference_function  # noqa: E402
from dtctl.sweep.axes import substitute  # noqa: E402
from dtctl.sweep.execute import run_sweep  # noqa: E402
from dtctl.sweep.grid import cell_values, parse_grid  # noqa: E402
from dtctl.sweep.plan import SweepDefinition, make_plan  # noqa: E402
from dtctl.sweep.runners import DaskRunner, ProcessRunner, SerialRunner  # noqa: E402
from dtctl.sweep.worker import prepared  # noqa: E402

METRICS = ("stable", "unstable_at", "max_error", "steady_state_error", "max_input", "estimation_error", "held_steps")


def naive(plan, cells: int) -> tuple[float, float, dict]:
    """Time the first ``cells`` cells run one at a time (B = 1): wall and CPU seconds, metrics."""
    case, analysis, compiled = prepared(plan.case_text, plan.case_file)
    values = cell_values(plan.axes, np.arange(cells))
    out = {name: [] for name in METRICS}
    start, cpu = time.perf_counter(), time.process_time()
    for row in values:
        spec = replace(build_run(case, analysis, compiled, plan.scenario, batch=1, record=False), steps=plan.steps)
        spec, _ = substitute(spec, compiled, plan.targets, row[None, :], state_names=plan.state_names, period_symbol=plan.period_symbol)
        result = run_batch(spec, compiled, reference_function(case, spec))
        for name in METRICS:
            out[name].append(getattr(result, name)[0])
    return time.perf_counter() - start, time.process_time() - cpu, {name: np.array(v) for name, v in out.items()}


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_sweep(plan, runner, worker_cpu=None) -> tuple[float, float, dict]:
    """Wall and CPU seconds of a whole sweep with ``runner`` (entered here), and its table.

    CPU: this process, plus its finished child processes, plus ``worker_cpu()`` (the dask
    workers' own clocks) when given.
    """
    folder = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        before = (time.process_time(), _children_cpu(), worker_cpu() if worker_cpu else 0.0)
        start = time.perf_counter()
        with runner:
            outcome = run_sweep(plan, folder, runner=runner)
        wall = time.perf_counter() - start
        after = (time.process_time(), _children_cpu(), worker_cpu() if worker_cpu else 0.0)
        return wall, sum(a - b for a, b in zip(after, before)), outcome.table
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def identical(left: dict, right: dict) -> bool:
    """Bitwise equality of every column (NaN where NaN)."""
    if list(left) != list(right):
        return False
    for name in left:
        a, b = np.asarray(left[name]), np.asarray(right[name])
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        if a.dtype.kind == "f":
            if not np.array_equal(a.view(np.int64), b.view(np.int64)):
                return False
        elif not np.array_equal(a, b):
            return False
    return True


def main(argv=None) -> int:
    """Run the benchmark; 0 when every check passes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=100, help="grid side (cells = side^2)")
    parser.add_argument("--steps", type=int, default=200, help="samples per cell")
    parser.add_argument("--batch", type=int, default=1000, help="cells per batch")
    parser.add_argument("--naive", type=int, default=100, help="cells timed one at a time (extrapolated)")
    parser.add_argument("--no-dask", action="store_true", help="skip the dask LocalCluster")
    args = parser.parse_args(argv)

    definition = SweepDefinition(
        case=str(ROOT / "cases" / "flexlink.yaml"), scenario="fig4.8",
        axes=(parse_grid(f"beta1=1.0:1.8:{args.side}"), parse_grid(f"T=0.004:0.02:{args.side}")),
        steps=args.steps, batch=args.batch,
    )
    start = time.perf_counter()
    plan = make_plan(definition)  # loads, analyzes and compiles once in this process
    setup = time.perf_counter() - start
    cells = plan.cells
    print(f"flexlink fig4.8 (ZOH, RK4 x10, adaptive + RLS): {cells} cells x {args.steps} samples, batches of {plan.batch}")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; analysis + compilation {setup:.1f} s")

    naive_cells = min(args.naive, cells)
    naive_seconds, naive_cpu, naive_metrics = naive(plan, naive_cells)
    scale = cells / naive_cells
    print(f"naive B = 1: {naive_cells} cells in {naive_seconds:.2f} s ({naive_cpu:.2f} s CPU) -> x {scale:g} for {cells} cells (extrapolated)")
    timings = {"naive (B = 1, extrapolated)": (naive_seconds * scale, naive_cpu * scale)}
    tables = {}
    for label, runner in (("1 process", SerialRunner()), ("2 processes", ProcessRunner(2))):
        wall, cpu, tables[label] = timed_sweep(plan, runner)
        timings[label] = (wall, cpu)
        print(f"{label}: {wall:.1f} s ({cpu:.1f} s CPU)")
    if not args.no_dask:
        from distributed import Client, LocalCluster

        start = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, Client(cluster.scheduler_address, set_as_default=False) as client:
            cluster_start = time.perf_counter() - start
            worker_cpu = lambda: sum(client.run(time.process_time).values())  # noqa: E731
            wall, cpu, tables["dask"] = timed_sweep(plan, DaskRunner(client), worker_cpu)
        timings["dask LocalCluster, 2 workers"] = (wall, cpu)
        print(f"dask: {wall:.1f} s ({cpu:.1f} s CPU; cluster start {cluster_start:.1f} s, not counted)")

    ok = True
    reference = tables["1 process"]
    for label, table in tables.items():
        same = identical(table, reference)
        ok &= same
        print(f"table of {label} identical to 1 process: {same}")
    for name in METRICS:
        mine = np.asarray(reference[name][:naive_cells])
        theirs = np.asarray(naive_metrics[name], dtype=mine.dtype)
        same = np.array_equal(mine, theirs, equal_nan=mine.dtype.kind == "f")
        ok &= same
        if not same:
            print(f"naive cells differ from the sweep in {name}")

    naive_wall, naive_cpu_total = timings["naive (B = 1, extrapolated)"]
    print(f"\nload average at the end {os.getloadavg()[0]:.2f} (2 cores: above 2 the wall times are not the machine's)")
    print(f"| way | wall time, {cells} cells | cells/s (wall) | speed-up vs naive (wall) | CPU time | cells per CPU-second | speed-up vs naive (CPU) |")
    print("| --- | --: | --: | --: | --: | --: | --: |")
    for label, (wall, cpu) in timings.items():
        print(f"| {label} | {wall:.1f} s | {cells / wall:,.0f} | {naive_wall / wall:.1f}x | {cpu:.1f} s | {cells / cpu:,.0f} | {naive_cpu_total / cpu:.1f}x |")
    print(f"\nstable cells: {int(np.sum(reference['stable']))} of {cells}; checks {'passed' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
