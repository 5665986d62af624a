"""From a case's scenario to a batch of runs, and the per-scenario result.

``simulate(case, analysis, name)`` is the library entry point of
``dtctl simulate``; ``build_run(...)`` makes the plain-data RunSpec that a
sweep varies.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dtctl.case.loader import Case, load_case, load_linked_case
from dtctl.case.testbed_spec import merge_testbed
from dtctl.errors import CaseError
from dtctl.numeric.compile import CompiledModel, compile_model
from dtctl.numeric.loop import loop_verdict
from dtctl.sim.backend import choose_engine
from dtctl.sim.backend import run as run_with_engine
from dtctl.sim.engine import BatchResult, RunSpec
from dtctl.sim.plant_model import PlantModel, compile_plant_model
from dtctl.sim.reference import make_reference
from dtctl.sim.testbed import TestbedConfig, operation_count, resolve_testbed
from dtctl.observe.setup import scenario_observer  # issue 15 (observer helper)


def _matrix(value, size: int) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    return array * np.eye(size) if array.ndim == 0 else array


def run_period(case: Case, design=None) -> float:
    """The sampling period of a case in seconds (1 for a discrete case), with a scenario's design values."""
    model = case.model
    if model.period is None:
        return 1.0
    period = model.period
    if design and getattr(period, "name", None) in design:
        return float(design[period.name])
    return float(model.values[period]) if period in model.values else float(period)


def plant_model_of(case: Case, compiled: CompiledModel, name: str) -> PlantModel | None:
    """The compiled plant of scenario ``name``'s ``plant_case`` (None without one); built once per ``compiled``.

    Kept in ``compiled.built["plants"]`` keyed by (plant file, mtime, state map):
    the cache belongs to the controller's compiled model (no module-level state).

    Parameters
    ----------
    case : Case
        The controller's case; ``plant_case`` is relative to its file.
    compiled : CompiledModel
    name : str

    Returns
    -------
    PlantModel or None

    Raises
    ------
    CaseError
        When the plant case cannot be read or does not fit the controller.
    """
    scenario = case.spec.scenarios[name]
    if scenario.plant_case is None:
        return None
    where = f"scenarios.{name}.plant_case"
    path = (Path(case.file).parent / scenario.plant_case).resolve()
    if not path.is_file():
        raise CaseError.single(case.file, where, f"no plant case file {scenario.plant_case} (looked for {path})")
    key = (str(path), path.stat().st_mtime, tuple(sorted(scenario.plant_states.items())))
    plants = compiled.built.setdefault("plants", {})
    plant = plants.get(key)
    if plant is None:
        try:
            plant = compile_plant_model(load_linked_case(case.file, scenario.plant_case, where), case, compiled, scenario.plant_states)
        except CaseError:  # already names this file and key path, without the other file's contents
            raise
        except ValueError as exc:
            raise CaseError.single(case.file, where, str(exc)) from exc
        plants[key] = plant
    if scenario.plant == "zoh" and "rhs" not in plant.functions:
        raise CaseError.single(case.file, where, f"plant: zoh needs a continuous plant case; {scenario.plant_case} is discrete")
    return plant


def scenario_testbed(case: Case, name: str) -> tuple[TestbedConfig | None, dict]:
    """The test-bed of scenario ``name`` (None unless ``plant: testbed``) and the design values it sets.

    The scenario's ``testbed:`` block over the case's, over the thesis's
    defaults; its ``period`` becomes the case's period symbol for the run.

    Parameters
    ----------
    case : Case
    name : str

    Returns
    -------
    config : TestbedConfig or None
    design : dict
        The scenario's design values, with the test-bed's period.

    Raises
    ------
    CaseError
        A ``testbed`` block on another plant, a discrete case, or a design period
        that contradicts the test-bed's.
    """
    scenario = case.spec.scenarios[name]
    design = dict(scenario.design)
    path = f"scenarios.{name}"
    if scenario.plant != "testbed":
        if scenario.testbed is not None:
            raise CaseError.single(case.file, f"{path}.testbed", f"a testbed block applies to plant: testbed, not plant: {scenario.plant}")
        return None, design
    model = case.model
    if model.period is None or model.continuous_rhs is None:
        raise CaseError.single(case.file, f"{path}.plant", "plant: testbed needs a continuous case (kind: continuous): the link runs behind the board's zero-order hold")
    block = merge_testbed(case.spec.testbed, scenario.testbed)
    where = f"{path}.testbed" if scenario.testbed is not None else "testbed"
    config = resolve_testbed(block, case, where)
    symbol = getattr(model.period, "name", None)
    if symbol is None:
        if abs(float(model.period) - config.period) > 1e-12 * config.period:
            raise CaseError.single(case.file, f"{where}.period", f"the case's sampling period is {float(model.period)}, the test-bed's {config.period}: make them agree")
    elif symbol in scenario.design and float(scenario.design[symbol]) != config.period:
        raise CaseError.single(case.file, f"{path}.design.{symbol}", f"the test-bed samples at its period {config.period} s (testbed.period); design {symbol} = {scenario.design[symbol]} contradicts it")
    else:
        design[symbol] = config.period
    return config, design


