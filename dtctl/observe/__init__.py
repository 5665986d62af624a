"""Observers and noise-robust estimation for the closed loop (issue 15).

The arithmetic is the one definition: the observer steps in
:mod:`dtctl.sim.step.observers`, the RLS and its options in
:mod:`dtctl.sim.step.estimators`, sequenced by the numpy engine's observer
slot (:mod:`dtctl.sim.observer`, ``RunSpec.observer``).  This package holds
what is built around them, once per case:

* :mod:`dtctl.observe.spec`: the ``observer:`` options as plain data, and :class:`~dtctl.observe.spec.ObserverSetup`;
* :mod:`dtctl.observe.model`: the prediction model and its Jacobians from sympy;
* :mod:`dtctl.observe.design`: fixed observer gains (python-control ``dlqe`` / ``place``);
* :mod:`dtctl.observe.setup`: the setup of a run, and scenarios run with an observer;
* :mod:`dtctl.observe.analysis`: the observer loop at rest and the separation check;
* :mod:`dtctl.observe.case_loops`: those loops for every observer scenario of a case (``dtctl analyze``);
* :mod:`dtctl.observe.ops`: operations per sample, counted on the one definition;
* :mod:`dtctl.observe.options`: the options compared on the test-bed.
"""

__all__ = ["has_observer_blocks", "result_has_observers"]


def has_observer_blocks(case) -> bool:
    """Whether the case or one of its scenarios has an ``observer:`` block (here: asking imports nothing).

    Parameters
    ----------
    case : dtctl.case.loader.Case

    Returns
    -------
    bool
    """
    spec = case.spec
    return getattr(spec, "observer", None) is not None or any(getattr(s, "observer", None) is not None for s in spec.scenarios.values())


def result_has_observers(result) -> bool:
    """Whether an analysis result comes with its case and that case has an ``observer:`` block (imports nothing).

    Parameters
    ----------
    result : dtctl.analysis.AnalysisResult
        A result may come without its case (``case`` None or absent): then False.

    Returns
    -------
    bool
    """
    case = getattr(result, "case", None)
    return case is not None and has_observer_blocks(case)
