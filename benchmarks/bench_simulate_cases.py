"""`dtctl simulate` of the multi-mode and test-bed cases, old tree against this one (issue 13's acceptance), on demand.

Run from the repository root (never part of the test suite)::

    python benchmarks/bench_simulate_cases.py --old /work/wt/old        # ~7 min wall on 2 idle cores

The issue measured ``dtctl simulate cases/multimode/flexlink-m1.yaml`` at 303 CPU s (numpy: a
``plant_case`` was not on the kernel) and ``dtctl simulate cases/flexlink-testbed.yaml`` at 65 CPU s
(numpy: the test-bed was not on the kernel), and asks for at least 5x less.  Both trees run the
*old tree's* case files (the shipped test-bed case has gained observer scenarios since, and the
multi-mode cases moved to ``cases/``), each command a child process with ``--engine auto`` (the
default) and every scenario, CPU seconds as ``getrusage(RUSAGE_CHILDREN)`` counts them (user +
system).  This tree runs twice: on an empty kernel cache (it compiles its loops: what a first
``simulate`` costs) and again on the cache that run filled.  The old tree runs on its own empty
cache (it had none for these loops).  Ratios are old / new within this run.

A third run of this tree (session 8, ``auto`` asks the disk cache: ``dtctl.sim.backend.loop_cached``)
follows ``dtctl simulate case --engine numba --steps 1`` (not counted), which compiles every loop of
the case into the cache: a lone short run whose loop was never compiled (the test-bed case's ZOH
run fig6.4) stays on numpy in the warm run and goes to its loaded loop in this one.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ("multimode/flexlink-m1.yaml", "flexlink-testbed.yaml")
"""The issue's two rows, as paths under the old tree's ``cases/``."""
TARGET = 5.0


def _cpu_of(tree: Path, case: Path, cache: Path, out: Path, timeout: float, *extra: str) -> tuple[float | None, float]:
    """(CPU s, wall s) of ``dtctl simulate case --out out [extra]`` run from ``tree`` on ``cache``; CPU None on failure or timeout."""
    env = {**os.environ, "PYTHONPATH": str(tree), "DTCTL_CACHE_DIR": str(cache)}
    env.pop("DTCTL_NO_DISK_CACHE", None)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, "-m", "dtctl", "simulate", str(case), "--out", str(out), *extra], env=env,
                              cwd=tempfile.gettempdir(), capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - start
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        print(f"  ({tree}: {case.name} exited {done.returncode}: {done.stderr.strip().splitlines()[-1:]})")
        return None, wall
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), wall


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, default=Path("/work/wt/old"), help="the issue-era tree (its cases/ are run by both trees)")
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds before a command counts as failed")
    args = parser.parse_args(argv)
    print(f"old: {args.old}   new: {ROOT}   CPUs: {os.cpu_count()}   load {os.getloadavg()[0]:.1f}")
    print("\n| `dtctl simulate` (old tree's case file, every scenario, --engine auto) | old CPU s | new, empty kernel cache | new, warm cache"
          " | new, every loop cached | old / new (empty) | old / new (warm) | old / new (every loop) |")
    print("| --- | --: | --: | --: | --: | --: | --: | --: |")
    worst = None
    with tempfile.TemporaryDirectory() as folder:
        base = Path(folder)
        for name in CASES:
            case = args.old / "cases" / name
            old, _ = _cpu_of(args.old, case, base / "old-cache", base / "old-out", args.timeout)
            cold, _ = _cpu_of(ROOT, case, base / "new-cache", base / "new-out", args.timeout)
            warm, _ = _cpu_of(ROOT, case, base / "new-cache", base / "new-out2", args.timeout)
            _cpu_of(ROOT, case, base / "new-cache", base / "new-prime", args.timeout, "--engine", "numba", "--steps", "1")  # every loop compiled
            primed, _ = _cpu_of(ROOT, case, base / "new-cache", base / "new-out3", args.timeout)

            def cell(x):
                return "failed" if x is None else f"{x:.1f}"

            def ratio(a, b):
                return "" if a is None or b is None else f"{a / b:.1f}x"

            print(f"| {name} | {cell(old)} | {cell(cold)} | {cell(warm)} | {cell(primed)} | {ratio(old, cold)} | {ratio(old, warm)}"
                  f" | {ratio(old, primed)} |")
            if old is not None and cold is not None:
                worst = old / cold if worst is None else min(worst, old / cold)
    print(f"\nload at the end {os.getloadavg()[0]:.1f}; target: at least {TARGET:.0f}x less CPU than the old tree"
          f" (empty cache, the worse row): {'met' if worst is not None and worst >= TARGET else 'NOT met'}"
          f"{'' if worst is None else f' ({worst:.1f}x)'}")


if __name__ == "__main__":
    main()
