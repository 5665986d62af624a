"""Published-figure checks: the `published.checks` extension (dtctl.case.published) and their evaluation
(dtctl.report.checks), and `dtctl report` failing when one marked `hold` does not hold."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from conftest import CASES

from dtctl.case.loader import load_case
from dtctl.case.published import PublishedCheck, published_checks
from dtctl.cli.main import cli
from dtctl.errors import CaseError
from dtctl.report.checks import evaluate

SHIPPED_CHECKS = {"ch2-full": 14, "ch3-partial": 18, "ch5-io": 4, "flexlink": 19, "flexlink-sigma2": 4}

CH5_CHECKS = """  checks:
    - {quantity: relative_degree, published: 1, note: "d = 1: n - d = 2 internal states (section 5.6)"}
    - {scenario: fig5.1, metric: stable, published: true}
    - {scenario: fig5.1, metric: steady_state_error, published: 0, abs: 0.01}
"""


def _ch5_with(tmp_path, checks: str):
    """ch5-io with its `checks` list replaced by ``checks`` (YAML lines under `published:`)."""
    text = (CASES / "ch5-io.yaml").read_text()
    start = text.index("  checks:\n")
    end = text.index("scenarios:\n", start)
    assert CH5_CHECKS.splitlines()[1] in text[start:end]
    path = tmp_path / "ch5-io.yaml"
    path.write_text(text[:start] + checks + text[end:])
    return path


@pytest.mark.parametrize("name", sorted(SHIPPED_CHECKS))
def test_shipped_checks_validate_and_explain_what_differs(name):
    checks = published_checks(load_case(CASES / f"{name}.yaml"))
    assert len(checks) == SHIPPED_CHECKS[name]
    assert all(check.note for check in checks if check.expect == "differ")
    assert any(check.expect == "hold" for check in checks)


@pytest.mark.parametrize(
    ("entry", "path", "words"),
    [
        ("{scenario: fig9, metric: stable, published: true}", "published.checks[0].scenario", "no scenario 'fig9'"),
        ("{scenario: fig5.1, metric: top_speed, published: 1, rel: 0.1}", "published.checks[0].metric", "unknown metric 'top_speed'"),
        ("{quantity: radius, published: 1, abs: 0.1}", "published.checks[0].quantity", "unknown quantity 'radius'"),
        ("{quantity: T_upper, published: 1, abs: 0.1}", "published.checks[0].quantity", "unknown quantity"),  # ch5 has no design symbol T
        ("{scenario: fig5.1, metric: max_error, published: 0.1}", "published.checks[0]", "give a tolerance"),
        ("{scenario: fig5.1, metric: stable, published: true, rel: 0.1}", "published.checks[0]", "takes no 'rel' or 'abs'"),
        ("{scenario: fig5.1, metric: stable, published: 3}", "published.checks[0].published", "true/false"),
        ("{scenario: fig5.1, metric: max_error, published: true, abs: 1}", "published.checks[0].published", "is a number"),
        ("{scenario: fig5.1, published: true}", "published.checks[0]", "needs a 'metric'"),
        ("{quantity: relative_degree, scenario: fig5.1, metric: stable, published: true}", "published.checks[0]", "either 'scenario'"),
        ("{quantity: relative_degree, published: 1, expect: maybe}", "published.checks[0].expect", "hold"),
        ("{quantity: relative_degree, published: 1, tolerance: 2}", "published.checks[0].tolerance", "unknown key 'tolerance'"),
        ("{quantity: zero_dynamics_eigenvalues, published: [0, [1, 2, 3]], abs: 0.1}", "published.checks[0].published", "eigenvalues"),
    ],
)
def test_bad_checks_name_the_key_path(tmp_path, entry, path, words):
    case = load_case(_ch5_with(tmp_path, f"  checks:\n    - {entry}\n"))
    with pytest.raises(CaseError) as caught:
        published_checks(case)
    rendered = caught.value.render()
    assert str(tmp_path / "ch5-io.yaml") in rendered and f"{path}:" in rendered and words in rendered, rendered


def test_checks_must_be_a_list(tmp_path):
    with pytest.raises(CaseError, match="published.checks: expected a list"):
        published_checks(load_case(_ch5_with(tmp_path, "  checks: {scenario: fig5.1}\n")))


def _check(**fields) -> PublishedCheck:
    return PublishedCheck.model_validate(fields)


RUNS = {"a": {"stable": True, "max_error": 0.12, "unstable_at": None, "outputs": {"yt": {"max_error": 0.5}}},
        "b": {"stable": False, "max_error": None, "unstable_at": 152, "outputs": {}}}
ANALYSIS = {"relative_degree": 2, "zero_dynamics": {"minimum_phase": True, "spectral_radius": 0.5,
                                                    "eigenvalues": [[0.2, 0.0], [0.5, 0.0], [0.1, 0.3], [0.1, -0.3]]},
            "lyapunov": {"K2": 2.0}, "stability_region": {"T": {"lower": 0.0, "upper": 0.0229226}, "beta1": {"lower": None, "upper": None}}}


def test_numbers_hold_within_the_larger_of_abs_and_rel():
    # |0.12 - 0.1| = 0.02: rel 0.2 allows 0.02 (holds, at the boundary), abs 0.01 alone does not
    assert evaluate(_check(scenario="a", metric="max_error", published=0.1, rel=0.2), ANALYSIS, RUNS).holds
    assert not evaluate(_check(scenario="a", metric="max_error", published=0.1, abs=0.01), ANALYSIS, RUNS).holds
    assert evaluate(_check(scenario="a", metric="max_error", published=0.1, abs=0.01, rel=0.25), ANALYSIS, RUNS).holds
    outcome = evaluate(_check(quantity="T_upper", published=0.0229, abs=5e-5), ANALYSIS, RUNS)
    assert outcome.holds and outcome.difference == pytest.approx(2.26e-5)
    assert evaluate(_check(scenario="a", metric="outputs.yt.max_error", published=0.55, rel=0.1), ANALYSIS, RUNS).holds
    assert evaluate(_check(quantity="relative_degree", published=2), ANALYSIS, RUNS).holds


def test_booleans_missing_figures_and_runs_not_made():
    stable = evaluate(_check(scenario="b", metric="stable", published=False), ANALYSIS, RUNS)
    assert stable.holds and stable.status == "holds" and not stable.failed
    wrong = evaluate(_check(scenario="a", metric="stable", published=False), ANALYSIS, RUNS)
    assert wrong.holds is False and wrong.failed and wrong.status == "FAILS"
    differ = evaluate(_check(scenario="a", metric="stable", published=False, expect="differ", note="n"), ANALYSIS, RUNS)
    assert differ.holds is False and not differ.failed and differ.status == "differs (expected)"
    gone = evaluate(_check(scenario="b", metric="max_error", published=0.24, rel=0.1), ANALYSIS, RUNS)
    assert gone.holds is False and "diverged" in gone.reason
    unbounded = evaluate(_check(quantity="beta1_upper", published=1.51, abs=0.01), ANALYSIS, RUNS)
    assert unbounded.holds is False and unbounded.failed
    skipped = evaluate(_check(scenario="c", metric="stable", published=True), ANALYSIS, RUNS)
    assert skipped.holds is None and not skipped.failed and skipped.status == "not evaluated"


def test_eigenvalues_compare_as_a_set():
    published = [0.5, 0.2, [0.1, -0.3], [0.1, 0.3]]  # any order; reals or [re, im] pairs
    assert evaluate(_check(quantity="zero_dynamics_eigenvalues", published=published, abs=1e-12), ANALYSIS, RUNS).holds
    off = evaluate(_check(quantity="zero_dynamics_eigenvalues", published=[0.5, 0.2, [0.1, 0.3], [0.1, -0.31]], abs=1e-3), ANALYSIS, RUNS)
    assert off.holds is False and off.difference == pytest.approx(0.01)
    short = evaluate(_check(quantity="zero_dynamics_eigenvalues", published=[0.5, 0.2], abs=1), ANALYSIS, RUNS)
    assert short.holds is False and "2 published" in short.reason


def _report(tmp_path, case_path):
    return CliRunner().invoke(cli, ["report", str(case_path), "--out", str(tmp_path / "out"), "--no-attraction", "--jobs", "1"])


def test_report_fails_on_a_check_expected_to_hold(tmp_path):
    wrong = CH5_CHECKS + "    - {scenario: fig5.1, metric: max_input, published: 2.0, rel: 0.1}\n"
    done = _report(tmp_path, _ch5_with(tmp_path, wrong))
    assert done.exit_code == 1, done.output
    message = "\n".join(line for line in done.stderr.splitlines() if not line.startswith("dtctl report ["))  # not the progress
    # names the case, the check, dtctl's value, the published one and the tolerance
    assert message.startswith("ch5-io: published check 3 (fig5.1: max_input) does not hold: dtctl 5.5715")
    assert "published 2, tolerance rel 0.1" in message
    page = (tmp_path / "out" / "ch5-io.html").read_text()  # the reports are written all the same
    assert "FAILS" in page and "published checks: 3/4 hold" in (tmp_path / "out" / "index.html").read_text()


def test_report_passes_when_the_failing_check_is_expected_to_differ(tmp_path):
    differ = CH5_CHECKS + "    - {scenario: fig5.1, metric: max_input, published: 2.0, rel: 0.1, expect: differ, note: why}\n"
    done = _report(tmp_path, _ch5_with(tmp_path, differ))
    assert done.exit_code == 0, done.output
    page = (tmp_path / "out" / "ch5-io.html").read_text()
    assert "differs (expected)" in page and "why" in page


def test_report_rejects_invalid_checks_before_running(tmp_path):
    done = _report(tmp_path, _ch5_with(tmp_path, "  checks:\n    - {scenario: fig9, metric: stable, published: true}\n"))
    assert done.exit_code == 2 and "published.checks[0].scenario: no scenario 'fig9'" in done.output
    assert not (tmp_path / "out").exists()
