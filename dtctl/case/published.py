"""Published-figure checks: the ``published.checks`` list of a case file (an extension).

A case may list comparisons between dtctl's results and the thesis's printed
figures that must hold (or that dtctl honestly does not reproduce)::

    published:
      table: "3.1"
      checks:
        - {scenario: nominal-120, metric: stable, published: false}
        - {scenario: adaptive, metric: max_error, published: 0.175, rel: 0.5, expect: differ,
           note: "initial estimates not printed"}
        - {quantity: T_upper, published: 0.0229, abs: 5.0e-5}
        - {quantity: zero_dynamics_eigenvalues, published: [0.5, 0.2], abs: 1.0e-9}

Each entry names either a scenario and one of its metrics (the keys of
``dtctl simulate --json``; ``outputs.NAME.max_error`` for a named output) or
an analysis quantity (:data:`QUANTITIES`, and ``S_upper`` / ``S_lower`` for
the stability interval of a design symbol S).  Numbers need a tolerance,
``rel`` (relative to the published value) and/or ``abs``; the check holds
when |dtctl - published| <= max(abs, rel |published|).  Booleans and integer
quantities compare exactly.  ``expect: hold`` (the default) makes
``dtctl report`` fail when the check does not hold; ``expect: differ`` marks a
figure dtctl does not reproduce (shown, never failing); ``note`` says why.

This module validates the entries against the case (pydantic, then the
scenario, metric and quantity names); evaluating them is
:mod:`dtctl.report.checks`'s, from the results objects only.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    model_validator,
)

from dtctl.case.validation_errors import issues_from_validation
from dtctl.errors import CaseError, CaseIssue

SCENARIO_METRICS = {
    "max_error": "number",
    "steady_state_error": "number",
    "max_input": "number",
    "estimation_error": "number",
    "zero_dynamics_radius": "number",
    "unstable_at": "integer",
    "held_steps": "integer",
    "stable": "bool",
    "zero_dynamics_stable": "bool",
}
"""Metrics of a scenario a check may name (``dtctl simulate --json``), with their kind."""

OUTPUT_METRICS = ("max_error", "steady_state_error")
"""Metrics of a named output, written ``outputs.NAME.METRIC``."""

QUANTITIES = {
    "relative_degree": "integer",
    "minimum_phase": "bool",
    "zero_dynamics_radius": "number",
    "zero_dynamics_eigenvalues": "eigenvalues",
    "lambda_min_Q": "number",
    "Lambda_norm": "number",
    "K2": "number",
}
"""Analysis quantities a check may name, with their kind (plus ``S_upper``, ``S_lower``)."""

INTERVAL_ENDS = ("upper", "lower")
"""Ends of a stability interval: quantity ``S_upper`` or ``S_lower`` for a design symbol S."""


class PublishedCheck(BaseModel):
    """One comparison of a dtctl figure with a published one.

    Attributes
    ----------
    scenario, metric : str or None
        A scenario of the case and one of its metrics.
    quantity : str or None
        An analysis quantity (instead of scenario and metric).
    published : bool, float or list
        The published figure (a list of numbers or [re, im] pairs for
        eigenvalues).
    rel, abs : float or None
        Tolerances (non-negative); the check holds when
        |dtctl - published| <= max(abs, rel |published|).
    expect : {"hold", "differ"}
        Whether dtctl is expected to reproduce the figure.
    note : str
        Why (shown in the report).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    scenario: str | None = None
    metric: str | None = None
    quantity: str | None = None
    published: StrictBool | float | list[float | list[float]]
    rel: float | None = Field(default=None, ge=0)
    abs: float | None = Field(default=None, ge=0)
    expect: Literal["hold", "differ"] = "hold"
    note: str = ""

    @model_validator(mode="after")
    def _one_subject(self) -> PublishedCheck:
        if (self.scenario is None) == (self.quantity is None):
            raise ValueError("give either 'scenario' with 'metric', or 'quantity'")
        if self.scenario is not None and self.metric is None:
            raise ValueError("a scenario check needs a 'metric'")
        if self.quantity is not None and self.metric is not None:
            raise ValueError("'metric' belongs to a scenario check; a 'quantity' check has none")
        for name in ("rel", "abs"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"'{name}' must be a finite number")
        return self

    @property
    def label(self) -> str:
        """``scenario: metric`` or the quantity's name."""
        return f"{self.scenario}: {self.metric}" if self.scenario is not None else str(self.quantity)

    @property
    def tolerance_text(self) -> str:
        """The tolerance as shown in the report (``exact`` when none)."""
        parts = []
        if self.rel is not None:
            parts.append(f"rel {self.rel:g}")
        if self.abs is not None:
            parts.append(f"abs {self.abs:g}")
        return ", ".join(parts) or "exact"


