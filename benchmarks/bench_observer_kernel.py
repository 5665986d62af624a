"""The observer scenarios of cases/flexlink-testbed.yaml on the numpy engine and the test-bed kernel (issue 15).

Run from the repository root, on demand (never part of the test suite)::

    python benchmarks/bench_observer_kernel.py               # ~1 min CPU on 2 cores
    python benchmarks/bench_observer_kernel.py --steps 300   # shorter runs
    python benchmarks/bench_observer_kernel.py --only output # ch3-output only (y = x3 + x4 measured)
    python benchmarks/bench_observer_kernel.py --only plant-case --steps 400   # observers on a plant_case

For each option (``fig6.9-ekf``, ``-joint``, ``-luenberger``, ``-filtered-rls`` and ``fig6.9``
without an observer) the CPU time (``time.process_time``) of one run on each engine, in this
process, the kernel's compile (or disk-cache load) excluded (a warm-up run first), and the
ratio numpy / kernel; the metrics' largest relative difference is printed beside them (the
kernel's tanh is numba's: docs/observers.md).  Then the same for the observers of
cases/ch3-output.yaml, which measure the output y = x3 + x4 only, on the plain kernel
(``sim/kernel.py``; the case's 600 samples).  Then (issue 13 item 2) the joint EKF and the EKF +
RLS, measuring x1 and x3, on cases/flexlink-m1.yaml's Table 4.1 runs against the two- and three-mode
plant cases (``plant_case``, ZOH) on the plain kernel, with the largest absolute difference of the
trajectories u, x, x_hat and theta beside the metrics'.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OPTIONS = ("fig6.9", "fig6.9-filtered-rls", "fig6.9-luenberger", "fig6.9-ekf", "fig6.9-joint")
OUTPUT_OPTIONS = ("adaptive", "nominal-luenberger", "nominal-ekf", "adaptive-joint")
"""cases/ch3-output.yaml: full state (no observer), then the observers on y."""


def _row(name, numpy_seconds, kernel_seconds, numpy_run, kernel_run) -> str:
    diff = max(
        float(np.max(np.abs(getattr(kernel_run, f) - getattr(numpy_run, f)) / np.maximum(np.abs(getattr(numpy_run, f)), 1e-300)))
        for f in ("max_error", "steady_state_error", "max_input", "estimation_error") if getattr(numpy_run, f) is not None
    )
    return f"{name:22s} {numpy_seconds:9.3f} {kernel_seconds:9.4f} {numpy_seconds / max(kernel_seconds, 1e-9):8.0f} {diff:18.1e}"


def _timed(function, *args, **kwargs):
    start = time.process_time()
    result = function(*args, **kwargs)
    return result, time.process_time() - start


def output_feedback() -> None:
    """cases/ch3-output.yaml's scenarios on numpy and the plain kernel (every observer measures y = C x)."""
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.engine import run_batch
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function

    case = load_case(ROOT / "cases" / "ch3-output.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    kernel = compile_kernel(analysis, compiled)
    print(f"{'ch3-output':22s} {'numpy s':>9s} {'kernel s':>9s} {'ratio':>8s} {'metrics rel. diff':>18s}")
    for name in OUTPUT_OPTIONS:
        spec = build_run(case, analysis, compiled, name)
        reference = reference_function(case, spec)
        run_batch_compiled(replace(spec, steps=1), kernel, reference, compiled=compiled)  # compile or load
        numpy_run, numpy_seconds = _timed(run_batch, spec, compiled, reference)
        kernel_run, kernel_seconds = _timed(run_batch_compiled, spec, kernel, reference, compiled=compiled)
        print(_row(name, numpy_seconds, kernel_seconds, numpy_run, kernel_run))


def plant_case_observers(steps: int) -> None:
    """Observers with a plant from another case file: cases/flexlink-m1.yaml's m = 1 controller on the m = 2, 3 plants."""
    from dtctl import analyze, load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.observe.setup import observer_setup
    from dtctl.observe.spec import EstimatorOptions, ObserverOptions
    from dtctl.sim.engine import run_batch
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function

    case = load_case(ROOT / "cases" / "flexlink-m1.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    kernel = compile_kernel(analysis, compiled)
    noise = {"measured": ("x1", "x3"), "model": "zoh", "Q": (1e-14, 1e-9, 1e-14, 1e-9), "R": (1e-12, 1e-12), "P0": 1e-10}  # test_observe_loop's joint EKF
    observers = {"joint": (ObserverOptions(type="joint-ekf", parameter_P0=1.0, **noise), EstimatorOptions(type="none")),
                 "ekf+rls": (ObserverOptions(type="ekf", **noise), EstimatorOptions(type="rls"))}
    print(f"{'flexlink-m1 plant_case':22s} {'numpy s':>9s} {'kernel s':>9s} {'ratio':>8s} {'metrics rel. diff':>18s}   max |numba - numpy|")
    for name in ("table4.1-m2", "table4.1-m3"):
        for label, (observer, estimation) in observers.items():
            spec = replace(build_run(case, analysis, compiled, name), steps=steps)
            spec = replace(spec, observer=observer_setup(analysis, compiled, observer, estimation, substeps=spec.substeps))
            reference = reference_function(case, spec)
            run_batch_compiled(replace(spec, steps=1), kernel, reference, compiled=compiled)  # compile or load
            numpy_run, numpy_seconds = _timed(run_batch, spec, compiled, reference)
            kernel_run, kernel_seconds = _timed(run_batch_compiled, spec, kernel, reference, compiled=compiled)
            a, b = numpy_run.trajectories, kernel_run.trajectories
            traces = "  ".join(f"{f} {float(np.nanmax(np.abs(getattr(a, f) - getattr(b, f)))):.1e}" for f in ("u", "x", "x_hat", "theta"))
            print(_row(f"{name[-2:]} {label}", numpy_seconds, kernel_seconds, numpy_run, kernel_run), f"  {traces} (max |u| {float(np.nanmax(np.abs(a.u))):.2f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=700)
    parser.add_argument("--only", choices=("all", "testbed", "output", "plant-case"), default="all")
    args = parser.parse_args()
    if args.only in ("all", "plant-case"):
        plant_case_observers(args.steps)
    if args.only in ("all", "output"):
        output_feedback()
    if args.only in ("output", "plant-case"):
        return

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
        numpy_run, numpy_seconds = _timed(run_batch, spec, compiled, reference)
        kernel_run, kernel_seconds = _timed(run_testbed_compiled, spec, kernel, reference, compiled=compiled)
        print(_row(name, numpy_seconds, kernel_seconds, numpy_run, kernel_run))

if __name__ == "__main__":
    main()