def build_run(case: Case, analysis, compiled: CompiledModel, name: str, *, batch: int = 1, record: bool = True) -> RunSpec:
    """The RunSpec of scenario ``name`` (B identical runs; a sweep then edits the arrays).

    Parameters
    ----------
    case : Case
    analysis : AnalysisResult
    compiled : CompiledModel
    name : str
        A key of ``case.spec.scenarios``.
    batch : int
    record : bool

    Returns
    -------
    RunSpec

    Raises
    ------
    CaseError
        When the scenario asks for something the case cannot give.
    """
    spec = case.spec
    scenario = spec.scenarios[name]
    model = case.model
    path = f"scenarios.{name}"
    symbols = compiled.value_symbols
    nominal = compiled.nominal_values.copy()
    column = {s.name: i for i, s in enumerate(symbols)}
    truth = nominal.copy()
    for key, value in scenario.truth.items():
        if key == "scale":
            truth[compiled.unknown_index] = nominal[compiled.unknown_index] * float(value)
    for key, value in scenario.truth.items():
        if key != "scale":
            truth[column[key]] = float(value)
    testbed, design = scenario_testbed(case, name)
    for key, value in design.items():  # the run's design values, for plant and controller alike
        truth[column[key]] = nominal[column[key]] = float(value)
    x0 = np.array(model.equilibrium, dtype=float)
    for key, value in scenario.x0.items():
        x0[[s.name for s in model.states].index(key)] = float(value)
    theta0 = nominal[compiled.unknown_index].copy()
    estimator = spec.estimator
    controller = scenario.controller
    if controller in ("adaptive", "direct-adaptive"):
        if estimator is None:
            raise CaseError.single(case.file, "estimator", f"scenario '{name}' is adaptive: the case needs an 'estimator' block")
        if analysis.regressor is None:
            raise CaseError.single(case.file, path, "an adaptive controller needs unknown parameters that enter linearly (no regressor form)"
                                   + (f": {analysis.regressor_reason}" if getattr(analysis, "regressor_reason", None) else ""))
        for key, value in {**estimator.initial, **scenario.initial}.items():
            theta0[[s.name for s in model.unknown].index(key)] = float(value)
        if controller == "direct-adaptive" and estimator.type != "projection":
            raise CaseError.single(case.file, "estimator.type", "direct-adaptive control uses the projection estimator (type: projection)")
        if estimator.type == "projection" and compiled.regressor_rows != 1:
            raise CaseError.single(case.file, "estimator.type", f"the projection algorithm needs a single-output regressor; this one has {compiled.regressor_rows} rows")
    elif controller == "nominal":
        # the nominal law's fixed parameter values, e.g. (M_L)controller of thesis Figures 6.5-6.8
        for key, value in scenario.initial.items():
            nominal[column[key]] = float(value)
    p = len(compiled.unknown_index)
    r = max(compiled.regressor_rows, 1)
    tile = lambda a: np.tile(a, (batch, 1))  # noqa: E731
    period = run_period(case, design)
    return RunSpec(
        controller=controller,
        plant=scenario.plant,
        steps=scenario.steps,
        x0=tile(x0),
        plant_values=tile(truth),
        controller_values=tile(nominal),
        theta0=tile(theta0),
        period=np.full(batch, period),
        alpha=np.asarray(analysis.tracking.alpha, dtype=float),
        estimator=None if estimator is None or controller not in ("adaptive", "direct-adaptive") else estimator.type,
        P0=_matrix(estimator.P0, p) if estimator is not None else None,
        R=_matrix(estimator.R, r) if estimator is not None else None,
        gain=float(estimator.gain) if estimator is not None else 1.0,
        offset=float(estimator.offset) if estimator is not None else 1.0,
        kp=scenario.kp,
        kd=scenario.kd,
        substeps=testbed.substeps if testbed is not None else 10,
        record=record,
        plant_model=plant_model_of(case, compiled, name),
        testbed=testbed,
        reference=scenario.reference,
        observer=scenario_observer(case, analysis, compiled, name, testbed=testbed, substeps=testbed.substeps if testbed is not None else 10),  # issue 15
    )


