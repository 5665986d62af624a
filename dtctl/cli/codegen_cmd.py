"""``dtctl codegen``: the C99 library of a scenario's controller side (issue 16)."""

from __future__ import annotations

from pathlib import Path

import click

from dtctl.errors import CaseError


@click.command()
@click.argument("case", type=click.Path(dir_okay=False))
@click.option("--scenario", default=None, metavar="NAME", help="The scenario whose controller to generate (default: the case's first).")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Folder for <prefix>.h, <prefix>.c, example_main.c and the Makefile.")
@click.option("--float32/--float64", "single", default=None, help="dt_real precision (default: the scenario's; float32 on a float32 test-bed).")
@click.option("--prefix", default="dtctl_controller", show_default=True, help="C identifier prefix and file stem.")
@click.option("--check/--no-check", default=True, show_default=True, help="Compile the generated files with cc -std=c99 -Wall -Wextra -Werror -pedantic.")
def codegen(case, scenario, out, single, prefix, check):
    """Write a self-contained C99 library of CASE's controller: init() and step() per sample.

    Supported: the adaptive, nominal, pd and direct-adaptive controllers (affine
    law or Newton inversion), their guards, RLS and projection, and on a
    test-bed the board's sensor processing (encoder wrap-around, camera
    scaling, velocity filters, D/A code, computation delay), and the
    scenario's observer (EKF, joint EKF, fixed gain; the filtered regressor,
    forgetting, resetting).  The reference is fed by the caller (y_m(k..k+g)
    in the inputs).
    """
    from dtctl.cli.main import run_guarded

    def action():
        import numpy as np

        from dtctl.analysis import analyze
        from dtctl.case.loader import load_case
        from dtctl.codegen.build import CompileError, compile_shared
        from dtctl.codegen.generate import Unsupported, generate_controller
        from dtctl.numeric.compile import compile_model
        from dtctl.io import atomic_write_text
        from dtctl.sim.scenario import build_run

        loaded = load_case(case)
        names = list(loaded.spec.scenarios)
        if not names:
            raise CaseError.single(loaded.file, "scenarios", "the case has no scenario: codegen generates a scenario's controller")
        name = scenario or names[0]
        if name not in loaded.spec.scenarios:
            raise CaseError.single(loaded.file, "scenarios", f"no scenario named '{name}'; the case has: {', '.join(names)}")
        if loaded.spec.inputs is not None:  # issue 17: the MIMO loop runs on the numpy engine (docs/mimo.md)
            raise CaseError.single(loaded.file, "inputs", "cannot generate C for a case with several inputs yet (its decoupling law runs on the numpy engine: docs/mimo.md)")
        analysis = analyze(loaded)
        compiled = compile_model(analysis)
        spec = build_run(loaded, analysis, compiled, name, record=False)
        dtype = None if single is None else (np.float32 if single else np.float64)
        try:
            generated = generate_controller(loaded, analysis, compiled, spec, dtype=dtype, prefix=prefix)
        except Unsupported as exc:
            raise CaseError.single(loaded.file, f"scenarios.{name}", f"cannot generate C: {exc}") from None
        if check:
            try:
                compile_shared(generated.source, generated.header, generated.prefix)
            except CompileError as exc:
                raise CaseError.single(loaded.file, f"scenarios.{name}", f"the generated code does not compile: {exc}") from None
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        for file_name, text in generated.files().items():
            atomic_write_text(folder / file_name, text)
            click.echo(str(folder / file_name))
        ops = generated.operations
        click.echo(f"{name}: {sum(v for k, v in ops.items() if k not in ('compare', 'select'))} operations per sample ({', '.join(f'{k} {v}' for k, v in ops.items())}); "
                   f"state {generated.state_bytes} B, constants {generated.static_bytes} B", err=True)

    run_guarded(action)
