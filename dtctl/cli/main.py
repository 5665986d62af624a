"""The ``dtctl`` command line: a thin layer over the library.

Library exceptions become exit statuses here and nowhere else: 2 for bad
input or usage (CaseError), 1 for a failed analysis.  Results go to stdout,
diagnostics to stderr.
"""

from __future__ import annotations

import json
import math
import os
import sys

import click

from dtctl import __version__
from dtctl.cli.process import import_command_modules, lazy_numpy_submodules, single_threaded_blas_default
from dtctl.errors import AnalysisError, CaseError, DtctlError, UsageError
from dtctl.sim.registry import ENGINES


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
    except UsageError as exc:  # bad option value or output folder (dtctl/errors.py, docs/errors.md)
        _fail(f"error: {exc}", 2)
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


def _frozen_estimates(ctx, param, values) -> dict:
    """Parse ``--frozen NAME=VALUE`` options into {name: value} (a usage error otherwise)."""
    out = {}
    for text in values:
        name, sep, number = text.partition("=")
        try:
            value = float(number)
        except ValueError:
            value = None
        if not sep or not name.strip() or value is None or not math.isfinite(value):
            raise click.BadParameter(f"expected NAME=VALUE with a finite number, got {text!r}", ctx=ctx, param=param)
        out[name.strip()] = value
    return out


def _finite_option(ctx, param, value):
    """Refuse nan and inf for a float option (click's FloatRange lets nan through)."""
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"expected a finite number, got {value}", ctx=ctx, param=param)
    return value


def _analysis_dict(result, free) -> dict:
    """``result.to_dict()``, with the observer loops of a case that has observers (issue 15; only then is dtctl.observe loaded)."""
    from dtctl.observe import result_has_observers

    data = result.to_dict()
    if not result_has_observers(result):
        return data
    from dtctl.observe.case_loops import with_observer_loops

    return with_observer_loops(result, data, free)


