"""The report of a case with several inputs (issue 17): its runs, panels per output and analysis section.

:mod:`dtctl.report.collect` calls :func:`mimo_runs` (in process) or :func:`mimo_run` per scenario (in a worker)
for a case with ``inputs``;
:mod:`dtctl.report.html` adds :func:`analysis_section` and :func:`xi_labels`.
The runs are those of ``dtctl simulate`` (:mod:`dtctl.sim.mimo_scenario`).
"""

from __future__ import annotations

import html

import numpy as np

from dtctl.report.numbers import format_number


def is_mimo_case(case) -> bool:
    """Whether ``case`` has several inputs (``inputs:``)."""
    return getattr(case.spec, "inputs", None) is not None


def has_loop(analysis) -> bool:
    """Whether the analysis gives a decoupling law to simulate (a vector relative degree; a dynamic extension runs its extended model)."""
    return analysis.decoupling is not None and analysis.tracking is not None and analysis.decoupling.affine


def mimo_run(case, analysis, name: str, compiled=None) -> tuple[dict, dict, str]:
    """(``simulate --json`` entry, signals, figure) of one scenario.

    Parameters
    ----------
    case : Case
    analysis : MimoAnalysisResult
    name : str
    compiled : MimoCompiled, optional

    Returns
    -------
    tuple
    """
    from dtctl.sim.mimo_scenario import simulate_mimo_scenario

    result = simulate_mimo_scenario(case, analysis, name, compiled=compiled, engine="auto")  # numba for a long or ZOH run (dtctl.sim.mimo_kernel)
    metrics = result.run_dict()
    signals = result.signals()
    return metrics, signals, mimo_run_figure(case, name, signals, metrics, result.true_unknowns)


def mimo_runs(case, analysis, names) -> tuple[dict, dict, dict]:
    """Runs, signals and figures of the scenarios ``names`` (in this process), as :func:`dtctl.report.collect.collect` keeps them.

    Parameters
    ----------
    case : Case
    analysis : MimoAnalysisResult
    names : list of str

    Returns
    -------
    runs, signals, figures : dict
        Scenario name -> ``run_dict()``, {column: ndarray}, SVG.
    """
    from dtctl.sim.mimo_scenario import compile_model_or_refuse

    runs, signals, figures = {}, {}, {}
    if not names or not has_loop(analysis):
        return runs, signals, figures
    compiled = compile_model_or_refuse(case, analysis)
    for name in names:
        runs[name], signals[name], figures[name] = mimo_run(case, analysis, name, compiled)
    return runs, signals, figures


def mimo_run_figure(case, name: str, table: dict, metrics: dict | None = None, truth: dict | None = None) -> str:
    """The panels of one MIMO run: one per output (y_i and y_m,i), the errors, the estimates, the inputs.

    Parameters
    ----------
    case : Case
    name : str
    table : dict
        Column -> ndarray (:meth:`dtctl.sim.mimo_scenario.MimoScenarioResult.columns`).
    metrics : dict, optional
        The run's ``simulate --json`` entry (``outputs`` labels the panels, ``unstable_at`` cuts them).
    truth : dict, optional
        Unknown parameter -> true value (dotted line on the estimate panel).

    Returns
    -------
    str
        An inline ``<svg>`` (or ``<img>`` for a dense figure).
    """
    from dtctl.report import figures

    plt = figures.plt
    metrics = metrics or {}
    truth = truth or {}
    outputs = list((metrics.get("outputs") or {}).items())
    inputs = [s.name for s in case.model.inputs]
    thetas = [c for c in table if c.startswith("theta_hat_")]
    unstable_at = metrics.get("unstable_at")
    k = np.asarray(table["k"])
    cut = len(k) if unstable_at is None else min(len(k), int(unstable_at) + 1)
    view = {c: np.asarray(v)[:cut] for c, v in table.items()}
    time_unit = figures.signal_units(case).get("time", "")
    t = view["t"] if time_unit else view["k"]
    rows = len(outputs) + 1 + (1 if thetas else 0) + 1
    figure, axes = plt.subplots(rows, 1, figsize=(10.5, 1.55 * rows), sharex=True)
    axes = np.atleast_1d(axes)
    for axis, (label, entry) in zip(axes, outputs):
        axis.plot(t, view[label], lw=1.0, label=f"{label} = {entry.get('expression', '')}")
        axis.plot(t, view[f"{label}_m"], "--", lw=1.0, label=f"{label}_m")
        axis.set_ylabel(f"output {label}", fontsize=8)
    errors = axes[len(outputs)]
    for label, _ in outputs:
        errors.plot(t, view[f"e_{label}"], lw=1.0, label=f"e_{label} = {label} - {label}_m")
    errors.set_ylabel("tracking errors", fontsize=8)
    if thetas:
        axis = axes[len(outputs) + 1]
        for index, column in enumerate(thetas):
            parameter = column.replace("theta_hat_", "")
            color = f"C{index % 10}"
            axis.plot(t, view[column], lw=1.0, color=color, label=f"{parameter} estimate")
            if parameter in truth:
                axis.axhline(truth[parameter], color=color, ls=":", lw=1.2, label=f"{parameter} true = {format_number(truth[parameter])}")
        axis.set_ylabel("estimates", fontsize=8)
    for name_u in inputs:
        axes[-1].plot(t, view[name_u], lw=1.0, label=name_u)
    axes[-1].set_ylabel("inputs", fontsize=8)
    for axis in axes:
        if unstable_at is not None:
            axis.axvline(t[-1], color="tab:red", lw=1.2, label=f"diverged at k = {unstable_at}")
        axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)
    axes[-1].set_xlabel(f"t [{time_unit}]" if time_unit else "k (samples)")
    axes[0].set_title(f"{case.name}: {name}")
    if len(t) * (3 * len(outputs) + len(thetas) + len(inputs)) > figures.PNG_ABOVE_POINTS:  # the points drawn, as figures.scenario_figure counts them
        return figures.to_png_img(figure, f"{case.name}: {name}")
    return figures.to_svg(figure)


