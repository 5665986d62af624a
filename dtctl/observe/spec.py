"""The observer and estimator options of an observer-based loop (plain, frozen data).

A case file's ``observer:`` block (:mod:`dtctl.case.observer_schema`, docs/case-format.md)
becomes these options (:func:`dtctl.observe.setup.options_from_spec`); with the compiled
prediction model they make the :class:`ObserverSetup` a RunSpec's ``observer`` field holds,
which the numpy engine runs (:mod:`dtctl.sim.observer`).  ``EstimatorOptions.reset_trace`` is
the case file's ``estimation.reset``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ESTIMATOR_TYPES", "OBSERVER_TYPES", "EstimatorOptions", "ObserverOptions", "ObserverSetup", "output_rows"]

OBSERVER_TYPES = ("filter", "ekf", "joint-ekf", "luenberger")
"""The observer kinds (``filter``: the test-bed's derivative filters, today's runs)."""

ESTIMATOR_TYPES = ("rls", "filtered-rls", "none")
"""The parameter estimators beside an observer (``none``: no estimation, or the joint EKF's)."""


@dataclass(frozen=True)
class ObserverOptions:
    """One observer's settings.

    Attributes
    ----------
    type : str
        One of :data:`OBSERVER_TYPES`.
    measured : tuple of str or None
        The measured states, or outputs linear in the states (``y``, a name of the case's
        ``outputs``: :func:`output_rows`); None: the test-bed's encoder and camera states, or every state.
    model : str or None
        ``map`` or ``zoh`` (None: ``zoh`` for a continuous case).
    Q : float or tuple
        Process covariance: a number (times I), a diagonal, or a matrix (nested tuples).
    R : float or tuple
        Measurement covariance (same forms).
    P0 : float or tuple
        Initial state covariance.
    parameter_Q, parameter_P0 : float
        Joint EKF: random-walk variance of theta per sample and its initial variance.
    poles : tuple of float or None
        Luenberger observer poles (None: the steady-state Kalman gain from Q and R, python-control ``dlqe``).
    x0 : tuple of (int, float)
        The observer's initial estimate of these state columns (the others: the plant's x(0)).
    """

    type: str = "filter"
    measured: tuple | None = None
    model: str | None = None
    Q: object = 1e-6
    R: object = 1e-6
    P0: object = 1e-6
    parameter_Q: float = 0.0
    parameter_P0: float = 1.0
    poles: tuple | None = None
    x0: tuple = ()

    def __post_init__(self):
        if self.type not in OBSERVER_TYPES:
            raise ValueError(f"observer.type must be one of {', '.join(OBSERVER_TYPES)}, got {self.type!r}")
        if self.model not in (None, "map", "zoh"):
            raise ValueError(f"observer.model must be map or zoh, got {self.model!r}")
        if not self.parameter_Q >= 0 or not self.parameter_P0 > 0:
            raise ValueError("observer.parameter_Q must be >= 0 and parameter_P0 > 0")


@dataclass(frozen=True)
class EstimatorOptions:
    """The parameter estimator beside the observer.

    Attributes
    ----------
    type : str
        One of :data:`ESTIMATOR_TYPES`.
    source : str
        ``measured`` (the regressor from what the board measures, with the
        derivative filters' velocities) or ``observer`` (from the state estimate).
    bandwidth : float
        Corner of the regressor's second-order low-pass, rad/s (``filtered-rls``).
    forgetting : float
        lambda in (0, 1].
    reset_trace : float
        Covariance resetting: P back to P0 where trace(P) < reset_trace (0: never).
    P0, R : float or None
        Override the case estimator's P0 and R (None: the case's).
    """

    type: str = "rls"
    source: str = "measured"
    bandwidth: float = 10.0
    forgetting: float = 1.0
    reset_trace: float = 0.0
    P0: float | None = None
    R: float | None = None

    def __post_init__(self):
        if self.type not in ESTIMATOR_TYPES:
            raise ValueError(f"estimator.type must be one of {', '.join(ESTIMATOR_TYPES)}, got {self.type!r}")
        if self.source not in ("measured", "observer"):
            raise ValueError(f"estimator.source must be measured or observer, got {self.source!r}")
        if not (0.0 < self.forgetting <= 1.0):
            raise ValueError(f"estimator.forgetting must lie in (0, 1], got {self.forgetting}")
        if not self.bandwidth > 0 or self.reset_trace < 0:
            raise ValueError("estimator.bandwidth must be positive and reset_trace >= 0")


@dataclass(frozen=True)
class ObserverSetup:
    """What a RunSpec's ``observer`` field holds: the options and the compiled prediction model.

    Attributes
    ----------
    observer : ObserverOptions
    estimation : EstimatorOptions
    model : dtctl.observe.model.ObserverModel or None
        None for ``filter``.
    """

    observer: ObserverOptions
    estimation: EstimatorOptions
    model: object = None

    def __post_init__(self):
        if self.observer.type == "joint-ekf" and self.estimation.type != "none":
            raise ValueError("the joint EKF estimates theta itself: use estimation type 'none' with it")


def output_rows(model, measured):
    """The measurement matrix C of y = C x when ``measured`` names an output (None: states only).

    A measured name is a state, the case's output ``y`` or one of its named
    ``outputs``; an output must be linear in the states with constant
    coefficients (evaluated at the case's values), so that the observer's
    measurement is y = C x with a fixed C (e.g. ``y = x3 + x4`` of
    cases/ch3-partial.yaml: C = [0, 0, 1, 1]).

    Parameters
    ----------
    model : dtctl.symbolic.model.SymbolicModel
    measured : sequence of str or int
        State names or columns, ``y``, output names.

    Returns
    -------
    ndarray, shape (r, n), or None
        None when every item is a state (the measurement is x[measured]).

    Raises
    ------
    ValueError
        For a name that is neither a state nor an output, or an output that is
        not linear in the states.
    """
    import numpy as np
    import sympy

    states = list(model.states)
    names = [s.name for s in states]
    outputs = {"y": model.h, **dict(model.outputs)}
    rows, any_output = [], False
    for item in measured:
        if not isinstance(item, str):
            rows.append(np.eye(len(states))[int(item)])
        elif item in names:
            rows.append(np.eye(len(states))[names.index(item)])
        elif item in outputs:
            any_output = True
            gradient = [sympy.diff(outputs[item], s).subs(model.values) for s in states]
            if any(g.free_symbols for g in gradient):
                raise ValueError(f"measured: output '{item}' = {outputs[item]} is not linear in the states (an observer measures y = C x)")
            rows.append(np.array([float(g) for g in gradient]))
        else:
            signals = ", ".join(["y", *model.outputs])
            raise ValueError(f"measured: '{item}' is not a state or an output; the states are {', '.join(names)}, the outputs {signals}")
    return np.array(rows) if any_output else None