@cli.command()
@click.argument("cases", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--free", "free", multiple=True, metavar="SYMBOL", help="Leave a design symbol free (repeatable): Jury conditions and its stability interval.")
@click.option("--json", "as_json", is_flag=True, help="Print the analysis as JSON (one object; a list for several cases).")
@click.option("--attraction", is_flag=True, help="Also certify a region of attraction (SOS/LMI, slower): of the zero dynamics, or of --attraction-map.")
@click.option("--attraction-map", "attraction_map", type=click.Choice(["zero-dynamics", "tracking"]), default="zero-dynamics", show_default=True,
              help="The map --attraction certifies: the zero dynamics, or the tracking-error loop (e, eta) with frozen estimates and y_m = 0.")
@click.option("--frozen", "frozen", multiple=True, metavar="NAME=VALUE", callback=_frozen_estimates,
              help="Frozen estimate of an unknown parameter for --attraction-map tracking (repeatable; default: the true values).")
@click.option("--mu", type=click.FloatRange(min=0.0, min_open=True), default=None, callback=_finite_option, metavar="MU", help="mu of V2 = ln(1 + mu e'Le): adds beta of eq 2.40 and the steady-state error bound.")
@click.option("--no-cache", "no_cache", is_flag=True,
              help="Analyze even when the output of the same case, options and dtctl is stored (the result cache; see `dtctl cache`).")
@click.pass_context
def analyze(ctx, cases, free, as_json, attraction, attraction_map, frozen, mu, no_cache):
    """Relative degree, normal form, zero dynamics, Jury, Lyapunov and regressor of CASES.

    The console command stores what it prints and prints it again for the same case files
    (same bytes), options, terminal and dtctl/library versions, without importing sympy,
    scipy or pydantic (dtctl/cli/analysis_cache.py, docs/speed.md); --no-cache skips it.
    """

    if (attraction_map != "zero-dynamics" or frozen) and not attraction:
        raise click.UsageError("--attraction-map and --frozen choose what --attraction certifies: add --attraction")

    def action():
        import_command_modules(("dtctl.analysis", "dtctl.case.loader"), console=(ctx.obj or {}).get(CONSOLE, False))
        from dtctl.analysis import analyze as analyze_case
        from dtctl.case.loader import load_case

        results = [
            analyze_case(load_case(path), free=free, attraction=attraction, mu=mu, attraction_map=attraction_map, frozen=frozen or None)
            for path in cases
        ]
        for result in results:  # what is absent and what would give it (issue 11), on stderr
            for note in getattr(result, "notes", ()):  # a MIMO result has no notes
                click.echo(f"note: {result.case.file}: {note}", err=True)
        if as_json:
            payload = [_analysis_dict(r, free) for r in results]
            click.echo(json.dumps(payload[0] if len(payload) == 1 else payload, indent=2))
            return
        from dtctl.cli.render import render_analysis

        for result in results:
            render_analysis(_analysis_dict(result, free))

    if no_cache or not (ctx.obj or {}).get(RESULT_CACHE):
        run_guarded(action)
        return
    from dtctl.cli.analysis_cache import run_cached

    options = {"free": list(free), "attraction": attraction, "attraction_map": attraction_map, "frozen": list(frozen.items()),
               "mu": None if mu is None else repr(mu)}
    run_cached(cases, options, as_json, lambda: run_guarded(action))


@cli.command()
@click.argument("case", type=click.Path(dir_okay=False))
@click.option("--scenario", "scenarios", multiple=True, metavar="NAME", help="Run only this scenario (repeatable; default: all).")
@click.option("--out", "out", type=click.Path(file_okay=False), default="reports", show_default=True, help="Folder for the CSV and metrics JSON of each scenario.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON on stdout.")
@click.option("--engine", type=click.Choice(list(ENGINES)), default="auto", show_default=True,
              help="numpy engine, compiled numba kernel (2-25 s of JIT on the first run of a case, then loaded from the disk cache, see `dtctl cache`; 40-500x faster), auto by estimated cost, or c (the generated C controller in the loop).")
@click.option("--format", "signal_format", type=click.Choice(["csv", "parquet"]), default="csv", show_default=True,
              help="File format of the signals (parquet needs pyarrow: same columns, nulls where the CSV is empty).")
@click.option("--steps", type=click.IntRange(1, 10_000_000), default=None, metavar="N",
              help="Run N samples instead of each scenario's steps (at most 10,000,000).")
@click.option("--record-every", "record_every", type=click.IntRange(min=1), default=1, show_default=True, metavar="N",
              help="Write the signals at k = 0, N, 2N, ... only: memory and files independent of the horizon (metrics still use every sample).")
@click.pass_context
def simulate(ctx, case, scenarios, out, as_json, engine, signal_format, steps, record_every):
    """Run the closed-loop scenarios of CASE; write a CSV and a metrics JSON per scenario."""
    if record_every > 1 and engine == "c":
        raise click.UsageError("--record-every needs --engine numpy, numba or auto (the C engine records every sample)")

    if signal_format == "parquet":
        try:
            import pyarrow.parquet  # noqa: F401 - checked before any run
        except ImportError:
            raise click.UsageError("--format parquet needs pyarrow (pip install pyarrow)") from None

    def action():
        import_command_modules(("dtctl.analysis", "dtctl.case.loader", "dtctl.cli.render", "dtctl.numeric.compile", "dtctl.sim.backend",
                                "dtctl.sim.output", "dtctl.sim.scenario", "dtctl.case.checks", "dtctl.io"),
                               console=(ctx.obj or {}).get(CONSOLE, False))
        from dtctl.analysis import analyze as analyze_case
        from dtctl.case.checks import check_scenario_names, check_simulable
        from dtctl.case.loader import load_case
        from dtctl.cli.render import run_scenarios
        from dtctl.io import prepare_output_folder
        from dtctl.numeric.compile import compile_model
        from dtctl.sim.backend import plan_engines
        from dtctl.sim.output import write_scenario
        from dtctl.sim.scenario import scenario_spec, simulate as simulate_scenario

        loaded = load_case(case)
        names = list(scenarios) or list(loaded.spec.scenarios)
        if not names:
            raise CaseError.single(loaded.file, "scenarios", "the case has no scenarios to simulate")
        check_scenario_names([loaded], names, "--scenario")
        prepare_output_folder(out, create=False)
        if loaded.spec.inputs is not None:  # several inputs (issue 17): dtctl/cli/simulate_mimo.py
            from dtctl.cli.simulate_mimo import simulate_mimo_case

            return simulate_mimo_case(loaded, names, out, as_json, engine, signal_format, steps=steps, record_every=record_every)
        analysis = analyze_case(loaded)
        check_simulable(loaded, analysis, names)
        compiled = compile_model(analysis)
        # each scenario's RunSpec built once: for the plan and for its run
        specs = {name: scenario_spec(loaded, analysis, compiled, name, steps=steps, record_every=record_every) for name in names}
        # auto: the scenarios one compiled loop covers are judged together (dtctl.sim.backend.plan_engines)
        engines = plan_engines(loaded, analysis, compiled, specs, steps=steps)[0] if engine == "auto" else dict.fromkeys(names, engine)
        run_scenarios(loaded, names, out, as_json,
                      lambda name, progress: simulate_scenario(loaded, analysis, name, compiled=compiled, engine=engines[name], progress=progress,
                                                               steps=steps, record_every=record_every, spec=specs[name]),
                      write_scenario, signal_format, steps=steps)

    run_guarded(action)


@cli.command()
@click.argument("cases", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), default="reports", show_default=True, help="Folder for the HTML reports and index.html.")
@click.option("--scenario", "scenarios", multiple=True, metavar="NAME", help="Run only this scenario in each case (repeatable; default: all).")
@click.option("--attraction/--no-attraction", default=True, show_default=True, help="Certify the zero dynamics' region of attraction and draw it over the simulated basin.")
@click.option("--jobs", type=click.IntRange(min=1), default=None, metavar="N", help="Worker processes for the runs (default: the CPUs available).")
def report(cases, out, scenarios, attraction, jobs):
    """Write a self-contained HTML report per case and an index.

    Exits with status 1, after writing every report, when a published-figure
    check the case marks ``expect: hold`` does not hold, or a case cannot be
    simulated (no relative degree, B(x_eq) = 0: its report shows the analysis).
    """

    def action():
        from dtctl.case.loader import load_case
        from dtctl.report.collect import collect_many
        from dtctl.report.html import write_reports

        from dtctl.case.checks import check_scenario_names
        from dtctl.io import prepare_output_folder

        command = "dtctl " + " ".join(sys.argv[1:])
        loaded = [load_case(path) for path in cases]
        check_scenario_names(loaded, list(scenarios), "--scenario")
        prepare_output_folder(out, create=False)
        datas = collect_many(loaded, list(scenarios) or None, command=command, attraction=attraction, jobs=jobs,
                             progress=_report_progress())
        for written in write_reports(datas, out):
            click.echo(str(written))
        failures = [outcome.message(data.case.name, index) for data in datas for index, outcome in data.failed_checks]
        failures += [f"not simulated: {data.refusal}" for data in datas if data.refusal]  # report written, exit 1 (docs/reports.md)
        if failures:
            _fail("\n".join(failures), 1)

    run_guarded(action)


