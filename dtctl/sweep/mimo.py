"""Sweeps of a case with several inputs (issue 17; docs/sweeps.md, docs/mimo.md).

The MIMO counterpart of the SISO parts of :mod:`dtctl.sweep.plan` and
:mod:`dtctl.sweep.worker`; the grid, store, manifest, resume, runners,
bisection and figures are the SISO sweep's, unchanged.  Per cell:

* the analytic columns: ``zero_dynamics_radius`` / ``zero_dynamics_stable``
  from the numeric zero-dynamics Jacobian at the cell's true values
  (:func:`dtctl.numeric.mimo_region.zero_dynamics_radius`; 0 without internal
  dynamics), and the whole loop linearized at rest, ``loop_radius`` /
  ``loop_radius_true`` / ``loop_stable`` (:func:`loop_columns`);
* the closed-loop runs, on the MIMO engine named by ``plan.engine``
  (:data:`ENGINES`: the numpy loop :func:`dtctl.sim.mimo_batch.simulate_mimo`),
  with the metrics per output (``output.y1.max_error``, ...).

The MIMO engine takes one period, one horizon and one reference per call, and
per run the truths, initial estimates, initial states, controller values and
PD gains, so the cells of a batch are run in groups that share the former (a
batch over design symbols other than the period, or over gains, is one call).
The groups depend on the batch's cells only, and each run's arithmetic does
not depend on the others of its call (the step functions are elementwise over
the batch), so the table is the same whichever runner ran the batches, and the
same as one call per cell (tests/test_sweep_mimo.py).
"""

from __future__ import annotations

import hashlib

import numpy as np
import sympy

from dtctl.errors import CaseError

ENGINES = {"numpy": ("dtctl.sim.mimo_batch", "simulate_mimo"), "numba": ("dtctl.sim.mimo_kernel", "simulate_mimo_compiled")}
"""Engine name -> (module, function) of a MIMO closed-loop engine: ``simulate_mimo``'s signature, or
``simulate_mimo_compiled``'s (the compiled kernel after the model: :func:`engine_function` binds it)."""

PLANTS = ("discrete", "zoh")
"""The plants of a MIMO sweep (those of :mod:`dtctl.sim.mimo_scenario`)."""


class MimoPrepared:
    """A MIMO case loaded, analyzed (no symbolic zero-dynamics Jacobian), compiled and linearized.

    Attributes
    ----------
    case : Case
    analysis : MimoAnalysisResult
    compiled : MimoCompiled
    linearization : MechanicalLinearization or MapLinearization
        At the equilibrium (:func:`dtctl.numeric.mimo_region.linearize_model`): the
        zero dynamics' radius (0 without internal dynamics) and the loop's.
    """

    def __init__(self, case):
        from dtctl.mimo_analysis import analyze_mimo
        from dtctl.numeric.mimo_region import linearize_model
        from dtctl.sim.mimo_scenario import compile_model_or_refuse

        self.case = case
        self.analysis = analyze_mimo(case, zero_dynamics=False)
        self.compiled = compile_model_or_refuse(case, self.analysis)
        self.linearization = linearize_model(self.analysis.model)  # same value order as compile_mimo's


def prepared_mimo(case_text: str, case_file: str) -> MimoPrepared:
    """The MIMO case of this text prepared once per process (in :func:`dtctl.sweep.worker.prepared_case`'s cache, its own key).

    Parameters
    ----------
    case_text : str
    case_file : str

    Returns
    -------
    MimoPrepared
    """
    from dtctl.sweep.worker import _PREPARED, PREPARED_CASES  # the sweep worker's one per-process cache (tests/test_layers.py)

    key = ("mimo", hashlib.sha256(case_text.encode("utf-8")).hexdigest(), case_file)
    found = _PREPARED.get(key)
    if found is None:
        import yaml

        from dtctl.case.loader import case_from_spec
        from dtctl.case.schema import CaseSpec

        case = case_from_spec(CaseSpec.model_validate(yaml.safe_load(case_text)), case_file)
        found = MimoPrepared(case)
        while len(_PREPARED) >= PREPARED_CASES:
            _PREPARED.pop(next(iter(_PREPARED)))
        _PREPARED[key] = found
    return found


def output_names(m: int) -> tuple:
    """``y1 .. ym``: the labels of the per-output metric columns (those of ``simulate --json``)."""
    from dtctl.sim.mimo_scenario import output_labels

    return output_labels(m)


