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

Three loops (``--loops``, default all): the kernel above, the test-bed kernel
(``cases/flexlink-testbed.yaml`` ``fig6.9``: float32 board, camera noise, RLS; session 8) and the
MIMO kernel (``cases/arm2-rigid.yaml`` ``adaptive``; session 8).  A tree before session 8
records every MIMO sample whatever ``--every`` (about 300 bytes a step for the arm, plus the
reference table over the horizon): ``--baseline-steps`` runs its MIMO row on a shorter horizon.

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
import inspect, json, resource, sys, time
from dataclasses import replace
from dtctl.case.loader import load_case

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
kind, steps, every, path, scenario = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
import numpy, sympy, scipy.linalg, numba  # noqa: E401 - what any simulate process holds
imports = status("VmRSS")
if kind == "kernel":  # the discrete/ZOH kernel (dtctl/sim/kernel.py)
    from dtctl.sim.prepared import PreparedCase
    from dtctl.sim.kernel import run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function
    prepared = PreparedCase.from_case(load_case(path))
    analysed = status("VmRSS")
    kernel = prepared.kernel()
    spec = replace(build_run(prepared.case, prepared.analysis, prepared.compiled, scenario, batch=1, record=every), steps=steps)
    jit_s = kernel.jit_seconds["serial"]
    def run():
        result = run_batch_compiled(spec, kernel, reference_function(prepared.case, spec))
        return (result.trajectories.x.shape[0] if result.trajectories is not None else 0), bool(result.stable[0])
elif kind == "testbed":  # the test-bed kernel (dtctl/sim/testbed_kernel.py), float32 board, camera noise
    from dtctl.analysis import analyze
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled
    case = load_case(path)
    analysis = analyze(case)
    compiled = compile_model(analysis)
    analysed = status("VmRSS")
    kernel = compile_testbed_kernel(analysis, compiled, numpy.float32)
    spec = replace(build_run(case, analysis, compiled, scenario, batch=1, record=every), steps=steps)
    run_testbed_compiled(replace(spec, steps=0), kernel, reference_function(case, spec))  # compiles or loads the loop
    jit_s = kernel.timings["jit_seconds"]
    def run():
        result = run_testbed_compiled(spec, kernel, reference_function(case, spec))
        return (result.trajectories.x.shape[0] if result.trajectories is not None else 0), bool(result.stable[0])
else:  # the MIMO kernel (dtctl/sim/mimo_kernel.py); a tree without record_every records every sample
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_batch import prepare_mimo
    from dtctl.sim.mimo_kernel import compile_mimo_kernel, simulate_mimo_compiled
    from dtctl.sim.mimo_scenario import compile_model_or_refuse, scenario_arguments
    case = load_case(path)
    analysis = analyze_mimo(case, zero_dynamics=False)
    compiled = compile_model_or_refuse(case, analysis)
    analysed = status("VmRSS")
    kernel = compile_mimo_kernel(analysis, compiled)
    arguments = scenario_arguments(case, analysis, compiled, scenario)
    arguments.pop("steps")
    references = arguments.pop("references")
    alpha = [channel.alpha for channel in analysis.tracking.channels]
    if "record_every" in inspect.signature(prepare_mimo).parameters:
        arguments["record_every"] = every
    jit_s = kernel.jit_seconds
    def run():
        result = simulate_mimo_compiled(compiled, kernel, alpha, references, steps, **arguments)
        return result.y.shape[0], bool(result.stable[0])
jit_peak, before = status("VmHWM"), status("VmRSS")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # reset the peak (VmHWM) to the current resident set: the run's own peak is measured
start = time.process_time()
rows, stable = run()
seconds = time.process_time() - start
print(json.dumps({"imports_mb": imports, "analysis_mb": analysed, "jit_s": jit_s, "jit_peak_mb": jit_peak, "before_mb": before, "run_peak_mb": status("VmHWM"), "rows": int(rows),
                  "stable": stable, "cpu_s": seconds}))
