"""Bad case files: each gets a message naming the file, the key path and what was expected, and exit status 2.

The table below is the one the issue asks for; every row runs through the
CLI (click's CliRunner), so it also checks that no traceback reaches the user.
"""

from __future__ import annotations

import re

import pytest
import yaml
from click.testing import CliRunner

from dtctl.cli.main import cli


def _mutate(text: str, change) -> str:
    document = yaml.safe_load(text)
    change(document)
    return yaml.safe_dump(document, sort_keys=False)


def _set(path, value):
    def change(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return change


def _delete(path):
    def change(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return change


SENTINEL = "dtctl-pwned-sentinel"

# (id, how to make the file from the valid ch3 text, fragments the message must contain)
BAD_INPUTS = [
    ("unknown-key", lambda t: t + "\ncolour: blue\n", ["colour", "unknown key", "expected one of", "states"]),
    ("unknown-nested-key", lambda t: _mutate(t, _set(["parameters", "theta1", "valu"], 1.0)), ["parameters.theta1", "unknown key 'valu'", "value"]),
    ("missing-state-equation", lambda t: _mutate(t, _delete(["dynamics", "x3"])), ["dynamics", "missing equation for state 'x3'"]),
    ("extra-state-equation", lambda t: _mutate(t, _set(["dynamics", "x9"], "x1")), ["dynamics.x9", "not a state"]),
    ("undeclared-name", lambda t: _mutate(t, _set(["dynamics", "x2"], "0.2*x2 + gamma*x1")), ["dynamics.x2", "undeclared name 'gamma'"]),
    ("import-call", lambda t: _mutate(t, _set(["output"], f"__import__('os').system('touch {SENTINEL}')")), ["output", "allowed functions", "attribute access"]),
    ("import-call-bare", lambda t: _mutate(t, _set(["output"], '__import__("os")')), ["output", "__import__"]),
    ("attribute-access", lambda t: _mutate(t, _set(["dynamics", "x1"], "x1.__class__")), ["dynamics.x1", "attribute"]),
    ("wrong-type-states", lambda t: _mutate(t, _set(["states"], "x1")), ["states", "list"]),
    ("wrong-type-value", lambda t: _mutate(t, _set(["parameters", "theta2", "value"], "big")), ["parameters.theta2.value", "number"]),
    ("wrong-type-expression", lambda t: _mutate(t, _set(["dynamics", "x4"], [1, 2])), ["dynamics.x4", "expected"]),
    ("boolean-expression", lambda t: _mutate(t, _set(["output"], True)), ["output", "boolean"]),
    ("poles-outside-unit-circle", lambda t: _mutate(t, _set(["tracking", "poles"], [0.9, 1.2])), ["tracking.poles", "unit circle", "1.2"]),
    ("wrong-number-of-poles", lambda t: _mutate(t, _set(["tracking", "poles"], [0.9])), ["tracking.poles", "expected g = 2 poles"]),
    ("singular-coordinate-change", lambda t: _mutate(t, _set(["internal"], ["x3", "x4"])), ["internal", "singular", "rank"]),
    ("wrong-number-of-internal", lambda t: _mutate(t, _set(["internal"], ["x4"])), ["internal", "expected n - g"]),
    ("not-an-equilibrium", lambda t: _mutate(t, _set(["equilibrium"], {"x1": 1.0})), ["equilibrium", "not an equilibrium"]),
    ("bad-name", lambda t: _mutate(t, _set(["name"], "Ch3 Partial")), ["name", "pattern"]),
    ("reserved-name", lambda t: _mutate(t, _set(["constants"], {"sin": 1.0})), ["constants.sin", "reserved"]),
    ("duplicate-key", lambda t: t + "\ntitle: again\n", ["duplicate key 'title'"]),
    ("malformed-yaml", lambda t: t.replace("states: [x1, x2, x3, x4]", "states: [x1, x2, x3, x4"), ["malformed YAML", "line"]),
    ("empty-file", lambda t: "", ["file is empty"]),
    ("only-comments", lambda t: "# nothing here\n", ["file is empty"]),
    ("top-level-list", lambda t: "- a\n- b\n", ["expected a mapping"]),
    ("ten-megabytes", lambda t: t + "\n# " + "x" * 10_000_000 + "\n", ["10.0 MB", "limited to 1 MB"]),
    ("deeply-nested-expression", lambda t: _mutate(t, _set(["output"], "(" * 500 + "x3" + ")" * 500)), ["output", "nested"]),
    ("deeply-nested-function", lambda t: _mutate(t, _set(["output"], "sin(" * 150 + "x3" + ")" * 150)), ["output", "nested"]),
    ("huge-power", lambda t: _mutate(t, _set(["output"], "9**9**9")), ["output"]),
    ("alias-bomb", lambda t: "a: &a [1, 1]\nb: &b [*a, *a]\nc: [*b, *b]\n", ["aliases"]),
    ("continuous-without-discretization", lambda t: _mutate(t, _set(["kind"], "continuous")), ["discretization"]),
    ("free-symbol-not-design", None, ["--free", "not a design symbol"]),
]


@pytest.mark.parametrize("row", BAD_INPUTS, ids=[row[0] for row in BAD_INPUTS])
def test_bad_input_is_rejected_with_status_2(row, ch3_text, tmp_path, monkeypatch):
    name, make, fragments = row
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "case.yaml"
    args = ["analyze", str(path)]
    if make is None:  # a usage error rather than a file error
        path.write_text(ch3_text)
        args += ["--free", "T"]
    else:
        path.write_text(make(ch3_text))
    result = CliRunner().invoke(cli, args)
    message = result.stderr if hasattr(result, "stderr") else result.output
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert "Traceback" not in result.output
    assert str(path) in message, message
    for fragment in fragments:
        assert fragment.lower() in message.lower(), (fragment, message)
    assert not (tmp_path / SENTINEL).exists(), "a case file ran code"
    assert result.stdout == "" or not re.search(r"\{", result.stdout), "nothing on stdout for a rejected case"


def test_every_issue_is_reported_at_once(ch3_text, tmp_path):
    text = _mutate(ch3_text, _set(["dynamics", "x2"], "foo"))
    text = _mutate(text, _set(["dynamics", "x3"], "bar"))
    path = tmp_path / "case.yaml"
    path.write_text(text)
    result = CliRunner().invoke(cli, ["analyze", str(path)])
    assert result.exit_code == 2
    assert "dynamics.x2" in result.stderr and "dynamics.x3" in result.stderr


def test_missing_file(tmp_path):
    result = CliRunner().invoke(cli, ["analyze", str(tmp_path / "nope.yaml")])
    assert result.exit_code == 2
    assert "no such file" in result.stderr


@pytest.mark.parametrize("row", [r for r in BAD_INPUTS if r[1] is not None], ids=[r[0] for r in BAD_INPUTS if r[1] is not None])
def test_validate_reports_the_bad_input_table(row, ch3_text, tmp_path):
    # issue 14 item 3: `dtctl validate` (parse and check only) reports each file's errors with their key paths
    name, make, fragments = row
    path = tmp_path / "case.yaml"
    path.write_text(make(ch3_text))
    needs_analysis = name in ("wrong-number-of-poles", "singular-coordinate-change", "wrong-number-of-internal")
    if needs_analysis:  # these need the relative degree: plain validate accepts them, validate --deep refuses them
        assert CliRunner().invoke(cli, ["validate", str(path)]).exit_code == 0
    result = CliRunner().invoke(cli, ["validate", *(["--deep"] if needs_analysis else []), str(path)])
    assert result.exit_code == 2, result.output
    assert str(path) in result.stderr and "Traceback" not in result.output
    for fragment in fragments:
        assert fragment.lower() in result.stderr.lower(), (fragment, result.stderr)


def test_validate_lists_every_error_of_a_file_at_once(ch3_text, tmp_path):
    text = _mutate(ch3_text, _set(["parameters", "theta1", "value"], float("nan")))
    text = _mutate(text, _set(["tracking", "poles"], [0.5, float("inf")]))
    text = _mutate(text, _set(["parameters", "theta2", "value"], "big"))
    text = _mutate(text, _set(["colour"], "blue"))
    path = tmp_path / "case.yaml"
    path.write_text(text)
    result = CliRunner().invoke(cli, ["validate", "--json", str(path), str(tmp_path / "missing.yaml")])
    assert result.exit_code == 2
    import json

    first, second = json.loads(result.stdout)
    paths = {issue["path"] for issue in first["issues"]}
    assert {"parameters.theta1.value", "tracking.poles[1]", "parameters.theta2.value", "colour"} <= paths, first
    assert not second["valid"] and "no such file" in second["issues"][0]["message"]


def test_number_and_schema_issues_name_the_same_key_path():
    """The raw-document walk (case/checks.py) and the pydantic errors (case/validation_errors.py) print one path syntax."""
    from dtctl.case.checks import number_issues
    from dtctl.case.validation_errors import format_path

    document = {"parameters": {"theta1": {"bounds": [0.0, float("nan")]}}, "poles": [0.5, float("inf")]}
    paths = sorted(issue.path for issue in number_issues(document))
    assert paths == ["parameters.theta1.bounds[1]", "poles[1]"]
    assert format_path(("parameters", "theta1", "bounds", 1)) == "parameters.theta1.bounds[1]"
    deep = {"a": [[[[1.0]]]]}
    (issue,) = number_issues(deep, max_depth=3)
    assert issue.path == "a[0][0]" and "nested more than 3 levels deep" in issue.message


@pytest.mark.parametrize(
    "key, table",
    [(("scenarios", "adaptive", "controller"), "CONTROLLERS"), (("scenarios", "adaptive", "plant"), "PLANTS"), (("estimator", "type"), "ESTIMATORS")],
)
def test_unknown_part_names_list_the_registered_ones(key, table, ch3_text, tmp_path):
    """The schema's choices come from dtctl/sim/registry.py: the message lists every name a case may give, in its order."""
    from dtctl.case.schema import NOT_CASE_PLANTS
    from dtctl.sim import registry

    path = tmp_path / "case.yaml"
    path.write_text(_mutate(ch3_text, _set(list(key), "bogus")))
    result = CliRunner().invoke(cli, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    message = result.stderr
    assert ".".join(key) in message and "'bogus'" in message
    names = [name for name in getattr(registry, table) if name not in NOT_CASE_PLANTS]
    positions = [message.find(f"'{name}'") for name in names]
    assert -1 not in positions and positions == sorted(positions), (names, message)
    assert "zoh-reference" not in message
