"""MIMO sweep benchmark: what grouping the cells of a batch into engine calls buys, in one run.

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_sweep_mimo.py            # about 1-2 min at load 2
    PYTHONPATH=. python benchmarks/bench_sweep_mimo.py --side 6   # a quick look

The sweep: ``cases/mimo/arm2-flexible.yaml`` (elbow link flexible, n = 6), scenario
``adaptive-inside`` (decoupling law with RLS, Euler plant, T = 0.5 ms), ``--steps`` (200)
samples per cell.  Two grids of ``--side`` x ``--side`` cells, each run two ways:

* ``truth.ML x initial.ML``: the cells differ only in what the MIMO engine takes per run
  (plant values, initial estimates), so one batch is one engine call of B cells;
* ``T x beta2``: design symbols, which the engine takes once per call (controller values,
  period), so every cell is its own call: the grouped sweep degenerates to the naive loop;
* ``naive``: one engine call per cell for the same cells (``run_mimo_points`` on one row at a
  time), the baseline of each grid.

The numbers are CPU seconds of this process (the load of a shared machine inflates the wall
time, not the CPU time).  Checks: the grouped and the naive tables are equal bit for bit (a
mismatch exits with status 1): a cell's arithmetic does not depend on the other runs of its call.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from dtctl.sweep.grid import parse_grid
from dtctl.sweep.mimo import run_mimo_points
from dtctl.sweep.plan import SweepDefinition, make_plan

CASE = "cases/mimo/arm2-flexible.yaml"


def timed(fn):
    start = time.process_time()
    out = fn()
    return out, time.process_time() - start


def compare(grouped: dict, naive: dict) -> bool:
    same = True
    for name in grouped:
        a, b = np.asarray(grouped[name]), np.asarray(naive[name])
        equal = np.array_equal(a.view(np.int64), b.view(np.int64)) if a.dtype.kind == "f" else np.array_equal(a, b)
        if not equal:
            print(f"  MISMATCH in {name}")
            same = False
    return same


def run_grid(label: str, grids, steps: int) -> bool:
    definition = SweepDefinition(case=CASE, scenario="adaptive-inside", axes=tuple(parse_grid(g) for g in grids), steps=steps)
    plan, plan_seconds = timed(lambda: make_plan(definition))
    values = np.vstack([plan.chunk_values(c) for c in range(plan.chunks)])
    grouped, grouped_seconds = timed(lambda: run_mimo_points(plan, values))
    def one_by_one():
        rows = [run_mimo_points(plan, values[i : i + 1]) for i in range(len(values))]
        return {name: np.concatenate([r[name] for r in rows]) for name in rows[0]}
    naive, naive_seconds = timed(one_by_one)
    cells = len(values)
    print(f"{label}: {cells} cells x {steps} steps (plan {plan_seconds:.1f} s CPU)")
    print(f"  grouped: {grouped_seconds:7.2f} s CPU  {cells / grouped_seconds:8.1f} cells/CPU-s")
    print(f"  naive:   {naive_seconds:7.2f} s CPU  {cells / naive_seconds:8.1f} cells/CPU-s   grouped/naive speed-up {naive_seconds / grouped_seconds:.1f}x")
    return compare(grouped, naive)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=10)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f}, python {sys.version.split()[0]}")
    side = args.side
    ok = run_grid("truth.ML x initial.ML", (f"truth.ML=0:2:{side}", f"initial.ML=0.1:1.9:{side}"), args.steps)
    ok &= run_grid("T x beta2", (f"T=0.0002:0.0006:{side}", f"beta2=-2:2:{side}"), args.steps)
    print("tables: grouped == naive bit for bit" if ok else "tables differ")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
