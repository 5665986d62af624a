"""The numpy MIMO loop's cost per step against the size of the case: the data of ``auto``'s cost model (issue 17).

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_mimo_cost.py               # about 2 min on 2 loaded cores
    PYTHONPATH=. python benchmarks/bench_mimo_cost.py --flexible2   # + the two-flexible-link arm (+1 min)

Cases: generated chains (:func:`dtctl.testing.mimo_cases.chain_case`: m channels of g integrators, n = m g states, the last
state of each channel x(k+1) = 0.5 x + th sin(x_1) + u_i + 0.2 u_(i+1), p unknowns th, outputs the
first states: relative degree g per channel, cheap model functions) and the shipped arms (rigid
n = 4, elbow-flexible n = 6, both flexible n = 8: the model functions grow with n).  For each:
the CPU seconds per step of ``simulate_mimo`` (B = 1, numpy) for the nominal and the adaptive
(RLS) controller on the discrete plant, and the rigid arm behind the ZOH, printed beside
:func:`dtctl.sim.mimo_kernel.numpy_seconds_per_step` (the model, whose constants were fitted to these rows) and their ratio.

Check: every run is stable (a benchmark of diverging runs times the guard, not the loop).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dtctl.testing.mimo_cases import chain_case


def per_step(compiled, alpha, arguments, references, steps: int, repeats: int = 3) -> float:
    from dtctl.sim.mimo_batch import simulate_mimo

    best = np.inf
    for _ in range(repeats):
        start = time.process_time()
        run = simulate_mimo(compiled, alpha, references, steps, **arguments)
        best = min(best, time.process_time() - start)
    if not run.stable.all():
        raise SystemExit(f"a benchmark run diverged ({arguments['controller']}, {arguments['plant']})")
    return best / steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--flexible2", action="store_true")
    args = parser.parse_args(argv)

    from dtctl.case.loader import load_case
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_kernel import loop_size, numpy_seconds_per_step
    from dtctl.sim.mimo_scenario import compile_model_or_refuse, scenario_arguments

    print(f"load average {os.getloadavg()[0]:.1f}, python {sys.version.split()[0]}")
    folder = Path(tempfile.mkdtemp(prefix="bench-mimo-cost-"))
    cases = []
    for m, g, p in ((2, 1, 1), (2, 2, 1), (2, 3, 1), (3, 2, 1), (4, 2, 1), (6, 2, 1), (4, 2, 4), (2, 2, 2)):
        path = folder / f"chain{m}x{g}p{p}.yaml"
        path.write_text(chain_case(m, g, p))
        cases.append((str(path), ("nominal", "adaptive"), ("discrete",)))
    cases += [("cases/arm2-rigid.yaml", ("nominal", "adaptive", "pd"), ("discrete", "zoh")), ("cases/mimo/arm2-flexible.yaml", ("adaptive-inside",), ("discrete",))]
    if args.flexible2:
        cases.append(("cases/mimo/arm2-flexible2.yaml", ("adaptive-inside",), ("discrete",)))
    print(f"{'case':<28} {'n':>2} {'m':>2} {'p':>2} {'run':<16} {'plant':<8} {'measured ms':>11} {'model ms':>9} {'model/measured':>14}")
    for path, scenarios, plants in cases:
        case = load_case(path)
        analysis = analyze_mimo(case, zero_dynamics=False)
        compiled = compile_model_or_refuse(case, analysis)
        alpha = [channel.alpha for channel in analysis.tracking.channels]
        for name in scenarios:
            arguments = scenario_arguments(case, analysis, compiled, name)
            arguments.pop("steps")
            references = arguments.pop("references")
            for plant in plants:
                arguments["plant"] = plant
                steps = args.steps // (10 if plant == "zoh" else 1)
                measured = per_step(compiled, alpha, arguments, references, steps)
                model = numpy_seconds_per_step(loop_size(compiled), arguments["controller"], plant, 10)
                print(f"{Path(path).stem:<28} {compiled.n:>2} {compiled.m:>2} {compiled.unknown_index.size:>2} {name:<16} {plant:<8} "
                      f"{1e3 * measured:11.3f} {1e3 * model:9.3f} {model / measured:14.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
