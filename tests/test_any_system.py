"""Any system a user writes (issue 11): generated families through the library and the CLI, against oracles.

The families (:mod:`dtctl.testing.families`) write real case files; every one
must end in a result or a clear refusal (exit 1 or 2 with a message naming
the file), never an internal error.  The oracles
(:mod:`dtctl.testing.oracles`) compute the relative degree, y(k+g), the
zero-dynamics eigenvalues, a nominal tracking run and an RLS identification
from the generated case's own numeric map, without dtctl's symbolic path.

Profiles (tests/conftest.py): ``ci`` draws a fixed, derandomized set;
``DTCTL_HYPOTHESIS=deep`` draws thousands (docs/any-system.md).
"""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402

from dtctl.analysis import analyze  # noqa: E402
from dtctl.case.loader import load_case  # noqa: E402
from dtctl.errors import AnalysisError, CaseError  # noqa: E402
from dtctl.numeric.compile import compile_model  # noqa: E402
from dtctl.numeric.loop import loop_verdict  # noqa: E402
from dtctl.sim.scenario import build_run  # noqa: E402
from dtctl.testing import oracles  # noqa: E402
from dtctl.testing.families import case_strategy, chain_case, mechanics_case, sample_cases  # noqa: E402
from dtctl.testing.spectra import as_complex, assert_same_spectrum  # noqa: E402

PROFILE = settings()  # the loaded profile (ci or deep)

Y_AHEAD_TOLERANCE = 1e-9
"""|y(k+g)| of dtctl's compiled normal form against the oracle's composition, relative to 1 + |y|.

Both evaluate the same function in double precision in different forms
(sympy's expanded or factored expression, lambdified with cse, against the
nested composition of the map): their rounding differs by ~1e-15 times the
sum of the magnitudes of the terms, which for the families' coefficients
(|c| <= 1, |x| <= 1.5, up to 8 compositions) stays below ~1e-12.
"""

LOOP_TOLERANCE = 1e-6
"""dtctl's loop radius (exact derivatives, :mod:`dtctl.numeric.loop`) against max(|poles|, zero-dynamics radius).

With exact Jacobian pieces a simple eigenvalue is right to rounding times its
condition; one where a zero-dynamics eigenvalue meets a tracking pole (a
possible Jordan block) to ~sqrt(eps) = 1e-8; the zero-dynamics radius itself
is dtctl's (30-digit) value.  1e-6 leaves a margin for conditioning.
"""


# ---------------------------------------------------------------- the check of one generated case


def _analyze_or_refuse(case, folder, free=()):
    """Analyze a generated case in process as the CLI does: (data or None, refusal message or None)."""
    path = case.write(folder)
    try:
        result = analyze(load_case(path), free=free)
    except CaseError as exc:
        message = exc.render()
        assert path in message or case.name in message, message
        return None, message, path
    except AnalysisError as exc:
        return None, str(exc), path
    data = json.loads(json.dumps(result.to_dict()))  # what --json prints (plain JSON numbers)
    return (data, result), None, path


