"""``dtctl simulate`` of a case with several inputs (issue 17): the glue over :mod:`dtctl.sim.mimo_scenario`.

Called by :func:`dtctl.cli.main.simulate` when the case gives ``inputs``; it
writes the same files (a CSV or Parquet of the signals and a metrics JSON per
scenario) and prints the same table or ``--json`` object, with the metrics per
output (docs/mimo.md).
"""

from __future__ import annotations

from dtctl.errors import UsageError


def simulate_mimo_case(loaded, names, out, as_json: bool, engine: str, signal_format: str, *, steps: int | None = None,
                       record_every: int = 1) -> None:
    """Run the scenarios ``names`` of the MIMO case ``loaded`` and report them.

    Parameters
    ----------
    loaded : Case
        A case with ``inputs`` (its scenario names already checked).
    names : list of str
    out : str
        The output folder (checked by the caller).
    as_json : bool
        Print the metrics as JSON instead of the table.
    engine : str
        ``auto``, ``numpy`` or ``numba`` (:func:`dtctl.sim.mimo_kernel.choose_mimo_engine`); ``c`` is refused.
    signal_format : {"csv", "parquet"}
    steps : int, optional
        ``--steps``: every scenario runs this many samples.
    record_every : int, optional
        ``--record-every``: the signals at k = 0, N, 2N, ... only (the metrics over every sample).

    Raises
    ------
    UsageError
        For ``--engine c`` (exit 2), or ``numba`` on a model numba cannot compile.
    """
    if engine not in ("auto", "numpy", "numba"):
        raise UsageError("--engine", f"{engine}: the loop of several inputs runs on the numpy or numba engine, not C yet (docs/mimo.md, 'Left to do')")
    from dtctl.cli.render import run_scenarios
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.sim.mimo_scenario import (
        compile_model_or_refuse,
        scenario_arguments,
        simulate_mimo_scenario,
        write_mimo_scenario,
        zero_dynamics_linearization,
    )

    # the loop needs no symbolic zero-dynamics Jacobian (32 s for the elbow-flexible arm, unfinished
    # for two flexible links): the runs' zero-dynamics radius comes from the numeric linearization
    analysis = analyze_mimo(loaded, zero_dynamics=False)
    compiled = compile_model_or_refuse(loaded, analysis)
    linearization = zero_dynamics_linearization(analysis)
    for name in names:  # every scenario's refusals before the first run
        scenario_arguments(loaded, analysis, compiled, name)
    if engine == "numba":  # compiled before the first run: a model numba cannot print is refused with nothing written
        from dtctl.sim.mimo_kernel import compile_mimo_kernel

        try:
            compile_mimo_kernel(analysis, compiled)
        except NotImplementedError as exc:
            raise UsageError("--engine", f"numba: {exc}") from exc
    run_scenarios(loaded, names, out, as_json,
                  lambda name, progress: simulate_mimo_scenario(loaded, analysis, name, compiled=compiled, linearization=linearization,
                                                                progress=progress, engine=engine, steps=steps, record_every=record_every),
                  write_mimo_scenario, signal_format, steps=steps)
