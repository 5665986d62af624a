"""What the report says of each run beyond its metrics: the closed-loop verdict and, on the test-bed, the cost on the target.

Plain functions of the ``simulate --json`` entries (:meth:`ScenarioResult.run_dict`),
so that the report and ``simulate --json`` cannot disagree.  The verdict's
words are the sweep pages' (:data:`dtctl.sweep.figures.CATEGORY_LABELS`):
"large signal" only where the loop linearized at rest is stable.
"""

from __future__ import annotations

import math

from dtctl.report.numbers import format_number
from dtctl.sim.registry import CONTROLLERS

__all__ = ["loop_verdict", "target_cost", "target_cost_row"]

NOT_COMPUTED = "loop at rest not computed"


def _radius(value) -> str:
    return "not finite" if value is None or not math.isfinite(value) else format_number(value, 4)


def loop_verdict(run: dict, zero_dynamics: bool = True) -> dict:
    """The closed-loop verdict of one run, in the sweep pages' words.

    Parameters
    ----------
    run : dict
        A ``simulate --json`` entry: ``controller``, ``stable``,
        ``loop_radius``, ``loop_radius_true``, ``loop_stable`` (None when the
        loop was not linearized; ``loop_reason`` says why),
        ``zero_dynamics_radius``.
    zero_dynamics : bool
        Whether the case has zero dynamics (g < n); else their radius is
        shown as "none".

    Returns
    -------
    dict
        ``loop`` (the radius text: at the initial estimates and at the true
        values for a controller that estimates, at the controller's values
        otherwise), ``loop_stable`` (bool or None), ``zero`` (the zero
        dynamics' radius text), ``label`` (the category) and ``large_signal``.
    """
    from dtctl.sweep.figures import CATEGORY_LABELS, categories

    stable = bool(run["stable"])
    loop_stable = run.get("loop_stable")
    estimates = CONTROLLERS[run["controller"]].estimates if run["controller"] in CONTROLLERS else False
    if loop_stable is None:
        reason = run.get("loop_reason") or ""
        loop = reason if reason.startswith("not computed") else "not computed" + (f" ({reason})" if reason else "")
        label = ("stable" if stable else "diverged") + f"; {NOT_COMPUTED}"
    else:
        if estimates:
            loop = f"{_radius(run.get('loop_radius'))} at the initial estimates, {_radius(run.get('loop_radius_true'))} at the true values"
        else:
            loop = f"{_radius(run.get('loop_radius'))} at the controller's values"
        label = CATEGORY_LABELS[int(categories([stable], [bool(loop_stable)])[0])]
    zero = _radius(run.get("zero_dynamics_radius")) if zero_dynamics else "none (g = n)"
    return {"loop": loop, "loop_stable": loop_stable, "zero": zero, "label": label, "large_signal": "large signal" in label}


def target_cost(prepared, spec) -> dict:
    """The generated C controller's cost on the target for a test-bed run (:func:`dtctl.codegen.engine.controller_cost`).

    Parameters
    ----------
    prepared : dtctl.sim.prepared.PreparedCase
    spec : dtctl.sim.engine.RunSpec
        The run's spec (``plant: testbed``).

    Returns
    -------
    dict
        ``controller_cost``'s entry (operations by type, their total per
        sample, stack/static/state bytes, ``budget_mflops``, ``period``,
        ``utilization``), or ``{"refused": message}`` when the generator does
        not cover the scenario or no C compiler is found (the stack is
        measured by compiling).
    """
    from dtctl.codegen.build import CompileError
    from dtctl.codegen.engine import controller_cost
    from dtctl.codegen.generate import Unsupported

    try:
        return controller_cost(spec, prepared.analysis, prepared.compiled, case=prepared.case, mflops=spec.testbed.mflops)
    except (Unsupported, CompileError) as exc:  # not generated, or no C compiler to measure the stack
        return {"refused": str(exc)}


def target_cost_row(name: str, run: dict) -> dict | None:
    """One row of the report's "controller on the target" table (None unless a test-bed run).

    Parameters
    ----------
    name : str
        The scenario.
    run : dict
        Its ``simulate --json`` entry; ``testbed`` holds the operation count
        of the compiled expressions (:func:`dtctl.sim.testbed.operation_count`)
        and ``c_code`` the generated C's (:func:`target_cost`).

    Returns
    -------
    dict or None
    """
    board = run.get("testbed")
    if not board:
        return None
    code = board.get("c_code") or {}
    row = {
        "name": name,
        "controller": run["controller"],
        "expressions": board["operations_per_sample"],
        "breakdown": ", ".join(f"{k} {v}" for k, v in board["breakdown"].items()),
        "expressions_share": board["utilization"],
        "refused": code.get("refused"),
        "precision": code.get("precision", ""),
        "operations": ", ".join(f"{k} {v}" for k, v in sorted(code.get("operations", {}).items())),
        "total": code.get("operations_per_sample"),
        "share": code.get("utilization"),
        "budget": f"{format_number(code.get('budget_mflops', board['board_mflops']))} MFLOPS at T = {format_number(board['period'])} s",
        "memory": f"stack {code['stack_bytes']}, static {code['static_bytes']}, state {code['state_bytes']}" if "static_bytes" in code else "",
    }
    return row