def reference_function(case: Case, spec: RunSpec):
    """``f(k) -> (B, len(k))``: y_m for each run, grouping runs that share a period.

    The scenario's own ``reference`` (carried by ``spec.reference``) replaces the case's.

    Parameters
    ----------
    case : Case
    spec : RunSpec
    """
    reference_spec = spec.reference if spec.reference is not None else case.spec.reference
    if reference_spec is None:
        raise CaseError.single(case.file, "reference", "simulation needs a 'reference' block (sines, quintic or steps), in the case or in the scenario")
    periods = spec.period
    unique = np.unique(periods)
    references = {float(T): make_reference(reference_spec, float(T)) for T in unique}
    if len(unique) == 1:
        only = references[float(unique[0])]
        return lambda k: np.broadcast_to(only.values(np.asarray(k)), (spec.batch, len(k)))

    def values(k):
        out = np.empty((spec.batch, len(k)))
        for T, ref in references.items():
            out[periods == T] = ref.values(np.asarray(k))
        return out

    return values


@dataclass(frozen=True)
class ScenarioResult:
    """One scenario's outcome (B = 1 for ``dtctl simulate``).

    Attributes
    ----------
    name : str
    spec : RunSpec
    batch : BatchResult
    zero_dynamics_radius : ndarray, shape (B,)
        Spectral radius of the zero dynamics at each run's true values.
    output_names, state_names, theta_names : tuple of str
    testbed : dict or None
        For ``plant: testbed``: the board's settings, the controller's operation
        count per sample against its capacity (run_dict adds each run's saturated samples).
    engine : str
        ``numpy``, ``numba`` or ``c``: the engine that ran it.
    """

    name: str
    spec: RunSpec
    batch: BatchResult
    zero_dynamics_radius: np.ndarray
    output_names: tuple = ()
    state_names: tuple = ()
    theta_names: tuple = ()
    eta_trajectory: np.ndarray | None = field(default=None, repr=False)
    testbed: dict | None = None
    engine: str = "numpy"
    loop: object | None = None  # dtctl.numeric.loop.LoopVerdict (anysys, issue 11)

    def run_dict(self, b: int = 0) -> dict:
        """Metrics of run ``b`` in the ``dtctl simulate --json`` form (CASE_FORMAT.md)."""
        res = self.batch
        number = lambda a: None if a is None or not np.isfinite(a[b]) else float(a[b])  # noqa: E731
        outputs = {
            name: {
                "max_error": None if not np.isfinite(res.output_max_error[b, i]) else float(res.output_max_error[b, i]),
                "steady_state_error": None if not np.isfinite(res.output_steady_state_error[b, i]) else float(res.output_steady_state_error[b, i]),
            }
            for i, name in enumerate(self.output_names)
        }
        return {
            "controller": self.spec.controller,
            "plant": self.spec.plant,
            "engine": self.engine,
            "stable": bool(res.stable[b]),
            "steps": int(self.spec.steps),
            "unstable_at": None if res.unstable_at[b] < 0 else int(res.unstable_at[b]),
            "zero_dynamics_stable": bool(self.zero_dynamics_radius[b] < 1.0),
            "zero_dynamics_radius": float(self.zero_dynamics_radius[b]),
            "max_error": number(res.max_error),
            "steady_state_error": number(res.steady_state_error),
            "max_input": number(res.max_input),
            "estimation_error": number(res.estimation_error),
            "held_steps": int(res.held_steps[b]),
            **(self.loop.run_dict(b) if self.loop is not None else {}),
            **_until_divergence(res, b, int(self.spec.record)),
            "outputs": outputs,
            **({"testbed": self._testbed_dict(b)} if self.testbed is not None else {}),
        }

    def _testbed_dict(self, b: int) -> dict:
        counts = self.batch.diagnostics or {}
        return {**self.testbed, **{key: int(value[b]) for key, value in counts.items()}}

    # interop: thin delegations to dtctl.results (owned there)
    def to_dataframe(self, run: int = 0):
        """The signals of run ``run`` as a pandas DataFrame (:func:`dtctl.results.to_dataframe`).

        Parameters
        ----------
        run : int
        """
        from dtctl.results import to_dataframe

        return to_dataframe(self, run)

    def to_response(self, run: int = 0, case=None):
        """The signals of run ``run`` as a python-control TimeResponseData (:func:`dtctl.results.to_response`).

        Parameters
        ----------
        run : int
        case : Case, optional
            Adds the true parameter values to the response's ``params``.
        """
        from dtctl.results import to_response

        return to_response(self, run, case)


