"""The MIMO closed loop: the numpy loop against the numba kernel, per step, in one run (issue 17).

Run from the repository root (never part of the test suite)::

    DTCTL_CACHE_DIR=/tmp/bench-mimo-cache PYTHONPATH=. python benchmarks/bench_mimo.py   # ~3 min on 2 loaded cores

Cases and runs (B = 1, as ``dtctl simulate`` runs a scenario):

* ``cases/arm2-rigid.yaml`` (n = 4, m = 2): ``adaptive`` (RLS, Euler plant) and ``pd``, and
  the adaptive loop behind the zero-order hold (RK4, 10 substeps);
* ``cases/mimo/arm2-flexible.yaml`` (elbow link flexible, n = 6): ``adaptive-inside``.

For each: the numpy loop (``simulate_mimo``) on ``--numpy-steps`` steps, the kernel
(``simulate_mimo_compiled``) on ``--steps`` steps (the numpy loop's cost per step does not
depend on the horizon), their seconds per step and the ratio; the kernel's compilation
(``compile_mimo_kernel``: the first call compiles, or loads the disk cache) is reported
separately.  Check (a benchmark of another computation is worthless): the two engines'
trajectories over the numpy run's steps agree to 1e-11 of each signal's size (printed).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _check(a, b) -> float:
    """max |numpy - numba| / max(1, |signal|) over the numpy run's samples (the kernel ran longer)."""
    worst = 0.0
    for name in ("y", "x", "u", "theta"):
        left = getattr(a, name)
        right = getattr(b, name)[: left.shape[0]]
        if np.isfinite(left).any():
            scale = max(1.0, float(np.nanmax(np.abs(left))))
            worst = max(worst, float(np.nanmax(np.abs(left - right))) / scale)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--numpy-steps", type=int, default=400)
    parser.add_argument("--no-flexible", action="store_true", help="skip the elbow-flexible arm (10 s to load, 40 s to compile cold)")
    args = parser.parse_args()

    from dtctl.case.loader import load_case
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_batch import simulate_mimo
    from dtctl.sim.mimo_kernel import compile_mimo_kernel, simulate_mimo_compiled
    from dtctl.sim.mimo_scenario import compile_model_or_refuse, scenario_arguments

    runs = [("cases/arm2-rigid.yaml", "adaptive", None), ("cases/arm2-rigid.yaml", "pd", None), ("cases/arm2-rigid.yaml", "adaptive", "zoh")]
    if not args.no_flexible:
        runs.append(("cases/mimo/arm2-flexible.yaml", "adaptive-inside", None))
    prepared = {}
    rows = []
    for path, name, plant in runs:
        if path not in prepared:
            start = time.perf_counter()
            case = load_case(path)
            analysis = analyze_mimo(case, zero_dynamics=False)
            compiled = compile_model_or_refuse(case, analysis)
            load = time.perf_counter() - start
            start = time.perf_counter()
            kernel = compile_mimo_kernel(analysis, compiled)
            prepared[path] = (case, analysis, compiled, kernel)
            print(f"{path}: load + analysis {load:.1f} s, kernel {time.perf_counter() - start:.1f} s "
                  f"(codegen {kernel.codegen_seconds:.2f} s, jit or cache load {kernel.jit_seconds:.1f} s)", flush=True)
        case, analysis, compiled, kernel = prepared[path]
        kw = scenario_arguments(case, analysis, compiled, name)
        kw.pop("steps")
        references = kw.pop("references")
        if plant is not None:
            kw["plant"] = plant
        alpha = [channel.alpha for channel in analysis.tracking.channels]
        numpy_steps = args.numpy_steps // (10 if kw["plant"] == "zoh" else 1)
        start = time.perf_counter()
        a = simulate_mimo(compiled, alpha, references, numpy_steps, **kw)
        numpy_seconds = (time.perf_counter() - start) / numpy_steps
        simulate_mimo_compiled(compiled, kernel, alpha, references, 10, **kw)  # warm (the compiled loop is already built)
        start = time.perf_counter()
        b = simulate_mimo_compiled(compiled, kernel, alpha, references, args.steps, **kw)
        numba_seconds = (time.perf_counter() - start) / args.steps
        check = _check(a, b)
        rows.append((path.split("/")[-1], name, kw["plant"], numpy_seconds, numba_seconds, check))
        print(f"  {name} ({kw['plant']}): numpy {numpy_seconds * 1e3:.3f} ms/step, numba {numba_seconds * 1e6:.2f} us/step, "
              f"ratio {numpy_seconds / numba_seconds:.0f}, check {check:.1e} {'ok' if check <= 1e-11 else 'FAILED'}", flush=True)
    print("\n| case | run | plant | numpy ms/step | numba us/step | numpy/numba | check (max diff / size) |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: |")
    for case, name, plant, n_s, k_s, check in rows:
        print(f"| {case} | {name} | {plant} | {n_s * 1e3:.3f} | {k_s * 1e6:.2f} | {n_s / k_s:.0f} | {check:.1e} |")


if __name__ == "__main__":
    main()
