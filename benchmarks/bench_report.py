"""`dtctl report` of every shipped case, old code against new (issue 13 items 5 and 7), on demand.

Run from the repository root (never part of the test suite)::

    python benchmarks/bench_report.py                      # /work/main against this tree, --jobs 2
    python benchmarks/bench_report.py --old /path/to/tree --jobs 2 --timeout 900
    python benchmarks/bench_report.py --no-old             # this tree only

Each tree makes the reports of the same cases, found where that tree keeps them
(``cases/*.yaml``, and ``cases/multimode/*.yaml`` in a tree from before the
multi-mode cases moved into ``cases/``), as ``dtctl report FILES --jobs N``
in a child process with ``PYTHONPATH=<tree>``: first with an empty kernel cache
(``DTCTL_CACHE_DIR`` a fresh folder: every compiled loop is JIT-compiled), then
again on that folder (warm: the loops are loaded from disk).  The rows give
the wall time and the CPU time (user + system of the child and its worker
processes, from ``resource.getrusage(RUSAGE_CHILDREN)``), the exit status and
the number of HTML reports written; the load average is printed with each row,
since the wall time on a shared machine depends on it and the CPU time much
less.  The runs alternate between the trees (old cold, new cold, old warm, new
warm) so that a change of load hits both.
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

ROOT = Path(__file__).resolve().parent.parent
BUDGET_WALL_S = 120.0
"""The issue's budget for ``dtctl report cases/*.yaml`` on 2 cores (wall)."""


def case_files(tree: Path) -> list[str]:
    """The shipped case files of ``tree``: ``cases/*.yaml`` plus ``cases/multimode/*.yaml`` where that folder exists."""
    files = sorted((tree / "cases").glob("*.yaml")) + sorted((tree / "cases" / "multimode").glob("*.yaml"))
    return [str(path) for path in files]


def run_report(tree: Path, cache: Path, jobs: int, timeout: float) -> dict:
    """Wall and CPU seconds of one ``dtctl report`` of ``tree``'s cases into a temporary folder."""
    env = {**os.environ, "PYTHONPATH": str(tree), "DTCTL_CACHE_DIR": str(cache)}
    env.pop("DTCTL_NO_DISK_CACHE", None)
    check = subprocess.run([sys.executable, "-c", "import dtctl; print(dtctl.__file__)"], env=env, cwd=tempfile.gettempdir(),
                           capture_output=True, text=True)
    if not check.stdout.startswith(str(tree)):
        raise SystemExit(f"PYTHONPATH={tree} imports dtctl from {check.stdout.strip()}: cannot compare trees")
    with tempfile.TemporaryDirectory(prefix="dtctl-bench-report-") as out:
        command = [sys.executable, "-c", "from dtctl.cli.main import main; main()", "report", *case_files(tree), "--jobs", str(jobs),
                   "--out", out]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        try:
            done = subprocess.run(command, env=env, cwd=tempfile.gettempdir(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  timeout=timeout)
            status = done.returncode
        except subprocess.TimeoutExpired:
            status = None
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        reports = len([p for p in Path(out).glob("*.html") if p.name != "index.html"])
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": wall, "cpu": cpu, "status": status, "reports": reports, "cases": len(case_files(tree)),
            "load": os.getloadavg()[0]}


def _row(label: str, cache: str, result: dict) -> str:
    status = "timeout" if result["status"] is None else str(result["status"])
    return (f"| {label} | {cache} | {result['cases']} | {result['wall']:.1f} | {result['cpu']:.1f} | {status} | "
            f"{result['reports']} | {result['load']:.1f} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, default=Path("/work/main"), help="the tree to compare with (default /work/main)")
    parser.add_argument("--no-old", action="store_true", help="measure this tree only")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds before a run is stopped")
    args = parser.parse_args(argv)
    trees = [("new (this tree)", ROOT)] if args.no_old else [("old", args.old.resolve()), ("new (this tree)", ROOT)]
    print(f"dtctl report of every shipped case, --jobs {args.jobs}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}\n")
    print("| tree | kernel cache | cases | wall s | CPU s | exit | reports | load |")
    print("| --- | --- | --: | --: | --: | --: | --: | --: |")
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="dtctl-bench-cache-") as caches:
        for cache in ("cold", "warm"):
            for label, tree in trees:
                folder = Path(caches) / label.split()[0]  # one cache folder per tree: warm means warmed by that tree's cold run
                results[label, cache] = run_report(tree, folder, args.jobs, args.timeout)
                print(_row(label, cache, results[label, cache]), flush=True)
    if not args.no_old:
        print()
        for cache in ("cold", "warm"):
            old, new = results["old", cache], results["new (this tree)", cache]
            if old["status"] is not None and new["cpu"] > 0:
                print(f"{cache}: old / new CPU {old['cpu'] / new['cpu']:.2f}x, wall {old['wall'] / new['wall']:.2f}x")
    for cache in ("cold", "warm"):
        new = results["new (this tree)", cache]
        verdict = "within" if new["status"] == 0 and new["wall"] < BUDGET_WALL_S else "OVER"
        print(f"budget {BUDGET_WALL_S:.0f} s wall on 2 cores, {cache} cache: {new['wall']:.1f} s, {verdict} (load {new['load']:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
