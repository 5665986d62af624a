"""`dtctl report` on a case that cannot be simulated: the report is written (the analysis) and says why; exit status 1."""

from __future__ import annotations

import json

from click.testing import CliRunner

from dtctl.cli.main import cli

# y(k+1) = 0.5 x1 + b x2 u: u reaches y, but dy(k+1)/du = b x2 vanishes at the equilibrium x = 0,
# so the relative degree is not defined there (Definition 2.1) and there is no linearizing law.
AT_REST = """
name: at-rest
kind: discrete
states: [x1, x2]
input: u
parameters:
  b: {value: 1.0, unknown: true}
dynamics:
  x1: 0.5*x1 + b*x2*u
  x2: 0.2*x2
output: x1
tracking: {poles: [0.5]}
estimator: {type: rls, initial: {b: 0.8}}
reference:
  type: sines
  terms: [{amplitude: 0.1, period: 50}]
scenarios:
  nominal: {controller: nominal, plant: discrete, steps: 50}
"""

GOOD = AT_REST.replace("name: at-rest", "name: good").replace("x1: 0.5*x1 + b*x2*u", "x1: 0.5*x1 + b*u")


def test_report_of_a_case_without_relative_degree_says_so_and_exits_1(tmp_path):
    case = tmp_path / "at-rest.yaml"
    case.write_text(AT_REST)
    good = tmp_path / "good.yaml"
    good.write_text(GOOD)
    out = tmp_path / "reports"
    result = CliRunner().invoke(cli, ["report", str(good), str(case), "--out", str(out), "--no-attraction", "--jobs", "1"])
    assert result.exit_code == 1, result.output
    assert "not simulated" in result.stderr and str(case) in result.stderr and "relative degree is not defined" in result.stderr
    assert "Traceback" not in result.output
    html = (out / "at-rest.html").read_text()
    assert "Not simulated:" in html and "dy(k+1)/du vanishes at the equilibrium" in html
    assert "NOT SIMULATED" in (out / "index.html").read_text()
    document = json.loads((out / "at-rest.results.json").read_text())
    assert document["runs"] == {} and "relative degree" in document["not_simulated"]
    good_document = json.loads((out / "good.results.json").read_text())  # the other case is reported as usual
    assert good_document["not_simulated"] is None and good_document["runs"]["nominal"]["stable"] is True


def test_a_worker_task_runs_nothing_of_a_refused_case(tmp_path):
    """The task a worker process runs (called here: the pool itself is tested in test_report.py) skips the refused case."""
    from dtctl.case.loader import load_case
    from dtctl.report.collect import _worker_runs

    results = {}
    for name, text in (("at-rest", AT_REST), ("good", GOOD)):
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        case = load_case(path)
        file, outcome = _worker_runs(None, str(path), case.sha256, ("nominal",))
        assert file == str(path)
        results[name] = outcome["runs"]
    assert results["at-rest"] == {}
    metrics, table, figure = results["good"]["nominal"]
    assert metrics["stable"] is True and "<svg" in figure and len(next(iter(table.values()))) == 51  # k = 0..50
