"""The ``dtctl`` command line: a thin layer over the library.

Library exceptions become exit statuses here and nowhere else: 2 for bad
input or usage (CaseError), 1 for a failed analysis.  Results go to stdout,
diagnostics to stderr.
"""

from __future__ import annotations

import json
import os
import sys

import click

from dtctl import __version__
from dtctl.errors import AnalysisError, CaseError, DtctlError


def _fail(message: str, status: int) -> None:
    click.echo(message, err=True)
    sys.exit(status)


def run_guarded(action):
    """Run ``action()``, turning library errors into messages and exit statuses.

    Set ``DTCTL_DEBUG=1`` to see the traceback of an unexpected error.
    """
    try:
        return action()
    except CaseError as exc:
        _fail(exc.render(), 2)
    except AnalysisError as exc:
        _fail(f"analysis failed: {exc}", 1)
    except DtctlError as exc:
        _fail(f"error: {exc}", 1)
    except KeyboardInterrupt:
        _fail("interrupted", 130)
    except Exception as exc:  # noqa: BLE001 - the CLI boundary: no traceback for users
        if os.environ.get("DTCTL_DEBUG"):
            raise
        _fail(f"internal error: {type(exc).__name__}: {exc} (set DTCTL_DEBUG=1 for the traceback)", 1)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="dtctl")
def cli():
    """Analysis and adaptive control of nonlinear discrete-time systems."""


@cli.command()
@click.argument("cases", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--free", "free", multiple=True, metavar="SYMBOL", help="Leave a design symbol free (repeatable): Jury conditions and its stability interval.")
@click.option("--json", "as_json", is_flag=True, help="Print the analysis as JSON (one object; a list for several cases).")
def analyze(cases, free, as_json):
    """Relative degree, normal form, zero dynamics, Jury, Lyapunov and regressor of CASES."""

    def action():
        from dtctl.analysis import analyze as analyze_case
        from dtctl.case.loader import load_case

        results = [analyze_case(load_case(path), free=free) for path in cases]
        if as_json:
            payload = [r.to_dict() for r in results]
            click.echo(json.dumps(payload[0] if len(payload) == 1 else payload, indent=2))
            return
        from dtctl.cli.render import render_analysis

        for result in results:
            render_analysis(result.to_dict())

    run_guarded(action)


def main():
    """Console-script entry point."""
    cli(prog_name="dtctl")


if __name__ == "__main__":
    main()