def check_generated_case(case, folder):
    """The whole check of one generated case; returns a short outcome word for statistics.

    Any exception that is not a CaseError or AnalysisError is an internal error and fails the test.
    """
    g_oracle = case.expected["g_oracle"]
    outcome, refusal, path = _analyze_or_refuse(case, folder, free=case.free)
    if refusal is not None:
        # a refusal is acceptable only where the oracle finds no relative degree within n steps
        assert g_oracle is None, (path, refusal, case.yaml_text())
        assert "relative degree" in refusal or "input" in refusal, refusal
        return "refused"
    data, result = outcome
    assert data["relative_degree"] == g_oracle, (path, data["relative_degree"], g_oracle, case.yaml_text())
    if g_oracle is None:
        assert data["relative_degree_reason"], data
        return "no-degree"
    g, n = g_oracle, case.n
    assert data["linearization"] == ("full" if g == n else "partial")
    # y(k+g) at probe points, dtctl's compiled normal form against the oracle's composition
    compiled = compile_model(result)
    rng = np.random.default_rng(3)
    x_e = case.equilibrium_vector()
    xs = x_e + rng.uniform(-0.2, 0.2, (4, n))
    us = rng.uniform(-0.2, 0.2, 4)
    values = np.tile(compiled.nominal_values, (4, 1))
    mine, slope = compiled.y_ahead(xs, us, values)
    for k in range(4):
        expected = oracles.y_ahead(case, xs[k], us[k], g).real
        assert abs(mine[k] - expected) <= Y_AHEAD_TOLERANCE * (1 + abs(expected)), (path, mine[k], expected)
        assert abs(slope[k] - oracles.du(case, xs[k], us[k], g)) <= Y_AHEAD_TOLERANCE * (1 + abs(slope[k])), path
    if data["affine_in_input"]:
        A, B = compiled.law_terms(xs, values)
        for k in range(4):
            assert abs(A[k] - oracles.y_ahead(case, xs[k], 0.0, g).real) <= Y_AHEAD_TOLERANCE * (1 + abs(A[k])), path
            assert abs(B[k] - oracles.du(case, xs[k], 0.0, g)) <= Y_AHEAD_TOLERANCE * (1 + abs(B[k])), path
    else:
        assert case.expected["affine"] is False or case.mechanics is not None, path  # u^3 and tanh(u) are not affine
    if case.expected["affine"] is False:
        assert data["affine_in_input"] is False, path
    # zero dynamics: the invariant zeros of the linearization (scipy, complex-step Jacobians)
    A_l, B_l, C_l = oracles.linearization(case)
    zeros = oracles.invariant_zeros(A_l, B_l, C_l)
    zd = data["zero_dynamics"]
    if g == n:
        assert zd["eigenvalues"] is None and zeros.size == 0, path
        zd_radius = 0.0
    else:
        assert_same_spectrum(as_complex(zd["eigenvalues"]), zeros, atol=oracles.ZERO_TOLERANCE)
        zd_radius = zd["spectral_radius"]
    # the loop at rest with the law at the true values: tracking poles and zero dynamics (thesis ch. 2-3)
    spec = build_run(result.case, result, compiled, "nominal")
    verdict = loop_verdict(spec, compiled, x_e, result.model)
    expected_radius = max(max(abs(p) for p in case.poles), zd_radius)
    assert verdict.radius[0] == pytest.approx(expected_radius, abs=LOOP_TOLERANCE), (path, verdict.radius, expected_radius)
    # the unknown parameters: a regressor when they enter linearly, a reason naming them when not
    unknown = [k for k, v in case.parameters.items() if v.get("unknown")]
    if unknown and data["regressor"] is None:
        assert any(name in data["regressor_reason"] for name in unknown), data.get("regressor_reason")
        assert "mechanics" in data["regressor_reason"] or "reparametrize" in data["regressor_reason"]
    if case.expected["linear_unknowns"] and unknown:
        assert data["regressor"] is not None, path
    if case.free:
        if g < n and "d" in case.free:
            assert data["jury"] is not None and "d" in data["stability_region"], path
            region = data["stability_region"]["d"]
            d = case.design["d"]
            inside = (region["lower"] is None or region["lower"] < d) and (region["upper"] is None or d < region["upper"])
            if not any("bounds" in p for p in case.parameters.values()):
                assert inside == zd["minimum_phase"], (path, region, d, zd)
        elif g == n:
            assert any("--free" in note for note in data.get("notes", [])), data.get("notes")
    return "analyzed"


# ---------------------------------------------------------------- generated families (hypothesis)


DEEP = PROFILE.max_examples > 100
"""The deep profile (DTCTL_HYPOTHESIS=deep): 5 x its examples (10 000), n up to 8, random; ci: 2 x 40 = 80, n up to 6."""

CI_CASES = 300
CI_MAX_N = 3
"""The fixed ci family: 300 derandomized draws with n <= 3, beside the 80 hypothesis draws with n <= 6.

Measured (CPU time, 2 cores shared with other jobs): ~0.02-0.05 s per case for n <= 3,
0.09 s at n = 4, 0.18 s at n = 5 and 1.4 s at n = 6, but single draws cost far more: an
n = 5 Euler case with T free spent 135 s in the symbolic analysis (normal_form's factor,
left for the deep run), and 300 draws of n <= 5 took 550 s.  n = 4..8 are covered by the
80 draws below (n <= 6), the sample cases (n = 7, 8) and the deep run.
"""

CI_CHUNKS = 6
CI_CLI_EVERY = 10
"""Every 10th ci case also goes through the real CLI (``dtctl analyze --json``, click's runner, in process)."""

BRANCHES = ("discrete", "continuous-euler", "continuous-taylor2", "continuous-mechanics", "n=1", "A=none", "B=const", "B=state",
            "B=none", "B=vanishing", "input=affine", "input=cubic", "input=tanh", "zero-dynamics", "linear", "nonlinear-output",
            "unknown=none", "unknown=linear", "unknown=inverse", "unknown=gain", "equilibrium-shifted", "free-design")
"""The branches of issue 11 item 1 as the families tag them."""


