"""Where a compiled loop's numba compilation goes, per loop and per function, old tree against this one.

Run from the repository root, on demand (never part of the test suite)::

    python benchmarks/bench_compile.py                    # the report's five loops and two observer loops, both trees: ~5-7 min CPU
    python benchmarks/bench_compile.py --plain            # the report's five loops only
    python benchmarks/bench_compile.py --quick            # flexlink.yaml fig4.5 only
    python benchmarks/bench_compile.py --old /work/main   # the tree to compare with (default: /work/main)

Each (tree, case) is one child process (``PYTHONPATH`` = the tree) with the disk cache off
(``DTCTL_NO_DISK_CACHE=1``: every loop is compiled, nothing loaded) and a private
``DTCTL_CACHE_DIR``.  The child runs the scenarios' first sample on ``--engine numba``
(``dtctl.sim.backend.run``), one scenario per distinct loop, in the order a report worker
would, and measures

* per loop: the CPU seconds (``time.process_time``) of that first run - the loop's
  compilation and the compilation of everything it calls that an earlier loop of the same
  process did not already compile (numba keeps compiled library functions per process);
* per function, from numba's compile events (``numba.core.event``, ``numba:compile``):
  the exclusive wall seconds of each compilation (its own time minus the nested
  compilations it triggered), summed over groups: ``model`` (the printed model functions
  ``_dt_*``), ``step`` (the step functions of ``dtctl.sim.step``), ``loop`` (the loop
  itself, which includes LLVM's optimisation of the whole linked module) and ``numba``
  (numba's own library implementations: array constructors, error messages, ...); and the
  LLVM share of the loop (``metadata["timers"]["llvm_lock"]``, which includes the callees').

The cases are the five loops of a cold ``dtctl report cases/*.yaml`` (benchmarks/results.md,
"Kernel disk cache"): ``flexlink.yaml`` fig4.5, ``flexlink-m1.yaml`` table4.1-m1 and its
``plant_case`` loops table4.1-m2 / -m3, ``flexlink-testbed.yaml`` fig6.9; and two observer loops,
each alone in its process as a cold ``simulate`` of it would compile it: the test-bed's EKF
(``fig6.9-ekf``) and ``ch3-output.yaml``'s ``nominal-ekf`` (an EKF on the map).  Ratios are old / new
within the run.  Results: benchmarks/results.md, "What a loop's compilation costs".
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = (
    ("cases/flexlink.yaml", ("fig4.5",)),
    ("cases/flexlink-m1.yaml", ("table4.1-m1", "table4.1-m2", "table4.1-m3")),
    ("cases/flexlink-testbed.yaml", ("fig6.9",)),
    ("cases/flexlink-testbed.yaml", ("fig6.9-ekf",)),
    ("cases/ch3-output.yaml", ("nominal-ekf",)),
)
"""(case, scenarios): one child process each; the last two are observer loops (the test-bed's EKF, the kernel's EKF on a map model)."""

CHILD = r"""
import json, sys, time
from dataclasses import replace
from numba.core import event
from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.numeric.compile import compile_model
from dtctl.sim.backend import run
from dtctl.sim.scenario import build_run, reference_function

stack, events = [], []


class Recorder(event.Listener):
    def on_start(self, ev):
        stack.append([ev.data["dispatcher"], time.perf_counter(), 0.0])

    def on_end(self, ev):
        dispatcher, start, nested = stack.pop()
        seconds = time.perf_counter() - start
        if stack:
            stack[-1][2] += seconds
        events.append((dispatcher, seconds - nested))


def group(dispatcher):
    function = dispatcher.py_func
    module = getattr(function, "__module__", None) or ""
    if function.__name__ == "loop":
        return "loop"
    if function.__name__.startswith("_dt_") or function.__name__.startswith("model_") or "dtctl_source" in function.__dict__:
        return "model"
    if module.startswith("numba") or module.startswith("numpy"):
        return "numba"
    return "step"


