"""Start-up, large-model analysis and output benchmark (issue 13 items 1, 5, 6), old code against new.

Run from the repository root, on demand (never part of the test suite)::

    python benchmarks/bench_startup.py                       # ~2-4 min CPU on 2 cores
    python benchmarks/bench_startup.py --old /work/main      # the tree to compare with
    python benchmarks/bench_startup.py --quick               # start-up rows only

Every figure is the CPU time (user + system) of a child process, from
``resource.getrusage(RUSAGE_CHILDREN)``, so other jobs on the machine change
the wall time but much less the CPU time; the best of ``--repeat`` runs is kept.
A command still running after ``--timeout`` seconds of wall time is killed and
shown as "not done" (no ratio: its CPU time is not known).
The start-up rows interleave the trees' runs (old, new, ... repeated), so that a change of
the load falls on all of them alike.  The old and the new code run in the same session: ``PYTHONPATH=<old>`` against
``PYTHONPATH=<this tree>`` with the same interpreter and packages (each command
runs in a temporary folder, so that neither tree is on ``sys.path`` by accident).

Rows:

* ``import dtctl.cli.main``, ``dtctl --help``: the issue asks for ``--help`` under 0.3 s;
* ``dtctl analyze`` of a one-state linear case (written to a temporary folder) and of
  ``cases/ch2-full.yaml``: the issue asks for 4x less CPU.  Two rows each for this tree:
  *cold* (``DTCTL_NO_DISK_CACHE=1``: the analysis-result cache off, every module imported,
  the analysis computed) and *cached* (the second call of the same command on a private
  ``DTCTL_CACHE_DIR``: the stored output printed without sympy, scipy or pydantic,
  docs/speed.md), both against the same measurement of the old tree (which has no such cache);
* each of these rows again *with bytecode* (``PYTHONDONTWRITEBYTECODE`` unset, a private
  ``PYTHONPYCACHEPREFIX`` per tree, one warm-up run first): what a pip-installed user sees; this
  machine sets ``PYTHONDONTWRITEBYTECODE=1``, so the plain rows compile every tree's source each run;
* ``analyze --free T --free beta1`` on ``flexlink-m2`` / ``flexlink-m3``: under 30 s each;
* ``analyze --attraction`` on ``flexlink-m3``: finishes or refuses in under a minute;
* ``analyze`` of ``cases/flexlink-testbed.yaml``, plain and ``--free beta1``: its observer loops at rest;
* writing the signals of a 200,000-step table (16 columns) as CSV and Parquet, against
  the former per-value CSV formatter, in this process.

The frame-stack chunks a cold one-state ``analyze`` maps (16 KiB ``mmap`` calls, counted by
strace where it is installed) and its minor page faults are printed per tree: CPython 3.11's
chunk churn (docs/speed.md, "Session 12"), another figure the load does not move.

The issue-13 verdict of the one-state row gives, beside the ratio of the two best runs, the
ratios of the runs made in the same round (median, range, how many rounds reach 4x): on a
machine whose speed drifts, the spread says how much one run's verdict can be trusted.

``--instructions`` adds the instruction counts (valgrind's cachegrind) of the cold one-state
``analyze`` per tree, with and without bytecode: a figure the machine's load does not move.

The import-time budget (``-X importtime``, cumulative microseconds of the heaviest
top-level imports of ``dtctl analyze``) is printed with the packages that must not be
imported there (python-control, cvxpy, numba, matplotlib, dask, scipy.signal,
scipy.optimize); a listed package that is imported is a FAIL line.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # dtctl.testing of this tree (the timed children get their tree by PYTHONPATH)
from dtctl.testing.small_cases import ONE_STATE_CASE  # noqa: E402

HELP_BUDGET_S = 0.3
ANALYZE_TARGET = 4.0  # issue 13: `dtctl analyze` of a one-state case at least 4x less CPU than the tree (e36341c: --before)
FORBIDDEN_AT_ANALYZE = ("control", "cvxpy", "numba", "matplotlib", "dask", "scipy.signal", "scipy.optimize")

ONE_STATE = ONE_STATE_CASE


def _cpu_of(command: list[str], tree: Path, timeout: float, env_extra: dict | None = None) -> float | None:
    """CPU seconds (user + sys) of ``command`` with ``PYTHONPATH=tree`` (and ``env_extra``); None on failure or timeout."""
    env = {**os.environ, "PYTHONPATH": str(tree), **(env_extra or {})}
    env = {key: value for key, value in env.items() if value is not None}  # None in env_extra: unset (PYTHONDONTWRITEBYTECODE)
    check = subprocess.run([sys.executable, "-c", "import dtctl; print(dtctl.__file__)"], env=env, cwd=tempfile.gettempdir(),
                           capture_output=True, text=True)
    if not check.stdout.startswith(str(tree)):
        raise SystemExit(f"PYTHONPATH={tree} imports dtctl from {check.stdout.strip()}: cannot compare trees")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        # cwd outside both trees: with ``-c`` the current folder comes first on sys.path
        done = subprocess.run(command, env=env, cwd=tempfile.gettempdir(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        print(f"  (failed with {tree}: {done.stderr.decode(errors='replace').strip().splitlines()[-1:]})")
        return None
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _bytecode(folder: Path, label: str) -> dict:
    """Environment of a run *with bytecode*, as a pip-installed user has it: a private ``PYTHONPYCACHEPREFIX`` per tree.

    This machine sets ``PYTHONDONTWRITEBYTECODE=1``, so every run compiles each tree's source again;
    with the variable unset and a prefix of its own per tree (nothing written into the trees; one
    warm-up run fills it), a run reads the ``.pyc`` files as an installed dtctl would.
    """
    return {"PYTHONDONTWRITEBYTECODE": None, "PYTHONPYCACHEPREFIX": str(folder / f"pycache-{label}")}


def _instructions(command: list[str], tree: Path, env_extra: dict | None = None) -> int | None:
    """User-space instructions of ``command`` under valgrind (cachegrind, no cache simulation); None without valgrind.

    Unlike CPU seconds, the count does not depend on the machine's load (the interpreter's hash
    seed is fixed: ``PYTHONHASHSEED=0``); it leaves out the kernel's time (page faults, file
    reads), which is part of the CPU seconds of the other rows.
    """
    import re
    import shutil

    if shutil.which("valgrind") is None:
        return None
    env = {**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0", **(env_extra or {})}
    env = {key: value for key, value in env.items() if value is not None}
    done = subprocess.run(["valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null", *command], env=env,
                          cwd=tempfile.gettempdir(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    found = re.search(r"I\s+refs:\s+([\d,]+)", done.stderr)
    return int(found.group(1).replace(",", "")) if done.returncode == 0 and found else None


def instruction_rows(trees: list, one_state: Path, folder: Path, cold: dict) -> None:
    """Instructions of a cold ``dtctl analyze`` of the one-state case per tree, source compiled and with bytecode."""
    print("\ninstructions (valgrind, millions) of `dtctl analyze <one-state case>`, cold; ratio against this tree:")
    command = _dtctl("analyze", str(one_state))
    one_thread = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    counts = {}
    for label, tree in trees:
        pyc = _bytecode(folder, f"ir-{label}")
        _cpu_of(command, tree, 600, {**cold, **pyc})  # warm-up outside valgrind: writes the bytecode
        counts[label] = (_instructions(command, tree, {**cold, **one_thread}), _instructions(command, tree, {**cold, **one_thread, **pyc}))
    new = counts["new"]
    print("| tree | source compiled | with bytecode |\n| --- | --: | --: |")
    for label, tree in trees:
        cells = []
        for value, base in zip(counts[label], new):
            cells.append("valgrind not found" if value is None else
                         f"{value / 1e6:,.0f}" + (f" ({value / base:.2f}x)" if base and label != "new" else ""))
        print(f"| {tree} | {cells[0]} | {cells[1]} |")


def stack_chunk_rows(trees: list, one_state: Path) -> None:
    """Frame-stack chunks mapped by a cold ``dtctl analyze`` of the one-state case per tree (strace), and its page faults.

    CPython 3.11 maps a 16 KiB chunk (``mmap(NULL, 16384, ...)``) each time a call lands past
    the end of the thread's frame-stack chunk, and unmaps it when that call returns
    (https://github.com/python/cpython/issues/142183): counts the kernel's work that
    ``dtctl.cli.process.import_command_modules`` avoids.  Like the instructions, a figure the
    machine's load does not move; skipped where strace is not installed.
    """
    import re
    import resource
    import shutil

    print("\nframe-stack chunks (16 KiB mmap, strace) and minor page faults of `dtctl analyze <one-state case>`, cold:")
    if shutil.which("strace") is None:
        print("  strace not found: skipped")
        return
    print("| tree | chunks mapped | minor faults |\n| --- | --: | --: |")
    command = _dtctl("analyze", str(one_state))
    for label, tree in trees:
        env = {**os.environ, "PYTHONPATH": str(tree), "DTCTL_NO_DISK_CACHE": "1"}
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_minflt
        subprocess.run(command, env=env, cwd=tempfile.gettempdir(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        faults = resource.getrusage(resource.RUSAGE_CHILDREN).ru_minflt - before
        with tempfile.NamedTemporaryFile("r", suffix=".strace") as trace:
            subprocess.run(["strace", "-f", "-e", "trace=mmap", "-o", trace.name, *command], env=env, cwd=tempfile.gettempdir(),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            chunks = len(re.findall(r"mmap\(NULL, 16384,", trace.read()))
        print(f"| {tree} | {chunks:,} | {faults:,} |")


def _best(command, tree, repeat, timeout, env_extra=None):
    times = [_cpu_of(command, tree, timeout, env_extra) for _ in range(repeat)]
    ok = [t for t in times if t is not None]
    return min(ok) if ok else None


def _dtctl(*args: str) -> list[str]:
    return [sys.executable, "-c", "from dtctl.cli.main import main; main()", *args]


def _fmt(value, timeout):
    return f"not done in {timeout:.0f} s wall" if value is None else f"{value:.2f}"


def _round_ratios(olds: list, news: list) -> str:
    """The old / new ratios of the runs made in the same round (interleaved, so under the same load), summarized.

    The best-of-N ratio above compares two minima taken at different moments; these pair runs
    seconds apart, and their spread shows how far the machine moves the row within one run.
    """
    import statistics

    ratios = sorted(old / new for old, new in zip(olds, news) if old is not None and new)
    if not ratios:
        return "no complete round"
    met = sum(ratio >= ANALYZE_TARGET for ratio in ratios)
    return (f"per round {statistics.median(ratios):.2f}x median, {ratios[0]:.2f}-{ratios[-1]:.2f}x,"
            f" >= {ANALYZE_TARGET:g}x in {met} of {len(ratios)} rounds")


def _row(label, old, new, timeout):
    ratio = "" if old is None or new is None or new == 0 else f"{old / new:.1f}x"
    print(f"| {label} | {_fmt(old, timeout)} | {_fmt(new, timeout)} | {ratio} |", flush=True)


def import_budget(tree: Path, one_state: Path) -> None:
    """Print the heaviest imports of ``dtctl analyze`` (one-state case) and the forbidden ones."""
    # the console's process settings first (dtctl.cli.process: one BLAS thread, the lazy numpy submodules), as `dtctl` has them
    code = ("import os\nfor name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):\n    os.environ.setdefault(name, '1')\n"
            "from dtctl.cli.process import lazy_numpy_submodules\nlazy_numpy_submodules()\n"
            "from dtctl.cli.main import cli\nfrom dtctl.analysis import analyze\nfrom dtctl.case.loader import load_case\n"
            f"analyze(load_case({str(one_state)!r})).to_dict()\nfrom dtctl.cli.render import render_analysis\n"
            "import sys\nprint('\\n'.join(sorted(sys.modules)))")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", code], env=env, cwd=tempfile.gettempdir(), capture_output=True,
                          text=True)
    modules = set(done.stdout.split())
    rows = []
    for line in done.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[1].strip().isdigit() and not parts[2].startswith("   "):
            rows.append((int(parts[1]), parts[2].strip()))
    print("\nimport-time budget of `dtctl analyze <one-state case>` (cumulative, top-level imports):")
    for micros, name in sorted(rows, reverse=True)[:8]:
        print(f"  {micros / 1e6:6.3f} s  {name}")
    for name in FORBIDDEN_AT_ANALYZE:
        print(f"  {'FAIL' if name in modules else 'ok  '} {name} {'imported' if name in modules else 'not imported'}")


def output_rows() -> None:
    """CSV (former per-value formatter, new column-wise one), Parquet, of a 200,000 x 16 table."""
    import csv
    import io

    import numpy as np

    sys.path.insert(0, str(ROOT))
    from dtctl.sim.output import csv_chunks, parquet_bytes

    rng = np.random.default_rng(0)
    table = rng.standard_normal((200_001, 16))
    table[:, 0] = np.arange(table.shape[0])
    header = ["k"] + [f"c{i}" for i in range(15)]

    def former():
        lines = io.StringIO()
        writer = csv.writer(lines, lineterminator="\n")
        writer.writerow(header)
        for row in table:
            writer.writerow(["" if not np.isfinite(v) else repr(float(v)) if not float(v).is_integer() else int(v) for v in row])
        return lines.getvalue().encode()

    def timed(fn):
        start = time.process_time()
        out = fn()
        return time.process_time() - start, out

    old, old_bytes = timed(former)
    new, new_bytes = timed(lambda: b"".join(csv_chunks(header, table)))
    print(f"| write 200,000 x 16 signals, CSV | {old:.2f} | {new:.2f} | {old / new:.1f}x |")
    print(f"  (same bytes: {old_bytes == new_bytes})")
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        print("  (pyarrow not installed: no Parquet row)")
        return
    parquet_bytes(header, table[:10])  # warm the import
    pq, _ = timed(lambda: parquet_bytes(header, table))
    print(f"| write 200,000 x 16 signals, Parquet (new) vs former CSV | {old:.2f} | {pq:.2f} | {old / pq:.1f}x |")


SIMULATE_VS_WRITE = r"""
import json, sys, tempfile, time
from pathlib import Path
from dtctl.case.loader import load_case
from dtctl.sim.prepared import PreparedCase
from dtctl.sim.scenario import simulate
from dtctl.sim.output import write_scenario

text = Path(sys.argv[1]).read_text().replace("adaptive:     {controller: adaptive, plant: discrete, steps: 600}",
                                             "adaptive:     {controller: adaptive, plant: discrete, steps: %d}" % int(sys.argv[2]))
folder = Path(tempfile.mkdtemp())
(folder / "long.yaml").write_text(text)
prepared = PreparedCase.from_case(load_case(folder / "long.yaml"))
simulate(prepared.case, prepared.analysis, "adaptive", compiled=prepared.compiled, engine="numba")  # JIT or disk-cache load, writers' imports
write_scenario(simulate(prepared.case, prepared.analysis, "nominal", compiled=prepared.compiled, engine="numba"), folder, "warm", "parquet")
out = {}
start = time.process_time()
result = simulate(prepared.case, prepared.analysis, "adaptive", compiled=prepared.compiled, engine="numba")
out["simulate"] = time.process_time() - start
for fmt in ("parquet", "csv"):  # Parquet first: it does not reuse the memory the CSV's text freed
    start = time.process_time()
    path, _ = write_scenario(result, folder, "long", fmt)
    out[fmt] = time.process_time() - start
    out[fmt + "_bytes"] = path.stat().st_size
out["rows"] = int(result.batch.trajectories.y.shape[0])
out["columns"] = int(len(open(folder / "long-adaptive.csv").readline().split(",")))
print(json.dumps(out))
"""


def simulate_vs_write(steps: int = 200_000, repeat: int = 3) -> None:
    """``simulate`` of ch3-partial ``adaptive`` for ``steps`` samples on the kernel, then writing its signals (CPU s).

    Each of ``repeat`` fresh processes times the three steps once; the best of each is kept
    (the first large write of a process pays its page faults, which other jobs make noisy).
    """
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    rows = []
    for _ in range(repeat):
        done = subprocess.run([sys.executable, "-c", SIMULATE_VS_WRITE, str(ROOT / "cases" / "ch3-partial.yaml"), str(steps)], env=env,
                              cwd=tempfile.gettempdir(), capture_output=True, text=True)
        if done.returncode != 0:
            print(f"  (simulate vs write failed: {done.stderr.strip().splitlines()[-1:]})")
            return
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    row = {key: min(r[key] for r in rows) for key in ("simulate", "csv", "parquet")}
    row.update({key: rows[0][key] for key in ("rows", "columns", "csv_bytes", "parquet_bytes")})
    print(f"\n`simulate` (scenario.simulate on the kernel, warm) of {row['rows']:,} samples x {row['columns']} signals against writing them,"
          f" CPU s, best of {repeat} processes:")
    print("| step | CPU s | / simulate |\n| --- | --: | --: |")
    print(f"| simulate (run, recording, metrics, loop verdict) | {row['simulate']:.3f} | 1.0 |")
    for fmt in ("parquet", "csv"):
        print(f"| write {fmt} ({row[fmt + '_bytes'] / 1e6:.1f} MB) | {row[fmt]:.3f} | {row[fmt] / row['simulate']:.2f} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, default=Path("/work/main"), help="tree of the old code (PYTHONPATH)")
    parser.add_argument("--before", type=Path, default=None,
                        help="an older tree for the start-up rows, e.g. the issue's 'now' (/work/wt/old, e36341c): its own column and ratio")
    parser.add_argument("--repeat", type=int, default=3, help="runs per short row (best kept)")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds before an old command counts as '>'")
    parser.add_argument("--quick", action="store_true", help="start-up rows only")
    parser.add_argument("--instructions", action="store_true",
                        help="also count the instructions of a cold one-state analyze per tree under valgrind (load-independent; minutes)")
    args = parser.parse_args(argv)
    new_tree = ROOT
    multimode = ROOT / "cases" if (ROOT / "cases" / "flexlink-m2.yaml").exists() else ROOT / "cases" / "multimode"
    print(f"old: {args.old}   new: {new_tree}   python {sys.version.split()[0]}   load {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as folder:
        one = Path(folder) / "one-state.yaml"
        one.write_text(ONE_STATE)
        print("\n| CPU seconds | old | new | old / new |\n| --- | --- | --- | --- |")
        cold = {"DTCTL_NO_DISK_CACHE": "1"}  # this tree's analysis-result cache off (the old trees have none)
        cached = {"DTCTL_CACHE_DIR": str(Path(folder) / "cache")}  # a private cache, filled by a first call
        short = [
            ("import dtctl.cli.main", [sys.executable, "-c", "import dtctl.cli.main"], False),
            ("dtctl --help", _dtctl("--help"), False),
            ("dtctl analyze one-state", _dtctl("analyze", str(one)), True),
            ("dtctl analyze cases/ch2-full.yaml", _dtctl("analyze", str(ROOT / "cases" / "ch2-full.yaml")), True),
        ]
        if args.before is not None:
            print(f"(start-up rows of --before {args.before}: its CPU s / this tree's)")
        for label, command, analyze in short:
            # interleaved (old, new cold, each with bytecode, new cached, --before) x repeat, so that a change of the
            # machine's load falls on every column alike; the best of each column is kept
            pyc = {"old": _bytecode(Path(folder), "old"), "new": _bytecode(Path(folder), "new"), "before": _bytecode(Path(folder), "before")}
            # every tree cold (DTCTL_NO_DISK_CACHE=1): a tree with the analysis-result cache (such as /work/main) must not replay
            runs = [("old", args.old, cold), ("cold", new_tree, cold), ("old+pyc", args.old, {**cold, **pyc["old"]}),
                    ("cold+pyc", new_tree, {**cold, **pyc["new"]})]
            if analyze:
                _cpu_of(command, new_tree, args.timeout, cached)  # the first call computes and stores
                runs.append(("cached", new_tree, cached))
            if args.before is not None:
                runs += [("before", args.before, cold), ("before+pyc", args.before, {**cold, **pyc["before"]})]
            for name, tree, extra in runs:
                if name.endswith("+pyc"):
                    _cpu_of(command, tree, args.timeout, extra)  # warm-up: writes the tree's bytecode under its prefix
            if analyze:
                runs.append(("first", new_tree, "fresh"))  # an empty cache each time: computes, then stores
            times = {name: [] for name, _, _ in runs}
            for repeat in range(args.repeat):
                for name, tree, extra in runs:
                    if extra == "fresh":
                        extra = {"DTCTL_CACHE_DIR": str(Path(folder) / f"first-{label.split()[-1]}-{repeat}")}
                    times[name].append(_cpu_of(command, tree, args.timeout, extra))
            best = {name: min((t for t in found if t is not None), default=None) for name, found in times.items()}
            olds = [(label, best["old"])] + ([(f"{label} (--before)", best["before"])] if args.before is not None else [])
            for old_label, old in olds:
                _row(f"{old_label}{', cold (no result cache)' if analyze else ''}", old, best["cold"], args.timeout)
            pyc_olds = [(label, best["old+pyc"])] + ([(f"{label} (--before)", best["before+pyc"])] if args.before is not None else [])
            for old_label, old in pyc_olds:
                _row(f"{old_label}{', cold' if analyze else ''}, with bytecode (.pyc, as installed)", old, best["cold+pyc"], args.timeout)
            for old_label, old in olds if analyze else ():
                _row(f"{old_label}, cached (same command again)", old, best["cached"], args.timeout)
            if analyze:
                _row(f"{label}: first call on an empty cache (computes and stores) against cold", best["cold"], best["first"], args.timeout)
            if label == "dtctl analyze one-state":
                target, target_runs = best, times
        floor_imports = "import numpy, sympy, scipy.linalg, pydantic, rich.console, rich.table, yaml, click"
        one_thread = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        floor = _best([sys.executable, "-c", floor_imports], new_tree, args.repeat, args.timeout, one_thread)
        print(f"| floor: import numpy, sympy, scipy.linalg, pydantic, rich, yaml, click (what cold analyze uses; one BLAS thread) | | {_fmt(floor, 0)} | |")
        lazy_floor = _best([sys.executable, "-c", "from dtctl.cli.process import lazy_numpy_submodules\nlazy_numpy_submodules()\nimport gc\n"
                            "gc.disable()\n" + floor_imports], new_tree, args.repeat, args.timeout, one_thread)
        print(f"| floor with the console's settings (lazy numpy submodules, no collector) | | {_fmt(lazy_floor, 0)} | |")
        if not args.quick:
            long = [
                (f"analyze --free T --free beta1 {m}", _dtctl("analyze", str(multimode / f"{m}.yaml"), "--free", "T", "--free", "beta1"))
                for m in ("flexlink-m2", "flexlink-m3")
            ]
            long.append(("analyze --attraction flexlink-m3", _dtctl("analyze", str(multimode / "flexlink-m3.yaml"), "--attraction")))
            testbed = str(ROOT / "cases" / "flexlink-testbed.yaml")  # observer loops at rest (session 13; a tree before issue 15 refuses the case)
            long += [("analyze flexlink-testbed", _dtctl("analyze", testbed)),
                     ("analyze flexlink-testbed --free beta1", _dtctl("analyze", testbed, "--free", "beta1"))]
            for label, command in long:
                new = _cpu_of(command, new_tree, args.timeout, cold)
                old = _cpu_of(command, args.old, args.timeout)
                _row(label, old, new, args.timeout)
            output_rows()
            simulate_vs_write()
        references = [("old", args.old)] + ([("before", args.before)] if args.before is not None else [])
        print(f"\nissue 13 target: cold `dtctl analyze` of a one-state case at least {ANALYZE_TARGET:g}x less CPU than the issue's tree (e36341c)")
        for reference, tree in references:
            for suffix, what in (("", "source compiled each run"), ("+pyc", "with bytecode")):
                old, new = target[reference + suffix], target["cold" + suffix]
                ratio = None if old is None or not new else old / new
                verdict = "not measured" if ratio is None else f"{ratio:.2f}x ({'met' if ratio >= ANALYZE_TARGET else 'NOT met'} if {tree} is e36341c)"
                print(f"  {tree} / this tree, {what}: {verdict}; {_round_ratios(target_runs[reference + suffix], target_runs['cold' + suffix])}")
        help_cpu = _best(_dtctl("--help"), new_tree, args.repeat, args.timeout)
        print(f"\n`dtctl --help` budget {HELP_BUDGET_S} s: {'ok' if help_cpu is not None and help_cpu < HELP_BUDGET_S else 'FAIL'} ({_fmt(help_cpu, 0)} s CPU)")
        import_budget(new_tree, one)
        trees = [("old", args.old)] + ([("before", args.before)] if args.before is not None else []) + [("new", new_tree)]
        stack_chunk_rows(trees, one)
        if args.instructions:
            instruction_rows(trees, one, Path(folder), {"DTCTL_NO_DISK_CACHE": "1"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
