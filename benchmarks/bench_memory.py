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

Three figures per run (``/proc/self/status``): the resident set before the run, the peak during the
run (``VmHWM`` after resetting it through ``/proc/self/clear_refs``), and the peak of the JIT before
it (LLVM's working memory; a disk-cached kernel would not have it);
* ``long, every sample`` is not run: at 10,000,000 rows of x, y, u, theta, y_m it would be
  about 1.3 GB (the issue's 2.4 GB at 2,000,000 steps was before decimation and with more signals).

The acceptance: the long run's peak under 300 MB.  A third row is a what-if: the same run with
the kernel's reference table filled in chunks of 65,536 samples (``_reference_table`` replaced in
the child only; the change proposed for ``dtctl/sim/kernel.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT_MB = 300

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
steps, every, chunked = int(sys.argv[1]), int(sys.argv[2]), sys.argv[4] == "1"
if chunked:  # what-if: the reference table filled in chunks (the proposed change to sim/kernel.py, not in it yet)
    import numpy as np
    import dtctl.sim.kernel as K

    def _chunked_table(reference_values, B, length, chunk=1 << 16):
        first = np.asarray(reference_values(np.arange(min(chunk, length))), dtype=np.float64)
        shared = B > 1 and first.strides[0] == 0
        table = np.empty((1 if shared else B, length))
        for start in range(0, length, chunk):
            part = first if start == 0 else np.asarray(reference_values(np.arange(start, min(start + chunk, length))), dtype=np.float64)
            table[:, start : start + part.shape[1]] = part[:1] if shared else part
        return table, (np.zeros(B, dtype=np.int64) if shared else np.arange(B, dtype=np.int64))

    K._reference_table = _chunked_table
prepared = PreparedCase.from_case(load_case(sys.argv[3]))
kernel = prepared.kernel()
spec = replace(build_run(prepared.case, prepared.analysis, prepared.compiled, "adaptive", batch=1, record=every), steps=steps)
jit_peak, before = status("VmHWM"), status("VmRSS")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # reset the peak (VmHWM) to the current resident set: the run's own peak is measured
start = time.process_time()
result = run_batch_compiled(spec, kernel, reference_function(prepared.case, spec))
seconds = time.process_time() - start
rows = result.trajectories.x.shape[0] if result.trajectories is not None else 0
print(json.dumps({"jit_peak_mb": jit_peak, "before_mb": before, "run_peak_mb": status("VmHWM"), "rows": int(rows),
                  "stable": bool(result.stable[0]), "cpu_s": seconds}))
"""


def measure(steps: int, every: int, chunked: bool = False) -> dict:
    """Peak resident memory of one child run."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", CHILD, str(steps), str(every), str(ROOT / "cases" / "ch3-partial.yaml"), "1" if chunked else "0"],
                         capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    """Print both rows; 0 when the long run stays under the limit."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000_000)
    parser.add_argument("--every", type=int, default=1000)
    args = parser.parse_args(argv)
    setup = measure(10, args.every)
    long = measure(args.steps, args.every)
    what_if = measure(args.steps, args.every, chunked=True)
    print("| run | samples | recorded rows | resident before the run | peak during the run | peak of the JIT (earlier) | run CPU |")
    print("| --- | --: | --: | --: | --: | --: | --: |")
    for label, row, steps in (("10 steps", setup, 10), (f"record every {args.every}", long, args.steps),
                              (f"record every {args.every}, reference table in chunks (what-if)", what_if, args.steps)):
        print(f"| {label} | {steps:,} | {row['rows']:,} | {row['before_mb']:.0f} MB | {row['run_peak_mb']:.0f} MB | {row['jit_peak_mb']:.0f} MB | {row['cpu_s']:.1f} s |")
    ok = long["run_peak_mb"] < LIMIT_MB
    print(f"the horizon costs {long['run_peak_mb'] - long['before_mb']:.0f} MB at its peak; limit {LIMIT_MB} MB for the run: {'ok' if ok else 'EXCEEDED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
