"""Sweep benchmark: cells per second of a 10,000-cell flexible-link sweep, numpy engine against the kernel, in one run.

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_sweep.py                 # ~4 min at load 2, more when shared
    PYTHONPATH=. python benchmarks/bench_sweep.py --side 30 --no-dask   # a quick look

The sweep: ``cases/flexlink.yaml`` scenario ``fig4.8`` (adaptive law, RLS, the continuous
plant behind a ZOH: RK4 with 10 substeps per period), a ``--side`` x ``--side`` grid
(100 x 100 = 10,000 cells) of beta1 in [1.0, 1.8] and T in [0.004, 0.02], ``--steps`` (200)
samples per cell (0.8 to 4 s of simulated time).

Ways, every ratio against the numpy sweep of the same run:

* ``numpy sweep``: what the sweep did before the kernel: the numpy engine, one process, the
  former default batch (1/16 of the grid, 625 cells);
* ``kernel sweep``: ``engine="numba"`` and the measured batch (the new default), one process,
  the serial loop; ``kernel sweep, threads``: the same on numba's threads (``prange``);
* ``kernel, 2 processes`` and ``kernel, dask``: ``ProcessRunner(2)`` and a 2-worker
  ``LocalCluster``; their time includes each worker's analysis and JIT of the kernel;
* ``hand-written numba``: the loop of ``benchmarks/bench_closed_loop.py`` (the same equations
  written by hand, serial), run on the same cells, one call per T (its runs share one reference),
  as the ceiling of the simulation alone;
* ``analytic columns only``: ``run_points(simulate=False)``: the zero-dynamics and closed-loop
  verdicts that every sweep cell carries and a bare simulation loop does not.

JIT and analysis in this process (``make_plan``) are reported apart, not in the rates.
Checks: the kernel tables of the four ways are compared bit for bit (a mismatch exits with
status 1).  The numpy table against the kernel's is reported (verdict flips, divergence steps,
metric differences), not checked: the bound on it is tested in tests/test_sweep_engine.py.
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

from dtctl.sim.scenario import build_run, reference_function  # noqa: E402
from dtctl.sweep.axes import substitute  # noqa: E402
from dtctl.sweep.execute import run_sweep  # noqa: E402
from dtctl.sweep.grid import cell_values, parse_grid  # noqa: E402
from dtctl.sweep.plan import SweepDefinition, default_batch, make_plan  # noqa: E402
from dtctl.sweep.runners import DaskRunner, ProcessRunner, SerialRunner  # noqa: E402
from dtctl.sweep.worker import prepared, prepared_case, run_points  # noqa: E402



def hand_numba(plan, setup) -> tuple[float, float, dict]:
    """The hand-written numba loop on every cell of ``plan``: one call per period (runs share a reference)."""
    from bench_closed_loop import run_numba

    case, analysis, compiled = prepared(plan.case_text, plan.case_file)
    values = cell_values(plan.axes, np.arange(plan.cells))
    base = replace(build_run(case, analysis, compiled, plan.scenario, batch=plan.cells, record=False), steps=plan.steps)
    spec, _ = substitute(base, compiled, plan.targets, values, state_names=plan.state_names, period_symbol=plan.period_symbol)
    stable = np.zeros(plan.cells, dtype=bool)
    seconds = cpu = 0.0
    for period in np.unique(spec.period):
        rows = np.flatnonzero(spec.period == period)
        part = replace(spec, x0=spec.x0[rows], plant_values=spec.plant_values[rows], controller_values=spec.controller_values[rows],
                       theta0=spec.theta0[rows], period=spec.period[rows])
        ym = np.ascontiguousarray(reference_function(case, part)(np.arange(plan.steps + compiled.g + 1))[0])
        start, c0 = time.perf_counter(), time.process_time()
        out = run_numba(setup, part, ym)
        seconds += time.perf_counter() - start
        cpu += time.process_time() - c0
        stable[rows] = out.stable
    return seconds, cpu, {"stable": stable}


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


OLD_SWEEP = r"""
import sys, time, resource, tempfile
from dtctl.sweep.execute import run_sweep
from dtctl.sweep.grid import parse_grid
from dtctl.sweep.plan import SweepDefinition, make_plan
side, steps, case = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
plan = make_plan(SweepDefinition(case=case, scenario="fig4.8", axes=(parse_grid(f"beta1=1.0:1.8:{side}"), parse_grid(f"T=0.004:0.02:{side}")), steps=steps))
start, cpu = time.perf_counter(), time.process_time()
outcome = run_sweep(plan, tempfile.mkdtemp(prefix="bench-old-"))
print(time.perf_counter() - start, time.process_time() - cpu, int(outcome.table["stable"].sum()), plan.batch)
"""


def old_sweep(tree: str, side: int, steps: int) -> tuple[float, float, int, int]:
    """Today's sweep (the code of ``tree``, e.g. /work/main: numpy engine, its default batch) in a child process."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": tree}
    out = subprocess.run([sys.executable, "-c", OLD_SWEEP, str(side), str(steps), str(Path(tree) / "cases" / "flexlink.yaml")],
                         capture_output=True, text=True, env=env, check=True, cwd=tree)
    wall, cpu, stable, batch = out.stdout.split()[-4:]
    return float(wall), float(cpu), int(stable), int(batch)


