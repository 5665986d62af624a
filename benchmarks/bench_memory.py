"""Resident memory of a long single run with decimated recording (issue 13 item 6).

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_memory.py                    # 10,000,000 steps, ~1 min
    PYTHONPATH=. python benchmarks/bench_memory.py --steps 1000000 --every 100

Each measurement runs in a fresh child process (``resource.getrusage(RUSAGE_SELF).ru_maxrss``,
the peak resident set, at its end): ``cases/ch3-partial.yaml`` scenario ``adaptive`` on the
compiled kernel, B = 1,

* ``10 steps``: load, analyze, compile, JIT and a 10-step run: the floor of the process;
* ``record every N``: the same with ``--steps`` (10,000,000) samples, recording every ``--every``
  (1000) samples (``RunSpec.record = N``): 10,001 recorded rows.

Figures per run (``/proc/self/status``): the resident set after the imports (numpy, sympy,
scipy.linalg, numba), after the analysis, and before the run (the kernel loaded or compiled), the
peak during the run (``VmHWM`` after resetting it through ``/proc/self/clear_refs``), and the peak
before it (the JIT's working memory, when the kernel was compiled);
* ``long, every sample`` is not run: at 10,000,000 rows of x, y, u, theta, y_m it would be
  about 1.3 GB (the issue's 2.4 GB at 2,000,000 steps was before decimation and with more signals).

The long run is measured twice: with the kernel in the disk cache (``~/.cache/dtctl`` or
``$DTCTL_CACHE_DIR``, filled by the first row if it was not), and with an empty private cache
(``--cold``: the kernel is compiled in the child, LLVM's passes included), and, on another empty
cache, the protocol "compile in a short process, run in a new one" (a 10-step child fills the cache,
the long run's child loads the machine code).

``--baseline TREE`` adds the long row (and the command line) on another tree, e.g. ``/work/main``:
before and after in one run, on the same machine and load.

``--cli`` adds the command line itself: ``dtctl simulate cases/ch3-partial.yaml --scenario adaptive
--steps N --record-every M --engine numba --json`` in a child, its maximum resident set from
``getrusage(RUSAGE_CHILDREN)`` of a wrapper process that runs nothing else.
Sizes are printed twice: MiB (``/proc`` counts kB = KiB: kB / 1024) and MB (10^6 bytes,
1 MiB = 1.048576 MB).

The acceptance: the long run's peak under 300 MB = 300 * 10^6 bytes (286 MiB).  Since session 5 the
kernel's reference table is filled in chunks of ``REFERENCE_CHUNK`` samples; before, one evaluation
over the horizon took about 64 bytes a sample of temporaries (610 MB at 10,000,000 steps).  Since
session 7 the loop runs over windows of ``REFERENCE_WINDOW`` steps, each with its own table of
``window + g`` samples (``dtctl/sim/kernel.py: run_batch_compiled``): the 80 MB table over the horizon
is gone, and the run's peak is the process before it plus the recorded rows.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT_MB = 300
"""The limit, in 10^6 bytes."""
MB_PER_MIB = 1.048576


def _size(mib: float) -> str:
    """``"293 MiB = 307 MB"``: a /proc size in MiB and in 10^6 bytes."""
    return f"{mib:.0f} MiB = {mib * MB_PER_MIB:.0f} MB"

CHILD = r"""
import json, resource, sys, time
from dataclasses import replace
from dtctl.case.loader import load_case
from dtctl.sim.prepared import PreparedCase
from dtctl.sim.kernel import run_batch_compiled
from dtctl.sim.scenario import build_run, reference_function

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
steps, every = int(sys.argv[1]), int(sys.argv[2])
import numpy, sympy, scipy.linalg, numba  # noqa: E401 - what any simulate process holds
imports = status("VmRSS")
prepared = PreparedCase.from_case(load_case(sys.argv[3]))
analysed = status("VmRSS")
kernel = prepared.kernel()
spec = replace(build_run(prepared.case, prepared.analysis, prepared.compiled, "adaptive", batch=1, record=every), steps=steps)
jit_peak, before = status("VmHWM"), status("VmRSS")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # reset the peak (VmHWM) to the current resident set: the run's own peak is measured
start = time.process_time()
result = run_batch_compiled(spec, kernel, reference_function(prepared.case, spec))
seconds = time.process_time() - start
rows = result.trajectories.x.shape[0] if result.trajectories is not None else 0
print(json.dumps({"imports_mb": imports, "analysis_mb": analysed, "jit_s": kernel.jit_seconds["serial"], "jit_peak_mb": jit_peak, "before_mb": before, "run_peak_mb": status("VmHWM"), "rows": int(rows),
                  "stable": bool(result.stable[0]), "cpu_s": seconds}))
