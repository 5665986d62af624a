"""`dtctl analyze` through click's CliRunner: JSON contract of CASE_FORMAT.md and the rich summary."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from conftest import CASES

from dtctl.cli.main import cli

SHIPPED = sorted(p.stem for p in CASES.glob("*.yaml"))
REQUIRED_KEYS = {
    "case", "n", "relative_degree", "linearization", "affine_in_input", "xi", "A", "B", "internal",
    "diffeomorphism_rank", "zero_dynamics", "tracking", "lyapunov", "regressor",
}


def test_the_five_shipped_cases_exist():
    assert {"ch2-full", "ch3-partial", "flexlink", "flexlink-sigma2", "ch5-io"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_json_contract(name):
    result = CliRunner().invoke(cli, ["analyze", str(CASES / f"{name}.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)  # nothing but one JSON object on stdout
    assert REQUIRED_KEYS <= set(data)
    assert data["case"] == name
    assert set(data["zero_dynamics"]) >= {"jacobian", "eigenvalues", "spectral_radius", "minimum_phase"}
    assert set(data["tracking"]) >= {"poles", "alpha", "schur_stable"}
    assert set(data["lyapunov"]) >= {"Lambda", "residual", "K2", "c2"}
    assert data["lyapunov"]["residual"] < 1e-9
    if data["regressor"] is not None:
        assert set(data["regressor"]) >= {"observation", "matrix"}
    # expressions are strings in the case-file syntax: they parse back
    import sympy
    from conftest import loaded

    from dtctl.case.expr import parse_expression

    model = loaded(name).model
    names = {s.name: s for s in (*model.states, model.input, *model.parameters, *model.constants, *model.design)}
    for text in data["xi"] + data["internal"] + [t for t in (data["A"], data["B"]) if t]:
        # the case-file limit of 10,000 characters guards what users write; printed results may be longer
        # (flexlink-m3's xi2 is about 34,000 characters since the multi-mode cases are in cases/)
        assert isinstance(parse_expression(text, names, max_length=max(10_000, len(text))), sympy.Expr)


def test_free_adds_jury_and_region():
    result = CliRunner().invoke(cli, ["analyze", str(CASES / "flexlink.yaml"), "--free", "T", "--free", "beta1", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert set(data["stability_region"]) == {"T", "beta1"}
    assert set(data["jury"]) >= {"polynomial", "conditions"}
    assert len(data["jury"]["conditions"]) == 4  # Jury for a degree-2 polynomial, written as 4 expressions


def test_several_cases_give_a_json_list():
    result = CliRunner().invoke(cli, ["analyze", str(CASES / "ch2-full.yaml"), str(CASES / "ch5-io.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert [d["case"] for d in data] == ["ch2-full", "ch5-io"]


def test_rich_summary_names_the_verdicts():
    result = CliRunner().invoke(cli, ["analyze", str(CASES / "ch3-partial.yaml")])
    assert result.exit_code == 0, result.output
    assert "relative degree g = 2" in result.stdout
    assert "minimum phase" in result.stdout
    assert "0.5" in result.stdout and "0.2" in result.stdout


def test_every_shipped_case_at_once():
    result = CliRunner().invoke(cli, ["analyze", *[str(CASES / f"{n}.yaml") for n in SHIPPED]])
    assert result.exit_code == 0, result.output
    for name in SHIPPED:
        assert name in result.stdout


def test_attraction_entry_in_json():
    # issue 5: the `attraction` entry of `dtctl analyze --attraction --json` (ch3, eq 3.38)
    result = CliRunner().invoke(cli, ["analyze", str(CASES / "ch3-partial.yaml"), "--attraction", "--json"])
    assert result.exit_code == 0, result.output
    att = json.loads(result.stdout)["attraction"]
    assert set(att) >= {"certified", "unbounded", "P", "level", "semi_axes", "extent", "ball_radius", "method",
                        "solver_status", "margin", "validation"}
    assert att["certified"] and not att["unbounded"]
    assert 2.5 <= att["extent"][0] < 5.0  # inside the exact basin (-5, 10), at least half the way to -5
    assert att["validation"]["inside_diverged"] == 0


def test_mu_adds_the_eq_2_40_quantities():
    import numpy as np

    result = CliRunner().invoke(cli, ["analyze", str(CASES / "ch3-partial.yaml"), "--mu", "0.5", "--json"])
    assert result.exit_code == 0, result.output
    lyap = json.loads(result.stdout)["lyapunov"]
    steady = lyap["steady_state"]
    # independent evaluation of beta = alpha1/(c (1 - alpha2)) sqrt(mu lambda_min(Q)/||Lambda||), eq 2.40
    beta = lyap["alpha1"] / (np.sqrt(lyap["c2"]) * (1 - lyap["alpha2"])) * np.sqrt(0.5 * lyap["lambda_min_Q"] / lyap["Lambda_norm"])
    assert steady["beta"] == pytest.approx(beta, rel=1e-12)
    expected = np.sqrt((beta**2 - 1) / (0.5 * lyap["Lambda_norm"])) if beta > 1 else 0.0
    assert steady["bound"] == pytest.approx(expected, rel=1e-12)
    assert "user's assumptions" in steady["assumptions"]
    assert lyap["Lambda_norm"] == pytest.approx(np.linalg.norm(np.array(lyap["Lambda"]), 2), rel=1e-12)


def test_bad_mu_is_a_usage_error():
    result = CliRunner().invoke(cli, ["analyze", str(CASES / "ch3-partial.yaml"), "--mu", "-1"])
    assert result.exit_code == 2
    assert "mu" in result.stderr
