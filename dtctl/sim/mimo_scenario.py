"""The scenarios of a case with several inputs: from the case file to :func:`dtctl.sim.mimo_batch.simulate_mimo` (issue 17).

The MIMO counterpart of :mod:`dtctl.sim.scenario` for ``dtctl simulate`` and
``dtctl report``: it reads a scenario's keys (controller, plant, steps, truth,
design, initial, x0, kp/kd per joint, references per output), runs it once
(B = 1, on the numpy loop or the numba kernel of :mod:`dtctl.sim.mimo_kernel`) and gives the metrics per output in the ``simulate --json``
form, the closed-loop verdict of the loop linearized at rest (:func:`mimo_loop_verdict`, the SISO
keys ``loop_radius``, ``loop_radius_true``, ``loop_stable``) and the signals as CSV columns (docs/mimo.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sympy

from dtctl.errors import CaseError, ModelError
from dtctl.sim.mimo_batch import MimoCompiled, MimoRun, compile_mimo, simulate_mimo
from dtctl.sim.mimo_kernel import choose_mimo_engine, compile_mimo_kernel, simulate_mimo_compiled
from dtctl.sim.step.constants import RK4_SUBSTEPS

CONTROLLERS = ("nominal", "adaptive", "pd")
"""The controllers a MIMO scenario may ask for."""

PLANTS = ("discrete", "zoh")
"""The plants a MIMO scenario may ask for."""

ESTIMATORS = ("rls", "projection")
"""The estimator types of the adaptive MIMO loop."""


def output_labels(m: int) -> tuple[str, ...]:
    """``y1 .. ym``: the names of the controlled outputs in the metrics and the CSV."""
    return tuple(f"y{i + 1}" for i in range(m))


@dataclass(frozen=True)
class MimoScenarioResult:
    """One MIMO scenario's outcome (B = 1).

    Attributes
    ----------
    name, controller, plant : str
    steps : int
    period : float
        The sampling period of the run.
    run : MimoRun
    outputs : tuple of str
        The controlled outputs' expressions (case file text), labelled ``y1 .. ym``.
    input_names, state_names, theta_names : tuple of str
    zero_dynamics_radius : float
        Spectral radius of the zero dynamics' Jacobian at the plant's values
        (0 without internal dynamics).
    true_unknowns : dict
        Unknown parameter name -> the plant's value (for the estimate panel).
    loop : LoopVerdict or None
        The whole loop linearized at rest (``loop_radius``, ``loop_radius_true``, ``loop_stable``
        in :meth:`run_dict`, the SISO keys).
    """

    name: str
    controller: str
    plant: str
    steps: int
    period: float
    run: MimoRun
    outputs: tuple
    input_names: tuple
    state_names: tuple
    theta_names: tuple
    zero_dynamics_radius: float = 0.0
    engine: str = field(default="numpy")
    true_unknowns: dict = field(default_factory=dict)
    loop: object | None = None
    """The closed-loop verdict (:class:`dtctl.numeric.loop.LoopVerdict` of B = 1, :func:`mimo_loop_verdict`)."""

    def run_dict(self) -> dict:
        """The ``dtctl simulate --json`` entry: the SISO keys (maxima over the outputs) plus ``outputs`` and ``inputs`` per channel."""
        r = self.run
        number = lambda a: None if a is None or not np.isfinite(a) else float(a)  # noqa: E731
        outputs = {
            label: {"expression": text, "max_error": number(r.max_error[i, 0]), "steady_state_error": number(r.steady_state_error[i, 0])}
            for i, (label, text) in enumerate(zip(output_labels(len(self.outputs)), self.outputs))
        }
        inputs = {name: {"max_input": number(r.max_input[j, 0])} for j, name in enumerate(self.input_names)}
        with np.errstate(all="ignore"):
            top = lambda a: number(np.nanmax(a[:, 0])) if np.isfinite(a[:, 0]).any() else None  # noqa: E731
            return {
                "controller": self.controller,
                "plant": self.plant,
                "engine": self.engine,
                "stable": bool(r.stable[0]),
                "steps": int(self.steps),
                "unstable_at": None if r.unstable_at[0] < 0 else int(r.unstable_at[0]),
                "zero_dynamics_stable": bool(self.zero_dynamics_radius < 1.0),
                "zero_dynamics_radius": float(self.zero_dynamics_radius),
                "max_error": top(r.max_error),
                "steady_state_error": top(r.steady_state_error),
                "max_input": top(r.max_input),
                "estimation_error": number(r.estimation_error[0]),
                "held_steps": int(r.held_steps[0]),
                **(self.loop.run_dict(0) if self.loop is not None else {}),
                "final_estimates": {name: number(r.final_theta[i, 0]) for i, name in enumerate(self.theta_names)},
                "outputs": outputs,
                "inputs": inputs,
            }

    def columns(self) -> list[str]:
        """The CSV header: k, t, then y_i, y_m_i, e_i per output, the inputs, the states, the estimates."""
        labels = output_labels(len(self.outputs))
        out = ["k", "t"]
        for label in labels:
            out += [label, f"{label}_m", f"e_{label}"]
        return out + list(self.input_names) + list(self.state_names) + [f"theta_hat_{name}" for name in self.theta_names]

    def table(self) -> np.ndarray:
        """The signals as a (rows, columns) array in the order of :meth:`columns` (the inputs NaN at the last sample).

        One row per recorded sample: k = 0, N, 2N, ... with ``--record-every N`` (``run.record_every``).
        """
        r = self.run
        K = r.y.shape[0]
        k = np.arange(K, dtype=float) * r.record_every
        parts = [k, k * self.period]
        for i in range(r.y.shape[1]):
            parts += [r.y[:, i, 0], r.ym[:, i, 0], r.y[:, i, 0] - r.ym[:, i, 0]]
        u = np.vstack([r.u[:, :, 0], np.full((K - r.u.shape[0], r.u.shape[1]), np.nan)])  # no input at k = steps
        parts += [u[:, j] for j in range(u.shape[1])]
        parts += [r.x[:, i, 0] for i in range(r.x.shape[1])]
        parts += [r.theta[:, i, 0] for i in range(r.theta.shape[1])]
        return np.column_stack(parts)

    def signals(self) -> dict:
        """{CSV column: ndarray}, the form ``dtctl report`` keeps."""
        table = self.table()
        return {column: table[:, i] for i, column in enumerate(self.columns())}


def _gains(value, m: int):
    if value is None:
        return None
    return [float(v) for v in value] if isinstance(value, list) else [float(value)] * m


def _period(model, values: dict) -> float:
    if model.period is None:
        return 1.0
    return float(sympy.sympify(model.period, strict=True).xreplace(values))  # safe: a sympy object, not text


def scenario_arguments(case, analysis, compiled: MimoCompiled, name: str) -> dict:
    """The keyword arguments of :func:`simulate_mimo` for scenario ``name`` (plus ``steps``).

    Parameters
    ----------
    case : Case
        A MIMO case.
    analysis : MimoAnalysisResult
    compiled : MimoCompiled
    name : str
        A key of ``case.spec.scenarios``.

    Returns
    -------
    dict

    Raises
    ------
    CaseError
        When the scenario asks for something the MIMO loop does not have (exit 2).
    """
    spec = case.spec
    scenario = spec.scenarios[name]
    path = f"scenarios.{name}"
    model = analysis.model  # the extended model when the case was dynamically extended (its delay states z)
    if scenario.controller not in CONTROLLERS:
        raise CaseError.single(case.file, f"{path}.controller", f"a case with several inputs runs {', '.join(CONTROLLERS)}, not {scenario.controller}")
    if scenario.plant not in PLANTS or scenario.plant_case is not None:
        raise CaseError.single(case.file, f"{path}.plant", f"a case with several inputs runs plant {' or '.join(PLANTS)} of its own model (no plant_case, no testbed yet)")
    if scenario.plant == "zoh" and analysis.extension is not None:
        raise CaseError.single(case.file, f"{path}.plant", "the dynamically extended model is a discrete map (the delayed inputs are its states): plant discrete")
    if scenario.plant == "zoh" and "rhs" not in compiled.functions:
        raise CaseError.single(case.file, f"{path}.plant", "plant: zoh needs a continuous case (kind: continuous)")
    references = scenario.reference if scenario.reference is not None else spec.reference
    if references is None:
        raise CaseError.single(case.file, f"{path}.reference", f"a case with several outputs needs a list of {model.m} references (here or in 'reference')")
    symbols = compiled.value_symbols
    column = {s.name: i for i, s in enumerate(symbols)}
    nominal = compiled.nominal_values.copy()
    unknown = compiled.unknown_index
    truth = nominal.copy()
    if "scale" in scenario.truth:
        truth[unknown] = nominal[unknown] * float(scenario.truth["scale"])
    for key, value in scenario.truth.items():
        if key != "scale":
            truth[column[key]] = float(value)
    for key, value in scenario.design.items():
        truth[column[key]] = nominal[column[key]] = float(value)
    period = _period(model, {s: nominal[i] for i, s in enumerate(symbols)})
    x0 = np.array(model.equilibrium, dtype=float)
    names = [s.name for s in model.states]
    for key, value in scenario.x0.items():
        x0[names.index(key)] = float(value)
    arguments = {"steps": scenario.steps, "controller": scenario.controller, "plant": scenario.plant, "truth": truth, "x0": x0,
                 "references": references, "period": period}
    unknown_names = [s.name for s in model.unknown]
    if scenario.controller == "adaptive":
        estimator = spec.estimator
        if estimator is None:
            raise CaseError.single(case.file, "estimator", f"scenario '{name}' is adaptive: the case needs an 'estimator' block")
        if estimator.type not in ESTIMATORS:
            raise CaseError.single(case.file, "estimator.type", f"the adaptive loop of several outputs uses {' or '.join(ESTIMATORS)}, not {estimator.type}")
        if "regressor" not in compiled.functions:
            raise CaseError.single(case.file, path, "an adaptive controller needs unknown parameters that enter linearly (no regressor form)")
        if estimator.type == "rls":
            from dtctl.sim.estimators import rls_init, rls_weight

            for key, check in (("P0", lambda v: rls_init(np.zeros(len(unknown)), v, 1)), ("R", lambda v: rls_weight(v, compiled.regressor_rows))):
                try:
                    check(getattr(estimator, key))
                except ValueError as exc:
                    raise CaseError.single(case.file, f"estimator.{key}", f"{exc} (P0 is p x p = {len(unknown)}, R r x r = {compiled.regressor_rows})") from exc
        initial = nominal[unknown].copy()
        for key, value in {**estimator.initial, **scenario.initial}.items():
            initial[unknown_names.index(key)] = float(value)
        arguments.update(initial=initial, controller_values=nominal, estimator=estimator.type, gain=float(estimator.gain), offset=float(estimator.offset))
        if estimator.type == "rls":
            arguments.update(P0=estimator.P0, R=estimator.R)
    else:
        for key, value in scenario.initial.items():  # nominal: the law's parameter values
            nominal[column[key]] = float(value)
        arguments["controller_values"] = nominal
    if scenario.controller == "pd":
        arguments.update(kp=_gains(scenario.kp, model.m), kd=_gains(scenario.kd, model.m))
    return arguments


def zero_dynamics_linearization(analysis):
    """The numeric linearization that gives the zero dynamics' radius when the analysis skipped the symbolic Jacobian.

    Parameters
    ----------
    analysis : MimoAnalysisResult

    Returns
    -------
    MechanicalLinearization or MapLinearization or None
        None when the symbolic Jacobian is there or there are no internal dynamics.
    """
    if analysis.zero_jacobian is not None or analysis.internal is None or not analysis.internal.eta:
        return None
    from dtctl.numeric.mimo_region import linearize_model

    return linearize_model(analysis.model)


def _zero_radius(analysis, compiled: MimoCompiled, values: np.ndarray, linearization=None) -> float:
    jacobian = analysis.zero_jacobian
    if jacobian is None:
        linearization = linearization or zero_dynamics_linearization(analysis)
        if linearization is None:
            return 0.0
        from dtctl.numeric.mimo_region import zero_dynamics_radius

        return zero_dynamics_radius(linearization, values)  # same value order as compile_mimo's
    if jacobian.shape[0] == 0:
        return 0.0
    point = {s: float(v) for s, v in zip(compiled.value_symbols, values)}
    matrix = np.array(jacobian.xreplace(point).evalf().tolist(), dtype=float)
    return float(np.max(np.abs(np.linalg.eigvals(matrix)))) if np.all(np.isfinite(matrix)) else float("inf")


def loop_linearization(analysis, compiled: MimoCompiled):
    """The model linearized at its equilibrium for the loop verdict, built once per compiled model.

    Parameters
    ----------
    analysis : MimoAnalysisResult
    compiled : MimoCompiled
        Keeps it in ``compiled.built["linearization"]``.

    Returns
    -------
    MechanicalLinearization or MapLinearization
        :func:`dtctl.numeric.mimo_region.linearize_model` of ``analysis.model`` (the extended model
        when the case was dynamically extended), in ``compiled.value_symbols`` order.
    """
    found = compiled.built.get("linearization")
    if found is None:
        from dtctl.numeric.mimo_region import linearize_model

        found = compiled.built["linearization"] = linearize_model(analysis.model)
    return found


def mimo_loop_verdict(lin, controller: str, plant: str, truth, law, *, alpha, unknown, period, initial=None, kp=None, kd=None,
                      zero_dynamics_radius=None):
    """The closed-loop verdict of C MIMO runs: the whole loop linearized at rest (:mod:`dtctl.numeric.mimo_loop`).

    The MIMO counterpart of :func:`dtctl.numeric.loop.loop_verdict`, in its
    :class:`~dtctl.numeric.loop.LoopVerdict` (so ``simulate --json`` has the
    SISO keys and a sweep the SISO columns): ``radius`` with the law at the
    controller's values (adaptive: the unknowns at the initial estimates
    theta_hat(0)), ``radius_true`` with the law at the run's true values,
    ``stable`` both below 1 for the adaptive controller.  Not computed (NaN,
    ``reason``) for a ``zoh`` plant of a model without the continuous
    mechanical linearization; inf where the law is singular at rest.

    Parameters
    ----------
    lin : MechanicalLinearization or MapLinearization
        :func:`loop_linearization`.
    controller : {"nominal", "adaptive", "pd"}
    plant : {"discrete", "zoh"}
    truth, law : ndarray, shape (C, V)
        The plant's values and the law's (before the initial estimates replace the unknowns).
    alpha : sequence of sequence of float
        Tracking coefficients per output.
    unknown : ndarray of int, shape (p,)
        The unknowns' rows in the values.
    period : float or ndarray, shape (C,)
    initial : ndarray, shape (C, p), optional
        The adaptive law's initial estimates.
    kp, kd : ndarray, shape (C, m), optional
        PD gains per joint.
    zero_dynamics_radius : ndarray, shape (C,), optional
        Kept in the verdict (its fallback where the loop is not computed; default 0).

    Returns
    -------
    dtctl.numeric.loop.LoopVerdict
    """
    from dtctl.numeric.loop import LoopVerdict
    from dtctl.numeric.mimo_loop import loop_radius

    truth, law = np.atleast_2d(np.asarray(truth, dtype=float)), np.atleast_2d(np.asarray(law, dtype=float))
    count = truth.shape[0]
    period = np.broadcast_to(np.asarray(period, dtype=float), (count,))
    zero = np.zeros(count) if zero_dynamics_radius is None else np.asarray(zero_dynamics_radius, dtype=float).reshape(count)
    estimating = controller == "adaptive"
    if plant == "zoh" and not hasattr(lin, "continuous"):
        nan = np.full(count, np.nan)
        return LoopVerdict(nan, nan.copy(), zero, estimating, "not computed: plant zoh of a model without a mechanical linearization")
    radius, radius_true = np.empty(count), np.empty(count)
    for i in range(count):
        start = law[i].copy()
        if estimating and initial is not None:
            start[unknown] = initial[i]
        options = {"alpha": alpha, "period": float(period[i]), "plant": plant,
                   "kp": None if kp is None else kp[i], "kd": None if kd is None else kd[i]}
        radius[i] = loop_radius(lin, truth[i], start, controller, **options)
        radius_true[i] = loop_radius(lin, truth[i], truth[i], controller, **options)
    return LoopVerdict(radius, radius_true, zero, estimating)


def simulate_mimo_scenario(case, analysis, name: str, *, compiled: MimoCompiled | None = None, progress=None, linearization=None,
                           engine: str = "numpy", steps: int | None = None, record_every: int = 1) -> MimoScenarioResult:
    """Run scenario ``name`` of a MIMO case once (B = 1, numpy or numba backend), recording every signal (or every N-th sample).

    Parameters
    ----------
    case : Case
    analysis : MimoAnalysisResult
    name : str
    compiled : MimoCompiled, optional
        Reuse an already compiled model (:func:`compile_model_or_refuse`).
    progress : callable, optional
        ``progress(step)``.
    linearization : optional
        :func:`zero_dynamics_linearization` of the analysis, built once by a
        caller that runs several scenarios (an analysis without the symbolic
        zero-dynamics Jacobian; default: built here when needed).
    engine : {"numpy", "numba", "auto"}
        The loop's backend (:func:`dtctl.sim.mimo_kernel.choose_mimo_engine`; ``auto``: the kernel
        when it is built for ``compiled`` or the numpy loop would be slow).
    steps : int, optional
        Run this many samples instead of the scenario's ``steps`` (``dtctl simulate --steps``).
    record_every : int, optional
        Record the signals at k = 0, N, 2N, ... only (``--record-every N``; default 1, every
        sample); the metrics are computed online over every sample either way, and with the
        references evaluated window by window the run's memory does not grow with the horizon.

    Returns
    -------
    MimoScenarioResult

    Raises
    ------
    CaseError
        An unknown scenario or one the MIMO loop cannot run (exit 2).
    ModelError
        No decoupling law to simulate (exit 1).
    NotImplementedError
        ``engine="numba"`` for a model numba cannot compile.
    """
    if name not in case.spec.scenarios:
        known = ", ".join(case.spec.scenarios) or "none"
        raise CaseError.single(case.file, "scenarios", f"no scenario named '{name}'; the case has: {known}")
    compiled = compiled or compile_model_or_refuse(case, analysis)
    arguments = scenario_arguments(case, analysis, compiled, name)
    scenario_steps = arguments.pop("steps")
    steps = scenario_steps if steps is None else int(steps)
    arguments["record_every"] = int(record_every)
    references = arguments.pop("references")
    alpha = [channel.alpha for channel in analysis.tracking.channels]
    chosen = choose_mimo_engine(compiled, arguments["plant"], steps, RK4_SUBSTEPS, engine, controller=arguments["controller"])
    if chosen == "numba":
        try:
            kernel = compile_mimo_kernel(analysis, compiled)
        except NotImplementedError:
            if engine == "numba":
                raise
            chosen = "numpy"
    if chosen == "numba":
        run = simulate_mimo_compiled(compiled, kernel, alpha, references, steps, progress=progress, **arguments)
    else:
        run = simulate_mimo(compiled, alpha, references, steps, progress=progress, **arguments)
    truth = arguments["truth"]
    zero_radius = _zero_radius(analysis, compiled, truth, linearization)
    initial = arguments.get("initial")
    gains = {key: None if arguments.get(key) is None else np.asarray(arguments[key], dtype=float).reshape(1, -1) for key in ("kp", "kd")}
    loop = mimo_loop_verdict(loop_linearization(analysis, compiled), arguments["controller"], arguments["plant"], truth, arguments["controller_values"],
                             alpha=alpha, unknown=compiled.unknown_index, period=arguments["period"],
                             initial=None if initial is None else np.asarray(initial, dtype=float).reshape(1, -1),
                             zero_dynamics_radius=[zero_radius], **gains)
    return MimoScenarioResult(
        name=name,
        controller=arguments["controller"],
        plant=arguments["plant"],
        steps=steps,
        period=arguments["period"],
        run=run,
        outputs=tuple(str(text) for text in case.spec.output),
        input_names=tuple(s.name for s in case.model.inputs),
        state_names=tuple(s.name for s in analysis.model.states),
        theta_names=tuple(s.name for s in case.model.unknown),
        zero_dynamics_radius=zero_radius,
        engine=chosen,
        true_unknowns={s.name: float(truth[i]) for s, i in zip(case.model.unknown, compiled.unknown_index)},
        loop=loop,
    )


def compile_model_or_refuse(case, analysis) -> MimoCompiled:
    """:func:`compile_mimo`, its refusals as a ModelError naming the case (exit 1).

    Parameters
    ----------
    case : Case
    analysis : MimoAnalysisResult

    Returns
    -------
    MimoCompiled

    Raises
    ------
    ModelError
        No vector relative degree, or y(k+g) not affine in the inputs.
    """
    if analysis.decoupling is None or analysis.tracking is None:
        raise ModelError(case.file, "output", "the vector relative degree is not defined at the equilibrium; there is no decoupling law to simulate")
    try:
        return compile_mimo(analysis)
    except ValueError as exc:
        raise ModelError(case.file, "output", str(exc)) from exc


def write_mimo_scenario(result: MimoScenarioResult, directory: Path, case_name: str, signal_format: str = "csv") -> tuple[Path, Path]:
    """Write ``<case>-<scenario>.csv`` (or ``.parquet``) and ``<case>-<scenario>.json``, atomically (as :func:`dtctl.sim.output.write_scenario`).

    Parameters
    ----------
    result : MimoScenarioResult
    directory : Path
    case_name : str
    signal_format : {"csv", "parquet"}

    Returns
    -------
    signals_path, json_path : Path
    """
    from dtctl.sim.output import write_signals_and_metrics

    return write_signals_and_metrics(directory, case_name, result.name, result.columns(), result.table(), result.run_dict(), signal_format)
