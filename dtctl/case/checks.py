"""Boundary checks of a case file that pydantic's shape checks do not cover (issue 18).

* every number of the document is finite and representable as a float
  (:func:`number_issues`, on the raw YAML document, so the key path is exact);
* the weights P0, R and Q are positive numbers or symmetric positive definite
  matrices of the right size, with a bounded condition number
  (:func:`weight_issues`);
* a design period is positive, files named by the case stay inside its
  folder tree (:func:`path_issues`);
* before a simulation: the relative degree exists and B(x_eq) != 0 at the
  values the controller uses (:func:`check_simulable`).

Refusals of the document are :class:`~dtctl.errors.CaseIssue` lists (exit 2);
refusals that need the model are :class:`~dtctl.errors.ModelError` (exit 1).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from dtctl.case.validation_errors import format_path
from dtctl.errors import CaseIssue, ModelError, UsageError

MAX_MAGNITUDE = 1e300
"""Largest |number| accepted anywhere in a case or sweep file (a float's range, with margin)."""

MAX_DEPTH = 64
"""Deepest nesting of mappings and lists accepted in a case or sweep file (real files use 5)."""

WEIGHT_EIGEN_RANGE = (1e-100, 1e100)
"""Eigenvalues of P0, R and Q must lie in this range: 1e-300 would overflow the RLS inverse."""

MAX_WEIGHT_CONDITION = 1e12
"""Largest condition number of a P0, R or Q matrix (beyond it the RLS and Lyapunov solves lose all digits)."""

SYMMETRY_TOLERANCE = 1e-12
"""Relative asymmetry |W - W'| / |W| accepted in a weight matrix."""

ALLOW_OUTSIDE_ENV = "DTCTL_ALLOW_OUTSIDE_PATHS"
"""Set to 1 to let ``plant_case`` and a sweep file's ``case`` name files outside the folder tree."""


def number_issues(document, max_depth: int = MAX_DEPTH) -> list[CaseIssue]:
    """Non-finite, oversized or too deeply nested values of a parsed YAML document.

    Walks the document iteratively (a 20,000-deep list cannot exhaust the
    stack).

    Parameters
    ----------
    document : object
        The parsed YAML (mappings, lists, scalars).
    max_depth : int
        Deepest nesting accepted.

    Returns
    -------
    list of CaseIssue
        One per offending value, with its key path.
    """
    issues = []
    stack = [((), document)]
    while stack:
        parts, value = stack.pop()
        if len(parts) > max_depth:
            issues.append(CaseIssue(format_path(parts[:max_depth]), f"nested more than {max_depth} levels deep"))
            continue
        if isinstance(value, dict):
            stack.extend(((*parts, str(k)), v) for k, v in reversed(list(value.items())))
        elif isinstance(value, list):
            stack.extend(((*parts, i), v) for i, v in reversed(list(enumerate(value))))
        elif isinstance(value, bool):
            continue
        elif isinstance(value, float):
            if not math.isfinite(value):
                issues.append(CaseIssue(format_path(parts), f"expected a finite number, found {value}"))
            elif abs(value) > MAX_MAGNITUDE:
                issues.append(CaseIssue(format_path(parts), f"expected a number of magnitude at most {MAX_MAGNITUDE:g}"))
        elif isinstance(value, int):
            if value.bit_length() > 1000 or abs(value) > MAX_MAGNITUDE:
                digits = str(len(str(abs(value)))) if value.bit_length() < 13_000 else "more than 3900"
                issues.append(CaseIssue(format_path(parts), f"integer of {digits} digits; expected a number of magnitude at most {MAX_MAGNITUDE:g}"))
    return issues


def weight_issues(value, path: str, size: int | None) -> list[CaseIssue]:
    """Check a weight (P0, R, Q): a positive number or an SPD ``size`` x ``size`` matrix.

    Parameters
    ----------
    value : number or list of lists
    path : str
        Its key path, for messages.
    size : int or None
        The required size (None: only square).

    Returns
    -------
    list of CaseIssue
    """
    low, high = WEIGHT_EIGEN_RANGE
    if not isinstance(value, list):
        number = float(value)
        if not low <= number <= high:
            return [CaseIssue(path, f"expected a positive number in [{low:g}, {high:g}] (meaning that number times I) or an SPD matrix, found {value}")]
        return []
    rows = len(value)
    if rows == 0 or any(len(row) != rows for row in value):
        lengths = [len(row) for row in value]
        return [CaseIssue(path, f"expected a square matrix (a list of equal rows), found {rows} rows of lengths {lengths}")]
    if size is not None and rows != size:
        return [CaseIssue(path, f"expected a number or a {size}x{size} matrix, found {rows}x{rows}")]
    matrix = np.array(value, dtype=float)
    scale = float(np.max(np.abs(matrix)))
    if scale == 0.0:
        return [CaseIssue(path, "the matrix is zero; expected a symmetric positive definite matrix")]
    if float(np.max(np.abs(matrix - matrix.T))) > SYMMETRY_TOLERANCE * scale:
        return [CaseIssue(path, "the matrix is not symmetric; expected a symmetric positive definite matrix")]
    eigenvalues = np.linalg.eigvalsh((matrix + matrix.T) / 2)
    smallest, largest = float(eigenvalues[0]), float(eigenvalues[-1])
    if smallest <= 0:
        return [CaseIssue(path, f"the matrix is not positive definite (smallest eigenvalue {smallest:.3g})")]
    if smallest < low or largest > high:
        return [CaseIssue(path, f"eigenvalues {smallest:.3g} .. {largest:.3g}; expected them within [{low:g}, {high:g}]")]
    if largest / smallest > MAX_WEIGHT_CONDITION:
        return [CaseIssue(path, f"condition number {largest / smallest:.3g} exceeds {MAX_WEIGHT_CONDITION:g}; the matrix is numerically singular")]
    return []


def spec_issues(spec) -> list[CaseIssue]:
    """Value checks of a validated :class:`~dtctl.case.schema.CaseSpec` that need no model.

    Parameters
    ----------
    spec : CaseSpec

    Returns
    -------
    list of CaseIssue
    """
    issues = []
    p = sum(1 for parameter in spec.parameters.values() if parameter.unknown)
    if spec.estimator is not None:
        issues += weight_issues(spec.estimator.P0, "estimator.P0", p if p else None)
        issues += weight_issues(spec.estimator.R, "estimator.R", None)
    issues += weight_issues(spec.lyapunov.Q, "lyapunov.Q", len(spec.tracking.poles))
    disc = spec.discretization
    if disc is not None and isinstance(disc.period, str):
        name = disc.period
        if name in spec.design and not spec.design[name] > 0:
            issues.append(CaseIssue(f"design.{name}", f"'{name}' is the sampling period (discretization.period): expected a positive number, found {spec.design[name]}"))
        for scenario_name, scenario in spec.scenarios.items():
            if name in scenario.design and not scenario.design[name] > 0:
                issues.append(CaseIssue(f"scenarios.{scenario_name}.design.{name}", f"'{name}' is the sampling period: expected a positive number, found {scenario.design[name]}"))
    return issues


def outside_paths_allowed() -> bool:
    """Whether ``DTCTL_ALLOW_OUTSIDE_PATHS=1`` lets case and sweep files name files outside their folder tree."""
    return os.environ.get(ALLOW_OUTSIDE_ENV, "") not in ("", "0")


def resolve_inside(base_file: str | Path, relative: str, levels_up: int = 0) -> tuple[Path, str | None]:
    """Resolve ``relative`` against the folder of ``base_file``, refusing a path that leaves its tree.

    Parameters
    ----------
    base_file : str or Path
        The file that names the other file (a case or sweep file).
    relative : str
        The path as written in that file.
    levels_up : int
        The tree starts this many folders above ``base_file``'s folder (0 for
        a case's ``plant_case``; 1 for a sweep file's ``case``, so that
        ``sweeps/x.yaml`` may name ``../cases/y.yaml``).

    Returns
    -------
    path : Path
        The resolved path (symbolic links followed).
    problem : str or None
        Why the path is refused (None when accepted); the contents of the
        file are never read here.
    """
    folder = Path(base_file).resolve().parent
    path = (folder / relative).resolve()
    tree = folder.parents[levels_up - 1] if levels_up > 0 and len(folder.parents) >= levels_up else folder
    if not outside_paths_allowed():
        try:
            path.relative_to(tree)
        except ValueError:
            return path, (
                f"{relative!s} resolves outside the folder tree {tree}; "
                f"keep the file in that folder (or below), or set {ALLOW_OUTSIDE_ENV}=1"
            )
    if not path.is_file():
        return path, f"no such file {relative!s} (looked for {path})"
    return path, None


def check_scenario_names(cases, names, option: str) -> None:
    """Refuse a ``--scenario`` name that no given case has.

    Parameters
    ----------
    cases : list of Case
    names : list of str
    option : str
        The option, for the message.

    Raises
    ------
    UsageError
    """
    for name in names:
        if not any(name in case.spec.scenarios for case in cases):
            known = sorted({s for case in cases for s in case.spec.scenarios})
            shown = ", ".join(known[:30]) + (" ..." if len(known) > 30 else "")
            raise UsageError(f"{option} {name}", f"no scenario named '{name}' in {', '.join(c.file for c in cases)}; scenarios are: {shown or '(none)'}")


def _finite_value(expr, point) -> float | None:
    try:
        value = complex(expr.evalf(subs=point))
    except (TypeError, ValueError, ZeroDivisionError, OverflowError, ArithmeticError):
        return None
    if not (math.isfinite(value.real) and math.isfinite(value.imag)):
        return None
    return value.real if abs(value.imag) <= 1e-12 * max(1.0, abs(value.real)) else None


def check_simulable(case, analysis, names=None) -> None:
    """Refuse, before a simulation starts, a model whose control law is undefined at the equilibrium.

    Parameters
    ----------
    case : Case
    analysis : AnalysisResult
    names : list of str, optional
        The scenarios to be run (their initial estimates and design values
        are checked too); default: none, only the nominal values.

    Raises
    ------
    ModelError
        No relative degree (``dynamics``/``output``), or B(x_eq) = 0 with the
        values the controller uses (the key path of the parameter block or
        of the scenario).
    """
    _check_plant_mass(case, names or ())
    degree = analysis.degree
    if degree.g is None or analysis.form is None:
        reason = f": {degree.reason}" if getattr(degree, "reason", "") else ""
        raise ModelError(case.file, "output", f"the relative degree is not defined at the equilibrium{reason}; there is no linearizing control law to simulate")
    form = analysis.form
    if not form.affine or form.B is None:
        return
    model = case.model
    base = dict(model.values)
    base.update(model.equilibrium_point())
    for name in ("k", "t"):
        for sym in form.B.free_symbols:
            if sym.name == name:
                base[sym] = 0.0
    checks = [("parameters", "the parameter values", base)]
    spec = case.spec
    by_name = {sym.name: sym for sym in base if hasattr(sym, "name")}
    for scenario_name in names or ():
        scenario = spec.scenarios.get(scenario_name)
        if scenario is None:
            continue
        point = dict(base)
        for key, value in scenario.design.items():
            if key in by_name:
                point[by_name[key]] = float(value)
        if scenario.controller in ("adaptive", "direct-adaptive") and spec.estimator is not None:
            for key, value in {**spec.estimator.initial, **scenario.initial}.items():
                if key in by_name:
                    point[by_name[key]] = float(value)
        elif scenario.controller == "nominal":
            for key, value in scenario.initial.items():
                if key in by_name:
                    point[by_name[key]] = float(value)
        checks.append((f"scenarios.{scenario_name}", "the scenario's initial estimates and design values", point))
    for path, what, point in checks:
        value = _finite_value(form.B, point)
        if value is None or value == 0.0:
            shown = "not finite" if value is None else "0"
            raise ModelError(
                case.file, path,
                f"B(x_eq) = {shown} at the equilibrium with {what} (y(k+g) = A(x) + B(x) u): the linearizing law u = (v - A)/B is undefined",
            )


def _check_plant_mass(case, names) -> None:
    """The mass matrix of a mechanics plant must be invertible at the equilibrium with each scenario's true values."""
    model = case.model
    mechanics = getattr(model, "mechanics", None)
    if mechanics is None:
        return
    unknown = {sym.name for sym in model.unknown}
    by_name = {sym.name: sym for sym in model.values}
    for name in names:
        scenario = case.spec.scenarios.get(name)
        if scenario is None or not scenario.truth:
            continue
        point = dict(model.values)
        scale = scenario.truth.get("scale")
        if scale is not None:
            for key in unknown:
                point[by_name[key]] = point[by_name[key]] * float(scale)
        for key, value in scenario.truth.items():
            if key != "scale" and key in by_name:
                point[by_name[key]] = float(value)
        for key, value in scenario.design.items():
            if key in by_name:
                point[by_name[key]] = float(value)
        point.update(model.equilibrium_point())
        point.update({sym: 0.0 for sym in mechanics.mass.free_symbols if sym.name in ("k", "t")})
        try:
            numeric = np.array([[complex(entry.evalf(subs=point)) for entry in row] for row in mechanics.mass.tolist()])
            singular = np.linalg.svd(numeric, compute_uv=False) if np.all(np.isfinite(numeric)) else None
        except (TypeError, ValueError, ZeroDivisionError, OverflowError, ArithmeticError):
            singular = None
        if singular is None or singular[-1] <= 1e-12 * max(singular[0], 1e-300):
            raise ModelError(
                case.file, f"scenarios.{name}.truth",
                "the plant's mass matrix is singular (or not finite) at the equilibrium with the scenario's true values",
            )

