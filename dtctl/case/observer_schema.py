"""The ``observer:`` block of a case file (issue 15): an observer between the measurement and the law.

At case level it applies to every scenario; a scenario's block overrides
the case's key by key (``estimation`` too).  ``type: filter`` is the loop
without an observer (on the test-bed: the derivative filters' velocities),
so a scenario can switch a case-level observer off and still set the
estimation options::

    observer:
      type: joint-ekf          # filter | ekf | joint-ekf | luenberger
      measured: [x1, x3]       # states, or outputs linear in them (y, a name of outputs:); default: the
                               # test-bed's encoder and camera states, else every state
      model: zoh               # map | zoh (default: zoh for a continuous case)
      Q: [1.0e-12, 1.0e-7, 1.0e-12, 1.0e-7]    # a number (times I), a diagonal or a matrix
      R: [3.3e-10, 5.2e-7]
      P0: 1.0e-8
      parameter_Q: 0.0         # joint-ekf: random-walk variance of theta per sample
      parameter_P0: 1.0        # joint-ekf: initial variance of theta
      poles: [0.5, 0.5, 0.6, 0.6]   # luenberger: error poles (else the steady-state Kalman gain from Q, R)
      x0: {x2: 0.1}            # the observer's initial estimate of these states (default: the plant's x(0))
      estimation:              # the case's estimator beside the observer
        type: filtered-rls     # rls | filtered-rls | none (default: none for joint-ekf, else rls)
        source: measured       # measured | observer: the regressor from the measurement or the estimate
        bandwidth: 5.0         # filtered-rls: corner of the second-order low-pass, rad/s
        forgetting: 1.0        # lambda in (0, 1]
        reset: 0.0             # covariance resetting: P back to P0 when trace P < reset (0: never)

The schema checks shapes and ranges; state names and matrix sizes are
checked against the case when a run is built (:func:`dtctl.observe.setup.scenario_observer`).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt, StrictStr, model_validator

__all__ = ["EstimationSpec", "ObserverSpec", "merge_observer"]

_Number = Union[StrictInt, StrictFloat]
_Name = Annotated[StrictStr, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
_Covariance = Union[_Number, list[_Number], list[list[_Number]]]


class _Block(BaseModel):
    """Base of the observer blocks: unknown keys are errors, blocks are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)  # built on first use (start-up, docs/speed.md)


class EstimationSpec(_Block):
    """The parameter estimation beside the observer: the case's RLS, filtered or not, and its options."""

    type: Literal["rls", "filtered-rls", "none"] | None = None
    source: Literal["measured", "observer"] = "measured"
    bandwidth: Annotated[_Number, Field(gt=0)] = 10.0
    forgetting: Annotated[_Number, Field(gt=0, le=1)] = 1.0
    reset: Annotated[_Number, Field(ge=0)] = 0.0


class ObserverSpec(_Block):
    """An observer: its kind, what is measured, its covariances or poles, and the estimation beside it."""

    type: Literal["filter", "ekf", "joint-ekf", "luenberger"] = "filter"
    measured: list[_Name] | None = Field(default=None, min_length=1)
    model: Literal["map", "zoh"] | None = None
    Q: _Covariance = 1e-6
    R: _Covariance = 1e-6
    P0: _Covariance = 1e-6
    parameter_Q: Annotated[_Number, Field(ge=0)] = 0.0
    parameter_P0: Annotated[_Number, Field(gt=0)] = 1.0
    poles: list[_Number] | None = None
    x0: dict[_Name, _Number] = Field(default_factory=dict)
    estimation: EstimationSpec = Field(default_factory=EstimationSpec)

    @model_validator(mode="after")
    def _consistent(self) -> "ObserverSpec":
        if self.type == "joint-ekf" and self.estimation.type not in (None, "none"):
            raise ValueError("the joint EKF estimates the parameters itself: estimation.type must be none (or left out)")
        if self.poles is not None:
            if self.type != "luenberger":
                raise ValueError("'poles' place a luenberger observer's error poles")
            if any(abs(p) >= 1 for p in self.poles):
                raise ValueError(f"observer poles must lie inside the unit disc, got {self.poles}")
        return self


def _deep_merge(base: dict, override: dict) -> dict:
    merged = dict(base)
    for key, value in override.items():
        merged[key] = _deep_merge(merged[key], value) if isinstance(value, dict) and isinstance(merged.get(key), dict) else value
    return merged


def merge_observer(case_block: ObserverSpec | None, scenario_block: ObserverSpec | None) -> ObserverSpec | None:
    """A scenario's observer: its own block over the case's, key by key (None: no observer).

    Parameters
    ----------
    case_block, scenario_block : ObserverSpec or None

    Returns
    -------
    ObserverSpec or None
    """
    if case_block is None and scenario_block is None:
        return None
    merged: dict[str, Any] = {}
    for block in (case_block, scenario_block):
        if block is not None:
            merged = _deep_merge(merged, block.model_dump(exclude_unset=True))
    return ObserverSpec.model_validate(merged)