"""


def measure(steps: int, every: int, cache: str | None = None, root: Path = ROOT) -> dict:
    """Peak resident memory of one child run (``cache``: a private DTCTL_CACHE_DIR; ``root``: the dtctl tree)."""
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    if cache is not None:
        env["DTCTL_CACHE_DIR"] = cache
    out = subprocess.run([sys.executable, "-c", CHILD, str(steps), str(every), str(root / "cases" / "ch3-partial.yaml")],
                         capture_output=True, text=True, env=env, check=True, cwd=root)  # cwd: ``-c`` puts it first on sys.path
    return json.loads(out.stdout.strip().splitlines()[-1])


CLI_WRAPPER = r"""
import resource, subprocess, sys
done = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
if done.returncode != 0:
    raise SystemExit(done.stderr)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)
"""


def measure_cli(steps: int, every: int, folder: str, root: Path = ROOT) -> float:
    """Maximum resident set (MiB) of ``dtctl simulate --steps --record-every`` on the kernel (``root``: the dtctl tree)."""
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    command = [sys.executable, "-m", "dtctl", "simulate", str(root / "cases" / "ch3-partial.yaml"), "--scenario", "adaptive",
               "--steps", str(steps), "--record-every", str(every), "--engine", "numba", "--json", "--out", folder]
    out = subprocess.run([sys.executable, "-c", CLI_WRAPPER, *command], capture_output=True, text=True, env=env, check=True, cwd=root)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    """Print both rows; 0 when the long run stays under the limit."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000_000)
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("--cli", action="store_true", help="also measure the command line (dtctl simulate --steps --record-every)")
    parser.add_argument("--cold", action="store_true", help="also run the long row on an empty private kernel cache (adds a JIT, ~60 s)")
    parser.add_argument("--baseline", type=Path, metavar="TREE",
                        help="also measure the long row (and with --cli the command) on another dtctl tree, e.g. /work/main (its kernel cache warmed first)")
    args = parser.parse_args(argv)
    setup = measure(10, args.every)
    long = measure(args.steps, args.every)
    rows = [("10 steps (warm cache)", setup, 10), (f"record every {args.every} (warm cache)", long, args.steps)]
    if args.baseline is not None:
        measure(10, args.every, root=args.baseline)  # fills the baseline's kernel cache (its loop source differs)
        rows.append((f"baseline {args.baseline}: record every {args.every} (warm cache)", measure(args.steps, args.every, root=args.baseline), args.steps))
    if args.cold:
        with tempfile.TemporaryDirectory() as cache:
            rows.append((f"record every {args.every} (empty cache: JIT in the process)", measure(args.steps, args.every, cache), args.steps))
        with tempfile.TemporaryDirectory() as cache:  # what a compile in a short child process would give
            rows.append(("empty cache, step 1: a 10-step child compiles (fills the cache)", measure(10, args.every, cache), 10))
            rows.append((f"empty cache, step 2: record every {args.every} in a new process (loads)", measure(args.steps, args.every, cache), args.steps))
    print("| run | samples | recorded rows | after imports | after analysis | before the run | peak during the run | peak before (JIT) | kernel load/JIT | run CPU |")
    print("| --- | --: | --: | --: | --: | --: | --: | --: | --: | --: |")
    for label, row, steps in rows:
        print(f"| {label} | {steps:,} | {row['rows']:,} | {_size(row['imports_mb'])} | {_size(row['analysis_mb'])} | {_size(row['before_mb'])} "
              f"| {_size(row['run_peak_mb'])} | {_size(row['jit_peak_mb'])} | {row['jit_s']:.1f} s | {row['cpu_s']:.1f} s |")
    if args.cli:
        for label, root in [("", ROOT)] + ([(f"baseline {args.baseline}: ", args.baseline)] if args.baseline is not None else []):
            with tempfile.TemporaryDirectory() as folder:
                peak = measure_cli(args.steps, args.every, folder, root)
            print(f"| {label}`dtctl simulate --steps {args.steps} --record-every {args.every} --engine numba` (warm cache) | {args.steps:,} | "
                  f"{args.steps // args.every + 1:,} | | | | {_size(peak)} (max resident, whole command) | | | |")
    ok = long["run_peak_mb"] * MB_PER_MIB < LIMIT_MB
    print(f"the horizon costs {_size(long['run_peak_mb'] - long['before_mb'])} at its peak; "
          f"limit {LIMIT_MB} MB (10^6 bytes) for the run: {'ok' if ok else 'EXCEEDED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
