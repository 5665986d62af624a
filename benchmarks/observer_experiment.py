"""The acceptance experiment of issue 15 (run on demand): every observer / estimator option on the
emulated test-bed, Figures 6.9-6.11 (M_L-hat(0) = 0.1, 1.0, 1.5) x seeds 1, 2, 3, 7.

    python benchmarks/observer_experiment.py [option ...]

Prints one row per option: the final M_L-hat range over the 12 runs, the worst relative error to
0.55 kg, the worst max |e| over the quintic (k < 500) and over the run, the steady |e|.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from dtctl import analyze, load_case
from dtctl.numeric.compile import compile_model
from dtctl.observe.options import OPTIONS
from dtctl.observe.setup import run_observer_scenario

SEEDS = (1, 2, 3, 7)
INITIAL = (0.1, 1.0, 1.5)


def run_option(case, analysis, compiled, name, seeds=SEEDS, initial=INITIAL, scenario="fig6.9", steps=None):
    """One option through the engine (dtctl.sim.engine.run_batch with RunSpec.observer): one batch per seed."""
    observer, estimator = OPTIONS[name]
    return run_observer_scenario(case, analysis, compiled, scenario, observer, estimator, initial=initial, seeds=seeds, steps=steps)


def _max_error(result, start=0, stop=None):
    tr = result.trajectories
    return np.nanmax(np.abs(tr.y[start:stop] - tr.y_m[start:stop]), axis=0)


def summary(runs, truth=0.55, quintic=500):
    final = np.concatenate([r.trajectories.theta[-1, :, 0] for r in runs])
    stable = np.concatenate([r.stable for r in runs])
    max_q = np.concatenate([_max_error(r, 0, quintic) for r in runs])
    max_all = np.concatenate([r.max_error for r in runs])
    steady = np.concatenate([r.steady_state_error for r in runs])
    return {
        "stable": int(stable.sum()), "runs": stable.size,
        "final_min": float(np.nanmin(final)), "final_max": float(np.nanmax(final)),
        "worst_relative": float(np.nanmax(np.abs(final - truth)) / truth),
        "max_error_quintic": float(np.nanmax(max_q)), "max_error": float(np.nanmax(max_all)),
        "steady_error": float(np.nanmax(steady)),
    }


def main(argv):
    case = load_case("cases/flexlink-testbed.yaml")
    analysis = analyze(case)
    compiled = compile_model(analysis)
    names = argv or list(OPTIONS)
    for name in names:
        start = time.process_time()
        s = summary(run_option(case, analysis, compiled, name))
        cpu = time.process_time() - start
        print(f"{name:24s} stable {s['stable']}/{s['runs']}  ML-hat [{s['final_min']:+.4f}, {s['final_max']:+.4f}]  worst {100*s['worst_relative']:6.1f} %  "
              f"max|e| quintic {s['max_error_quintic']:.2e}  max|e| {s['max_error']:.2e}  steady {s['steady_error']:.2e}  cpu {cpu:.1f} s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
