"""MIMO sweep benchmark: what grouping the cells of a batch into engine calls buys, in one run.

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_sweep_mimo.py            # about 2-3 min at load 2
    PYTHONPATH=. python benchmarks/bench_sweep_mimo.py --side 4   # a quick look

The sweep: ``cases/mimo/arm2-flexible.yaml`` (elbow link flexible, n = 6), scenario
``adaptive-inside`` (decoupling law with RLS, Euler plant, T = 0.5 ms), ``--steps`` (200)
samples per cell.  Three grids of ``--side`` x ``--side`` cells, each run three ways:

* ``after`` (the sweep now): the engine takes the truths, initial estimates, initial states,
  controller values and PD gains per run, one period, horizon and reference per call;
* ``before`` (the sweep up to session 6): the controller values and gains once per call too, so
  the cells were grouped by their design values as well (emulated here: one ``run_mimo_points``
  call per distinct design value of the grid);
* ``naive``: one engine call per cell, the baseline of each grid.

Grids: ``truth.ML x initial.ML`` (one call per batch before and after), ``beta2 x initial.ML``
(a design symbol other than the period: ``side`` calls before, one after) and ``T x beta2`` (the
period splits the calls: one per cell before, one per T after).

The numbers are CPU seconds of this process (the load of a shared machine inflates the wall
time, not the CPU time).  Checks: the three tables are equal bit for bit (a mismatch exits with
status 1): a cell's arithmetic does not depend on the other runs of its call.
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

    def in_calls(groups):
        out = {}
        for rows in groups:
            part = run_mimo_points(plan, values[rows])
            for name, column in part.items():
                out.setdefault(name, np.empty(len(values), dtype=column.dtype))[rows] = column
        return out

    design = [a for a, target in enumerate(plan.targets) if target.kind in ("design", "gain")]
    keys = {}
    for i, row in enumerate(values):
        keys.setdefault(tuple(row[design]), []).append(i)
    before_groups = [np.array(rows) for rows in keys.values()]
    after, after_seconds = timed(lambda: run_mimo_points(plan, values))
    before, before_seconds = timed(lambda: in_calls(before_groups))
    naive, naive_seconds = timed(lambda: in_calls([np.array([i]) for i in range(len(values))]))
    cells = len(values)
    print(f"{label}: {cells} cells x {steps} steps (plan {plan_seconds:.1f} s CPU)")
    print(f"  after:  {after_seconds:7.2f} s CPU  {cells / after_seconds:8.1f} cells/CPU-s")
    print(f"  before: {before_seconds:7.2f} s CPU  {cells / before_seconds:8.1f} cells/CPU-s   ({len(before_groups)} calls)")
    print(f"  naive:  {naive_seconds:7.2f} s CPU  {cells / naive_seconds:8.1f} cells/CPU-s   "
          f"after/naive {naive_seconds / after_seconds:.1f}x, after/before {before_seconds / after_seconds:.1f}x")
    return compare(after, naive) & compare(before, naive)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=8)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f}, python {sys.version.split()[0]}")
    side = args.side
    ok = run_grid("truth.ML x initial.ML", (f"truth.ML=0:2:{side}", f"initial.ML=0.1:1.9:{side}"), args.steps)
    ok &= run_grid("beta2 x initial.ML", (f"beta2=-2:2:{side}", f"initial.ML=0.1:1.9:{side}"), args.steps)
    ok &= run_grid("T x beta2", (f"T=0.0002:0.0006:{side}", f"beta2=-2:2:{side}"), args.steps)
    print("tables: after == before == naive bit for bit" if ok else "tables differ")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
