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
        try:
            case = load_case(path)
            entry["name"] = case.name
            if deep:
                from dtctl.analysis import analyze
                from dtctl.case.checks import check_simulable

                check_simulable(case, analyze(case), list(case.spec.scenarios))
        except CaseError as exc:
            entry.update(valid=False, status=2, issues=[{"path": i.path, "message": i.message} for i in exc.issues])
        except ModelError as exc:
            entry.update(valid=False, status=1, issues=[{"path": exc.path, "message": exc.message}])
        except AnalysisError as exc:
            entry.update(valid=False, status=1, issues=[{"path": "", "message": f"analysis failed: {exc}"}])
        except DtctlError as exc:
            entry.update(valid=False, status=1, issues=[{"path": "", "message": str(exc)}])
        results.append(entry)
    return results


@click.command("validate")
@click.argument("cases", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object per file (a list) on stdout.")
@click.option("--deep", is_flag=True, help="Also run the analysis and the pre-simulation checks (relative degree, B(x_eq) != 0; seconds per case).")
def validate(cases, as_json, deep):
    """Parse and check CASES (schema, names, expressions, numbers, weights, equilibrium) without analysing them.

    Every problem of a file is listed with its key path.  Exit status 0 when
    every file is valid, 2 when a file is refused, 1 when only model checks
    (e.g. a singular mass matrix) fail.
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
