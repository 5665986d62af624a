"""The report section comparing observer and estimator options (issue 15).

A case whose scenarios run with an observer (``observer:`` block, see
docs/observers.md) gets a section that sets each such scenario beside its
base scenario (the name without the ending, e.g. ``fig6.9`` for
``fig6.9-joint``): the final parameter estimate and its bias against the
truth, max and steady tracking error, the named outputs' max error (the
tip on the flexible link), max input, and on the test-bed the operations
per sample against the board's budget; and a figure of the estimate
trajectories of each group.  Everything is read from the runs the report
already made (``run_dict()`` and the signal tables): nothing is simulated here.
"""

from __future__ import annotations

import html

from dtctl.report.numbers import format_number

__all__ = ["off_board_loops", "observer_rows", "observer_section"]


def _observer_block(case, name: str):
    from dtctl.case.observer_schema import merge_observer

    scenario = case.spec.scenarios[name]
    return merge_observer(getattr(case.spec, "observer", None), getattr(scenario, "observer", None))


def _option_text(block, scenario=None) -> str:
    """``ekf + filtered-rls (measured)``, ``joint-ekf``, ``rls``: what a scenario runs.

    A scenario without an observer: ``filter + rls`` on the test-bed (its derivative
    filters), else ``exact states`` (+ ``rls`` for an estimating law).
    """
    if block is None:
        if scenario is None or scenario.plant == "testbed":
            return "filter + rls"
        return "exact states" + (" + rls" if scenario.controller in ("adaptive", "direct-adaptive") else "")
    est = block.estimation
    kind = est.type if est.type is not None else ("none" if block.type == "joint-ekf" else "rls")
    parts = [block.type + (f" on {', '.join(block.measured)}" if block.measured and scenario is not None and scenario.plant != "testbed" else "")]
    if kind != "none":
        extra = [] if kind == "rls" else [f"{format_number(est.bandwidth, 3)} rad/s"]
        if block.type != "filter":
            extra.append(f"from the {'estimate' if est.source == 'observer' else 'measurement'}")
        if est.forgetting != 1:
            extra.append(f"lambda {format_number(est.forgetting, 4)}")
        if est.reset:
            extra.append(f"reset below {format_number(est.reset, 3)}")
        parts.append(kind + (f" ({', '.join(extra)})" if extra else ""))
    return " + ".join(parts)


def _truth(case, name: str) -> dict:
    scenario = case.spec.scenarios[name]
    values = {n: float(p.value) for n, p in case.spec.parameters.items() if p.unknown}
    scale = scenario.truth.get("scale")
    if scale is not None:
        values = {n: v * float(scale) for n, v in values.items()}
    for key, value in scenario.truth.items():
        if key in values:
            values[key] = float(value)
    return values


def _uses_observer(case, name: str) -> bool:
    block = _observer_block(case, name)
    if block is None:
        return False
    est = block.estimation
    plain = block.type == "filter" and est.type in (None, "rls") and est.forgetting == 1 and est.reset == 0
    return not plain


def _base_name(case, name: str) -> str | None:
    """The scenario this one varies: the longest other scenario name it starts with, followed by '-'."""
    candidates = [other for other in case.spec.scenarios if other != name and name.startswith(other + "-")]
    return max(candidates, key=len) if candidates else None


def off_board_loops(case) -> dict:
    """The observer loop at rest of the state-observer scenarios off the test-bed, by name.

    On the test-bed the run's own summary carries it (``testbed.observer.loop_at_rest``);
    elsewhere it comes from ``dtctl analyze``'s computation
    (:func:`dtctl.observe.case_loops.case_observer_loops`, at the case's equilibrium
    with theta-hat(0)): the case is analysed here, once, only when it has such a scenario.

    Parameters
    ----------
    case : dtctl.case.loader.Case

    Returns
    -------
    dict
        Scenario name -> ``{"radius", "separation_mismatch"}``.
    """
    from dtctl.observe.case_loops import STATE_OBSERVERS

    wanted = [name for name, scenario in case.spec.scenarios.items()
              if scenario.plant != "testbed" and _uses_observer(case, name) and _observer_block(case, name).type in STATE_OBSERVERS]
    if not wanted:
        return {}
    from dtctl.analysis import analyze
    from dtctl.observe.case_loops import case_observer_loops

    return {entry["scenario"]: entry["loop"] for entry in case_observer_loops(case, analyze(case)) if entry["scenario"] in wanted}