def _report_progress():
    """``dtctl report``'s progress: one line on stderr per case analysed and per batch of runs done, with the time so far."""
    import time

    start = time.monotonic()

    def tell(done: int, total: int, what: str) -> None:
        click.echo(f"dtctl report [{done:>{len(str(total))}}/{total}, {time.monotonic() - start:5.1f} s] {what}", err=True)

    return tell


@cli.group()
def case():
    """Write case files: templates (new) or from physical data (flexlink), to stdout."""


@case.command("flexlink")
@click.option("--modes", type=click.IntRange(1, 6), default=1, show_default=True, help="Number of assumed modes m.")
@click.option("--payload", type=click.FloatRange(0.0, 2.0), default=0.5, show_default=True, callback=_finite_option, help="Payload mass M_L [kg] (the unknown parameter).")
@click.option("--period", "period", type=click.FloatRange(min=0.0, min_open=True, max=1e3), default=0.01, show_default=True, callback=_finite_option, help="Default sampling period T [s].")
@click.option("--beta1", type=float, default=1.0, show_default=True, callback=_finite_option, help="Output re-definition y = x1 + beta1 x3.")
@click.option("--friction", type=click.Choice(["sigmoid", "asymmetric"]), default="sigmoid", show_default=True, help="Coulomb friction model (section 4.6 or 6.2).")
@click.option("--name", default=None, help="Case name (default flexlink-m<modes>).")
def case_flexlink(modes, payload, period, beta1, friction, name):
    """A single-link flexible manipulator with m assumed modes (thesis Appendix C)."""

    def action():
        from dtctl.models.flexlink import flexlink_case_yaml

        click.echo(flexlink_case_yaml(modes=modes, payload=payload, design_T=period, beta1=beta1, friction=friction, name=name), nl=False)

    run_guarded(action)