event.register("numba:compile", Recorder())
case = load_case(sys.argv[1])
analysis = analyze(case)
compiled = compile_model(analysis)
loops = []
for name in sys.argv[2:]:
    spec = replace(build_run(case, analysis, compiled, name), steps=1)
    events.clear()
    cpu = time.process_time()
    _, engine = run(spec, analysis, compiled, reference_function(case, spec), engine="numba")
    cpu = time.process_time() - cpu
    groups = {"model": 0.0, "step": 0.0, "loop": 0.0, "numba": 0.0}
    functions = {}
    llvm = 0.0
    for dispatcher, seconds in events:
        groups[group(dispatcher)] += seconds
        key = dispatcher.py_func.__name__
        functions[key] = functions.get(key, 0.0) + seconds
        if dispatcher.py_func.__name__ == "loop" and dispatcher.signatures:
            llvm = dispatcher.get_metadata(dispatcher.signatures[-1]).get("timers", {}).get("llvm_lock", 0.0)
    top = sorted(functions.items(), key=lambda item: -item[1])[:8]
    loops.append({"scenario": name, "engine": engine, "cpu": cpu, "groups": groups, "llvm": llvm, "compilations": len(events), "top": top})
print(json.dumps(loops))
"""


def _child(tree: Path, case: str, scenarios, cache: Path) -> list:
    env = {**os.environ, "PYTHONPATH": str(tree), "DTCTL_CACHE_DIR": str(cache), "DTCTL_NO_DISK_CACHE": "1"}
    done = subprocess.run([sys.executable, "-c", CHILD, str(ROOT / case), *scenarios], env=env, capture_output=True, text=True, cwd=tree,
                          timeout=1800)
    if done.returncode != 0:
        raise SystemExit(f"failed in {tree}: {case} {scenarios}\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="flexlink.yaml fig4.5 only")
    parser.add_argument("--old", default="/work/main", help="the tree to compare with (default /work/main)")
    parser.add_argument("--plain", action="store_true", help="the five loops without an observer only")
    args = parser.parse_args()
    cases = CASES[:1] if args.quick else CASES[:3] if args.plain else CASES
    trees = (("old", Path(args.old)), ("new", ROOT))
    results = {}
    with tempfile.TemporaryDirectory(prefix="dtctl-bench-compile-") as scratch:
        for case, scenarios in cases:
            for label, tree in trees:
                results[(label, case, scenarios)] = _child(tree, case, scenarios, Path(scratch) / label)
                for row in results[(label, case, scenarios)]:
                    print(f"{label} {case} {row['scenario']}: {row['cpu']:.2f} CPU s ({row['engine']})", file=sys.stderr, flush=True)
    print("| loop | old CPU s | new CPU s | old / new | new: loop (LLVM) / step / model / numba wall s | new compilations |")
    print("| --- | ---: | ---: | ---: | --- | ---: |")
    totals = [0.0, 0.0]
    for case, scenarios in cases:
        for old, new in zip(results[("old", case, scenarios)], results[("new", case, scenarios)]):
            totals[0] += old["cpu"]
            totals[1] += new["cpu"]
            g = new["groups"]
            print(f"| {Path(case).name} {new['scenario']} | {old['cpu']:.2f} | {new['cpu']:.2f} | {old['cpu'] / new['cpu']:.2f}x | "
                  f"{g['loop']:.2f} ({new['llvm']:.2f}) / {g['step']:.2f} / {g['model']:.2f} / {g['numba']:.2f} | {new['compilations']} |")
    print(f"| total | {totals[0]:.2f} | {totals[1]:.2f} | {totals[0] / totals[1]:.2f}x | | |")
    print()
    print("Old tree, per function (exclusive wall s, the eight largest of each loop):")
    for case, scenarios in cases:
        for row in results[("old", case, scenarios)]:
            print(f"- {Path(case).name} {row['scenario']}: " + ", ".join(f"{name} {seconds:.2f}" for name, seconds in row["top"]))
            g = row["groups"]
            print(f"  groups: loop {g['loop']:.2f} (LLVM {row['llvm']:.2f}), step {g['step']:.2f}, model {g['model']:.2f}, numba {g['numba']:.2f}")
    print("New tree, per function:")
    for case, scenarios in cases:
        for row in results[("new", case, scenarios)]:
            print(f"- {Path(case).name} {row['scenario']}: " + ", ".join(f"{name} {seconds:.2f}" for name, seconds in row["top"]))


if __name__ == "__main__":
    main()