@functools.lru_cache(maxsize=1)
def ci_cases() -> tuple:
    """The ci family: the first CI_CASES distinct draws of :func:`case_strategy`, derandomized (the same on every machine).

    Hypothesis repeats small examples (a quarter of the draws); twice as many
    are drawn (~2 s) and the repeats dropped.
    """
    drawn = {}

    @settings(derandomize=True, database=None, max_examples=2 * CI_CASES, deadline=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(case=case_strategy(max_n=CI_MAX_N))
    def draw(case):
        drawn.setdefault(case.yaml_text(), case)

    draw()
    return tuple(drawn.values())[:CI_CASES]


def _cli_round_trip(case, folder):
    """``dtctl analyze CASE --json`` through click (in process): a result, or a refusal with exit 1 or 2."""
    from click.testing import CliRunner

    from dtctl.cli.main import cli

    path = case.write(folder)
    done = CliRunner().invoke(cli, ["analyze", path, "--json"], catch_exceptions=False)
    assert "internal error" not in done.output and "Traceback" not in done.output, done.output
    if done.exit_code == 0:
        data = json.loads(done.stdout)
        assert data["relative_degree"] == case.expected["g_oracle"], (data["relative_degree"], case.expected["g_oracle"])
        return "analyzed"
    assert done.exit_code in (1, 2) and ("analysis failed" in done.output or path in done.output), done.output
    return "refused"


@pytest.mark.parametrize("chunk", range(CI_CHUNKS))
def test_ci_family_ends_in_results_or_clear_refusals_that_agree_with_the_oracles(chunk, tmp_path_factory):
    # 300 cases in 6 chunks (pytest-xdist spreads them); every 10th also through the CLI
    cases = ci_cases()
    for i in range(chunk, len(cases), CI_CHUNKS):
        case = cases[i]
        folder = tmp_path_factory.mktemp(f"ci{i}")
        try:
            outcome = check_generated_case(case, folder)
            if i % CI_CLI_EVERY == 0:
                cli_outcome = _cli_round_trip(case, tmp_path_factory.mktemp(f"cli{i}"))
                assert cli_outcome == ("refused" if outcome == "refused" else "analyzed"), (outcome, cli_outcome)
        except Exception as exc:  # name the case: its text reproduces the failure
            raise AssertionError(f"ci case {i} failed ({type(exc).__name__}: {exc})\n{case.yaml_text()}") from exc


def test_ci_family_is_a_few_hundred_distinct_cases_across_every_branch():
    cases = ci_cases()
    assert len({case.yaml_text() for case in cases}) == len(cases) == CI_CASES, len(cases)
    tags = [tag for case in cases for tag in case.tags]
    missing = [branch for branch in BRANCHES if branch not in tags]
    assert not missing, missing
    sizes = {case.n for case in cases}
    assert set(range(1, CI_MAX_N + 1)) <= sizes <= set(range(1, CI_MAX_N + 2)), sizes  # n = 4: mechanics with 2 dof
    # at least 10 cases with zero dynamics and 10 without, and relative degrees up to n
    assert sum(case.n > case.expected["g_oracle"] for case in cases if case.expected["g_oracle"]) >= 10
    assert sum(case.n == case.expected["g_oracle"] for case in cases) >= 10


@settings(PROFILE, max_examples=max(PROFILE.max_examples, 1) * (5 if DEEP else 2))
@given(case=case_strategy(max_n=8 if DEEP else 6))
def test_generated_cases_end_in_a_result_or_a_clear_refusal_and_agree_with_the_oracles(case, tmp_path_factory):
    # ci: 80 derandomized cases, n <= 6; deep: 10 000 random cases, n up to 8 (a failure is shrunk and
    # printed with its @reproduce_failure blob)
    check_generated_case(case, tmp_path_factory.mktemp("gen"))


def test_sample_cases_cover_every_branch_of_item_1(tmp_path):
    tags = set()
    outcomes = {}
    for case in sample_cases():
        outcomes[case.name] = check_generated_case(case, tmp_path)
        tags.update(case.tags)
    for branch in ("discrete", "continuous-euler", "continuous-taylor2", "continuous-mechanics", "n=1", "n=8", "A=none",
                   "B=const", "B=state", "input=cubic", "input=tanh", "zero-dynamics", "linear", "unknown=linear",
                   "unknown=inverse", "unknown=gain", "equilibrium-shifted", "free-design", "phi=rational+trig"):
        assert branch in tags, branch
    # the ill-posed gains: absent (then the input reaches y only through the internal states, one step
    # later: g = 2 here) and vanishing at the equilibrium (no relative degree there)
    assert outcomes["gen-k"] == "analyzed" and outcomes["gen-l"] == "no-degree"


def test_an_input_that_never_reaches_the_output_is_refused_with_exit_1(tmp_path):
    # x1(k+1) = 0: y = x1 never sees u (which drives x2 only)
    case = chain_case(2, 1, gain="none", a_kind="none", name="gen-unreached")
    assert case.expected["g_oracle"] is None and case.rows["x1"].text == "0"
    done = _cli("analyze", case.write(tmp_path), "--json")
    assert done.returncode == 1 and done.stdout == ""
    assert "analysis failed" in done.stderr and "not reached by the input" in done.stderr, done.stderr


# ---------------------------------------------------------------- through the CLI (a few subprocesses)


def _cli(*args):
    return subprocess.run([sys.executable, "-c", "from dtctl.cli.main import cli; cli()", *args], capture_output=True, text=True, check=False)


@pytest.mark.parametrize("case", [sample_cases()[i] for i in (2, 6, 11)], ids=lambda c: c.name)
def test_generated_cases_through_the_cli(case, tmp_path):
    path = case.write(tmp_path)
    done = _cli("analyze", path, "--json")
    assert "internal error" not in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["relative_degree"] == case.expected["g_oracle"]
    if case.name == "gen-g":  # u/m with m unknown: the refusal that teaches, on stderr and in the JSON
        assert "m" in data["regressor_reason"] and "note:" in done.stderr and "mechanics" in done.stderr


# ---------------------------------------------------------------- oracles that run the loop


@pytest.mark.parametrize("name", ["gen-b", "gen-d", "gen-e", "gen-h"])
def test_nominal_law_with_exact_parameters_tracks_to_rounding(name, tmp_path):
    # both the oracle's own loop (Newton on the numeric composition) and dtctl's simulation
    case = {c.name: c for c in sample_cases()}[name]
    result = analyze(load_case(case.write(tmp_path)))
    assert result.zero_verdict is None or result.zero_verdict.minimum_phase
    from dtctl.sim.reference import make_reference
    from dtctl.sim.scenario import simulate

    reference = make_reference(result.case.spec.reference, 1.0)
    alpha = list(result.tracking.alpha)
    mine = oracles.nominal_tracking(case, alpha, lambda k: float(reference.values(np.array([k]))[0]), 300)
    assert mine.stable
    assert np.max(np.abs(mine.error[-30:])) <= oracles.TRACKING_TOLERANCE
    run = simulate(result.case, result, "nominal").run_dict()
    assert run["stable"] and run["steady_state_error"] <= oracles.TRACKING_TOLERANCE
    assert run["loop_stable"] is True


@pytest.mark.parametrize("name", ["gen-d", "gen-f", "gen-m"])
def test_rls_identifies_a_linearly_parametrized_model_from_exciting_data(name, tmp_path):
    from dtctl.sim.estimators import rls_init, rls_update, rls_weight

    case = {c.name: c for c in sample_cases()}[name]
    result = analyze(load_case(case.write(tmp_path)))
    assert result.regressor is not None
    compiled = compile_model(result)
    unknown = [k for k, v in case.parameters.items() if v.get("unknown")]
    theta = np.array([case.parameters[k]["value"] for k in unknown])
    state = [rls_init(0.5 * theta, 1e6, 1)]
    weight = rls_weight(1.0, compiled.regressor_rows)
    values = compiled.nominal_values[None, :].copy()
    values[0, compiled.unknown_index] = np.nan  # the regressor must not use the unknowns' values

    def feed(x, u, x_next):
        obs, psi = compiled.regressor(x[None, :], np.array([u]), x_next[None, :], np.nan_to_num(values))
        state[0] = rls_update(state[0], psi, obs, weight)

    oracles.rls_identification(case, feed)
    error = np.abs(state[0].theta[0] - theta) / (1 + np.abs(theta))
    assert np.max(error) <= oracles.RLS_TOLERANCE, (state[0].theta, theta)


# ---------------------------------------------------------------- what the families found (docs/any-system.md)


def test_a_sum_too_long_for_pythons_compiler_is_compiled_flat():
    # the expanded A(x) of a generated n = 6, g = 4 case (rational phi) has ~2000 terms: Python's compiler
    # gave "maximum recursion depth exceeded during compilation" on the lambdified sum (an internal error
    # of analyze's compile step); the fallback prints it as one sum() of a flat tuple
    import sympy

    from dtctl.numeric.compile import lambdify_rows

    x, y = sympy.symbols("x y", real=True)
    terms = [(1.0 / k * (k % 3 + 1), k % 7, k % 5) for k in range(1, 3000)] + [(float(k), 1, k) for k in range(1, 3000)]
    expr = sympy.Add(*[sympy.Rational(1, k) * (k % 3 + 1) * x ** (k % 7) * y ** (k % 5) + k * x * y**k for k in range(1, 3000)])
    assert len(expr.args) > 3000
    with pytest.raises(RecursionError):
        sympy.lambdify((x, y), [expr], modules="numpy", cse=True)
    fn = lambdify_rows((x, y), [expr])
    xs, ys = np.array([0.3, -0.2]), np.array([0.5, 0.9])
    expected = [math.fsum(c * a**p * b**q for c, p, q in terms) for a, b in zip(xs, ys)]
    # the same terms summed in another order (fsum: exactly rounded): 6000 terms of size <= 3000 y**k, |y| < 1
    np.testing.assert_allclose(fn(xs, ys)[:, 0], expected, rtol=1e-11)
