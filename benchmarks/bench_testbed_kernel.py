"""The test-bed on the numba kernel against the numpy engine: ``simulate cases/flexlink-testbed.yaml``, CPU seconds.

Run from the repository root, on demand (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_testbed_kernel.py          # about 2 min of CPU

Rows, all measured in this one run (ratios against this run's numpy row):

* ``simulate --engine numpy|numba|auto``: the whole command in a child process
  (``dtctl simulate cases/flexlink-testbed.yaml --json``: 14 test-bed scenarios and
  one ZOH scenario, 13,300 samples), user + system CPU of the child (``getrusage``);
  ``numba`` pays the JIT of the test-bed loop (float32 board) and of the ZOH kernel
  for fig6.4 (no on-disk cache: issue 13 item 3 is the speed helper's);
* in-process, the 14 test-bed scenarios: the numpy engine's runs, the kernel's first
  call (JIT included) and its runs once compiled.

Results are printed and written to ``benchmarks/results_testbed_kernel.md`` (overwritten).
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASE = ROOT / "cases" / "flexlink-testbed.yaml"


def _child_cpu(engine: str) -> float:
    """CPU seconds (user + system) of one ``dtctl simulate`` child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-c", "import sys; from dtctl.cli.main import main; sys.argv[0] = 'dtctl'; sys.exit(main())",
               "simulate", str(CASE), "--json", "--engine", engine]
    subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL, cwd=ROOT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _in_process() -> dict:
    """CPU seconds of the 14 test-bed scenarios: numpy runs, kernel first call (with JIT), kernel runs."""
    import numpy as np

    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function
    from dtctl.sim.testbed_kernel import compile_testbed_kernel, run_testbed_compiled

    case = load_case(CASE)
    analysis = analyze(case)
    compiled = compile_model(analysis)
    names = [name for name, s in case.spec.scenarios.items() if s.plant == "testbed"]
    specs = [(name, build_run(case, analysis, compiled, name)) for name in names]
    refs = [reference_function(case, spec) for _, spec in specs]
    start = time.process_time()
    for (_, spec), ref in zip(specs, refs):
        run_batch(spec, compiled, ref)
    numpy_seconds = time.process_time() - start
    kernel = compile_testbed_kernel(analysis, compiled, np.float32)
    start = time.process_time()
    run_testbed_compiled(specs[0][1], kernel, refs[0])
    first = time.process_time() - start
    start = time.process_time()
    for (_, spec), ref in zip(specs, refs):
        run_testbed_compiled(spec, kernel, ref)
    kernel_seconds = time.process_time() - start
    return {"scenarios": len(names), "samples": sum(spec.steps for _, spec in specs), "numpy": numpy_seconds,
            "first_call": first, "kernel": kernel_seconds}


def main() -> None:
    """Run the benchmark and write ``benchmarks/results_testbed_kernel.md``."""
    rows = {engine: _child_cpu(engine) for engine in ("numpy", "numba", "auto")}
    inside = _in_process()
    load = os.getloadavg()[0]
    lines = [
        "# The test-bed on the numba kernel (`benchmarks/bench_testbed_kernel.py`)",
        "",
        f"One run, 2-core machine, load {load:.1f} (CPU seconds; ratios against this run's numpy numbers).",
        "",
        "| what | CPU s | / numpy |",
        "| --- | ---: | ---: |",
    ]
    for engine, seconds in rows.items():
        lines.append(f"| `simulate cases/flexlink-testbed.yaml --engine {engine}` | {seconds:.1f} | {seconds / rows['numpy']:.2f} |")
    n = inside["numpy"]
    lines += [
        f"| {inside['scenarios']} test-bed scenarios ({inside['samples']} samples), numpy engine, in process | {n:.2f} | 1.00 |",
        f"| the same on the kernel, first call only (JIT of the float32 loop included) | {inside['first_call']:.2f} | {inside['first_call'] / n:.2f} |",
        f"| the same on the kernel once compiled | {inside['kernel']:.3f} | {inside['kernel'] / n:.4f} |",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    (ROOT / "benchmarks" / "results_testbed_kernel.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
