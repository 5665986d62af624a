"""Observers in the generated C controller (issue 15): the c engine against the numpy engine, and the C's cost.

The generated controller transpiles the observers' step functions
(``dtctl.sim.step.observers``: ``observer_sample``, ``observer_predict``,
``covariance_predict`` and what they call) and prints the observer model's
``model_tangent`` (and the case's rhs / map for the fixed gain) in double, as
the numpy engine's ObserverSlot predicts in float64 beside the float32 board.
With numpy's elementary functions hooked in (``-DDT_SIL_HOOKS``) every option
of the shipped test-bed equals the numpy engine bit for bit; measured over the
full 700 samples (docs/codegen.md), checked here over 100.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dtctl.testing.small_cases import OBSERVER_DISCRETE_CASE as DISCRETE_CASE

CASES = Path(__file__).resolve().parents[1] / "cases"

pytestmark = pytest.mark.skipif(not __import__("shutil").which("cc"), reason="no C compiler")

METRICS = ("max_error", "steady_state_error", "max_input", "estimation_error", "held_steps", "unstable_at")

OPTIONS = ["fig6.9-ekf", "fig6.9-joint", "fig6.9-luenberger", "fig6.9-filtered-rls"]


def _prepared(path):
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(path)
    analysis = analyze(case)
    return case, analysis, compile_model(analysis)


@pytest.fixture(scope="module")
def testbed():
    return _prepared(CASES / "flexlink-testbed.yaml")


def _runs(prepared, name, steps=None, hooks=(True,)):
    from dtctl.codegen.generate import generate_controller
    from dtctl.codegen.sil import load_controller, run_batch_c
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    case, analysis, compiled = prepared
    spec = build_run(case, analysis, compiled, name)
    if steps is not None:
        spec = replace(spec, steps=steps)
    reference = reference_function(case, spec)
    generated = generate_controller(case, analysis, compiled, spec)
    c_runs = [run_batch_c(spec, compiled, reference, load_controller(generated, hooks=h)) for h in hooks]
    return run_batch(spec, compiled, reference), c_runs


def _identical(a, b):
    for field in ("x", "y", "y_m", "u", "theta", "x_hat"):
        np.testing.assert_array_equal(getattr(b.trajectories, field), getattr(a.trajectories, field), err_msg=field)
    for field in METRICS:
        np.testing.assert_array_equal(getattr(b, field), getattr(a, field), err_msg=field)


@pytest.mark.parametrize("name", OPTIONS)
def test_every_testbed_observer_option_runs_bit_for_bit(testbed, name):
    # the EKF (with the filtered RLS), the joint EKF, the fixed gain (filtered RLS) and the filtered
    # RLS alone: the same float32 update / covariance and float64 prediction as the numpy engine,
    # operation for operation; the estimate the law read (x_hat) included
    numpy_run, (c_run,) = _runs(testbed, name, steps=100)
    assert numpy_run.stable.all()
    if name != "fig6.9-filtered-rls":
        assert numpy_run.trajectories.x_hat is not None
    _identical(numpy_run, c_run)


def test_joint_ekf_with_the_boards_math_library(testbed):
    # <math.h>'s tanhf/tanh (the code a board runs) in place of numpy's: they differ in the last bit for
    # some arguments, so u(k) moves by float32 ulps (measured: 1.8 ulps of |u| <= 154 N m over 700
    # samples, first at k = 3); the D/A's code (1.08e-3 N m) absorbs them, so the link's x and the
    # joint EKF's M_L-hat are identical here.  Bounds: u 4 ulps; M_L-hat 1e-6 kg and the metrics
    # 1e-6 relative, room for another libm flipping a D/A code once (1.08e-3 N m for 5 ms moves
    # the link by far less).  (The EKF and the fixed-gain loops are last-bit sensitive through the
    # quantizers: docs/codegen.md gives their drift.)
    numpy_run, (hooked, plain) = _runs(testbed, "fig6.9-joint", steps=100, hooks=(True, False))
    _identical(numpy_run, hooked)
    a, b = numpy_run.trajectories, plain.trajectories
    assert np.nanmax(np.abs(b.u - a.u)) <= 4 * np.spacing(np.float32(160.0))
    np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=1e-6)
    np.testing.assert_allclose(plain.estimation_error, numpy_run.estimation_error, rtol=0, atol=1e-6)  # |M_L-hat - 0.55|
    for field in ("max_error", "steady_state_error", "max_input"):
        np.testing.assert_allclose(getattr(plain, field), getattr(numpy_run, field), rtol=1e-6, err_msg=field)




@pytest.fixture(scope="module")
def discrete(tmp_path_factory):
    path = tmp_path_factory.mktemp("case") / "lin2nl-c.yaml"
    path.write_text(DISCRETE_CASE)
    return _prepared(path)


@pytest.mark.parametrize("name", ["ekf", "joint", "luenberger-source", "ekf-forgetting", "nominal-ekf"])
def test_discrete_observer_options_bit_for_bit_in_float64(discrete, name):
    # float64 throughout, the case's map as the observer model (map_tangent_step; the fixed gain's
    # discrete_step), RLS with forgetting and resetting, the estimate as the regressor's source
    numpy_run, (c_run,) = _runs(discrete, name)
    assert numpy_run.stable.all()
    _identical(numpy_run, c_run)
    if name in ("ekf", "joint"):  # the observer-based adaptive loop does estimate b = 0.5 (not a run that does nothing)
        assert c_run.trajectories.theta[-1, 0, 0] == pytest.approx(0.5, abs=0.01)


def test_the_comparison_fails_when_the_c_observer_differs(testbed, monkeypatch):
    # the bit-for-bit test is not vacuous: one changed entry of the observer's R in the generated
    # constants (the C's alone) and the trajectories differ
    from dtctl.codegen import generate

    original = generate._observer_constants

    def perturbed(*args, **kwargs):
        c = original(*args, **kwargs)
        kind, value = c["OBS_R"]
        c["OBS_R"] = (kind, value * np.array([1.0, 0.0, 0.0, 1.5]))
        return c

    monkeypatch.setattr(generate, "_observer_constants", perturbed)
    numpy_run, (c_run,) = _runs(testbed, "fig6.9-joint", steps=40)
    assert not np.array_equal(numpy_run.trajectories.x_hat, c_run.trajectories.x_hat)


def test_operation_count_includes_the_observer_as_counted_on_its_one_definition(testbed):
    # The C's count by type (codegen/opcount.py) is the step functions' own: its totals equal
    # dtctl.observe.ops's one-definition counts when the model function costs the same.  The two
    # differ in one convention only, the cost of one model_tangent call: ops counts sympy's
    # count_ops after CSE (193 for the flexible link), the C the operations of the printed
    # expressions (183: count_ops counts 10 negations, which the printed C folds into its
    # subtractions and products: 26 ADD + 34 SUB = the C's 60 adds);
    # RK4 calls model_tangent 4 times per substep, 5 substeps: 20 calls.
    from collections import Counter

    from dtctl.codegen.cprint import double_model_functions
    from dtctl.codegen.engine import BOARD_MFLOPS, NOT_ARITHMETIC
    from dtctl.codegen.generate import generate_controller
    from dtctl.codegen.opcount import observer_operations, typed_operations
    from dtctl.observe import ops
    from dtctl.sim.scenario import build_run

    case, analysis, compiled = testbed
    base = generate_controller(case, analysis, compiled, build_run(case, analysis, compiled, "fig6.9", record=False))
    rows = compiled.regressor_rows  # the flexible link's two equations: Y (2,), Psi' (2, 1)
    assert rows == 2
    arithmetic = lambda counts: sum(v for k, v in counts.items() if k not in NOT_ARITHMETIC)  # noqa: E731
    for name, kind in (("fig6.9-ekf", 1), ("fig6.9-joint", 2), ("fig6.9-luenberger", 3)):
        spec = build_run(case, analysis, compiled, name, record=False)
        model = spec.observer.model
        n, p, r = model.n, model.p, model.r
        na = n + p if kind == 2 else n
        printed = {f"model_{k}": f.operations for k, f in double_model_functions(analysis, compiled, model).items()}
        parts = observer_operations(kind, True, model.substeps, n, p, r, printed)
        # the typed count's totals are the one definition's counts (the same model costs)
        flat = {k: sum(v.values()) for k, v in printed.items()}
        assert sum(parts["update"].values()) == ops.count_operations(
            "observer_update", kind, False, (n,), (na,), (na, na), (r, na), (r, r), (n, r), np.arange(r), (r,), (r,), (na,), (na, na),
            (r, na), (r, r), (r, na), (na, na), (na, na), (na, r), structural=(n, na, r))
        if kind != 3:
            assert sum(parts["update"].values()) + sum(parts["covariance"].values()) == ops.kalman_operations(na, r)
            tangent = ops.model_operations(model)
            calls = 4 * model.substeps
            assert printed["model_tangent"]["tanh"] == 1 and tangent["evaluation"] - flat["model_tangent"] == 10
            # docs/observers.md's ZOH prediction, 8,900 operations, less 10 per model_tangent call
            assert tangent["total"] == 8900
            assert arithmetic(parts["prediction"]) == tangent["total"] - calls * (tangent["evaluation"] - flat["model_tangent"])
        generated = generate_controller(case, analysis, compiled, spec)
        ops_c = Counter(generated.operations)
        # the controller's count: the observerless fig6.9's, the filtered regressor's sections (EKF and
        # fixed gain), the observer's parts; the joint EKF runs no RLS
        expected = Counter(base.operations) + parts["update"] + parts["prediction"] + parts["covariance"]
        if kind == 2:
            from dtctl.codegen.cprint import model_functions
            from dtctl.sim.testbed import rls_operations

            models = model_functions(analysis, compiled, np.float32)
            expected = expected - Counter(rls_operations(1, rows)) - models["observation"].operations - models["regressor"].operations
        else:  # p = 1, two regressor rows: two sections on each entry of Y and Psi'
            expected += typed_operations("regressor_lowpass", (rows,), (rows,), (2 * rows,), (2 * rows,), 0.9, structural=(rows, rows))
        assert ops_c == expected, name
        total = arithmetic(ops_c)
        assert total < BOARD_MFLOPS * 1e6 / 200  # within the C30's 166,500 operations per sample at T = 1/200


def test_the_c_engine_and_codegen_run_an_observer_scenario(tmp_path):
    # (Was tests/test_observe_loop.py's refusal of fig6.9-joint, exit 2: lifted.)  codegen writes and
    # compiles it with -Werror; simulate --engine c runs it and reports the C's cost with the observer
    import json

    from dtctl.cli.main import cli

    case = str(CASES / "flexlink-testbed.yaml")
    out = tmp_path / "c"
    result = CliRunner().invoke(cli, ["codegen", case, "--scenario", "fig6.9-joint", "--out", str(out)])
    assert result.exit_code == 0, result.output
    source = (out / "dtctl_controller.c").read_text()
    assert "dt_observer_sample(" in source and "dt_model64_tangent(" in source and "dt_covariance_predict(" in source
    short = tmp_path / "short.yaml"
    short.write_text(Path(case).read_text().replace("fig6.9-joint: {controller: adaptive, plant: testbed, steps: 700", "fig6.9-joint: {controller: adaptive, plant: testbed, steps: 30"))
    result = CliRunner().invoke(cli, ["simulate", str(short), "--scenario", "fig6.9-joint", "--engine", "c", "--json", "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    entry = json.loads(result.output)["scenarios"]["fig6.9-joint"]
    cost = entry["testbed"]["c_code"]
    assert entry["engine"] == "c" and cost["operations"]["select"] > 0 and cost["operations_per_sample"] > 9000
    assert cost["utilization"] == pytest.approx(cost["operations_per_sample"] / 166500.0)
    # the observer's state on top of fig6.9's 104 bytes: z_pred, z_post (na = 5) and P_pred, P_post, J
    # (5 x 5) in float32, theta_d (p = 1) in double; no filtered regressor (the joint EKF runs no RLS)
    assert cost["state_bytes"] == 104 + 4 * (2 * 5 + 3 * 25) + 8
    assert cost["stack_bytes"] > 192 and cost["static_bytes"] > 160  # fig6.9's: the observer's frames and tables on top


@pytest.fixture(scope="module")
def ch3_output():
    return _prepared(CASES / "ch3-output.yaml")


@pytest.mark.parametrize("name", ["adaptive-joint", "nominal-ekf", "nominal-luenberger"])
def test_observers_measuring_an_output_bit_for_bit(ch3_output, name):
    # cases/ch3-output.yaml: only y = x3 + x4 measured (observer_update's outputs flag: y = C x_meas,
    # C = H[:, :n], then output_innovation), float64, the map as the model: 200 of the 600 samples
    # (measured over all 600 too: bit for bit)
    numpy_run, (c_run,) = _runs(ch3_output, name, steps=200)
    assert numpy_run.stable.all()
    _identical(numpy_run, c_run)
    # the estimate converges to the state: the observer is doing its work (docs/observers.md's table)
    x, x_hat = c_run.trajectories.x[-1, 0], c_run.trajectories.x_hat[-1, 0]
    assert np.max(np.abs(x_hat - x)) < 1e-6 * max(1.0, np.max(np.abs(x))) or name == "adaptive-joint"


def test_output_measurement_operations_are_the_one_definitions():
    # observer_update with outputs (y = C x_meas, output_innovation): the typed count's total is ops's
    from dtctl.codegen.opcount import typed_operations
    from dtctl.observe import ops

    n, na, r = 4, 4, 1
    shapes = ((n,), (na,), (na, na), (r, na), (r, r), (n, r), np.zeros(r, dtype=np.int64), (r,), (r,), (na,), (na, na),
              (r, na), (r, r), (r, na), (na, na), (na, na), (na, r))
    typed = typed_operations("observer_update", 1, True, *shapes, structural=(n, na, r))
    assert sum(typed.values()) == ops.count_operations("observer_update", 1, True, *shapes, structural=(n, na, r))
    # y = C x (r (n products, n - 1 sums)) and the innovation y - C z (r n products and subtractions)
    # in place of the state-measured innovation's r subtractions
    states = typed_operations("observer_update", 1, False, *shapes[:6], np.arange(r), *shapes[7:], structural=(n, na, r))
    assert sum(typed.values()) - sum(states.values()) == r * (2 * n - 1) + 2 * r * n - r


def _structural(x: "real[2]", out: "real[2]"):
    if cfg.FLAG == 1:  # noqa: F821 - the step language's cfg
        out[0] = x[0] + F(0.1)  # noqa: F821
    else:
        out[0] = x[1] * undefined_in_this_branch  # noqa: F821 - never transpiled when FLAG is 1
    out[1] = F(0.1)  # noqa: F821


@pytest.mark.parametrize("flag", [0, 1])
def test_structural_branches_and_double_literals_in_the_transpiler(flag):
    # a test on compile-time constants only is resolved when transpiling: the other side is not
    # emitted (with FLAG = 1 the else branch names an unknown variable and still transpiles);
    # literal_kind="double" makes F(0.1) the double 0.1, not float32(0.1) (the float64 prediction
    # beside a float32 board), which differ: 0x1.999999999999ap-4 against 0x1.99999ap-4
    from dtctl.codegen.transpile import Scope, TranspileError, transpile_function

    scope = Scope(constants={"FLAG": ("long", flag)}, dtype=np.float32)
    if flag == 0:
        with pytest.raises(TranspileError, match="undefined_in_this_branch"):
            transpile_function(_structural, scope)
        return
    single = transpile_function(_structural, scope).source
    double = transpile_function(_structural, scope, literal_kind="double").source
    assert "undefined_in_this_branch" not in single and "DT_FLAG" not in single and "if (" not in single
    assert "0x1.99999a0000000p-4f" in single and "0x1.999999999999ap-4" in double and "p-4f" not in double
