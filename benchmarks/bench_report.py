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

``--cold`` makes the cold rows only (a private empty cache folder per tree:
what CI and a newcomer see).  For a tree whose
:func:`dtctl.report.collect.collect_many` takes ``timings`` (this one), the
child process runs the same ``dtctl report`` command through a small driver
that collects the CPU seconds per task and per phase (imports, preparing the
case, the first run on each compiled loop: its JIT or cache load, the other
runs, the figures, the analyses and the rendering in the calling process) and
prints them as a second table::

    python benchmarks/bench_report.py --no-old --cold      # one cold report of this tree, with its phases

A third table gives, per worker process, the CPU seconds of its tasks, its busy
wall time and when it finished: the largest CPU figure is what the report
would take on two idle cores at best, and the "idle tail" (the last worker's
finish less the first's) is what a better order of the tasks could win back.
``--keep DIR`` keeps every row's reports and compares the two trees'
``*.results.json`` value by value (exact ``==``: bit for bit).  ``--schedules N``
(this tree only) fills a cache cold, then makes N warm rounds with the tasks
balanced by samples only (as before session 7) and with the observers'
weights (:data:`dtctl.report.collect.OBSERVER_COST`), interleaved::

    python benchmarks/bench_report.py --keep /tmp/reports --timeout 1500
    python benchmarks/bench_report.py --schedules 1 --case flexlink-testbed
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUDGET_WALL_S = 120.0
"""The issue's budget for ``dtctl report cases/*.yaml`` on 2 cores (wall)."""


ONLY: list = []
"""Case names to keep (``--case``, repeatable; default: every shipped case)."""


def case_files(tree: Path) -> list[str]:
    """The shipped case files of ``tree``: ``cases/*.yaml`` plus ``cases/multimode/*.yaml`` where that folder exists."""
    files = sorted((tree / "cases").glob("*.yaml")) + sorted((tree / "cases" / "multimode").glob("*.yaml"))
    return [str(path) for path in files if not ONLY or path.stem in ONLY]


DRIVER = """
import json, sys, time
from dtctl.report import collect, html
from dtctl.report.timing import PhaseClock
timings, clock = [], PhaseClock()
many, write = collect.collect_many, html.write_reports
def collect_many(*args, **options):
    return many(*args, timings=timings, **options)
def write_reports(*args, **options):
    with clock.phase("render and write the reports"):
        return write(*args, **options)
collect.collect_many, html.write_reports = collect_many, write_reports
import os
if os.environ.get("DTCTL_BENCH_SCHEDULE") == "samples":  # --schedules: the tasks balanced by samples only (before session 7)
    collect.OBSERVER_COST.clear()
clock.add("imports and start", time.process_time())
target, sys.argv = sys.argv[1], ["dtctl", *sys.argv[2:]]
try:
    from dtctl.cli.main import main
    main()
finally:
    timings.append({"task": "calling process: imports, rendering", "phases": clock.as_dict()})
    open(target, "w").write(json.dumps(timings))
"""
"""The child process of a timed tree: ``dtctl report`` as the command runs it, with the phases written to a file."""


def supports_timings(tree: Path, env: dict) -> bool:
    """Whether ``tree``'s ``collect_many`` takes ``timings`` (the phases can be measured)."""
    probe = "import inspect; from dtctl.report.collect import collect_many; print('timings' in inspect.signature(collect_many).parameters)"
    done = subprocess.run([sys.executable, "-c", probe], env=env, cwd=tempfile.gettempdir(), capture_output=True, text=True)
    return done.stdout.strip() == "True"


def run_report(tree: Path, cache: Path, jobs: int, timeout: float, phases: bool = False, schedule: str | None = None,
               keep: Path | None = None) -> dict:
    """Wall and CPU seconds of one ``dtctl report`` of ``tree``'s cases into a temporary folder (and its phases when asked and possible).

    ``schedule="samples"`` (this tree, with the phases) balances the tasks by samples only, as before session 7.
    ``keep``: copy the reports there (to compare the trees' ``*.results.json``).
    """
    env = {**os.environ, "PYTHONPATH": str(tree), "DTCTL_CACHE_DIR": str(cache)}
    env.pop("DTCTL_BENCH_SCHEDULE", None)
    if schedule:
        env["DTCTL_BENCH_SCHEDULE"] = schedule
    env.pop("DTCTL_NO_DISK_CACHE", None)
    check = subprocess.run([sys.executable, "-c", "import dtctl; print(dtctl.__file__)"], env=env, cwd=tempfile.gettempdir(),
                           capture_output=True, text=True)
    if not check.stdout.startswith(str(tree)):
        raise SystemExit(f"PYTHONPATH={tree} imports dtctl from {check.stdout.strip()}: cannot compare trees")
    phases = phases and supports_timings(tree, env)
    with tempfile.TemporaryDirectory(prefix="dtctl-bench-report-") as out:
        timing_file = Path(out) / "timings.json"
        head = [sys.executable, "-c", DRIVER, str(timing_file)] if phases else [sys.executable, "-c", "from dtctl.cli.main import main; main()"]
        command = [*head, "report", *case_files(tree), "--jobs", str(jobs), "--out", str(Path(out) / "reports")]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        child = subprocess.Popen(command, env=env, cwd=tempfile.gettempdir(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 start_new_session=True)  # its own process group: a timeout stops its workers too
        try:
            status = child.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
            status = None
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        reports = len([p for p in (Path(out) / "reports").glob("*.html") if p.name != "index.html"])
        timings = json.loads(timing_file.read_text()) if phases and timing_file.is_file() else None
        if keep is not None and (Path(out) / "reports").is_dir():
            shutil.copytree(Path(out) / "reports", keep, dirs_exist_ok=True)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": wall, "cpu": cpu, "status": status, "reports": reports, "cases": len(case_files(tree)),
            "load": os.getloadavg()[0], "timings": timings}


def phase_tables(timings: list) -> str:
    """Markdown: CPU seconds per phase over all tasks, then per task (largest first)."""
    totals: dict = {}
    for task in timings:
        for name, value in task["phases"].items():
            key = name.split(":")[0] if name.startswith("analyses:") else name
            totals[key] = totals.get(key, 0.0) + value["cpu"]
    lines = ["| phase (all tasks) | CPU s |", "| --- | --: |"]
    lines += [f"| {name} | {cpu:.1f} |" for name, cpu in sorted(totals.items(), key=lambda item: -item[1])]
    lines += ["", f"total measured: {sum(totals.values()):.1f} CPU s", "", "| task | CPU s | largest phases |", "| --- | --: | --- |"]
    for task in sorted(timings, key=lambda t: -sum(v["cpu"] for v in t["phases"].values())):
        phases = sorted(task["phases"].items(), key=lambda item: -item[1]["cpu"])
        parts = ", ".join(f"{name} {value['cpu']:.1f}" for name, value in phases[:4])
        lines.append(f"| {task['task'][:70]} | {sum(v['cpu'] for v in task['phases'].values()):.1f} | {parts} |")
    return "\n".join(lines)


def worker_table(timings: list) -> str:
    """Markdown: per worker process, its tasks in order, busy wall seconds and when it finished (from the first task's start).

    The difference between the last and the first worker to finish is the
    tail during which a core had no report task left: what a better order
    of the tasks (or a split of the longest) can win back.  The CPU seconds
    of a worker's tasks do not depend much on the load: their largest is the
    wall time the report would take on two idle cores at best.
    """
    tasks = [t for t in timings if "wall" in t]
    if not tasks:
        return ""
    origin = min(t["wall"][0] for t in tasks)
    workers: dict = {}
    for task in sorted(tasks, key=lambda t: t["wall"][0]):
        workers.setdefault(task["worker"], []).append(task)
    lines = ["| worker | tasks | CPU s of its tasks | busy wall s | finished at s | longest task (wall s) |",
             "| --- | --: | --: | --: | --: | --- |"]
    ends = []
    for index, (pid, mine) in enumerate(sorted(workers.items(), key=lambda item: item[1][0]["wall"][0])):
        busy = sum(t["wall"][1] - t["wall"][0] for t in mine)
        end = max(t["wall"][1] for t in mine) - origin
        ends.append(end)
        longest = max(mine, key=lambda t: t["wall"][1] - t["wall"][0])
        cpu = sum(value["cpu"] for t in mine for value in t["phases"].values())
        lines.append(f"| {index + 1} | {len(mine)} | {cpu:.1f} | {busy:.1f} | {end:.1f} | {longest['task'][:50]} ({longest['wall'][1] - longest['wall'][0]:.1f}) |")
    lines += ["", f"idle tail (last worker done - first worker done): {max(ends) - min(ends):.1f} s"]
    return "\n".join(lines)


def _leaves(value, path=""):
    if isinstance(value, dict):
        for key in sorted(value):
            yield from _leaves(value[key], f"{path}.{key}")
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _leaves(item, f"{path}[{index}]")
    else:
        yield path, value


def compare_results(first: Path, second: Path) -> str:
    """How many values of the ``runs`` and ``analysis`` of each ``*.results.json`` differ between two folders of reports.

    Exact comparison (``==`` on the parsed JSON: bit for bit for the floats, which JSON writes with ``repr``);
    the provenance (date, command, paths) is left out.
    """
    lines, total = [], 0
    for path in sorted(first.glob("*.results.json")):
        other = second / path.name
        if not other.is_file():
            lines.append(f"{path.name}: missing in {second.name}")
            continue
        a, b = json.loads(path.read_text()), json.loads(other.read_text())
        left = dict(_leaves({k: a.get(k) for k in ("runs", "analysis")}))
        right = dict(_leaves({k: b.get(k) for k in ("runs", "analysis")}))
        differ = sorted(k for k in left.keys() | right.keys() if left.get(k, "<absent>") != right.get(k, "<absent>"))
        total += len(differ)
        if differ:
            lines.append(f"{path.name}: {len(differ)} of {len(left)} values differ, e.g. {differ[:3]}")
        else:
            lines.append(f"{path.name}: all {len(left)} values equal")
    return "\n".join([*lines, f"values that differ: {total}"])


def _row(label: str, cache: str, result: dict) -> str:
    status = "timeout" if result["status"] is None else str(result["status"])
    return (f"| {label} | {cache} | {result['cases']} | {result['wall']:.1f} | {result['cpu']:.1f} | {status} | "
            f"{result['reports']} | {result['load']:.1f} |")


def compare_schedules(jobs: int, timeout: float, rounds: int) -> int:
    """``--schedules N``: this tree warm, the tasks ordered by samples only against with the observer weights."""
    print(f"dtctl report of every shipped case, this tree, --jobs {jobs}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}\n")
    with tempfile.TemporaryDirectory(prefix="dtctl-bench-cache-") as caches:
        folder = Path(caches) / "shared"
        fill = run_report(ROOT, folder, jobs, timeout, phases=True)
        print(f"cold fill: wall {fill['wall']:.1f} s, CPU {fill['cpu']:.1f} s, load {fill['load']:.1f}\n")
        rows = []
        for index in range(rounds):
            for schedule in (("samples", "weighted") if index % 2 == 0 else ("weighted", "samples")):
                result = run_report(ROOT, folder, jobs, timeout, phases=True, schedule=schedule)
                timings = result["timings"] or []
                tail = worker_table(timings).rsplit(":", 1)[-1].strip() if timings else "?"
                rows.append((schedule, result, tail))
                print(f"| {schedule} | wall {result['wall']:.1f} | CPU {result['cpu']:.1f} | exit {result['status']} | idle tail {tail} | "
                      f"load {result['load']:.1f} |", flush=True)
                print(worker_table(timings) + "\n", flush=True)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, default=Path("/work/main"), help="the tree to compare with (default /work/main)")
    parser.add_argument("--no-old", action="store_true", help="measure this tree only")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds before a run is stopped")
    parser.add_argument("--cold", action="store_true", help="cold rows only (a private empty kernel cache per tree), with the phases")
    parser.add_argument("--case", action="append", default=[], metavar="NAME", help="only this case (repeatable; a quick check of the bench)")
    parser.add_argument("--warm", action="store_true",
                        help="warm rows from one shared cache: this tree cold (it fills the cache), then the old tree and this one warm "
                             "(the trees must compile the same kernel sources: check `git diff --stat OLD -- dtctl/sim`)")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="keep each row's reports in DIR/<tree>-<cache>/ (compare the trees' *.results.json)")
    parser.add_argument("--schedules", type=int, default=0, metavar="N",
                        help="this tree only: fill a cache cold, then N warm rounds of the tasks balanced by samples only "
                             "against balanced with the observers' weights (interleaved), with the per-worker tables")
    args = parser.parse_args(argv)
    ONLY[:] = args.case
    if args.schedules:
        return compare_schedules(args.jobs, args.timeout, args.schedules)
    modes = ("cold",) if args.cold else ("cold", "warm")
    trees = [("new (this tree)", ROOT)] if args.no_old else [("old", args.old.resolve()), ("new (this tree)", ROOT)]
    print(f"dtctl report of every shipped case, --jobs {args.jobs}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}\n")
    print("| tree | kernel cache | cases | wall s | CPU s | exit | reports | load |")
    print("| --- | --- | --: | --: | --: | --: | --: | --: |")
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="dtctl-bench-cache-") as caches:
        if args.warm:  # this tree fills one cache, then every tree runs on it
            plan = [(("new (this tree)", ROOT), "cold"), *(((label, tree), "warm") for label, tree in trees)]
        else:
            plan = [((label, tree), cache) for cache in modes for label, tree in trees]
        for (label, tree), cache in plan:
            folder = Path(caches) / ("shared" if args.warm else label.split()[0])  # per tree: warm means warmed by its cold run
            keep = args.keep / f"{label.split()[0]}-{cache}" if args.keep is not None else None
            results[label, cache] = run_report(tree, folder, args.jobs, args.timeout, phases=label.startswith("new"), keep=keep)
            print(_row(label, cache, results[label, cache]), flush=True)
    modes = ("cold", "warm")
    if args.warm or args.cold:
        modes = tuple(mode for mode in modes if all((label, mode) in results for label, _ in trees)) or ("cold",)
    for cache in ("cold", "warm"):
        timings = results.get(("new (this tree)", cache), {}).get("timings")
        if timings:
            print(f"\nCPU per phase, this tree, {cache} kernel cache:\n")
            print(phase_tables(timings))
            workers = worker_table(timings)
            if workers:
                print(f"\nWorkers, this tree, {cache} kernel cache (wall clock of the tasks):\n")
                print(workers)
    if args.keep is not None and not args.no_old:
        for cache in modes:
            if (args.keep / f"old-{cache}").is_dir() and (args.keep / f"new-{cache}").is_dir():
                print(f"\nresults.json, old against new, {cache}:\n")
                print(compare_results(args.keep / f"old-{cache}", args.keep / f"new-{cache}"))
    if not args.no_old:
        print()
        for cache in modes:
            old, new = results["old", cache], results["new (this tree)", cache]
            if old["status"] is not None and new["cpu"] > 0:
                print(f"{cache}: old / new CPU {old['cpu'] / new['cpu']:.2f}x, wall {old['wall'] / new['wall']:.2f}x")
    for cache in modes:
        new = results["new (this tree)", cache]
        verdict = "within" if new["status"] == 0 and new["wall"] < BUDGET_WALL_S else "OVER"
        print(f"budget {BUDGET_WALL_S:.0f} s wall on 2 cores, {cache} cache: {new['wall']:.1f} s, {verdict} (load {new['load']:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
