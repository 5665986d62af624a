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

from dtctl.observe.model import build_observer_model
from dtctl.observe.spec import EstimatorOptions, ObserverOptions, ObserverSetup

__all__ = ["default_measured", "observer_setup", "run_observer_scenario"]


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
