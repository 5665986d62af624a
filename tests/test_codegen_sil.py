"""The c engine (software in the loop) against the numpy engine, and dtctl codegen.

Acceptance of issue 16: the generated controller of ``cases/flexlink-testbed.yaml``
fig6.9 (adaptive, RLS, float32 board) reproduces the float32 numpy engine's
trajectories bit for bit with numpy's elementary functions hooked in; with the
C library's tanhf (the code as a board runs it) its inputs differ by at most a
few float32 ulps and, the D/A quantizing them, the metrics are equal to 1e-9
relative.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

CASES = Path(__file__).resolve().parents[1] / "cases"

pytestmark = pytest.mark.skipif(not __import__("shutil").which("cc"), reason="no C compiler")

METRICS = ("max_error", "steady_state_error", "max_input", "estimation_error", "held_steps", "unstable_at")


@pytest.fixture(scope="session")
def testbed_case():
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(CASES / "flexlink-testbed.yaml")
    analysis = analyze(case)
    return case, analysis, compile_model(analysis)


def _both(case, analysis, compiled, name, steps=None, hooks=(True,)):
    from dtctl.codegen.generate import generate_controller
    from dtctl.codegen.sil import load_controller, run_batch_c
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    spec = build_run(case, analysis, compiled, name)
    if steps is not None:
        spec = replace(spec, steps=steps)
    ref = reference_function(case, spec)
    generated = generate_controller(case, analysis, compiled, spec)
    return run_batch(spec, compiled, ref), [run_batch_c(spec, compiled, ref, load_controller(generated, hooks=h)) for h in hooks]


def _same(a, b):
    for field in ("x", "y", "y_m", "u", "theta"):
        np.testing.assert_array_equal(getattr(a.trajectories, field), getattr(b.trajectories, field), err_msg=field)
    for field in METRICS:
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


@pytest.mark.parametrize("name", ["fig6.10", "fig6.11", "fig6.12"])
def test_testbed_adaptive_runs_bit_for_bit(testbed_case, name):
    # the other adaptive test-bed runs (M_L-hat(0) = 1.0, 1.5; the step reference): every backend
    # solves the RLS's S X = M with the one definition's L D L' (spd_solve), so the C controller's
    # float32 arithmetic is the numpy engine's operation for operation
    numpy_run, (hooked,) = _both(*testbed_case, name)
    _same(numpy_run, hooked)


def test_testbed_adaptive_run_is_reproduced_bit_for_bit(testbed_case):
    numpy_run, (hooked, plain) = _both(*testbed_case, "fig6.9", hooks=(True, False))
    _same(numpy_run, hooked)
    # <math.h>'s tanhf instead of numpy's: u(k) moves by float32 ulps (|u| < 120 N m, ulp 7.6e-6),
    # 8 ulps at most here; the D/A (one code = 1.08e-3 N m) absorbs them, so the metrics agree to 1e-9
    du = np.nanmax(np.abs(numpy_run.trajectories.u - plain.trajectories.u))
    assert du <= 8 * np.spacing(np.float32(120.0))
    for field in METRICS:
        a, b = getattr(numpy_run, field), getattr(plain, field)
        np.testing.assert_allclose(b, a, rtol=1e-9, err_msg=field)


@pytest.mark.parametrize("name", ["fig6.5", "fig6.13"])
def test_testbed_nominal_and_pd_runs_bit_for_bit(testbed_case, name):
    numpy_run, (hooked,) = _both(*testbed_case, name, steps=150)
    _same(numpy_run, hooked)


@pytest.mark.parametrize(("file", "name"), [("ch3-partial", "adaptive"), ("ch5-io", "fig5.1"), ("ch2-full", "nominal")])
def test_discrete_runs_bit_for_bit(file, name):
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(CASES / f"{file}.yaml")
    analysis = analyze(case)
    numpy_run, (hooked,) = _both(case, analysis, compile_model(analysis), name)
    _same(numpy_run, hooked)


def test_rls_with_three_parameters_within_rounding():
    """ch2's adaptive-x0: p = 3, where numpy's matmul (BLAS) sums in another order: differences are rounding only."""
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(CASES / "ch2-full.yaml")
    analysis = analyze(case)
    numpy_run, (hooked,) = _both(case, analysis, compile_model(analysis), "adaptive-x0")
    np.testing.assert_allclose(hooked.trajectories.theta, numpy_run.trajectories.theta, rtol=1e-12, atol=1e-12)
    for field in ("max_error", "max_input", "estimation_error"):
        np.testing.assert_allclose(getattr(hooked, field), getattr(numpy_run, field), rtol=1e-9)


def test_codegen_command_writes_a_harness_that_builds(tmp_path):
    import subprocess

    from dtctl.cli.main import cli

    out = tmp_path / "gen"
    result = CliRunner().invoke(cli, ["codegen", str(CASES / "flexlink-testbed.yaml"), "--scenario", "fig6.9", "--out", str(out), "--prefix", "board"])
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} == {"board.h", "board.c", "example_main.c", "Makefile"}
    header = (out / "board.h").read_text()
    assert "typedef float dt_real;" in header and "[counts]" in header and "[N m" in header
    built = subprocess.run(["make", "-s", "-C", str(out)], capture_output=True, text=True, check=False)
    assert built.returncode == 0, built.stderr
    # the harness on a recorded input: the encoder at rest, the camera at 0, a zero reference
    lines = "\n".join("0 0 0 0 0" for _ in range(3)) + "\n"
    ran = subprocess.run([str(out / "example_main")], input=lines, capture_output=True, text=True, check=False)
    rows = [line.split() for line in ran.stdout.splitlines()]
    assert len(rows) == 3 and all(float(row[1]) == 0.0 or abs(float(row[1])) < 1e-3 for row in rows)


def test_codegen_refuses_with_a_message(tmp_path):
    from dtctl.cli.main import cli

    case = (CASES / "flexlink-testbed.yaml").read_text().replace("filter: {type: tustin, bandwidth: 200}", "filter: {type: none}")
    path = tmp_path / "none.yaml"
    path.write_text(case)
    result = CliRunner().invoke(cli, ["codegen", str(path), "--scenario", "fig6.9", "--out", str(tmp_path / "x")])
    assert result.exit_code == 2
    assert "cannot generate C" in result.output and "filter: none" in result.output


def test_codegen_refuses_a_case_with_several_inputs(tmp_path):
    from dtctl.cli.main import cli

    out = tmp_path / "arm"
    result = CliRunner().invoke(cli, ["codegen", str(CASES / "arm2-rigid.yaml"), "--scenario", "nominal", "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "cannot generate C for a case with several inputs" in result.output and "inputs" in result.output
    assert not out.exists()  # nothing half-written


def test_simulate_engine_c_reports_the_code_cost(tmp_path):
    from dtctl.cli.main import cli

    path = tmp_path / "short.yaml"
    path.write_text((CASES / "flexlink-testbed.yaml").read_text().replace("fig6.13: {controller: pd, plant: testbed, steps: 700", "fig6.13: {controller: pd, plant: testbed, steps: 40"))
    result = CliRunner().invoke(cli, ["simulate", str(path), "--scenario", "fig6.13", "--engine", "c", "--json", "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    entry = json.loads(result.output)["scenarios"]["fig6.13"]
    assert entry["engine"] == "c"
    cost = entry["testbed"]["c_code"]
    assert cost["precision"] == "float32" and cost["stack_bytes"] > 0 and cost["static_bytes"] > 0
    # fraction of the C30's 33.3 MFLOPS at T = 1/200: operations / 166,500
    assert cost["utilization"] == pytest.approx(cost["operations_per_sample"] / 166500.0)


def test_plant_case_run_bit_for_bit():
    """Table 4.1's m = 1 controller against the two-mode plant case (plant_case, ZOH): 60 samples."""
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(CASES / "flexlink-m1.yaml")
    analysis = analyze(case)
    numpy_run, (hooked,) = _both(case, analysis, compile_model(analysis), "table4.1-m2", steps=60)
    _same(numpy_run, hooked)