def scenario_spec(case: Case, analysis, compiled: CompiledModel, name: str, *, steps: int | None = None, record_every: int = 1,
                  plant: str | None = None) -> RunSpec:
    """The RunSpec :func:`simulate` runs for scenario ``name`` (B = 1), built once by a caller that also plans engines on it.

    ``dtctl simulate`` builds each scenario's spec with this, gives the specs to
    :func:`dtctl.sim.backend.plan_engines` and then to :func:`simulate` (``spec=``).

    Parameters
    ----------
    case : Case
    analysis : AnalysisResult
    compiled : CompiledModel
    name : str
    steps, record_every, plant
        As :func:`simulate`.

    Returns
    -------
    RunSpec

    Raises
    ------
    CaseError
        An unknown scenario, or one the case cannot run.
    """
    if name not in case.spec.scenarios:
        known = ", ".join(case.spec.scenarios) or "none"
        raise CaseError.single(case.file, "scenarios", f"no scenario named '{name}'; the case has: {known}")
    spec = build_run(case, analysis, compiled, name, record=True if int(record_every) == 1 else int(record_every))
    if steps is not None:
        spec = replace(spec, steps=int(steps))
    if plant is not None:
        spec = replace(spec, plant=plant)
    if spec.plant_model is not None and spec.plant not in ("discrete", "zoh"):
        raise CaseError.single(case.file, f"scenarios.{name}.plant_case", f"a plant_case runs as plant: zoh or discrete, not {spec.plant}")
    if spec.plant in ("zoh", "zoh-reference") and spec.plant_model is None and case.model.continuous_rhs is None:
        raise CaseError.single(case.file, f"scenarios.{name}.plant", "plant: zoh needs a continuous case (kind: continuous)")
    if spec.plant == "testbed" and spec.testbed is None:
        raise CaseError.single(case.file, f"scenarios.{name}.plant", "plant: testbed is set by the scenario's plant key (with its testbed block), not by an override")
    return spec