def check_mimo_definition(case, definition, targets) -> None:
    """The refusals of a MIMO sweep (exit 2), before any worker starts.

    Parameters
    ----------
    case : Case
    definition : SweepDefinition
    targets : tuple of AxisTarget

    Raises
    ------
    CaseError
    """
    file = case.file
    if definition.engine not in ("auto", *ENGINES):
        raise CaseError.single(file, "--engine", f"{definition.engine}: a sweep of several inputs runs on {' or '.join(ENGINES)} (docs/mimo.md)")
    plant = definition.plant or case.spec.scenarios[definition.scenario].plant
    if plant not in PLANTS:
        raise CaseError.single(file, "--plant", f"a case with several inputs is swept with plant {' or '.join(PLANTS)}, not {plant}")
    period = case.model.period
    period_symbol = getattr(period, "name", None)
    for target, axis in zip(targets, definition.axes):
        if target.name == period_symbol and target.kind == "design" and min(axis.values) <= 0:
            raise CaseError.single(file, "--grid", f"the sampling period {axis.name} must be positive; the grid has {min(axis.values)}")


def base_arguments(found: MimoPrepared, plan) -> dict:
    """The scenario's keyword arguments of the engine (:func:`dtctl.sim.mimo_scenario.scenario_arguments`), the plan's plant applied."""
    from dtctl.sim.mimo_scenario import scenario_arguments

    arguments = scenario_arguments(found.case, found.analysis, found.compiled, plan.scenario)
    if plan.plant is not None:
        arguments["plant"] = plan.plant
    return arguments


def cell_arguments(found: MimoPrepared, plan, values: np.ndarray, base: dict) -> dict:
    """Per-cell arrays of what the axes set, from the scenario's arguments (the semantics of :func:`dtctl.sweep.axes.substitute`).

    Parameters
    ----------
    found : MimoPrepared
    plan : SweepPlan
    values : ndarray, shape (C, A)
    base : dict
        :func:`base_arguments`.

    Returns
    -------
    dict
        ``truth`` (C, V), ``controller`` (C, V), ``x0`` (C, n), ``initial`` (C, p) or None,
        ``period`` (C,), ``scale`` (C,), ``kp``/``kd`` (C, m) or None.
    """
    compiled, model = found.compiled, found.case.model
    count = values.shape[0]
    column = {s.name: i for i, s in enumerate(compiled.value_symbols)}
    unknown = compiled.unknown_index
    unknown_names = [compiled.value_symbols[i].name for i in unknown]
    truth = np.tile(np.asarray(base["truth"], dtype=float), (count, 1))
    controller = np.tile(np.asarray(base["controller_values"], dtype=float), (count, 1))
    x0 = np.tile(np.asarray(base["x0"], dtype=float), (count, 1))
    initial = None if base.get("initial") is None else np.tile(np.asarray(base["initial"], dtype=float), (count, 1))
    gains = {name: None if base.get(name) is None else np.tile(np.asarray(base[name], dtype=float), (count, 1)) for name in ("kp", "kd")}
    scale = np.ones(count)
    by_kind: dict = {}
    for a, target in enumerate(plan.targets):
        by_kind.setdefault(target.kind, []).append((target, values[:, a]))
    for _, v in by_kind.get("truth_scale", []):
        truth[:, unknown] = compiled.nominal_values[unknown] * v[:, None]
    for target, v in by_kind.get("design", []):
        truth[:, column[target.name]] = v
        controller[:, column[target.name]] = v
    for target, v in by_kind.get("truth", []):
        truth[:, column[target.name]] = v
    for target, v in by_kind.get("initial", []):
        initial[:, unknown_names.index(target.name)] = v
    for target, v in by_kind.get("initial_error", []):
        initial[:, unknown_names.index(target.name)] = truth[:, column[target.name]] + v
    states = list(plan.state_names)
    for target, v in by_kind.get("x0", []):
        x0[:, states.index(target.name)] = v
    for target, v in by_kind.get("gain", []):
        gains[target.name] = np.repeat(v[:, None], model.m, axis=1)  # one gain for every joint
    for _, v in by_kind.get("reference_scale", []):
        scale = v.copy()
    period = np.full(count, float(base["period"]))
    design = {t.name for t, _ in by_kind.get("design", [])}
    if model.period is not None and design & {s.name for s in sympy.sympify(model.period, strict=True).free_symbols}:
        expression = sympy.lambdify(compiled.value_symbols, model.period, modules="numpy")
        period = np.array([float(expression(*row)) for row in controller])
    return {"truth": truth, "controller": controller, "x0": x0, "initial": initial, "period": period, "scale": scale, **gains}


def _radius(found: MimoPrepared, truth_row) -> float:
    from dtctl.numeric.mimo_region import zero_dynamics_radius

    with np.errstate(all="ignore"):
        try:
            return zero_dynamics_radius(found.linearization, truth_row)
        except (np.linalg.LinAlgError, ValueError):  # no relative degree / singular D at that point
            return float("inf")


