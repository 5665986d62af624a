"""The disk cache of the compiled kernels (issue 13 item 3): first against second ``simulate --engine numba``.

Run from the repository root, on demand (never part of the test suite)::

    python benchmarks/bench_jitcache.py            # ~3-6 min CPU on 2 cores
    python benchmarks/bench_jitcache.py --quick    # flexlink.yaml only

For each case (``cases/flexlink.yaml`` scenario fig4.5, ``cases/flexlink-testbed.yaml``
scenario fig6.9), in one session, each command a child process on an empty temporary cache
dir (``DTCTL_CACHE_DIR``):

* ``compile``: CPU seconds of building the kernel in a child process (``compile_kernel`` /
  the test-bed loop's first call on a one-step run), with ``DTCTL_NO_DISK_CACHE=1`` (today's
  in-memory JIT), then twice on the disk cache (first: compiles and writes; second: loads);
* ``simulate``: CPU seconds (user + system, ``getrusage(RUSAGE_CHILDREN)``) of the whole
  ``dtctl simulate CASE --scenario S --engine numba --json`` the same three ways.

The acceptance of the issue: a second ``simulate --engine numba`` spends under 1 s in
compilation.  Ratios are first / second within this run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = (("cases/flexlink.yaml", "fig4.5"), ("cases/flexlink-testbed.yaml", "fig6.9"))

COMPILE = """\
import json, sys, time
from dataclasses import replace
import numpy as np
from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.numeric.compile import compile_model
from dtctl.sim.scenario import build_run, reference_function
case = load_case(sys.argv[1]); analysis = analyze(case); compiled = compile_model(analysis)
spec = replace(build_run(case, analysis, compiled, sys.argv[2]), steps=1)
start = time.process_time()
if spec.plant == "testbed":
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled
    kernel = compile_testbed_kernel(analysis, compiled, np.float32 if spec.testbed.float32 else np.float64)
    run_testbed_compiled(spec, kernel, reference_function(case, spec))
else:
    from dtctl.sim.kernel import compile_kernel
    compile_kernel(analysis, compiled)
print(json.dumps({"cpu": time.process_time() - start}))
"""


def _child(args, env) -> tuple[float, str]:
    """(CPU seconds of the child, its stdout)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run(args, env=env, capture_output=True, text=True, cwd=ROOT, timeout=1800)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"failed: {' '.join(map(str, args))}\n{done.stderr[-2000:]}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), done.stdout


def _env(cache: Path, disk: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DTCTL_CACHE_DIR": str(cache)}
    env.pop("DTCTL_NO_DISK_CACHE", None)
    if not disk:
        env["DTCTL_NO_DISK_CACHE"] = "1"
    return env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="flexlink.yaml only")
    args = parser.parse_args()
    dtctl = [sys.executable, "-c", "from dtctl.cli.main import cli; cli()"]
    rows = []
    for case, scenario in CASES[:1] if args.quick else CASES:
        for what in ("compile", "simulate"):
            with tempfile.TemporaryDirectory(prefix="dtctl-bench-cache-") as cache, tempfile.TemporaryDirectory() as out:
                command = ([sys.executable, "-c", COMPILE, case, scenario] if what == "compile"
                           else [*dtctl, "simulate", case, "--scenario", scenario, "--engine", "numba", "--json", "--out", out])
                figures = {}
                for label, disk in (("no disk cache", False), ("first (cold cache)", True), ("second (warm cache)", True)):
                    cpu, stdout = _child(command, _env(Path(cache), disk))
                    figures[label] = json.loads(stdout.strip().splitlines()[-1])["cpu"] if what == "compile" else cpu
                    print(f"{case} {scenario} {what:8s} {label:20s} {figures[label]:7.2f} s CPU", flush=True)
                rows.append((case, scenario, what, figures))
    print()
    print("| case, scenario | measured | no disk cache | first (cold cache) | second (warm cache) | first / second |")
    print("| --- | --- | --- | --- | --- | --- |")
    for case, scenario, what, f in rows:
        first, second = f["first (cold cache)"], f["second (warm cache)"]
        name = "kernel compilation" if what == "compile" else "`simulate --engine numba` total"
        print(f"| {Path(case).name} {scenario} | {name} | {f['no disk cache']:.2f} s | {first:.2f} s | {second:.2f} s | {first / second:.1f}x |")


if __name__ == "__main__":
    main()