def xi_labels(analysis: dict) -> list[str] | None:
    """``xi_i,s = y_i(k+s)`` per output for a MIMO analysis (None for one output: the template's own labels)."""
    per_output = analysis.get("xi_per_output")
    if not per_output:
        return None
    return [f"xi{i + 1},{s} = y{i + 1}(k+{s})" for i, block in enumerate(per_output) for s in range(len(block))]


def _matrix_html(rows) -> str:
    cells = "".join("<tr>" + "".join(f'<td class="expr">{html.escape(str(v) if isinstance(v, str) else format_number(v, 5))}</td>' for v in row) + "</tr>" for row in rows)
    return f"<table>{cells}</table>"


def analysis_section(data) -> str:
    """The MIMO part of the analysis (decoupling, tracking per output, metrics per output of every run): HTML, '' for one output.

    Parameters
    ----------
    data : ReportData

    Returns
    -------
    str
    """
    a = data.analysis
    if not isinstance(a.get("relative_degree"), list):
        return ""
    parts = ["<h3>Several inputs and outputs (docs/mimo.md)</h3><table>"]
    parts.append(f"<tr><th>inputs</th><td>{html.escape(', '.join(a['inputs']))}</td></tr>")
    parts.append(f"<tr><th>vector relative degree</th><td>{html.escape(str(a['relative_degree']))}</td></tr>")
    parts.append(f"<tr><th>decoupling rank, condition number at the equilibrium</th><td>{a['decoupling_rank']}, {format_number(a['decoupling_condition'], 5)}</td></tr>")
    extension = a.get("dynamic_extension")
    if extension:
        parts.append(f"<tr><th>dynamic extension</th><td>{html.escape(str(extension.get('message', '')))}</td></tr>")
    for i, (poles, alpha) in enumerate(zip(a["tracking"]["poles"], a["tracking"]["alpha"])):
        parts.append(f"<tr><th>tracking y{i + 1}: poles, alpha</th><td>{html.escape(format_number(poles, 4))}; {html.escape(format_number(alpha, 5))}</td></tr>")
    parts.append("</table>")
    if a.get("decoupling_at_equilibrium"):
        parts.append("<p>Decoupling matrix D(x_e), D_ij = dy_i(k+g_i)/du_j:</p>" + _matrix_html(a["decoupling_at_equilibrium"]))
    if data.runs:
        labels = sorted({label for run in data.runs.values() for label in run.get("outputs", {})})
        head = "".join(f"<th>max |e_{label}|</th><th>steady |e_{label}|</th>" for label in labels)
        inputs = sorted({name for run in data.runs.values() for name in run.get("inputs", {})})
        head += "".join(f"<th>max |{name}|</th>" for name in inputs) + "<th>final estimates</th>"
        body = []
        for name, run in data.runs.items():
            cells = "".join(
                f"<td>{format_number(run['outputs'].get(label, {}).get('max_error'), 4)}</td><td>{format_number(run['outputs'].get(label, {}).get('steady_state_error'), 4)}</td>"
                for label in labels
            )
            cells += "".join(f"<td>{format_number(run['inputs'].get(n, {}).get('max_input'), 4)}</td>" for n in inputs)
            estimates = ", ".join(f"{k} = {format_number(v, 7)}" for k, v in (run.get("final_estimates") or {}).items()) if run["controller"] == "adaptive" else "-"
            body.append(f"<tr><td>{html.escape(name)}</td>{cells}<td>{html.escape(estimates)}</td></tr>")
        parts.append(f"<p>Metrics per output and input:</p><table><tr><th>scenario</th>{head}</tr>{''.join(body)}</table>")
    return "".join(parts)
