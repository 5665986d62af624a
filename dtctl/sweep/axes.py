"""What a sweep axis name means, and how a cell's values enter a RunSpec.

Axis names (``CASE`` is the case file, ``S`` the scenario):

``T``, ``beta1`` (a design symbol)
    The value is used by the plant and the controller alike (as a scenario's
    ``design`` block); the sampling-period symbol also sets the run's period.
``ML`` or ``truth.ML`` (a parameter), ``truth.k2`` (a constant)
    The plant's true value; the controller keeps the case's value (for a
    constant this is a model mismatch).
``truth.scale``
    Every unknown parameter's truth is its case value times the axis value
    (replacing the scenario's truth for those parameters; explicit
    ``truth.NAME`` axes are applied after it).
``initial.ML``
    The initial estimate theta_hat(0) (adaptive scenarios).
``initial_error.ML``
    The initial estimation error theta_hat(0) - theta of the cell (after the
    truth axes), e.g. the thesis's w1-tilde(0) of section 5.6.
``x0.x1``
    An initial state.
``kp``, ``kd``
    The PD gains (``pd`` scenarios).
``reference.scale``
    Multiplies the reference y_m (its amplitude).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dtctl.errors import CaseError, CaseIssue

ESTIMATING = ("adaptive", "direct-adaptive")
"""Controllers that use the initial estimates."""


@dataclass(frozen=True)
class AxisTarget:
    """The quantity an axis sets.

    Attributes
    ----------
    axis : str
        The axis name as written.
    kind : str
        ``design``, ``truth``, ``truth_scale``, ``initial``, ``initial_error``,
        ``x0``, ``gain`` or ``reference_scale``.
    name : str
        The symbol, state or gain name (``""`` for the scales).
    """

    axis: str
    kind: str
    name: str

    @property
    def key(self) -> tuple:
        """Two axes with the same key set the same quantity."""
        kind = "initial" if self.kind == "initial_error" else self.kind
        return (kind, self.name)


def sweepable(case, scenario_name: str) -> list[str]:
    """The axis names a scenario of a case accepts, for error messages.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    scenario_name : str

    Returns
    -------
    list of str
    """
    model = case.model
    scenario = case.spec.scenarios[scenario_name]
    names = [s.name for s in model.design]
    names += [s.name for s in model.parameters] + [f"truth.{s.name}" for s in (*model.parameters, *model.constants)]
    if model.unknown:
        names.append("truth.scale")
    if scenario.controller in ESTIMATING and model.unknown:
        names += [f"initial.{s.name}" for s in model.unknown] + [f"initial_error.{s.name}" for s in model.unknown]
    names += [f"x0.{s.name}" for s in model.states]
    if scenario.controller == "pd":
        names += ["kp", "kd"]
    if case.spec.reference is not None or scenario.reference is not None:
        names.append("reference.scale")
    return names


def resolve_axis(case, scenario_name: str, axis: str) -> AxisTarget:
    """The quantity the axis ``axis`` sets in scenario ``scenario_name``.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    scenario_name : str
    axis : str

    Returns
    -------
    AxisTarget

    Raises
    ------
    CaseError
        For a name that cannot be swept, listing those that can.
    """
    model = case.model
    scenario = case.spec.scenarios[scenario_name]
    design = {s.name for s in model.design}
    parameters = {s.name for s in model.parameters}
    constants = {s.name for s in model.constants}
    unknown = {s.name for s in model.unknown}
    states = {s.name for s in model.states}
    prefix, _, rest = axis.rpartition(".")
    target = None
    reason = ""
    if not prefix:
        if axis in design:
            target = AxisTarget(axis, "design", axis)
        elif axis in parameters:
            target = AxisTarget(axis, "truth", axis)
        elif axis in ("kp", "kd"):
            if scenario.controller == "pd":
                target = AxisTarget(axis, "gain", axis)
            else:
                reason = f"scenario '{scenario_name}' is not a pd scenario (controller: {scenario.controller})"
        elif axis in states:
            reason = f"'{axis}' is a state: sweep its initial value as x0.{axis}"
        elif axis in constants:
            reason = f"'{axis}' is a constant: sweep the plant's value as truth.{axis} (the controller keeps {axis} = case value)"
    elif prefix == "truth":
        if rest == "scale" and unknown:
            target = AxisTarget(axis, "truth_scale", "")
        elif rest in parameters or rest in constants:
            target = AxisTarget(axis, "truth", rest)
    elif prefix in ("initial", "initial_error"):
        if rest in unknown:
            if scenario.controller in ESTIMATING:
                target = AxisTarget(axis, prefix, rest)
            else:
                reason = f"scenario '{scenario_name}' does not estimate (controller: {scenario.controller}): initial estimates have no effect"
    elif prefix == "x0":
        if rest in states:
            target = AxisTarget(axis, "x0", rest)
    elif prefix == "reference" and rest == "scale" and (case.spec.reference is not None or scenario.reference is not None):
        target = AxisTarget(axis, "reference_scale", "")
    if target is not None:
        return target
    known = ", ".join(sweepable(case, scenario_name))
    message = f"cannot sweep '{axis}'" + (f": {reason}" if reason else "") + f"; scenario '{scenario_name}' can sweep: {known}"
    raise CaseError(case.file, [CaseIssue("--grid", message)])


def resolve_axes(case, scenario_name: str, names) -> tuple:
    """Resolve every axis name; two names for one quantity are an error.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    scenario_name : str
    names : sequence of str

    Returns
    -------
    tuple of AxisTarget

    Raises
    ------
    CaseError
    """
    targets = tuple(resolve_axis(case, scenario_name, name) for name in names)
    seen: dict = {}
    for target in targets:
        if target.key in seen:
            raise CaseError(case.file, [CaseIssue("--grid", f"axes '{seen[target.key]}' and '{target.axis}' set the same quantity")])
        seen[target.key] = target.axis
    return targets


def substitute(spec, compiled, targets, values, *, state_names, period_symbol: str | None):
    """A RunSpec with each cell's values substituted, and the reference scale.

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
        The scenario's runs, batch B = C (one run per cell).
    compiled : dtctl.numeric.compile.CompiledModel
    targets : sequence of AxisTarget, length A
    values : ndarray, shape (C, A)
        Column a holds the values of ``targets[a]``.
    state_names : sequence of str
        The case's states, in order (the columns of ``x0``).
    period_symbol : str or None
        Name of the design symbol that is the sampling period (continuous cases).

    Returns
    -------
    spec : RunSpec
    reference_scale : ndarray, shape (C,), or None
        The factor on y_m of each cell (None: no ``reference.scale`` axis).
    """
    values = np.asarray(values, dtype=float)
    column = {s.name: i for i, s in enumerate(compiled.value_symbols)}
    unknown_names = [compiled.value_symbols[i].name for i in compiled.unknown_index]
    plant_values = np.array(spec.plant_values, dtype=float, copy=True)
    controller_values = np.array(spec.controller_values, dtype=float, copy=True)
    theta0 = np.array(spec.theta0, dtype=float, copy=True)
    x0 = np.array(spec.x0, dtype=float, copy=True)
    period = np.array(spec.period, dtype=float, copy=True)
    gains = {"kp": spec.kp, "kd": spec.kd}
    scale = None
    by_kind: dict = {}
    for a, target in enumerate(targets):
        by_kind.setdefault(target.kind, []).append((target, values[:, a]))
    for _, column_values in by_kind.get("truth_scale", []):
        plant_values[:, compiled.unknown_index] = compiled.nominal_values[compiled.unknown_index] * column_values[:, None]
    for target, column_values in by_kind.get("design", []):
        plant_values[:, column[target.name]] = column_values
        controller_values[:, column[target.name]] = column_values
        if target.name == period_symbol:
            period = column_values.copy()
    for target, column_values in by_kind.get("truth", []):
        plant_values[:, column[target.name]] = column_values
    for target, column_values in by_kind.get("initial", []):
        theta0[:, unknown_names.index(target.name)] = column_values
    for target, column_values in by_kind.get("initial_error", []):
        theta0[:, unknown_names.index(target.name)] = plant_values[:, column[target.name]] + column_values
    state_names = list(state_names)
    for target, column_values in by_kind.get("x0", []):
        x0[:, state_names.index(target.name)] = column_values
    for target, column_values in by_kind.get("gain", []):
        gains[target.name] = column_values.copy()
    for _, column_values in by_kind.get("reference_scale", []):
        scale = column_values.copy()
    edited = replace(
        spec, plant_values=plant_values, controller_values=controller_values, theta0=theta0, x0=x0, period=period, kp=gains["kp"], kd=gains["kd"]
    )
    return edited, scale


def scaled_reference(reference_values, scale):
    """Wrap ``reference_values(k) -> (B, len(k))`` so that run b's y_m is multiplied by ``scale[b]``.

    Parameters
    ----------
    reference_values : callable
    scale : ndarray, shape (B,) or None
        None returns ``reference_values`` unchanged.

    Returns
    -------
    callable
    """
    if scale is None:
        return reference_values
    factor = np.asarray(scale, dtype=float)[:, None]
    return lambda k: factor * reference_values(k)
