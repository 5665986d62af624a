"""Render a case report and the index as self-contained HTML (inline SVG and CSS, no network)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import sympy

from dtctl.report import figures, mimo
from dtctl.report.checks import format_value
from dtctl.report.glossary import gloss
from dtctl.report.numbers import format_number
from dtctl.report.runs import loop_verdict, target_cost_row
from dtctl.report.observers import observer_section  # issue 15
from dtctl.io import atomic_write_text
from dtctl.templates import environment

# The page templates are files of dtctl/templates/html (package data), rendered by the one
# jinja environment of dtctl.templates (also used by dtctl.sweep.page).

MAX_TYPESET_CHARS = 400
"""LaTeX longer than this is not typeset (the case-file text column still shows it)."""

RUN_COLUMNS = ("max_error", "steady_state_error", "max_input", "estimation_error")
"""The metric columns of the runs table, in order."""


def _math_svg(latex: str) -> str:
    """Typeset a LaTeX fragment with matplotlib's mathtext ('' when mathtext cannot).

    The same fragment gives the same bytes (:data:`dtctl.report.figures.SVG_METADATA`,
    ``svg.hashsalt``).  The tight box is measured once on the Agg canvas
    (``bbox_inches="tight"`` would draw the equation twice).
    """
    if len(latex) > MAX_TYPESET_CHARS:
        return ""
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(0.01, 0.01))
    try:
        figure.text(0, 0, f"${latex}$", fontsize=11)
        buffer = io.StringIO()
        figure.savefig(buffer, format="svg", bbox_inches=figures.tight_bbox(figure, 0.02), metadata=figures.SVG_METADATA)
        text = buffer.getvalue()
        return text[text.index("<svg"):]
    except Exception:  # noqa: BLE001 - mathtext rejects some sympy LaTeX; the text column still shows it
        return ""
    finally:
        plt.close(figure)


class Typesetter:
    """:func:`_math_svg` with a memory, owned by its caller: a fragment met again is not typeset again.

    ``y = x_1`` or ``M(x) q'' + F(x) = G u`` come back in several cases of one
    ``dtctl report``; :func:`dtctl.report.collect.collect_many` keeps one
    Typesetter for all its cases (and drops it with them).
    """

    def __init__(self):
        self._done: dict[str, str] = {}

    def __call__(self, latex: str) -> str:
        if latex not in self._done:
            self._done[latex] = _math_svg(latex)
        return self._done[latex]


def verdict(data) -> str:
    """The one-line verdict of a case: relative degree, minimum phase, stable runs, published checks."""
    a = data.analysis
    parts = [f"relative degree {a['relative_degree'] if a['relative_degree'] is not None else 'undefined'}"]
    mp = a["zero_dynamics"]["minimum_phase"]
    parts.append("no internal dynamics" if mp is None else ("minimum phase" if mp else "NOT minimum phase"))
    if data.runs:
        stable = sum(1 for r in data.runs.values() if r["stable"])
        parts.append(f"{stable}/{len(data.runs)} runs stable")
    if getattr(data, "refusal", None):
        parts.append("NOT SIMULATED (no control law at the equilibrium)")
    checks = getattr(data, "checks", [])
    if checks:
        evaluated = [c for c in checks if c.holds is not None]
        held = sum(1 for c in evaluated if c.check.expect == "hold" and c.holds)
        expected = sum(1 for c in evaluated if c.check.expect == "hold")
        differ = sum(1 for c in evaluated if c.check.expect == "differ")
        text = f"published checks: {held}/{expected} hold"
        if differ:
            text += f", {differ} expected to differ"
        parts.append(text)
    return "; ".join(parts)


def _names(spec) -> dict:
    """Every declared name as a plain symbol (definitions kept as names, not substituted)."""
    names = [*spec.states, *(spec.inputs or [spec.input]), *spec.parameters, *spec.constants, *spec.design, *spec.definitions, "k", "t"]
    return {name: sympy.Symbol(name) for name in names}


def _typeset(lhs: str, text, names: dict, typeset=_math_svg) -> str:
    """The SVG of ``lhs = text`` ('' when the text cannot be parsed or typeset)."""
    from dtctl.case.expr import parse_expression
    from dtctl.errors import ExpressionError

    if isinstance(text, list):  # MIMO (issue 17): a row of the input map, or the list of outputs
        return ""
    try:
        expr = parse_expression(text, names)
    except ExpressionError:
        return ""
    return typeset(f"{lhs} = {sympy.latex(expr, mul_symbol='dot')}")


def _equations(data) -> list[dict]:
    """Rows (name, case-file text, typeset SVG) of the model: dynamics or mechanics, definitions, output."""
    made = getattr(data, "equations", None)
    return made if made is not None else typeset_model(data.case.spec, Typesetter())


def typeset_model(spec, typeset=_math_svg) -> list[dict]:
    """Rows (name, case-file text, typeset SVG) of a case's model (``Case.spec``).

    :func:`dtctl.report.collect.collect_many` calls it, with one
    :class:`Typesetter` for all its cases, while the runs are going on
    (``ReportData.equations``), so that rendering after the runs is shorter.

    Parameters
    ----------
    spec : CaseSpec
    typeset : callable
        LaTeX -> SVG (:func:`_math_svg`, or a :class:`Typesetter`).
    """
    names = _names(spec)
    latex = {name: sympy.latex(symbol) for name, symbol in names.items()}
    rows = []
    for name, text in spec.definitions.items():
        rows.append({"name": name, "text": str(text), "svg": _typeset(latex[name], text, names, typeset)})
    if spec.dynamics is not None:
        for state in spec.states:
            lhs = f"{latex[state]}(k+1)" if spec.kind == "discrete" else rf"\dot{{{latex[state]}}}"
            rows.append({"name": f"{state}{'(k+1)' if spec.kind == 'discrete' else ' (time derivative)'}", "text": str(spec.dynamics[state]),
                         "svg": _typeset(lhs, spec.dynamics[state], names, typeset)})
    else:
        mech = spec.mechanics
        for i, row in enumerate(mech.mass):
            for j, entry in enumerate(row):
                rows.append({"name": f"M[{i + 1},{j + 1}]", "text": str(entry), "svg": _typeset(f"M_{{{i + 1}{j + 1}}}", entry, names, typeset)})
        for i, entry in enumerate(mech.forces):
            rows.append({"name": f"F[{i + 1}]", "text": str(entry), "svg": _typeset(f"F_{{{i + 1}}}", entry, names, typeset)})
        for i, entry in enumerate(mech.input_map):
            rows.append({"name": f"G[{i + 1}]", "text": str(entry), "svg": _typeset(f"G_{{{i + 1}}}", entry, names, typeset)})
        accelerations = ", ".join(mech.velocities)
        rows.append({"name": "M(x) qdd + F(x) = G u", "text": f"positions {', '.join(mech.positions)}, velocities {accelerations}",
                     "svg": typeset(r"M(x)\,\ddot{q} + F(x) = G\,u")})
    rows.append({"name": "y", "text": str(spec.output), "svg": _typeset("y", spec.output, names, typeset)})
    for name, text in spec.outputs.items():
        rows.append({"name": name, "text": str(text), "svg": _typeset(latex.get(name, name), text, names, typeset) if name not in names else ""})
    return rows


def _cell(value, published, differs=None):
    text = format_number(value, 4)
    if published is not None:
        text += f" [{format_value(published) if not isinstance(published, str) else published}]"
        if differs is None and isinstance(published, (int, float)) and not isinstance(published, bool) and isinstance(value, float):
            differs = abs(value - published) > 0.1 * max(abs(published), 1e-12)
    return {"text": text, "differs": bool(differs)}


def _check_rows(data) -> list[dict]:
    rows = []
    for index, outcome in enumerate(data.checks):
        check = outcome.check
        status = outcome.status
        rows.append({
            "index": index,
            "label": check.label,
            "value": format_number(outcome.value, 4) if outcome.holds is not None else "-",
            "published": format_number(check.published),
            "tolerance": check.tolerance_text,
            "difference": "-" if outcome.difference is None else f"{outcome.difference:+.3g}",
            "expect": check.expect,
            "status": status + (f" ({outcome.reason})" if outcome.reason else ""),
            "status_class": "bad" if outcome.failed else ("good" if outcome.holds else ""),
            "row_class": "diff" if outcome.holds is False else "",
            "note": check.note,
        })
    return rows


def _scenario_checks(data) -> dict:
    """(scenario, metric) -> CheckOutcome of the scenario checks (for the runs table)."""
    return {(o.check.scenario, o.check.metric): o for o in data.checks if o.check.scenario is not None}


def _run_rows(data, published, output_names) -> list[dict]:
    by_metric = _scenario_checks(data)
    zero_dynamics = data.analysis["zero_dynamics"]["minimum_phase"] is not None
    rows = []
    for name, run in data.runs.items():
        pub = published.get(name, {}) if isinstance(published.get(name), dict) else {}
        cells = []
        for key in (*RUN_COLUMNS, *(f"outputs.{o}.max_error" for o in output_names)):
            value = run["outputs"].get(key.split(".")[1], {}).get("max_error") if key.startswith("outputs.") else run[key]
            outcome = by_metric.get((name, key))
            if outcome is not None:
                cells.append(_cell(value, outcome.check.published, outcome.holds is False))
            else:
                cells.append(_cell(value, pub.get(key)))
        stable_check = by_metric.get((name, "stable"))
        stable_text = "yes" if run["stable"] else f"no (k = {run['unstable_at']})"
        if stable_check is not None:
            stable_text += f" [{'stable' if stable_check.check.published else 'unstable'}]"
        elif "stable" in pub:
            stable_text += f" [{'stable' if pub['stable'] else 'unstable'}]"
        rows.append({"name": name, "controller": run["controller"], "plant": run["plant"], "stable": run["stable"],
                     "stable_text": stable_text, "stable_differs": stable_check is not None and stable_check.holds is False,
                     "zero_ok": run["zero_dynamics_stable"], "cells": cells, "verdict": loop_verdict(run, zero_dynamics)})
    return rows


def _region_svg(data, published) -> str:
    r = data.region
    if r is None:
        return ""
    if r["kind"] != "plane":
        return figures.interval_figure(r["name"], r["interval"], r["default"])
    bounds = []
    pub = published.get("bounds", {}) if isinstance(published.get("bounds"), dict) else {}
    for key, value in pub.items():
        symbol, _, end = key.rpartition("_")
        if end == "upper" and symbol == r["y_name"]:
            bounds.append(("y", value, f"thesis {symbol} < {value}"))
        elif end == "upper" and symbol == r["x_name"]:
            bounds.append(("x", value, f"thesis {symbol} < {value}"))
    return figures.region_figure(r["x_name"], r["x_grid"], r["y_name"], r["y_grid"], r["stable"], bounds, r["design"])


def _attraction_parts(data) -> dict:
    att = data.analysis.get("attraction")
    if not att:
        return {"attraction": None, "attraction_svg": "", "attraction_extent": [], "attraction_validation": "", "attraction_title": ""}
    validation = att.get("validation") or {}
    text = ""
    if "inside" in validation:
        ratio = validation["basin_ratio"]
        box = " x ".join(f"[{lo:.3g}, {hi:.3g}]" for lo, hi in validation["box"])
        text = (f"{validation['inside']} starts sampled in the set, {validation['inside_diverged']} did not converge; "
                f"{validation['grid_points']} starts over the box {box}: {validation['grid_converged']} converged, "
                f"{validation['grid_certified']} certified (basin ratio {'-' if ratio is None else f'{ratio:.3g}'}; {validation['steps']} steps)")
    svg = ""
    if att["certified"] and not att["unbounded"]:
        basin = getattr(data.attraction, "basin", None) if data.attraction is not None else None
        svg = figures.attraction_figure(att, basin)
    title = {"zero-dynamics": "zero dynamics", "tracking": "tracking-error loop with frozen estimates"}.get(att.get("map"), "map")
    return {"attraction": att, "attraction_svg": svg, "attraction_extent": list(zip(att.get("coordinates") or [], att.get("extent") or [])),
            "attraction_validation": text, "attraction_title": title}


def render_case(data) -> str:
    """The HTML text of one case report.

    Parameters
    ----------
    data : ReportData
        From :func:`dtctl.report.collect.collect`.

    Returns
    -------
    str
    """
    a = data.analysis
    spec = data.case.spec
    published = spec.published or {}
    output_names = sorted({n for r in data.runs.values() for n in r["outputs"]})
    eigen_svg = ""
    eigen_text = ""
    if a["zero_dynamics"]["eigenvalues"]:
        eigen_svg = figures.eigenvalue_figure(a["zero_dynamics"]["eigenvalues"])
        eigen_text = ", ".join(format_number(complex(re, im), 5) for re, im in a["zero_dynamics"]["eigenvalues"])
    zero_map = list(zip(a["zero_dynamics"]["map"]["eta"], a["zero_dynamics"]["map"]["next"])) if a["zero_dynamics"].get("map") else []
    drawn = getattr(data, "run_figures", {}) or {}
    run_figures = [(name, drawn.get(name) or figures.run_figure(data.case, name, table, data.runs.get(name)))
                   for name, table in data.signals.items()]
    units = figures.signal_units(data.case)
    parameters = [{"name": n, "value": p.value, "unknown": p.unknown, "bounds": list(p.bounds) if p.bounds else None} for n, p in spec.parameters.items()]
    constants = list(spec.constants.items()) + [(f"{k} (design)", v) for k, v in spec.design.items()]
    jury_rows = list(zip(a["jury"]["labels"], a["jury"]["conditions"])) if a.get("jury") else []
    regressor_rows = list(zip(a["regressor"]["observation"], a["regressor"]["matrix"])) if a.get("regressor") else []
    return environment().get_template("case.html.j2").render(
        gloss=gloss, unit_y=f" [{units['y']}]" if units.get("y") else "", unit_u=f" [{units['u']}]" if units.get("u") else "",
        name=data.case.name, title=spec.title, verdict=verdict(data), refusal=getattr(data, "refusal", None), kind=spec.kind,
        discretization=spec.discretization.method if spec.discretization else None, states=spec.states, input=spec.input or ", ".join(spec.inputs),
        output=spec.output, equations=_equations(data), parameters=parameters, constants=constants, a=a,
        eigen_svg=eigen_svg, eigen_text=eigen_text, zero_map=zero_map, region_svg=_region_svg(data, published),
        jury_rows=jury_rows, regressor_rows=regressor_rows, checks=_check_rows(data),
        runs=data.runs, run_rows=_run_rows(data, published, output_names), output_names=output_names,
        target_rows=[row for row in (target_cost_row(name, run) for name, run in data.runs.items()) if row is not None],
        run_figures=run_figures, provenance=data.provenance, **_attraction_parts(data),
        observer_section=observer_section(data),  # issue 15 (dtctl/report/observers.py)
        xi_labels=mimo.xi_labels(a), mimo_section=mimo.analysis_section(data),  # several inputs (issue 17): dtctl/report/mimo.py
    )


def results_document(data) -> dict:
    """The machine-readable content of a report (``<case>.results.json``).

    Parameters
    ----------
    data : ReportData

    Returns
    -------
    dict
        ``case``, ``title``, ``verdict``, ``report`` (the HTML file's name),
        ``analysis`` (``dtctl analyze --json``), ``runs`` (``dtctl simulate
        --json`` entries), ``not_simulated`` (why no scenario ran, or null),
        ``checks`` and ``provenance``: plain JSON values.
    """
    checks = [
        {"check": o.check.label, "value": o.value if o.holds is not None else None, "published": o.check.published,
         "expect": o.check.expect, "status": o.status, "holds": o.holds, "note": o.check.note}
        for o in data.checks
    ]
    return {
        "case": data.case.name,
        "title": data.case.spec.title,
        "verdict": verdict(data),
        "report": f"{data.case.name}.html",
        "analysis": data.analysis,
        "runs": data.runs,
        "not_simulated": getattr(data, "refusal", None),
        "checks": checks,
        "provenance": data.provenance,
    }


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, complex):
        return [value.real, value.imag]
    return str(value)


def index_rows(out: Path) -> list[dict]:
    """One row per report in ``out`` (every ``*.results.json`` with its HTML file), by case name.

    Parameters
    ----------
    out : Path

    Returns
    -------
    list of dict
        ``name``, ``verdict``, ``date``.
    """
    rows = []
    for path in sorted(Path(out).glob("*.results.json")):
        try:
            document = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        name = document.get("case")
        if not name or not (Path(out) / f"{name}.html").exists():
            continue
        rows.append({"name": name, "verdict": document.get("verdict", ""), "date": (document.get("provenance") or {}).get("date", "")})
    return rows


def write_reports(datas, out: Path) -> list[Path]:
    """Write one HTML file and one ``results.json`` per case, and ``index.html``, into ``out``.

    The index lists every report in the folder, those of earlier runs
    included (it is rebuilt from the ``*.results.json`` files).

    Parameters
    ----------
    datas : sequence of ReportData
    out : Path
        The folder (created when missing); every file is written atomically.

    Returns
    -------
    list of Path
        The HTML files, the JSON files, then the index.
    """
    out = Path(out)
    paths, documents = [], []
    for data in datas:
        path = out / f"{data.case.name}.html"
        atomic_write_text(path, render_case(data))
        paths.append(path)
        document = out / f"{data.case.name}.results.json"
        atomic_write_text(document, json.dumps(results_document(data), indent=1, allow_nan=False, default=_json_default) + "\n")
        documents.append(document)
    index = out / "index.html"
    atomic_write_text(index, environment().get_template("index.html.j2").render(rows=index_rows(out)))
    return [*paths, *documents, index]