class _Checks(BaseModel):
    """The ``checks`` list (validated on its own: ``published`` is free-form otherwise)."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    checks: list[PublishedCheck] = Field(default_factory=list)


def kind_of(check: PublishedCheck, case) -> str | None:
    """The kind of figure a check compares (``number``, ``integer``, ``bool``, ``eigenvalues``).

    Parameters
    ----------
    check : PublishedCheck
    case : Case

    Returns
    -------
    str or None
        None when the metric or quantity is not one dtctl knows for this case.
    """
    if check.scenario is not None:
        metric = check.metric
        if metric in SCENARIO_METRICS:
            return SCENARIO_METRICS[metric]
        parts = metric.split(".")
        if len(parts) == 3 and parts[0] == "outputs" and parts[1] in case.spec.outputs and parts[2] in OUTPUT_METRICS:
            return "number"
        return None
    if check.quantity in QUANTITIES:
        return QUANTITIES[check.quantity]
    symbol, _, end = check.quantity.rpartition("_")
    if end in INTERVAL_ENDS and symbol in case.spec.design:
        return "number"
    return None


def _subject_issues(check: PublishedCheck, case, path: str) -> list[CaseIssue]:
    """Names that do not exist in the case, and published values of the wrong kind."""
    spec = case.spec
    if check.scenario is not None and check.scenario not in spec.scenarios:
        return [CaseIssue(f"{path}.scenario", f"no scenario '{check.scenario}' in this case; "
                                              f"scenarios are {', '.join(spec.scenarios) or 'none'}")]
    kind = kind_of(check, case)
    if kind is None:
        if check.scenario is not None:
            outputs = [f"outputs.{name}.{m}" for name in spec.outputs for m in OUTPUT_METRICS]
            return [CaseIssue(f"{path}.metric", f"unknown metric '{check.metric}'; expected one of "
                                                f"{', '.join([*SCENARIO_METRICS, *outputs])}")]
        intervals = [f"{s}_{end}" for s in spec.design for end in INTERVAL_ENDS]
        return [CaseIssue(f"{path}.quantity", f"unknown quantity '{check.quantity}'; expected one of "
                                              f"{', '.join([*QUANTITIES, *intervals])}")]
    published = check.published
    tolerance = check.rel is not None or check.abs is not None
    if kind == "bool":
        if not isinstance(published, bool):
            return [CaseIssue(f"{path}.published", f"{check.label} is true/false; found {published!r}")]
        if tolerance:
            return [CaseIssue(path, f"{check.label} is true/false: it takes no 'rel' or 'abs'")]
        return []
    if kind == "eigenvalues":
        if not isinstance(published, list) or not all(
            isinstance(v, float) or (isinstance(v, list) and len(v) == 2) for v in published
        ):
            return [CaseIssue(f"{path}.published", "expected a list of eigenvalues: numbers or [re, im] pairs")]
    elif isinstance(published, (bool, list)):
        return [CaseIssue(f"{path}.published", f"{check.label} is a number; found {published!r}")]
    if kind in ("number", "eigenvalues") and not tolerance:
        return [CaseIssue(path, f"{check.label} is a number: give a tolerance 'rel' and/or 'abs'")]
    return []


def published_checks(case) -> tuple[PublishedCheck, ...]:
    """The validated ``published.checks`` of a case (empty when it has none).

    Parameters
    ----------
    case : Case

    Returns
    -------
    tuple of PublishedCheck

    Raises
    ------
    CaseError
        Naming the key path (``published.checks[i].metric`` ...) of every bad
        entry: unknown keys, a missing or unknown scenario, metric or
        quantity, a published value of the wrong kind, a number without a
        tolerance.
    """
    published = case.spec.published or {}
    if "checks" not in published:
        return ()
    raw = published["checks"]
    if not isinstance(raw, list):
        raise CaseError.single(case.file, "published.checks", "expected a list of checks")
    try:
        parsed = _Checks.model_validate({"checks": raw})
    except ValidationError as exc:
        issues = issues_from_validation(exc, _Checks)
        raise CaseError(case.file, [CaseIssue(f"published.{i.path}", i.message) for i in issues]) from None
    issues = []
    for index, check in enumerate(parsed.checks):
        issues += _subject_issues(check, case, f"published.checks[{index}]")
    if issues:
        raise CaseError(case.file, issues)
    return tuple(parsed.checks)
