"""Time per step of the generated C controller against the numba kernel and the numpy engine (B = 1).

Run from the repository root, on demand (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_c.py               # about 1 min of CPU
    PYTHONPATH=. python benchmarks/bench_c.py --steps 500   # a quick look
    PYTHONPATH=. python benchmarks/bench_c.py --observers --steps 300 --native-steps 20000   # issue 15's observers

Loops (``--steps`` samples each, B = 1):

* ``ch3-partial`` / ``adaptive``: discrete plant, affine law, RLS with r = p = 4;
* ``flexlink`` / ``fig4.5``: the flexible link behind a ZOH (RK4, 10 substeps), RLS r = 2, p = 1;
* ``flexlink-testbed`` / ``fig6.9``: the float32 board (sensors, filters, D/A), RLS r = 2, p = 1
  (numpy engine and C only: the kernel does not run the test-bed).

Rows, one run of this script (ratios against this run's own numbers):

* ``C step (native)``: ``<prefix>_step`` called in a C loop (``clock_gettime``; the
  controller alone: measure, estimate, law, D/A), the library compiled with ``-O2``;
* ``C step (ctypes)``: one call from Python through ctypes (what the SIL engine pays per sample);
* ``SIL loop``: the ``c`` engine's whole closed loop per sample (Python plant + ctypes step);
* ``numba kernel``: ``run_batch_compiled`` per sample (controller and plant, JIT excluded);
* ``numpy engine``: ``run_batch`` per sample (controller and plant).

Best of 3 (``time.perf_counter``).  Results are printed and written to
``benchmarks/results_c.md`` (overwritten).
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dtctl.analysis import analyze  # noqa: E402
from dtctl.case.loader import load_case  # noqa: E402
from dtctl.codegen.build import CFLAGS, compiler  # noqa: E402
from dtctl.codegen.generate import generate_controller  # noqa: E402
from dtctl.codegen.sil import load_controller, run_batch_c  # noqa: E402
from dtctl.numeric.compile import compile_model  # noqa: E402
from dtctl.sim.engine import run_batch  # noqa: E402
from dtctl.sim.scenario import build_run, reference_function  # noqa: E402

LOOPS = (("ch3-partial", "adaptive"), ("flexlink", "fig4.5"), ("flexlink-testbed", "fig6.9"))
OBSERVER_LOOPS = (("flexlink-testbed", "fig6.9-luenberger"), ("flexlink-testbed", "fig6.9-ekf"), ("flexlink-testbed", "fig6.9-joint"))
"""``--observers``: the test-bed's observer options (issue 15), written to ``results_c_observers.md``."""

_NATIVE = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{prefix}.h"
int main(void)
{{
    static dt_state s;
    static dt_inputs in;
    static dt_outputs out;
    struct timespec t0, t1;
    long k, repeat, best = -1;
    for (repeat = 0; repeat < 3; repeat++) {{
        {prefix}_init(&s);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (k = 0; k < {count}L; k++) {{
            in.y_m[0] = 1e-4 * (double)(k % 100);
            in.encoder_register = k % 7;
            in.camera_code = k % 5;
            in.x[0] = 1e-3 * (double)(k % 11);
            {prefix}_step(&s, &in, &out);
        }}
        clock_gettime(CLOCK_MONOTONIC, &t1);
        {{
            long ns = (t1.tv_sec - t0.tv_sec) * 1000000000L + (t1.tv_nsec - t0.tv_nsec);
            if (best < 0 || ns < best) best = ns;
        }}
    }}
    printf("%.3f %.17g\n", (double)best / {count}.0, out.u);
    return 0;
}}
"""


def best_of(fn, repeat=3):
    """Best wall time of ``repeat`` calls of ``fn`` (s)."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def native_ns(generated, count: int) -> float:
    """ns per ``step`` in a C loop (the library and the harness compiled with the project's flags)."""
    folder = Path(tempfile.mkdtemp(prefix="dtctl-bench-c-"))
    for name, text in generated.files().items():
        (folder / name).write_text(text)
    (folder / "bench.c").write_text(_NATIVE.format(prefix=generated.prefix, count=count))
    subprocess.run([compiler(), *CFLAGS, "bench.c", f"{generated.prefix}.c", "-o", "bench", "-lm"], cwd=folder, check=True)
    out = subprocess.run([str(folder / "bench")], capture_output=True, text=True, check=True)
    return float(out.stdout.split()[0])


def main(argv=None) -> int:
    """Run the benchmark; print and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--native-steps", type=int, default=200000)
    parser.add_argument("--observers", action="store_true", help="the test-bed's observer options instead (results_c_observers.md)")
    args = parser.parse_args(argv)
    rows = []
    for file, name in OBSERVER_LOOPS if args.observers else LOOPS:
        case = load_case(ROOT / "cases" / f"{file}.yaml")
        analysis = analyze(case)
        compiled = compile_model(analysis)
        spec = replace(build_run(case, analysis, compiled, name, record=False), steps=args.steps)
        ref = reference_function(case, spec)
        generated = generate_controller(case, analysis, compiled, spec)
        plain = load_controller(generated, hooks=False)
        state, inputs, outputs = plain.new()
        refs = (ctypes.byref(state), ctypes.byref(inputs), ctypes.byref(outputs))
        calls = 20000
        ctypes_ns = best_of(lambda: [plain.step(*refs) for _ in range(calls)]) / calls * 1e9
        native = native_ns(generated, args.native_steps)
        sil = best_of(lambda: run_batch_c(spec, compiled, ref, plain), repeat=1) / args.steps * 1e9
        numpy_ns = best_of(lambda: run_batch(spec, compiled, ref), repeat=1) / args.steps * 1e9
        numba_ns = None
        if spec.plant in ("discrete", "zoh"):
            from dtctl.sim.kernel import compile_kernel, run_batch_compiled

            kernel = compile_kernel(analysis, compiled)
            numba_ns = best_of(lambda: run_batch_compiled(spec, kernel, ref)) / args.steps * 1e9
        rows.append((f"{file}/{name}", generated.sizes, sum(v for k, v in generated.operations.items() if k not in ("compare", "select")), native, ctypes_ns, sil, numba_ns, numpy_ns))
        print(rows[-1], flush=True)
    lines = [
        "# Generated C controller: time per step (B = 1)" + (", observers" if args.observers else ""), "",
        f"`PYTHONPATH=. python benchmarks/bench_c.py --steps {args.steps}{' --observers' if args.observers else ''}`; ns per sample, best of 3 (loops: one run).", "",
        "| loop | ops/sample | C step native | C step ctypes | SIL loop | numba kernel | numpy engine | numpy / C native |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for label, _sizes, ops, native, ct, sil, nb, npy in rows:
        lines.append(f"| {label} | {ops} | {native:,.0f} | {ct:,.0f} | {sil:,.0f} | {'-' if nb is None else f'{nb:,.0f}'} | {npy:,.0f} | {npy / native:,.0f}x |")
    lines += ["", "C native and ctypes: the controller alone; SIL, numba and numpy: controller and plant per sample."]
    text = "\n".join(lines) + "\n"
    print(text)
    (ROOT / "benchmarks" / ("results_c_observers.md" if args.observers else "results_c.md")).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
