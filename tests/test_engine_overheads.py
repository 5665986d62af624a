"""The numpy engine's per-step shortcuts give the values of the per-step calls they replace, bit for bit.

* The reference is evaluated 256 steps at a time (``engine._ReferenceBlocks``): y_m is elementwise
  in the sample index, so every window must equal a per-step call exactly, across block borders,
  for a reference shared by the runs (broadcast) and for runs of different periods.
* The model functions' ``into`` without its own ``np.errstate`` (``compile.unguarded``), used
  inside run_batch's errstate: the same rows, in float64 and float32 outputs.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.numeric.compile import compile_model, unguarded
from dtctl.sim.engine import _ReferenceBlocks
from dtctl.sim.scenario import build_run, reference_function

CASES = Path(__file__).resolve().parent.parent / "cases"


@pytest.fixture(scope="module")
def ch3():
    case = load_case(CASES / "ch3-partial.yaml")
    analysis = analyze(case)
    return case, analysis, compile_model(analysis)


def _same_bits(a, b):
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("periods", [None, (1.0, 0.37, 1.0)])
def test_reference_blocks_equal_the_per_step_reference(ch3, periods):
    case, analysis, compiled = ch3
    spec = replace(build_run(case, analysis, compiled, "adaptive", batch=3, record=False), steps=600)
    if periods is not None:  # runs of different sampling periods: one reference per period
        spec = replace(spec, period=np.array(periods))
    values = reference_function(case, spec)
    blocks = _ReferenceBlocks(values, spec.steps, compiled.g)
    lookahead = np.arange(compiled.g + 1)
    seen = []
    for k in range(spec.steps + 1):  # in order, as the engine asks (blocks are recomputed on a new one)
        window = blocks(k)
        if k in (0, 1, 255, 256, 257, 511, 512, spec.steps - 1, spec.steps):
            assert _same_bits(window, values(k + lookahead)), k
            seen.append(k)
    assert seen[-1] == spec.steps
    shared = values(lookahead).strides[0] == 0  # one reference broadcast to the runs, or one row per run
    assert shared == (periods is None)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_unguarded_model_functions_write_the_same_rows(ch3, dtype):
    _, _, compiled = ch3
    rng = np.random.default_rng(5)
    B, n = 4, compiled.n
    x = rng.normal(size=(n, B)).astype(dtype)
    values = np.tile(compiled.nominal_values[:, None], (1, B)).astype(dtype)
    u = rng.normal(size=B).astype(dtype)
    fast = unguarded(compiled.functions)
    for name in ("regressor", "observation"):  # the regressor has constant (zero) rows: the bulk fill
        function = compiled.functions[name]
        rows = len(function.expressions)
        expected, got = np.full((rows, B), np.nan, dtype), np.full((rows, B), np.nan, dtype)
        function.into(expected, *x, u, *x, *values)
        with np.errstate(all="ignore"):
            fast[name].into(got, *x, u, *x, *values)
        assert _same_bits(expected, got)
        assert not np.isnan(got).any()  # every row written
    assert fast["xi"].expressions is compiled.functions["xi"].expressions  # the other attributes pass through