def loop_columns(found: MimoPrepared, base: dict, cells: dict, zero_radius=None) -> dict:
    """``loop_radius`` (the law at the controller's values; adaptive: the initial estimates), ``loop_radius_true``
    (the law at the true values) and ``loop_stable`` (both below 1 when estimating) per cell: the verdict
    ``dtctl simulate`` reports (:func:`dtctl.sim.mimo_scenario.mimo_loop_verdict`, on
    :func:`dtctl.numeric.mimo_loop.loop_radius`, the MIMO counterpart of :mod:`dtctl.numeric.loop`).

    Parameters
    ----------
    found : MimoPrepared
    base : dict
        :func:`base_arguments`.
    cells : dict
        :func:`cell_arguments`.
    zero_radius : ndarray, shape (C,), optional
        The cells' zero-dynamics radii: ``loop_stable`` where the loop is not computed (a ``zoh``
        plant of a model without a mechanical linearization), as the SISO column.

    Returns
    -------
    dict
        Column name -> ndarray, shape (C,).
    """
    from dtctl.sim.mimo_scenario import mimo_loop_verdict

    alpha = [channel.alpha for channel in found.analysis.tracking.channels]
    verdict = mimo_loop_verdict(found.linearization, base["controller"], base["plant"], cells["truth"], cells["controller"], alpha=alpha,
                                unknown=found.compiled.unknown_index, period=cells["period"], initial=cells["initial"], kp=cells["kp"],
                                kd=cells["kd"], zero_dynamics_radius=zero_radius)
    return {"loop_radius": verdict.radius, "loop_radius_true": verdict.radius_true, "loop_stable": verdict.column()}


def engine_function(name: str, found: MimoPrepared | None = None):
    """The MIMO engine called ``name`` (:data:`ENGINES`), as a function of ``simulate_mimo``'s signature.

    Parameters
    ----------
    name : {"numpy", "numba"}
    found : MimoPrepared, optional
        The prepared case (needed by ``numba``: its kernel is compiled, or loaded from the disk
        cache, once per prepared case and kept in ``found.compiled.built``).

    Returns
    -------
    callable
    """
    import functools
    import importlib

    module, function = ENGINES[name]
    engine = getattr(importlib.import_module(module), function)
    if name != "numba":
        return engine
    from dtctl.sim.mimo_kernel import compile_mimo_kernel

    return functools.partial(_on_kernel, engine, compile_mimo_kernel(found.analysis, found.compiled))


def _on_kernel(engine, kernel, compiled, alpha, references, steps, **options):
    """``simulate_mimo_compiled`` called as ``simulate_mimo`` is."""
    return engine(compiled, kernel, alpha, references, steps, **options)


def _steps(plan, scenario_steps: int, period: np.ndarray) -> np.ndarray:
    if plan.steps is not None:
        return np.full(period.shape, plan.steps, dtype=np.int64)
    if plan.duration is not None:
        return np.maximum(1, np.rint(plan.duration / period)).astype(np.int64)
    return np.full(period.shape, scenario_steps, dtype=np.int64)


def _scaled(references, factor: float, period: float):
    from dtctl.sim.reference import make_reference

    made = [make_reference(ref, period) for ref in references]
    return [lambda k, r=r: factor * np.asarray(r.values(k), dtype=float) for r in made]


def run_mimo_points(plan, values, simulate: bool = True) -> dict:
    """The MIMO counterpart of :func:`dtctl.sweep.worker.run_points` (same columns, ``y1 .. ym`` per output).

    Parameters
    ----------
    plan : SweepPlan
        With ``mimo`` True.
    values : ndarray, shape (C, A)
    simulate : bool
        False: the analytic columns only.

    Returns
    -------
    dict
        Column name -> ndarray, shape (C,).
    """
    from dtctl.sweep.worker import metric_columns

    found = prepared_mimo(plan.case_text, plan.case_file)
    values = np.asarray(values, dtype=float).reshape(-1, len(plan.axes))
    base = base_arguments(found, plan)
    cells = cell_arguments(found, plan, values, base)
    count = values.shape[0]
    radius = np.array([_radius(found, row) for row in cells["truth"]])
    out = {"zero_dynamics_radius": radius, "zero_dynamics_stable": radius < 1.0, **loop_columns(found, base, cells, radius)}
    if not simulate:
        return out
    for name, kind in metric_columns(plan.output_names):
        if name not in out:
            out[name] = np.zeros(count, dtype={"int": np.int64, "bool": bool, "float": float}[kind])
    steps = _steps(plan, int(base["steps"]), cells["period"])
    out["steps"][:] = steps
    engine = engine_function(plan.engine, found)
    alpha = [channel.alpha for channel in found.analysis.tracking.channels]
    fixed = {k: base[k] for k in ("controller", "plant", "P0", "R", "estimator", "gain", "offset") if k in base}
    for rows in _groups(cells, steps):
        i = rows[0]
        gains = {k: None if cells[k] is None else cells[k][rows].T for k in ("kp", "kd")}
        with np.errstate(all="ignore"):
            run = engine(
                found.compiled, alpha, _scaled(base["references"], float(cells["scale"][i]), float(cells["period"][i])), int(steps[i]),
                truth=cells["truth"][rows].T, x0=cells["x0"][rows].T,
                initial=None if cells["initial"] is None else cells["initial"][rows].T,
                controller_values=cells["controller"][rows].T, period=float(cells["period"][i]), **gains, **fixed,
            )
        _store(out, rows, run, plan.output_names)
    return out


