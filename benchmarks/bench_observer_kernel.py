"""The observer scenarios of cases/flexlink-testbed.yaml on the numpy engine and the test-bed kernel (issue 15).

Run from the repository root, on demand (never part of the test suite)::

    python benchmarks/bench_observer_kernel.py               # ~1 min CPU on 2 cores
    python benchmarks/bench_observer_kernel.py --steps 300   # shorter runs

For each option (``fig6.9-ekf``, ``-joint``, ``-luenberger``, ``-filtered-rls`` and ``fig6.9``
without an observer) the CPU time (``time.process_time``) of one run on each engine, in this
process, the kernel's compile (or disk-cache load) excluded (a warm-up run first), and the
ratio numpy / kernel; the metrics' largest relative difference is printed beside them (the
kernel's tanh is numba's: docs/observers.md).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OPTIONS = ("fig6.9", "fig6.9-filtered-rls", "fig6.9-luenberger", "fig6.9-ekf", "fig6.9-joint")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=700)
    args = parser.parse_args()

    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled

    case = load_case(ROOT / "cases" / "flexlink-testbed.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    print(f"{'scenario':22s} {'numpy s':>9s} {'kernel s':>9s} {'ratio':>8s} {'metrics rel. diff':>18s}")
    for name in OPTIONS:
        spec = replace(build_run(case, analysis, compiled, name), steps=args.steps)
        reference = reference_function(case, spec)
        kernel = compile_testbed_kernel(analysis, compiled, np.float32, spec.observer.model if spec.observer is not None else None)
        run_testbed_compiled(replace(spec, steps=1), kernel, reference, compiled=compiled)  # compile or load
        start = time.process_time()
        numpy_run = run_batch(spec, compiled, reference)
        numpy_seconds = time.process_time() - start
        start = time.process_time()
        kernel_run = run_testbed_compiled(spec, kernel, reference, compiled=compiled)
        kernel_seconds = time.process_time() - start
        diff = max(
            float(np.max(np.abs(getattr(kernel_run, f) - getattr(numpy_run, f)) / np.abs(getattr(numpy_run, f))))
            for f in ("max_error", "steady_state_error", "max_input", "estimation_error") if getattr(numpy_run, f) is not None
        )
        print(f"{name:22s} {numpy_seconds:9.3f} {kernel_seconds:9.4f} {numpy_seconds / max(kernel_seconds, 1e-9):8.0f} {diff:18.1e}")


if __name__ == "__main__":
    main()
