"""``auto``'s cost model for the numpy MIMO loop (dtctl/sim/mimo_kernel.py: numpy_seconds_per_step; docs/mimo.md).

The model counts the numpy operations of the case's compiled model functions (their generated,
common-subexpression-eliminated source) and adds the loop's bookkeeping in m, p and r; its
constants were fitted in benchmarks/bench_mimo_cost.py (no timing here).  Checked: the operation
count of a generated chain case against the hand count of its printed code, the model's seconds
against the formula evaluated by hand, and the documented flip: a 16 000-step nominal run of the
chain family stays on numpy with m = 3 inputs (3.17 s estimated) and goes to the kernel with
m = 4 (4.96 s), AUTO_SECONDS = 4.
"""

from __future__ import annotations

import pytest

from dtctl.case.loader import load_case
from dtctl.mimo_analysis import analyze_mimo
from dtctl.sim.backend import AUTO_SECONDS
from dtctl.sim.mimo_kernel import MIMO_NUMPY_COST, MimoLoopSize, choose_mimo_engine, estimated_numpy_seconds, loop_size, numpy_seconds_per_step
from dtctl.sim.mimo_scenario import compile_model_or_refuse
from dtctl.testing.mimo_cases import chain_case

FLIP_STEPS = 16000
"""The horizon of docs/mimo.md's flip (between m = 3 and m = 4 for the nominal chain)."""


@pytest.fixture(scope="module")
def chains(tmp_path_factory):
    folder = tmp_path_factory.mktemp("chains")
    out = {}
    for m in (3, 4):
        path = folder / f"chain{m}.yaml"
        path.write_text(chain_case(m))
        case = load_case(path)
        out[m] = compile_model_or_refuse(case, analyze_mimo(case, zero_dynamics=False))
    return out


def test_operations_are_those_of_the_printed_code(chains):
    # per channel, the map's last row prints as th1*sin(x1) + u1 + (1/5)*u2 + (1/2)*x2: one call, two products by
    # the state's and input's coefficients (each with the division sympy prints for 1/5 and 1/2), th1*sin and three
    # sums = 9; the first row (x1_2) none.  The law's A_i = th1*sin(x1) + (1/2)*x2: 5.  Outputs and xi are states: 0.
    for m, compiled in chains.items():
        size = loop_size(compiled)
        assert (size.n, size.m, size.p, size.r) == (2 * m, m, 1, m)
        assert size.operations["map"] == 9 * m and size.operations["law"] == 5 * m
        assert size.operations["output"] == 0 and size.operations["xi"] == 0 and size.operations["rhs"] == 0


def test_the_model_is_the_documented_formula():
    cost = MIMO_NUMPY_COST
    size = MimoLoopSize(n=6, m=2, p=3, r=4, operations={"map": 100, "rhs": 50, "xi": 7, "law": 200, "output": 3, "observation": 40, "regressor": 20})
    law = cost["law"] + 8 * cost["law_per_input_cubed"]
    rls = cost["rls"] + cost["rls_per_flop"] * (3 * 16 + 64 / 3 + 9 * 4)
    assert numpy_seconds_per_step(size, "nominal", "discrete", 10) == pytest.approx(law + cost["operation"] * 310, rel=1e-12)
    assert numpy_seconds_per_step(size, "adaptive", "zoh", 10) == pytest.approx(law + rls + cost["operation"] * (210 + 2000 + 60), rel=1e-12)
    assert numpy_seconds_per_step(size, "pd", "discrete", 10) == pytest.approx(2 * cost["pd_per_input"] + cost["operation"] * 106, rel=1e-12)
    # the ZOH's substeps are four rhs evaluations each; the batch adds 1 % per run
    assert estimated_numpy_seconds("zoh", 100, 20, 50, size=size, controller="pd") == pytest.approx(
        100 * 1.5 * (2 * cost["pd_per_input"] + cost["operation"] * (6 + 4 * 20 * 50)), rel=1e-12)


def test_the_choice_flips_at_the_documented_size(chains):
    expected = {}
    for m in (3, 4):  # by hand: 14 m operations (map 9 m, law 5 m) and the law's bookkeeping
        per_step = MIMO_NUMPY_COST["law"] + MIMO_NUMPY_COST["law_per_input_cubed"] * m**3 + MIMO_NUMPY_COST["operation"] * 14 * m
        expected[m] = FLIP_STEPS * per_step * 1.01
        seconds = estimated_numpy_seconds("discrete", FLIP_STEPS, 10, size=loop_size(chains[m]), controller="nominal")
        assert seconds == pytest.approx(expected[m], rel=1e-12)
    assert expected[3] == pytest.approx(3.17, abs=0.01) and expected[4] == pytest.approx(4.96, abs=0.01)  # docs/mimo.md
    assert expected[3] < AUTO_SECONDS < expected[4]
    assert choose_mimo_engine(chains[3], "discrete", FLIP_STEPS, 10, controller="nominal") == "numpy"
    assert choose_mimo_engine(chains[4], "discrete", FLIP_STEPS, 10, controller="nominal") == "numba"
    # the same case flips with the horizon: the 3-input chain at 4 s / (its seconds per step)
    flip = AUTO_SECONDS / (expected[3] / FLIP_STEPS)
    assert choose_mimo_engine(chains[3], "discrete", int(flip * 0.99), 10, controller="nominal") == "numpy"
    assert choose_mimo_engine(chains[3], "discrete", int(flip * 1.01), 10, controller="nominal") == "numba"
