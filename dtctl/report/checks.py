"""Evaluate a case's published-figure checks against dtctl's results (no computation of its own).

The values come from the analysis dictionary (``AnalysisResult.to_dict()``)
and the runs (``ScenarioResult.run_dict()``) the report already holds; this
module only looks them up and compares (:mod:`dtctl.case.published` says
what a check is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dtctl.case.published import INTERVAL_ENDS, QUANTITIES, PublishedCheck

_NOT_EVALUATED = object()


@dataclass(frozen=True)
class CheckOutcome:
    """A published-figure check, evaluated.

    Attributes
    ----------
    check : PublishedCheck
    value : object
        dtctl's figure (None when the run gave none, e.g. a diverged run's
        max_error).
    holds : bool or None
        Whether dtctl's figure is within the tolerance of the published one;
        None when the check could not be evaluated (its scenario was not run).
    difference : float or None
        dtctl - published for numbers (the largest |difference| for
        eigenvalues), None otherwise.
    reason : str
        Why the check was not evaluated, or why it cannot hold ("" otherwise).
    """

    check: PublishedCheck
    value: object
    holds: bool | None
    difference: float | None
    reason: str = ""

    @property
    def failed(self) -> bool:
        """A check expected to hold that does not."""
        return self.check.expect == "hold" and self.holds is False

    @property
    def status(self) -> str:
        """``holds``, ``FAILS``, ``differs (expected)``, ``holds (expected to differ)`` or ``not evaluated``."""
        if self.holds is None:
            return "not evaluated"
        if self.check.expect == "hold":
            return "holds" if self.holds else "FAILS"
        return "holds (expected to differ)" if self.holds else "differs (expected)"

    def message(self, case_name: str, index: int) -> str:
        """One line naming the case, the check, the value, the published figure and the tolerance.

        Parameters
        ----------
        case_name : str
        index : int
            The check's position in ``published.checks``.

        Returns
        -------
        str
        """
        return (f"{case_name}: published check {index} ({self.check.label}) does not hold: dtctl {format_value(self.value)}, "
                f"published {format_value(self.check.published)}, tolerance {self.check.tolerance_text}"
                f"{'; ' + self.reason if self.reason else ''} (expect: hold)")


def format_value(value) -> str:
    """A figure as shown in messages and tables."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


def _scenario_value(check: PublishedCheck, runs: dict):
    run = runs.get(check.scenario)
    if run is None:
        return _NOT_EVALUATED
    if check.metric.startswith("outputs."):
        _, name, metric = check.metric.split(".")
        return run.get("outputs", {}).get(name, {}).get(metric)
    return run.get(check.metric)


def _quantity_value(check: PublishedCheck, analysis: dict):
    name = check.quantity
    zero = analysis.get("zero_dynamics") or {}
    lyapunov = analysis.get("lyapunov") or {}
    simple = {
        "relative_degree": analysis.get("relative_degree"),
        "minimum_phase": zero.get("minimum_phase"),
        "zero_dynamics_radius": zero.get("spectral_radius"),
        "zero_dynamics_eigenvalues": zero.get("eigenvalues"),
        "lambda_min_Q": lyapunov.get("lambda_min_Q"),
        "Lambda_norm": lyapunov.get("Lambda_norm"),
        "K2": lyapunov.get("K2"),
    }
    if name in QUANTITIES:
        return simple[name]
    symbol, _, end = name.rpartition("_")
    region = (analysis.get("stability_region") or {}).get(symbol)
    if region is None or end not in INTERVAL_ENDS:
        return _NOT_EVALUATED
    return region[end]


def _within(value: float, published: float, check: PublishedCheck) -> bool:
    allowed = max(check.abs or 0.0, (check.rel or 0.0) * abs(published))
    return abs(value - published) <= allowed


def _as_pairs(values) -> list:
    return [complex(v[0], v[1]) if isinstance(v, (list, tuple)) else complex(v, 0.0) for v in values]


def _sorted_complex(values) -> list:
    return sorted(values, key=lambda z: (round(z.real, 9), round(z.imag, 9)))


def evaluate(check: PublishedCheck, analysis: dict, runs: dict) -> CheckOutcome:
    """Compare one check's published figure with dtctl's.

    Parameters
    ----------
    check : PublishedCheck
    analysis : dict
        ``AnalysisResult.to_dict()`` (with the stability region for
        ``S_upper`` / ``S_lower`` checks).
    runs : dict
        Scenario name -> ``run_dict()`` of the runs made.

    Returns
    -------
    CheckOutcome
    """
    value = _scenario_value(check, runs) if check.scenario is not None else _quantity_value(check, analysis)
    if value is _NOT_EVALUATED:
        what = f"scenario {check.scenario} was not run" if check.scenario is not None else f"{check.quantity} was not computed"
        return CheckOutcome(check, None, None, None, what)
    published = check.published
    if isinstance(published, bool):
        if value is None:
            return CheckOutcome(check, None, False, None, "dtctl has no verdict")
        return CheckOutcome(check, value, bool(value) == published, None)
    if value is None:
        return CheckOutcome(check, None, False, None, "dtctl has no figure (an unbounded interval or a diverged run)")
    if isinstance(published, list):
        mine = _sorted_complex(_as_pairs(value))
        theirs = _sorted_complex(_as_pairs(published))
        if len(mine) != len(theirs):
            return CheckOutcome(check, value, False, None, f"{len(mine)} eigenvalues, {len(theirs)} published")
        worst = max((abs(a - b) for a, b in zip(mine, theirs)), default=0.0)
        allowed = max(check.abs or 0.0, (check.rel or 0.0) * max((abs(b) for b in theirs), default=0.0))
        return CheckOutcome(check, value, worst <= allowed, worst)
    number = float(value)
    if not math.isfinite(number):
        return CheckOutcome(check, value, False, None, "dtctl's figure is not finite")
    return CheckOutcome(check, value, _within(number, float(published), check), number - float(published))


def evaluate_all(checks, analysis: dict, runs: dict) -> list[CheckOutcome]:
    """:func:`evaluate` for each check, in order.

    Parameters
    ----------
    checks : sequence of PublishedCheck
    analysis : dict
    runs : dict

    Returns
    -------
    list of CheckOutcome
    """
    return [evaluate(check, analysis, runs) for check in checks]