def observer_rows(data, loops=None) -> list[dict]:
    """One row per scenario with an observer, and each one's base scenario first.

    Parameters
    ----------
    data : dtctl.report.collect.ReportData
    loops : dict, optional
        :func:`off_board_loops` (the loop at rest of the runs off the test-bed).

    Returns
    -------
    list of dict
        ``name``, ``group`` (the base scenario), ``option``, ``stable``, ``final`` and
        ``bias`` ({parameter: value}), ``relative_bias``, ``max_error``,
        ``steady_error``, ``output_errors`` ({output: max |e|}), ``max_input``,
        ``operations``, ``utilization`` (None off the test-bed), ``loop_radius`` (the
        observer loop at rest, linearized: :func:`dtctl.observe.analysis.scenario_observer_loop`;
        None without a state observer or off the test-bed).
    """
    case = data.case
    chosen = [name for name in data.runs if _uses_observer(case, name)]
    order = []
    for name in chosen:
        base = _base_name(case, name)
        if base is not None and base in data.runs and base not in order and not _uses_observer(case, base):
            order.append(base)
        order.append(name)
    rows = []
    for name in order:
        run, table = data.runs[name], data.signals.get(name) or {}
        truth = _truth(case, name)
        final, bias = {}, {}
        for parameter, value in truth.items():
            column = table.get(f"theta_hat_{parameter}")
            if column is not None and len(column):
                final[parameter] = float(column[-1])
                bias[parameter] = float(column[-1]) - value
        relative = max((abs(b) / abs(truth[p]) for p, b in bias.items() if truth[p] != 0), default=None)
        board = run.get("testbed") or {}
        observer_ops = board.get("observer")
        operations = observer_ops["total"] if observer_ops else board.get("operations_per_sample")
        utilization = observer_ops["utilization"] if observer_ops else board.get("utilization")
        loop = (observer_ops or {}).get("loop_at_rest") or (loops or {}).get(name) or {}
        block = _observer_block(case, name) if _uses_observer(case, name) else None
        rows.append({
            "name": name, "group": _base_name(case, name) if block is not None else name, "option": _option_text(block, case.spec.scenarios[name]),
            "stable": bool(run["stable"]), "final": final, "bias": bias, "relative_bias": relative,
            "max_error": run["max_error"], "steady_error": run["steady_state_error"],
            "output_errors": {o: v.get("max_error") for o, v in run.get("outputs", {}).items()},
            "max_input": run["max_input"], "operations": operations, "utilization": utilization,
            "loop_radius": loop.get("radius"), "separation_mismatch": loop.get("separation_mismatch"),
        })
    return rows


def _estimate_figure(data, rows) -> str:
    """theta-hat over time, one panel per group (the base scenario and its observer variants)."""
    from dtctl.report.figures import plt, to_svg

    groups = []
    for row in rows:
        if row["group"] not in groups:
            groups.append(row["group"])
    parameters = [n for n, p in data.case.spec.parameters.items() if p.unknown]
    if not groups or not parameters:
        return ""
    parameter = parameters[0]
    figure, axes = plt.subplots(1, len(groups), figsize=(min(3.6 * len(groups), 12.8), 2.8), squeeze=False, sharey=True)
    for axis, group in zip(axes[0], groups):
        truth = None
        for row in rows:
            if row["group"] != group:
                continue
            table = data.signals.get(row["name"]) or {}
            column = table.get(f"theta_hat_{parameter}")
            if column is None:
                continue
            axis.plot(table["t"], column, lw=1.0, label=row["option"])
            truth = _truth(data.case, row["name"]).get(parameter)
        if truth is not None:
            axis.axhline(truth, color="k", lw=0.8, ls="--", label="truth")
        axis.set_title(group or "", fontsize=9)
        axis.set_xlabel("t [s]")
    axes[0][0].set_ylabel(f"{parameter} estimate")
    if axes[0][-1].get_legend_handles_labels()[0]:
        axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # outside: the curves stay visible
    return to_svg(figure)


