"""The closed-loop rows of results.md, timed for an old tree and this one in one run (issue 12's acceptance).

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_vs_old.py --old /work/wt/old            # ~4 min on a busy 2-core machine
    PYTHONPATH=. python benchmarks/bench_vs_old.py --old /work/wt/old --steps 1000 --repeat 1   # a quick look

Each tree runs in its own subprocess (``PYTHONPATH=<tree>``, so each imports its
own ``dtctl``), the same script in ``--child`` mode: for both loops of
``bench_closed_loop.py`` (ch3-partial ``adaptive``, flexlink ``fig4.5``) it times
``run_batch`` (the numpy engine) and ``run_batch_compiled`` (the numba kernel, JIT
excluded: a 2-step warm-up first) at B = 1 and B = ``--batch`` (the plant's unknown
parameters perturbed by +-1 % per run, seeded), ``--steps`` samples, and prints JSON.
Timing: CPU seconds of the child (``time.process_time``), best of ``--repeat``; the
trees alternate row by row in ``--rounds`` rounds (load drifts on a shared
machine), the best over rounds is kept.  The metrics of old and new are compared
(a benchmark of a different computation is worthless).  The table goes to
``benchmarks/results_vs_old.md`` (overwritten).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOOPS = [
    ("ch3-partial adaptive", "cases/ch3-partial.yaml", "adaptive"),
    ("flexlink ZOH adaptive", "cases/flexlink.yaml", "fig4.5"),
]


def child(args) -> None:
    """Time every row in this interpreter's dtctl; print one JSON object."""
    import numpy as np

    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.engine import run_batch
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function

    rows = {}
    for label, file, scenario in LOOPS:
        if args.loops and not any(label.startswith(prefix) for prefix in args.loops.split(",")):
            continue
        case = load_case(ROOT / file)
        analysis = analyze(case)
        compiled = compile_model(analysis)
        kernel = compile_kernel(analysis, compiled) if "numba" in args.engines.split(",") else None

        def spec_of(batch, steps):
            spec = dataclasses.replace(build_run(case, analysis, compiled, scenario, batch=batch, record=False), steps=steps)
            if batch > 1:
                rng = np.random.default_rng(20240601)
                values = spec.plant_values.copy()
                values[:, compiled.unknown_index] *= 1.0 + rng.uniform(-0.01, 0.01, size=(batch, len(compiled.unknown_index)))
                spec = dataclasses.replace(spec, plant_values=values)
            return spec

        engines = {
            "numpy": lambda spec: run_batch(spec, compiled, reference_function(case, spec)),
            "numba": lambda spec: run_batch_compiled(spec, kernel, reference_function(case, spec)),
        }
        for engine, run in engines.items():
            if engine not in args.engines.split(","):
                continue
            run(spec_of(1, 2))  # warm-up (JIT, traces)
            for batch in (1, args.batch):
                spec = spec_of(batch, args.steps)
                best = None
                for _ in range(args.repeat):
                    cpu = time.process_time()
                    result = run(spec)
                    elapsed = time.process_time() - cpu
                    best = elapsed if best is None else min(best, elapsed)
                metrics = [float(np.nanmax(result.max_error)), float(np.nanmax(result.max_input)), int(result.stable.sum())]
                rows[f"{label}|{engine}|{batch}"] = {"cpu": best, "metrics": metrics}
    print(json.dumps(rows))


def run_child(tree: Path, args) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    command = [sys.executable, str(Path(__file__).resolve()), "--child", "--steps", str(args.steps),
               "--batch", str(args.batch), "--repeat", str(args.repeat), "--loops", args.loops, "--engines", args.engines]
    done = subprocess.run(command, env=env, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, default=Path("/work/wt/old"), help="the tree to compare with")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--batch", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3, help="timings per row in a child (the best is kept)")
    parser.add_argument("--rounds", type=int, default=1, help="old/new child pairs (the best over rounds is kept)")
    parser.add_argument("--loops", default="", help="comma-separated label prefixes (ch3, flexlink; default: both)")
    parser.add_argument("--engines", default="numpy,numba", help="comma-separated: numpy, numba")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--output", type=Path, default=ROOT / "benchmarks" / "results_vs_old.md")
    args = parser.parse_args(argv)
    if args.child:
        child(args)
        return 0

    start = time.perf_counter()
    load_start = os.getloadavg()
    best = {"old": {}, "new": {}}
    for _ in range(args.rounds):
        for name, tree in (("old", args.old.resolve()), ("new", ROOT)):
            for key, row in run_child(tree, args).items():
                if key not in best[name] or row["cpu"] < best[name][key]["cpu"]:
                    best[name][key] = row
    old_commit = subprocess.run(["git", "-C", str(args.old), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    new_commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    import numpy

    lines = [
        "# The closed-loop rows, old tree against this one (issue 12)",
        "",
        f"Machine: {datetime.date.today().isoformat()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {numpy.__version__}; load average {load_start[0]:.2f} at the start, "
        f"{os.getloadavg()[0]:.2f} at the end (a machine shared with other jobs: CPU time, best of {args.repeat} x {args.rounds}).",
        "",
        f"`PYTHONPATH=. python benchmarks/bench_vs_old.py --steps {args.steps} --batch {args.batch} --repeat {args.repeat} "
        f"--rounds {args.rounds}`: old = `{args.old}` ({old_commit}), new = this tree ({new_commit}); {args.steps} steps per run.",
        "",
        "| loop | engine | B | old CPU [s] | new CPU [s] | new / old | metrics: max rel. diff |",
        "| --- | --- | ---: | ---: | ---: | ---: | --- |",
    ]
    worst = 0.0
    for key, old in best["old"].items():
        new = best["new"][key]
        label, engine, batch = key.split("|")
        ratio = new["cpu"] / old["cpu"]
        worst = max(worst, ratio)
        same = f"{max(abs(a - b) / max(abs(a), 1e-300) for a, b in zip(old['metrics'], new['metrics'])):.1e}"
        lines.append(f"| {label} | {engine} | {batch} | {old['cpu']:.3f} | {new['cpu']:.3f} | {ratio:.2f} | {same} |")
    lines += ["", f"Worst new / old: {worst:.2f} (acceptance: every row within 10 %, i.e. <= 1.10). "
              f"Benchmark wall time {time.perf_counter() - start:.0f} s.", ""]
    text = "\n".join(lines)
    print(text)
    args.output.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