"""

LOOPS = {
    "kernel": ("cases/ch3-partial.yaml", "adaptive"),
    "testbed": ("cases/flexlink-testbed.yaml", "fig6.9"),
    "mimo": ("cases/arm2-rigid.yaml", "adaptive"),
}
"""Loop -> (case file, scenario) of its rows: the discrete/ZOH kernel, the test-bed kernel, the MIMO kernel."""


def measure(steps: int, every: int, cache: str | None = None, root: Path = ROOT, loop: str = "kernel") -> dict:
    """Peak resident memory of one child run (``cache``: a private DTCTL_CACHE_DIR; ``root``: the dtctl tree; ``loop``: a key of LOOPS)."""
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    if cache is not None:
        env["DTCTL_CACHE_DIR"] = cache
    case, scenario = LOOPS[loop]
    out = subprocess.run([sys.executable, "-c", CHILD, loop, str(steps), str(every), str(root / case), scenario],
                         capture_output=True, text=True, env=env, check=True, cwd=root)  # cwd: ``-c`` puts it first on sys.path
    return json.loads(out.stdout.strip().splitlines()[-1])


CLI_WRAPPER = r"""
import resource, subprocess, sys
done = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
if done.returncode != 0:
    raise SystemExit(done.stderr)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)
"""


def measure_cli(steps: int, every: int, folder: str, root: Path = ROOT, loop: str = "kernel") -> float:
    """Maximum resident set (MiB) of ``dtctl simulate --steps --record-every`` on the kernel (``root``: the dtctl tree; ``loop``: a key of LOOPS)."""
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    case, scenario = LOOPS[loop]
    command = [sys.executable, "-m", "dtctl", "simulate", str(root / case), "--scenario", scenario,
               "--steps", str(steps), "--record-every", str(every), "--engine", "numba", "--json", "--out", folder]
    out = subprocess.run([sys.executable, "-c", CLI_WRAPPER, *command], capture_output=True, text=True, env=env, check=True, cwd=root)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    """Print the rows; 0 when every long run stays under the limit."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000_000)
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("--cli", action="store_true", help="also measure the command line (dtctl simulate --steps --record-every)")
    parser.add_argument("--cold", action="store_true", help="also run the long row on an empty private kernel cache (adds a JIT, ~60 s)")
    parser.add_argument("--baseline", type=Path, metavar="TREE",
                        help="also measure the long row (and with --cli the command) on another dtctl tree, e.g. /work/main (its kernel cache warmed first)")
    parser.add_argument("--loops", nargs="+", choices=list(LOOPS), default=list(LOOPS),
                        help="the loops measured: the kernel (ch3-partial), the test-bed kernel (flexlink-testbed fig6.9), the MIMO kernel (arm2-rigid)")
    parser.add_argument("--baseline-steps", type=int, default=None, metavar="N",
                        help="the baseline's MIMO row at N steps (a tree that records every MIMO sample needs about 300 bytes a step)")
    args = parser.parse_args(argv)
    rows, longs = [], []
    for loop in args.loops:
        name = "" if loop == "kernel" else f"{loop}: "
        setup = measure(10, args.every, loop=loop)  # fills the kernel cache if it was not
        long = measure(args.steps, args.every, loop=loop)
        rows += [(f"{name}10 steps (warm cache)", setup, 10), (f"{name}record every {args.every} (warm cache)", long, args.steps)]
        longs.append(long)
        if args.baseline is not None:
            measure(10, args.every, root=args.baseline, loop=loop)  # fills the baseline's kernel cache (its loop source differs)
            steps = args.baseline_steps if loop == "mimo" and args.baseline_steps else args.steps
            rows.append((f"{name}baseline {args.baseline}: record every {args.every} (warm cache)", measure(steps, args.every, root=args.baseline, loop=loop), steps))
    if args.cold and "kernel" in args.loops:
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
        for loop in args.loops:
            trees = [("", ROOT)]
            if args.baseline is not None and loop != "mimo":  # a tree before this change refuses --steps/--record-every for several inputs
                trees.append((f"baseline {args.baseline}: ", args.baseline))
            for label, root in trees:
                with tempfile.TemporaryDirectory() as folder:
                    peak = measure_cli(args.steps, args.every, folder, root, loop)
                print(f"| {label}`dtctl simulate {LOOPS[loop][0]} --steps {args.steps} --record-every {args.every} --engine numba` (warm cache) | {args.steps:,} | "
                      f"{args.steps // args.every + 1:,} | | | | {_size(peak)} (max resident, whole command) | | | |")
    ok = True
    for loop, long in zip(args.loops, longs):
        fits = long["run_peak_mb"] * MB_PER_MIB < LIMIT_MB
        ok = ok and fits
        print(f"{loop}: the horizon costs {_size(long['run_peak_mb'] - long['before_mb'])} at its peak; "
              f"limit {LIMIT_MB} MB (10^6 bytes) for the run: {'ok' if fits else 'EXCEEDED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