def _number(value, digits=3) -> str:
    return "" if value is None else html.escape(format_number(value, digits))


def observer_section(data) -> str:
    """The HTML of the section (an empty string for a case without an observer scenario).

    Parameters
    ----------
    data : dtctl.report.collect.ReportData

    Returns
    -------
    str
    """
    rows = observer_rows(data, off_board_loops(data.case) if any(_uses_observer(data.case, n) for n in data.runs) else None)
    if not any(row["group"] != row["name"] for row in rows):
        return ""
    outputs = sorted({o for row in rows for o in row["output_errors"]})
    parameters = sorted({p for row in rows for p in row["final"]})
    head = "".join(f"<th>final {html.escape(p)}-hat</th><th>bias</th>" for p in parameters)
    head += "<th>|bias| / truth</th><th>max |e|</th><th>steady |e|</th>"
    head += "".join(f"<th>max |e_{html.escape(o)}|</th>" for o in outputs)
    head += "<th>max |u|</th><th>operations / sample</th><th>of the board</th><th>loop radius at rest</th><th>separation mismatch</th>"
    lines = []
    for row in rows:
        cells = "".join(f"<td>{_number(row['final'].get(p), 4)}</td><td>{_number(row['bias'].get(p), 3)}</td>" for p in parameters)
        relative = row["relative_bias"]
        cells += f"<td>{'' if relative is None else f'{100 * relative:.1f} %'}</td>"
        cells += f"<td>{_number(row['max_error'])}</td><td>{_number(row['steady_error'])}</td>"
        cells += "".join(f"<td>{_number(row['output_errors'].get(o))}</td>" for o in outputs)
        share = row["utilization"]
        cells += f"<td>{_number(row['max_input'])}</td><td>{'' if row['operations'] is None else int(row['operations'])}</td>"
        cells += f"<td>{'' if share is None else f'{100 * share:.2f} %'}</td>"
        cells += f"<td>{_number(row['loop_radius'], 6)}</td><td>{_number(row['separation_mismatch'], 2)}</td>"
        stable = "" if row["stable"] else " (unstable)"
        lines.append(f"<tr><td>{html.escape(row['name'])}</td><td>{html.escape(row['option'] + stable)}</td>{cells}</tr>")
    figure = _estimate_figure(data, rows)
    return (
        "<h2>Observers and estimators</h2>\n"
        "<p>Each scenario with an observer (docs/observers.md) beside the scenario it varies: the law reads the "
        "observer's state estimate, the estimator the measurement or the estimate. Bias: final estimate minus the "
        "truth. Operations per sample: law, sensors, observer and estimator, counted on their one definition, "
        "against the board's budget. Loop radius at rest: the spectral radius of law + observer + plant linearized "
        "at the initial state (off the test-bed: at the case's equilibrium, as dtctl analyze) (the observer's model as "
        "the plant, its gain or the EKF's steady-state gain, the law's theta-hat(0)); separation mismatch: how far its eigenvalues are from those of the exact-state loop "
        "and the observer error's (0: they separate).</p>\n"
        f"<table><tr><th>scenario</th><th>option</th>{head}</tr>\n" + "\n".join(lines) + "</table>\n"
        + (f'<div class="figure wide">{figure}</div>\n' if figure else "")
    )
