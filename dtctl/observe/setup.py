"""The observer of a run: options + the compiled prediction model, and scenarios run with them.

:func:`observer_setup` builds what ``RunSpec.observer`` holds (an
:class:`~dtctl.observe.spec.ObserverSetup`), compiling the prediction model
once per case and options (kept in the compiled model's ``built`` dict, as
the kernel is); :func:`run_observer_scenario` runs a case's scenario with an
observer on the numpy engine (:func:`dtctl.sim.engine.run_batch`), one batch per
test-bed seed, one run per initial estimate (the experiment of docs/observers.md).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dtctl.observe import has_observer_blocks  # noqa: F401 - re-exported (defined where it costs no import)
from dtctl.observe.model import build_observer_model
from dtctl.observe.spec import EstimatorOptions, ObserverOptions, ObserverSetup

__all__ = ["check_scenario_observer", "default_measured", "has_observer_blocks", "observer_setup", "options_from_spec", "run_observer_scenario", "scenario_observer"]


def default_measured(state_names, testbed=None) -> tuple:
    """The measured states when the options name none: the test-bed's encoder and camera states, else every state.

    Parameters
    ----------
    state_names : sequence of str
    testbed : dtctl.sim.testbed.TestbedConfig, optional

    Returns
    -------
    tuple of str
    """
    names = list(state_names)
    if testbed is not None:
        return (names[testbed.hub], names[testbed.mode])
    return tuple(names)


def observer_setup(analysis, compiled, observer: ObserverOptions, estimation: EstimatorOptions, *, testbed=None, substeps: int = 10) -> ObserverSetup:
    """The ObserverSetup of these options, the prediction model compiled once per case (``compiled.built``).

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    observer : ObserverOptions
    estimation : EstimatorOptions
    testbed : dtctl.sim.testbed.TestbedConfig, optional
        The run's board (its encoder and camera states are the default measurement; its RK4 substeps the model's).
    substeps : int
        RK4 steps per period of a ``zoh`` model without a test-bed.

    Returns
    -------
    ObserverSetup

    Raises
    ------
    ValueError
        For a measured name that is not a state, or a model the case cannot give.
    """
    if observer.type == "filter":
        return ObserverSetup(observer, estimation, None)
    states = [s.name for s in analysis.model.states]
    measured = tuple(observer.measured) if observer.measured is not None else default_measured(states, testbed)
    steps = testbed.substeps if testbed is not None else int(substeps)
    key = ("observer-model", measured, observer.model, steps)
    if key not in compiled.built:
        compiled.built[key] = build_observer_model(analysis, list(measured), observer.model, substeps=steps)
    return ObserverSetup(observer, estimation, compiled.built[key])


def options_from_spec(block) -> tuple[ObserverOptions, EstimatorOptions]:
    """The plain options of a case file's ``observer:`` block (:class:`dtctl.case.observer_schema.ObserverSpec`).

    Parameters
    ----------
    block : dtctl.case.observer_schema.ObserverSpec

    Returns
    -------
    (ObserverOptions, EstimatorOptions)
    """
    def plain(value):
        return tuple(plain(v) for v in value) if isinstance(value, list) else value

    est = block.estimation
    kind = est.type if est.type is not None else ("none" if block.type == "joint-ekf" else "rls")
    observer = ObserverOptions(
        type=block.type, measured=plain(block.measured), model=block.model, Q=plain(block.Q), R=plain(block.R),
        P0=plain(block.P0), parameter_Q=float(block.parameter_Q), parameter_P0=float(block.parameter_P0), poles=plain(block.poles),
        x0=tuple((name, float(value)) for name, value in block.x0.items()),
    )
    estimation = EstimatorOptions(type=kind, source=est.source, bandwidth=float(est.bandwidth), forgetting=float(est.forgetting), reset_trace=float(est.reset))
    return observer, estimation


def check_scenario_observer(case, name: str, *, testbed=None) -> tuple[ObserverOptions, EstimatorOptions] | None:
    """The options of scenario ``name``'s observer, checked against the case (no analysis needed).

    ``dtctl validate`` runs this for every scenario; :func:`scenario_observer` too,
    before it compiles the prediction model.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    name : str
    testbed : dtctl.sim.testbed.TestbedConfig, optional
        The scenario's board (its encoder and camera states are the default measurement).

    Returns
    -------
    (ObserverOptions, EstimatorOptions) or None
        None without an ``observer:`` block.

    Raises
    ------
    CaseError
        With the block's path, for a measured name that is neither a state nor an
        output linear in the states, a covariance or pole list of the wrong size, a
        model the case cannot give, or options the case's estimator does not take.
    """
    from dtctl.case.observer_schema import merge_observer
    from dtctl.errors import CaseError
    from dtctl.observe.spec import output_rows
    from dtctl.sim.observer import covariance_matrix

    scenario = case.spec.scenarios[name]
    own = getattr(scenario, "observer", None)
    block = merge_observer(getattr(case.spec, "observer", None), own)
    if block is None:
        return None
    path = f"scenarios.{name}.observer" if own is not None else "observer"

    def fail(key, message):
        return CaseError.single(case.file, f"{path}.{key}" if key else path, message)

    observer, estimation = options_from_spec(block)
    states = [s.name for s in case.model.states]
    n = len(states)
    estimator = case.spec.estimator
    if estimation.type != "none" and estimator is not None and estimator.type == "projection" and (estimation.forgetting != 1.0 or estimation.reset_trace > 0):
        raise fail("estimation", "forgetting and reset are options of RLS; this case's estimator is the projection algorithm")
    if observer.type == "filter":
        return observer, estimation
    try:
        output_rows(case.model, observer.measured or ())
    except ValueError as exc:
        raise fail("measured", str(exc).removeprefix("measured: ")) from exc
    for state, _value in observer.x0:
        if state not in states:
            raise fail(f"x0.{state}", f"'{state}' is not a state; the states are {', '.join(states)}")
    observer = replace(observer, x0=tuple((states.index(state), value) for state, value in observer.x0))
    measured = observer.measured or default_measured(states, testbed)
    if observer.model == "zoh" and case.model.continuous_rhs is None:
        raise fail("model", "model: zoh needs a continuous case (kind: continuous); use model: map")
    for key, value, size in (("Q", observer.Q, n), ("R", observer.R, len(measured)), ("P0", observer.P0, n)):
        try:
            covariance_matrix(value, size, key)
        except ValueError as exc:
            raise fail(key, str(exc)) from exc
    if observer.poles is not None and len(observer.poles) != n:
        raise fail("poles", f"a luenberger observer of this case has {n} error poles, got {len(observer.poles)}")
    if observer.type == "joint-ekf" and not len(case.model.unknown):
        raise fail("type", "the joint EKF estimates the unknown parameters: this case has none")
    if observer.type == "joint-ekf" and scenario.controller not in ("adaptive", "direct-adaptive"):
        raise fail("type", f"the joint EKF's estimates feed an adaptive law; scenario '{name}' runs controller: {scenario.controller}")
    return observer, estimation


def scenario_observer(case, analysis, compiled, name: str, *, testbed=None, substeps: int = 10) -> ObserverSetup | None:
    """The ``RunSpec.observer`` of scenario ``name``: its ``observer:`` block over the case's (None: none).

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    name : str
    testbed : dtctl.sim.testbed.TestbedConfig, optional
    substeps : int

    Returns
    -------
    ObserverSetup or None

    Raises
    ------
    CaseError
        From :func:`check_scenario_observer`.
    """
    options = check_scenario_observer(case, name, testbed=testbed)
    if options is None:
        return None
    observer, estimation = options
    if observer.type == "filter":
        if estimation.type == "rls" and estimation.forgetting == 1.0 and estimation.reset_trace == 0.0:
            return None  # the measurement and the case's RLS as they are: the loop without an observer
        return ObserverSetup(observer, estimation, None)
    return observer_setup(analysis, compiled, observer, estimation, testbed=testbed, substeps=substeps)


def run_observer_scenario(case, analysis, compiled, name: str, observer: ObserverOptions, estimation: EstimatorOptions, *, initial=None, seeds=None, steps=None) -> list:
    """Run a case's scenario with an observer: one batch per seed, one run per initial estimate.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    name : str
        A scenario of the case (adaptive or nominal).
    observer : ObserverOptions
    estimation : EstimatorOptions
    initial : sequence of float, optional
        Initial estimates of the (single) unknown parameter, one run each (default: the scenario's).
    seeds : sequence of int, optional
        Test-bed noise seeds, one batch each (default: the scenario's).
    steps : int, optional
        Override the horizon.

    Returns
    -------
    list of dtctl.sim.engine.BatchResult
        One per seed.
    """
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    batch = 1 if initial is None else len(initial)
    base = build_run(case, analysis, compiled, name, batch=batch)
    if steps is not None:
        base = replace(base, steps=int(steps))
    if initial is not None:
        base = replace(base, theta0=np.array(initial, dtype=float).reshape(batch, -1))
    setup = observer_setup(analysis, compiled, observer, estimation, testbed=base.testbed, substeps=base.substeps)
    base = replace(base, observer=setup)
    runs = []
    for seed in (seeds if seeds is not None else [None]):
        spec = base if seed is None or base.testbed is None else replace(base, testbed=replace(base.testbed, seed=int(seed)))
        runs.append(run_batch(spec, compiled, reference_function(case, spec)))
    return runs