def _groups(cells: dict, steps: np.ndarray) -> list[np.ndarray]:
    """Rows that share what one engine call takes once (period, horizon, reference scale), in first-seen order.

    The controller values and PD gains are per run (one column per cell), so a batch over design
    symbols other than the period, or over gains, is one call.
    """
    keys: dict = {}
    for i in range(len(steps)):
        key = (cells["period"][i].tobytes(), int(steps[i]), cells["scale"][i].tobytes())
        keys.setdefault(key, []).append(i)
    return [np.array(rows, dtype=np.int64) for rows in keys.values()]


def _store(out: dict, rows, run, names) -> None:
    """One engine call's metrics into the columns (a diverged run's maxima go to the ``_before_divergence`` columns, NaN in the others)."""
    stable = np.asarray(run.stable, dtype=bool)
    with np.errstate(all="ignore"):
        top = lambda a: np.where(np.isfinite(a).any(axis=0), np.nanmax(np.where(np.isfinite(a), a, -np.inf), axis=0), np.nan)  # noqa: E731
        max_error, steady, max_input = top(run.max_error), top(run.steady_state_error), top(run.max_input)
    out["stable"][rows] = stable
    out["unstable_at"][rows] = run.unstable_at
    out["max_error"][rows] = np.where(stable, max_error, np.nan)
    out["steady_state_error"][rows] = np.where(stable, steady, np.nan)
    out["max_input"][rows] = np.where(stable, max_input, np.nan)
    out["max_error_before_divergence"][rows] = np.where(stable, np.nan, max_error)
    out["max_input_before_divergence"][rows] = np.where(stable, np.nan, max_input)
    out["estimation_error"][rows] = np.where(stable, run.estimation_error, np.nan)
    out["held_steps"][rows] = run.held.sum(axis=0)
    for i, name in enumerate(names):
        out[f"output.{name}.max_error"][rows] = np.where(stable, run.max_error[i], np.nan)
        out[f"output.{name}.steady_state_error"][rows] = np.where(stable, run.steady_state_error[i], np.nan)


def mimo_plan_parts(definition, case, text: str, targets) -> dict:
    """What :func:`dtctl.sweep.plan.make_plan` needs to make a MIMO plan: checks, the scenario read once, the output labels.

    Parameters
    ----------
    definition : SweepDefinition
    case : Case
    text : str
        The case file's text (the plan's ``case_text``).
    targets : tuple of AxisTarget

    Returns
    -------
    dict
        ``output_names``, ``engine``.

    Raises
    ------
    CaseError
        A scenario the MIMO loop cannot run, or no decoupling law (exit 1 for the latter).
    """
    check_mimo_definition(case, definition, targets)
    found = prepared_mimo(text, case.file)
    base = base_arguments(found, _Probe(definition.scenario, definition.plant))
    if base["plant"] == "zoh" and "rhs" not in found.compiled.functions:
        raise CaseError.single(case.file, "--plant", "plant: zoh needs a continuous case (kind: continuous)")
    gains = {t.name for t in targets if t.kind == "gain"}
    missing = [g for g in ("kp", "kd") if base["controller"] == "pd" and base.get(g) is None and g not in gains]
    if missing:
        raise CaseError.single(case.file, f"scenarios.{definition.scenario}", f"a pd scenario needs {' and '.join(missing)} (in the case or as an axis)")
    return {"output_names": output_names(found.case.model.m), "engine": "numba" if definition.engine == "numba" else "numpy"}


class _Probe:
    """The two plan fields :func:`base_arguments` reads, before the plan exists."""

    def __init__(self, scenario, plant):
        self.scenario, self.plant = scenario, plant