FAMILIES = ("gen-c", "gen-f", "gen-g", "gen-h")
"""Generated cases run in CI (trig/rational terms with a state-dependent gain, a cubic and a tanh input
(Newton inversion) with unknown parameters, a continuous Euler case); DTCTL_CODEGEN_FAMILIES=all runs every one."""


def _family_cases():
    import os

    try:
        from dtctl.testing.families import sample_cases
    except ImportError:
        return []
    cases = sample_cases()
    if os.environ.get("DTCTL_CODEGEN_FAMILIES") != "all":
        cases = [c for c in cases if c.name in FAMILIES]
    return cases


@pytest.mark.parametrize("generated_case", _family_cases() or [None], ids=lambda c: getattr(c, "name", "none"))
def test_generated_families_bit_for_bit_or_refused(generated_case, tmp_path):
    """Each generated case: nominal (and adaptive, with unknowns) through the C engine equals the numpy engine, or codegen refuses."""
    if generated_case is None:
        pytest.skip("dtctl.testing (issue 11's case families) is not in this tree")
    import yaml

    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.errors import DtctlError
    from dtctl.numeric.compile import compile_model

    spec = generated_case.spec()
    if "estimator" in spec:
        spec["scenarios"]["adaptive"] = {"controller": "adaptive", "plant": "discrete", "steps": 150}
    spec["scenarios"]["nominal"]["steps"] = 150
    path = tmp_path / f"{generated_case.name}.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    try:
        case = load_case(path)
        analysis = analyze(case)
    except (DtctlError, ValueError):
        pytest.skip("dtctl refuses this case (an ill-posed family): nothing to generate")
    if analysis.form is None:
        pytest.skip("no relative degree (an ill-posed family): nothing to generate")
    compiled = compile_model(analysis)
    for name in spec["scenarios"]:
        if name == "adaptive" and analysis.regressor is None:
            continue
        numpy_run, (hooked,) = _both(case, analysis, compiled, name)
        _same(numpy_run, hooked)