cli.add_command(__import__("dtctl.cli.sweep_cmd", fromlist=["sweep"]).sweep)  # dtctl sweep (dtctl/cli/sweep_cmd.py)
cli.add_command(__import__("dtctl.cli.validate_cmd", fromlist=["validate"]).validate)  # dtctl validate (dtctl/cli/validate_cmd.py)
case.add_command(__import__("dtctl.cli.case_new_cmd", fromlist=["case_new"]).case_new)  # dtctl case new (interop)
case.add_command(__import__("dtctl.cli.arm_cmd", fromlist=["case_arm"]).case_arm)  # dtctl case arm (dtctl/cli/arm_cmd.py)


RESULT_CACHE = "result_cache"
"""Key of click's context object that turns the analysis-result cache on (set by :func:`main` only)."""

CONSOLE = "console"
"""Key of click's context object: the command runs in its own process, from :func:`main` (process-wide settings are allowed)."""


def main():
    """Console-script entry point: one BLAS thread by default, lazy numpy submodules, the command, then :func:`_skip_final_collection`.

    Only this entry point (the ``dtctl`` script, ``python -m dtctl``) changes the
    environment (:func:`dtctl.cli.process.single_threaded_blas_default`), defers the numpy
    submodules no command uses (:func:`dtctl.cli.process.lazy_numpy_submodules`), imports a
    command's modules without garbage collections (:func:`dtctl.cli.process.imports_without_collections`)
    and uses the analysis-result cache (:mod:`dtctl.cli.analysis_cache`); ``import dtctl``
    and a call of :data:`cli` do none of these.
    """
    single_threaded_blas_default()
    lazy_numpy_submodules()
    try:
        cli(prog_name="dtctl", obj={RESULT_CACHE: True, CONSOLE: True})
    finally:
        _skip_final_collection()


def _skip_final_collection() -> None:
    """Let the interpreter's shutdown skip the garbage collector's passes over every live object.

    At exit CPython runs full collections over every object the collector tracks (the
    modules of sympy, numpy, scipy, pydantic: about 0.3 s of CPU after ``dtctl analyze``
    of a one-state case, a fifth of the command; docs/speed.md).  :func:`gc.freeze`
    moves them to the permanent generation, which those passes skip.  Nothing else
    changes: ``atexit`` handlers and ``weakref.finalize`` callbacks (temporary folders,
    worker pools) still run, and the memory goes back to the system with the process.
    Only the console entry point does this, never a library call.
    """
    import gc

    gc.freeze()


if __name__ == "__main__":
    main()
cli.add_command(__import__("dtctl.cli.codegen_cmd", fromlist=["codegen"]).codegen)  # dtctl codegen (dtctl/cli/codegen_cmd.py, issue 16)
cli.add_command(__import__("dtctl.cli.cache_cmd", fromlist=["cache"]).cache)  # dtctl cache info|clear (dtctl/cli/cache_cmd.py, issue 13)
