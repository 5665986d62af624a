"""``dtctl validate CASE...``: parse and check case files only (no analysis), every problem at once."""

from __future__ import annotations

import json

import click


def validate_files(paths, deep: bool = False) -> list[dict]:
    """Load every file and collect its problems.

    Parameters
    ----------
    paths : list of str
        Case files.
    deep : bool
        Also run the structural analysis and the checks made before a
        simulation (relative degree, poles count, internal coordinates,
        B(x_eq) != 0): slower (seconds per case).

    Returns
    -------
    list of dict
        One per file: ``file``, ``valid``, ``status`` (0, 1 or 2) and
        ``issues`` (``path``, ``message``).
    """
    from dtctl.case.loader import load_case
    from dtctl.errors import AnalysisError, CaseError, DtctlError, ModelError

    results = []
    for path in paths:
        entry = {"file": str(path), "valid": True, "status": 0, "issues": []}

        def fail(status, issues, entry=entry):  # added to what was found before (the observer blocks' problems)
            entry.update(valid=False, status=max(entry["status"], status), issues=entry["issues"] + issues)

        try:
            case = load_case(path)
            entry["name"] = case.name
            observer_issues = check_observers(case)
            if observer_issues:
                fail(1, observer_issues)
            if deep:
                from dtctl.analysis import analyze
                from dtctl.case.checks import check_simulable

                check_simulable(case, analyze(case), list(case.spec.scenarios))
        except CaseError as exc:
            fail(2, [{"path": i.path, "message": i.message} for i in exc.issues])
        except ModelError as exc:
            fail(1, [{"path": exc.path, "message": exc.message}])
        except AnalysisError as exc:
            fail(1, [{"path": "", "message": f"analysis failed: {exc}"}])
        except DtctlError as exc:
            fail(1, [{"path": "", "message": str(exc)}])
        results.append(entry)
    return results


def check_observers(case) -> list[dict]:
    """The problems of the case's ``observer:`` blocks against its states and outputs (issue 15).

    Each scenario's block over the case's (:func:`dtctl.observe.setup.check_scenario_observer`):
    ``measured`` names (states, or outputs linear in the states), the sizes of Q, R
    and P0 and of the poles, ``x0`` names, the model the case can give.  Without an
    observer block nothing is imported.

    Parameters
    ----------
    case : dtctl.case.loader.Case

    Returns
    -------
    list of dict
        ``path`` and ``message`` per problem (one per scenario at most).
    """
    from dtctl.errors import CaseError
    from dtctl.observe.setup import check_scenario_observer, has_observer_blocks

    if not has_observer_blocks(case):
        return []
    from dtctl.sim.scenario import scenario_testbed

    spec = case.spec

    issues, seen = [], set()
    for name in spec.scenarios:
        try:
            testbed, _design = scenario_testbed(case, name)
            check_scenario_observer(case, name, testbed=testbed)
        except CaseError as exc:
            for issue in exc.issues:
                if (issue.path, issue.message) not in seen:  # a case-level block's problem once, not per scenario
                    seen.add((issue.path, issue.message))
                    issues.append({"path": issue.path, "message": issue.message})
    return issues


@click.command("validate")
@click.argument("cases", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object per file (a list) on stdout.")
@click.option("--deep", is_flag=True, help="Also run the analysis and the pre-simulation checks (relative degree, B(x_eq) != 0; seconds per case).")
def validate(cases, as_json, deep):
    """Parse and check CASES (schema, names, expressions, numbers, weights, equilibrium) without analysing them.

    Every problem of a file is listed with its key path.  Exit status 0 when
    every file is valid, 2 when a file is refused, 1 when only model checks
    (e.g. a singular mass matrix, an observer's measured name or covariance
    size) fail.
    """
    from dtctl.cli.main import run_guarded

    def action():
        results = validate_files(cases, deep=deep)
        if as_json:
            click.echo(json.dumps(results, indent=2))
        else:
            for entry in results:
                if entry["valid"]:
                    click.echo(f"{entry['file']}: ok ({entry['name']})")
                    continue
                click.echo(f"{entry['file']}: invalid case file", err=True)
                for issue in entry["issues"]:
                    text = f"{issue['path']}: {issue['message']}" if issue["path"] else issue["message"]
                    click.echo(f"  {text}", err=True)
        status = max((entry["status"] for entry in results), default=0)
        if status:
            raise SystemExit(status)

    run_guarded(action)