def test_testbed_with_computation_delay_bit_for_bit(testbed_case):
    """The one-sample delay (the torque computed at k reaches the D/A at k + 1), 120 samples of fig6.9.

    The delayed run is the sharpest test of the solve: its first transition is motionless (the D/A
    holds 0), Psi' = (-58.39, -116.78) and S = P0 Psi' Psi + R has condition number
    1 + 10 |Psi|^2 = 1.7e5, so in float32 (eps 6e-8) two different solves round apart in the 4th
    digit (LAPACK's sgesv gave theta(1) = -0.40024, the L D L' -0.40049: the reason every backend
    now binds the one definition's L D L', docs/codegen.md).  With the same solve the runs are
    equal bit for bit.
    """
    from dtctl.codegen.generate import generate_controller
    from dtctl.codegen.sil import load_controller, run_batch_c
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    case, analysis, compiled = testbed_case
    spec = build_run(case, analysis, compiled, "fig6.9")
    spec = replace(spec, steps=120, testbed=replace(spec.testbed, delay=True))
    ref = reference_function(case, spec)
    generated = generate_controller(case, analysis, compiled, spec)
    assert "#define DT_DELAY 1L" in generated.source
    c_run = run_batch_c(spec, compiled, ref, load_controller(generated))
    numpy_run = run_batch(spec, compiled, ref)
    _same(numpy_run, c_run)
    assert abs(float(numpy_run.trajectories.theta[1, 0, 0]) + 0.40049) < 5e-5  # the L D L' value of the first update


@pytest.mark.parametrize("name", ["fig4.4", "fig4.5", "fig4.14"])
def test_flexible_link_runs_bit_for_bit(name):
    # Chapter 4's loop in C against the plants of dtctl: the Euler model (fig4.4), the continuous
    # model behind the ZOH with RK4 (fig4.5, adaptive), and the PD baseline on the ZOH (fig4.14);
    # 300 samples each
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    case = load_case(CASES / "flexlink.yaml")
    analysis = analyze(case)
    numpy_run, (hooked,) = _both(case, analysis, compile_model(analysis), name, steps=300)
    _same(numpy_run, hooked)