def simulate(case: Case, analysis, name: str, *, compiled: CompiledModel | None = None, plant: str | None = None, progress=None, engine: str = "auto",
             steps: int | None = None, record_every: int = 1, spec: RunSpec | None = None) -> ScenarioResult:
    """Run scenario ``name`` of ``case`` once (B = 1), recording every signal (or every ``record_every``-th sample).

    Parameters
    ----------
    case : Case
    analysis : AnalysisResult
    name : str
    compiled : CompiledModel, optional
        Reuse an already compiled model.
    plant : str, optional
        Override the scenario's plant (e.g. ``"zoh-reference"``).
    progress : callable, optional
        ``progress(step)``.
    engine : {"auto", "numpy", "numba", "c"}
        Which engine runs it (:mod:`dtctl.sim.backend`; same results either way).
    steps : int, optional
        Run this many samples instead of the scenario's ``steps`` (``dtctl simulate --steps``).
    record_every : int, optional
        Record the signals at k = 0, N, 2N, ... only (``--record-every N``; default 1, every
        sample); the metrics are computed online over every sample either way.
    spec : RunSpec, optional
        The spec :func:`scenario_spec` built for this scenario with the same ``steps``,
        ``record_every`` and ``plant`` (``dtctl simulate`` builds each once); default: built here.

    Returns
    -------
    ScenarioResult
    """
    compiled = compiled or compile_model(analysis)
    if spec is None:
        spec = scenario_spec(case, analysis, compiled, name, steps=steps, record_every=record_every, plant=plant)
    try:
        choose_engine(spec, compiled, engine)  # a refusal (numba for zoh-reference) as the case's error
    except ValueError as exc:
        raise CaseError.single(case.file, f"scenarios.{name}", str(exc)) from exc
    # the engine as asked: run() chooses for "auto" as above, and "c" asked differs from "c" chosen (numpy's functions)
    result, used = run_with_engine(spec, analysis, compiled, reference_function(case, spec), engine=engine, progress=progress)
    radius = compiled.zero_dynamics_radius(spec.plant_values)
    eta = None
    if result.trajectories is not None and "eta" in compiled.functions:
        tr = result.trajectories.x
        eta = compiled.eta(tr.reshape(-1, compiled.n), np.tile(spec.plant_values, (tr.shape[0], 1))).reshape(tr.shape[0], tr.shape[1], -1)
    summary = _testbed_summary(spec, compiled) if spec.plant == "testbed" else None
    if summary is not None and spec.observer is not None:  # issue 15: the observer's operations per sample
        from dtctl.observe.analysis import scenario_observer_loop
        from dtctl.observe.ops import option_operations

        summary["observer"] = option_operations(summary, compiled, spec.observer.model, spec.observer.observer, spec.observer.estimation)
        summary["observer"]["loop_at_rest"] = scenario_observer_loop(spec, compiled)
    if summary is not None and used == "c":  # issue 16: the generated C controller's cost (dtctl/codegen/engine.py)
        from dtctl.codegen.engine import controller_cost

        summary["c_code"] = controller_cost(spec, analysis, compiled, case=case, mflops=spec.testbed.mflops)
    return ScenarioResult(
        name=name,
        spec=spec,
        batch=result,
        zero_dynamics_radius=radius,
        output_names=compiled.output_names,
        state_names=tuple(s.name for s in case.model.states),
        theta_names=tuple(s.name for s in case.model.unknown),
        eta_trajectory=eta,
        testbed=summary,
        engine=used,
        loop=loop_verdict(spec, compiled, np.asarray(case.model.equilibrium, dtype=float), case.model),
    )


def _until_divergence(res, b: int, every: int = 1) -> dict:
    """max |e| and max |u| of a diverged run up to its divergence (issue 11; from the recorded trajectories).

    The samples before ``unstable_at`` (its input included: the step that
    crossed the guard) are those the run took while finite.
    """
    if res.stable[b] or res.trajectories is None:
        return {}
    if every > 1 and res.max_error_before_divergence is not None:  # rows every N samples: the engines' online maxima
        finite_or_none = lambda a: float(a[b]) if np.isfinite(a[b]) else None  # noqa: E731
        return {"max_error_before_divergence": finite_or_none(res.max_error_before_divergence),
                "max_input_before_divergence": finite_or_none(res.max_input_before_divergence)}
    tr = res.trajectories
    k = int(res.unstable_at[b])
    error = np.abs(tr.y[: k + 1, b] - tr.y_m[: k + 1, b])
    inputs = np.abs(tr.u[: k + 1, b])
    finite = lambda a: float(np.max(a[np.isfinite(a)])) if np.isfinite(a).any() else None  # noqa: E731
    return {"max_error_before_divergence": finite(error), "max_input_before_divergence": finite(inputs)}


def _testbed_summary(spec: RunSpec, compiled: CompiledModel) -> dict:
    """The board's settings and the operation count of a test-bed run (run 0)."""
    board = spec.testbed
    return {
        "seed": board.seed,
        "noise": board.noise,
        "float32": board.float32,
        "delay": board.delay,
        "filter": board.filter_type,
        "period": float(spec.period[0]),
        "torque_limit": board.actuator.torque_limit,
        **operation_count(compiled, spec.controller, spec.estimator, board, float(spec.period[0])),
    }