def last_bit_consistent(kernel: dict, numpy_table: dict) -> tuple[int, int, float, int]:
    """Verdict flips, cells with another divergence step, the largest relative max_error difference of cells stable in both, and how many exceed 1e-6."""
    flips = int(np.sum(kernel["stable"] != numpy_table["stable"]))
    steps = int(np.sum(kernel["unstable_at"] != numpy_table["unstable_at"]))
    both = kernel["stable"] & numpy_table["stable"]
    rel = np.abs(kernel["max_error"][both] - numpy_table["max_error"][both]) / np.abs(numpy_table["max_error"][both])
    return flips, steps, float(np.max(rel)) if rel.size else 0.0, int(np.sum(rel > 1e-6))


def main(argv=None) -> int:
    """Run the benchmark; 0 when every check passes."""
    import numba

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=100, help="grid side (cells = side^2)")
    parser.add_argument("--steps", type=int, default=200, help="samples per cell")
    parser.add_argument("--no-dask", action="store_true", help="skip the dask LocalCluster")
    parser.add_argument("--no-processes", action="store_true", help="skip the 2-process and dask runs")
    parser.add_argument("--old", default=None, metavar="TREE", help="also run today's sweep from this checkout (e.g. /work/main) in a child process")
    parser.add_argument("--no-hand", action="store_true", help="skip the hand-written numba loop")
    parser.add_argument("--no-threads", action="store_true", help="skip the threaded loop (its JIT)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_closed_loop import flexlink_equations, prepare

    axes = (parse_grid(f"beta1=1.0:1.8:{args.side}"), parse_grid(f"T=0.004:0.02:{args.side}"))
    case = str(ROOT / "cases" / "flexlink.yaml")
    start = time.perf_counter()
    plan_np = make_plan(SweepDefinition(case=case, scenario="fig4.8", axes=axes, steps=args.steps, engine="numpy", batch=default_batch(args.side**2)))
    setup_np = time.perf_counter() - start
    start = time.perf_counter()
    plan = make_plan(SweepDefinition(case=case, scenario="fig4.8", axes=axes, steps=args.steps, engine="numba"))  # JIT + pilot here
    setup_nb = time.perf_counter() - start
    kernel = prepared_case(plan.case_text, plan.case_file).kernel()
    cells = plan.cells
    print(f"flexlink fig4.8 (ZOH, RK4 x10, adaptive + RLS): {cells} cells x {args.steps} samples")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    print(f"numpy plan {setup_np:.1f} s (batch {plan_np.batch}); kernel plan {setup_nb:.1f} s (codegen {kernel.codegen_seconds:.1f} s, JIT {kernel.jit_seconds['serial']:.1f} s, pilot -> batch {plan.batch}, {plan.cell_seconds * 1e3:.2f} ms per cell)")

    timings, tables = {}, {}
    if args.old:
        wall, cpu, stable, batch = old_sweep(args.old, args.side, args.steps)
        timings[f"today's sweep ({args.old}: numpy, batch {batch})"] = (wall, cpu)
        print(f"today's sweep from {args.old}: {wall:.1f} s ({cpu:.1f} s CPU), {stable} stable cells")
    for label, p, runner in (("numpy sweep (former default batch)", plan_np, SerialRunner()), ("kernel sweep", plan, SerialRunner())):
        wall, cpu, tables[label] = timed_sweep(p, runner)
        timings[label] = (wall, cpu)
        print(f"{label}: {wall:.1f} s ({cpu:.1f} s CPU)")
    if numba.get_num_threads() > 1 and not args.no_threads:
        start = time.perf_counter()
        kernel.loop(parallel=True)
        print(f"threaded loop JIT {time.perf_counter() - start:.1f} s (not counted)")
        label = f"kernel sweep, {numba.get_num_threads()} threads"
        wall, cpu, tables[label] = timed_sweep(replace(plan, parallel=True), SerialRunner())
        timings[label] = (wall, cpu)
        print(f"{label}: {wall:.1f} s ({cpu:.1f} s CPU)")
    if not args.no_processes:
        wall, cpu, tables["kernel, 2 processes"] = timed_sweep(plan, ProcessRunner(2))
        timings["kernel, 2 processes (incl. their JIT)"] = (wall, cpu)
        print(f"2 processes: {wall:.1f} s ({cpu:.1f} s CPU)")
        if not args.no_dask:
            from distributed import Client, LocalCluster

            start = time.perf_counter()
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, Client(cluster.scheduler_address, set_as_default=False) as client:
                cluster_start = time.perf_counter() - start
                worker_cpu = lambda: sum(client.run(time.process_time).values())  # noqa: E731
                wall, cpu, tables["kernel, dask"] = timed_sweep(plan, DaskRunner(client), worker_cpu)
            timings["kernel, dask 2 workers (incl. their JIT)"] = (wall, cpu)
            print(f"dask: {wall:.1f} s ({cpu:.1f} s CPU; cluster start {cluster_start:.1f} s, not counted)")

    hand = None
    if not args.no_hand:
        setup = prepare("flexlink", "cases/flexlink.yaml", "fig4.8", flexlink_equations)
        wall, cpu, hand = hand_numba(plan, setup)
        timings["hand-written numba loop (simulation only)"] = (wall, cpu)
        print(f"hand-written numba: {wall:.1f} s ({cpu:.1f} s CPU)")
    values = cell_values(plan.axes, np.arange(cells))
    start, c0 = time.perf_counter(), time.process_time()
    for chunk in range(plan.chunks):
        run_points(plan, values[plan.chunk_cells(chunk)], simulate=False)
    timings["analytic columns only (part of every sweep)"] = (time.perf_counter() - start, time.process_time() - c0)

    ok = True
    reference = tables["kernel sweep"]
    for label, table in tables.items():
        if label.startswith("kernel") and label != "kernel sweep":
            same = identical(table, reference)
            ok &= same
            print(f"table of {label} identical to the kernel sweep in this process: {same}")
    if hand is not None:
        print(f"hand-written loop's verdicts: {int(np.sum(hand['stable'] != reference['stable']))} cells differ from the kernel's "
              "(its own guards and one reference per T; for information)")
    flips, steps, rel, far = last_bit_consistent(reference, tables["numpy sweep (former default batch)"])
    print(f"numpy vs kernel (information; the bound is tested in tests/test_sweep_engine.py): {flips} verdict flips, {steps} cells "
          f"with another divergence step, {far} cells stable in both with max_error differing by more than 1e-6 relative (max {rel:.1e})")

    base_wall, base_cpu = timings["numpy sweep (former default batch)"]
    print(f"\nload average at the end {os.getloadavg()[0]:.2f} (2 cores: above 2 the wall times are not the machine's)")
    print(f"| way | wall, {cells} cells | cells/s (wall) | vs numpy sweep (wall) | CPU | cells per CPU-s | vs numpy sweep (CPU) |")
    print("| --- | --: | --: | --: | --: | --: | --: |")
    for label, (wall, cpu) in timings.items():
        print(f"| {label} | {wall:.1f} s | {cells / wall:,.0f} | {base_wall / wall:.1f}x | {cpu:.1f} s | {cells / cpu:,.0f} | {base_cpu / cpu:.1f}x |")
    if hand is not None:
        hand_cpu = timings["hand-written numba loop (simulation only)"][1]
        print(f"\nkernel sweep CPU / hand-written loop CPU: {timings['kernel sweep'][1] / hand_cpu:.2f}x (target <= 1.5x); "
              f"without the analytic columns: {(timings['kernel sweep'][1] - timings['analytic columns only (part of every sweep)'][1]) / hand_cpu:.2f}x")
    for label, (wall, cpu) in timings.items():
        if label.startswith("today"):
            print(f"kernel sweep against today's sweep: {wall / timings['kernel sweep'][0]:.1f}x the cells/s (wall), {cpu / timings['kernel sweep'][1]:.1f}x (CPU); target >= 10x")
    print(f"stable cells: {int(np.sum(reference['stable']))} of {cells}; checks {'passed' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
