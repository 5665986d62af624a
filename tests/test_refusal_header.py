"""A refusal about the command's options is headed "refused", not "invalid case file" (dtctl/errors.py, docs/errors.md).

``CaseError`` carries both kinds (exit status 2 either way): problems of the file (schema, names,
expressions) and options the accepted file cannot satisfy (``--attraction`` on an unstable
linearization, ``--frozen`` without the tracking map, a ``--grid`` axis it lacks).  The header
says which, so that a user does not look for a mistake in a valid file.
"""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from dtctl.cli.main import cli
from dtctl.errors import CaseError, CaseIssue
from dtctl.testing.small_cases import ONE_STATE_CASE

ROOT = Path(__file__).resolve().parents[1]


def test_header_names_the_kind_of_problem():
    option = CaseError("c.yaml", [CaseIssue("--grid", "axes 'a' and 'b' set the same quantity")])
    message_only = CaseError.single("c.yaml", "", "--mu: must be positive")
    file_problem = CaseError.single("c.yaml", "dynamics.x", "unknown name 'z'")
    mixed = CaseError("c.yaml", [CaseIssue("--grid", "bad"), CaseIssue("tracking.poles[0]", "expected a number")])
    assert option.render().splitlines() == ["c.yaml: refused", "  --grid: axes 'a' and 'b' set the same quantity"]
    assert message_only.render().splitlines()[0] == "c.yaml: refused"
    assert file_problem.render().splitlines() == ["c.yaml: invalid case file", "  dynamics.x: unknown name 'z'"]
    assert mixed.render().splitlines()[0] == "c.yaml: invalid case file"  # any problem of the file: the file is invalid
    assert str(option) == option.render() and option.is_refusal and not mixed.is_refusal


def test_cli_option_refusal_keeps_exit_2_with_its_own_header(tmp_path):
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    done = CliRunner().invoke(cli, ["analyze", str(tmp_path / "one.yaml"), "--attraction", "--frozen", "b=1"])
    assert done.exit_code == 2
    assert done.output.splitlines()[:2] == [f"{tmp_path / 'one.yaml'}: refused",
                                            "  --frozen sets the estimates of the tracking loop: use it with --attraction-map tracking"]


def test_unstable_zero_dynamics_attraction_is_refused_not_invalid():
    # the example of the brief: arm2-flexible's zero dynamics has spectral radius 1.00631 >= 1 at the equilibrium
    case = str(ROOT / "cases" / "mimo" / "arm2-flexible.yaml")
    done = CliRunner().invoke(cli, ["analyze", case, "--attraction"])
    assert done.exit_code == 2
    lines = done.output.splitlines()
    assert lines[0] == f"{case}: refused"
    assert lines[1].startswith("  --attraction: the linearization of the zero dynamics at the equilibrium is not stable")
    assert "invalid case file" not in done.output
