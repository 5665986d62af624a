"""The case-file schema (pydantic), as described in CASE_FORMAT.md.

The schema checks the shape of a case file: which keys exist, their types,
and the constraints that need no symbolic work (name syntax, pole moduli,
bounds order).  Expressions stay strings here; :mod:`dtctl.case.loader`
parses them with the safe parser and checks the names they use.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
    field_validator,
    model_validator,
)

from dtctl.case.observer_schema import ObserverSpec  # issue 15 (observer helper)
from dtctl.case.testbed_spec import TestbedSpec
from dtctl.sim import registry

NOT_CASE_PLANTS = ("zoh-reference",)
"""Registered plants a case file cannot name: ``zoh-reference`` is an override of ``simulate()``."""

ControllerName = Literal[tuple(registry.CONTROLLERS)]
"""A scenario's ``controller``: the keys of :data:`dtctl.sim.registry.CONTROLLERS` (in its order)."""

PlantName = Literal[tuple(name for name in registry.PLANTS if name not in NOT_CASE_PLANTS)]
"""A scenario's ``plant``: the keys of :data:`dtctl.sim.registry.PLANTS` a case may name."""

EstimatorName = Literal[tuple(registry.ESTIMATORS)]
"""An estimator's ``type``: the keys of :data:`dtctl.sim.registry.ESTIMATORS`."""

Number = Union[StrictInt, StrictFloat]
"""A YAML number (booleans are not numbers here)."""

ExprText = Union[StrictStr, StrictInt, StrictFloat]
"""An expression: a string in the case-file syntax, or a plain number."""

Name = Annotated[StrictStr, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
"""A declared name: a letter, then letters, digits or underscores."""

ScenarioName = Annotated[StrictStr, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
"""A scenario name: letters, digits, '_', '.', '-'."""

Matrix = list[list[Number]]
ScalarOrMatrix = Union[Number, Matrix]


class _Strict(BaseModel):
    """Base of every schema model: unknown keys are errors, models are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)  # validators built on first use: only CaseSpec's on a load (docs/speed.md)


class ParameterSpec(_Strict):
    """A physical parameter: its value, whether it is estimated, its robust box."""

    value: Number
    unknown: bool = False
    bounds: tuple[Number, Number] | None = None

    @model_validator(mode="after")
    def _bounds_ordered(self) -> "ParameterSpec":
        if self.bounds is not None:
            lower, upper = self.bounds
            if lower > upper:
                raise ValueError(f"bounds must be [lower, upper] with lower <= upper, found [{lower}, {upper}]")
            if not lower <= self.value <= upper:
                raise ValueError(f"value {self.value} lies outside its bounds [{lower}, {upper}]")
        return self


class DiscretizationSpec(_Strict):
    """How a continuous case is turned into a discrete-time model."""

    method: Literal["euler", "taylor2"]
    period: Union[Number, Name]

    @field_validator("period")
    @classmethod
    def _positive_period(cls, value):
        if not isinstance(value, str) and value <= 0:
            raise ValueError(f"the sampling period must be positive, found {value}")
        return value


class MechanicsSpec(_Strict):
    """A mechanical plant M(x) qdd + F(x) = G u (thesis eqs 4.1-4.3, 4.33)."""

    positions: list[Name] = Field(min_length=1)
    velocities: list[Name] = Field(min_length=1)
    mass: list[list[ExprText]]
    forces: list[ExprText]
    input_map: Union[list[ExprText], list[list[ExprText]]]  # MIMO (issue 17): one row per position, one column per input

    @model_validator(mode="after")
    def _consistent_sizes(self) -> "MechanicsSpec":
        m = len(self.positions)
        if len(self.velocities) != m:
            raise ValueError(f"velocities must have one entry per position ({m}), found {len(self.velocities)}")
        if len(self.mass) != m or any(len(row) != m for row in self.mass):
            raise ValueError(f"mass must be a {m}x{m} matrix (one row and column per position)")
        if len(self.forces) != m:
            raise ValueError(f"forces must have {m} entries (one per position), found {len(self.forces)}")
        if len(self.input_map) != m:
            raise ValueError(f"input_map must have {m} entries (one per position), found {len(self.input_map)}")
        return self


class TrackingSpec(_Strict):
    """Tracking-error design: the roots of z^g + a1 z^(g-1) + ... + ag."""

    poles: Union[list[Number], list[list[Number]]] = Field(min_length=1)  # MIMO (issue 17): one list per output

    @field_validator("poles")
    @classmethod
    def _inside_unit_circle(cls, poles):
        flat = [p for entry in poles for p in (entry if isinstance(entry, list) else [entry])]  # MIMO: lists per output
        outside = [p for p in flat if abs(p) >= 1.0]
        if outside:
            raise ValueError(
                f"tracking poles must lie strictly inside the unit circle (|p| < 1), found {outside}"
            )
        return poles


class LyapunovSpec(_Strict):
    """Weight Q of A'LA - L + I = -Q (thesis eq 2.25)."""

    Q: ScalarOrMatrix = 1


class SineTerm(_Strict):
    """One term amplitude*sin(2*pi*k/period + phase) of a `sines` reference."""

    amplitude: Number
    period: Number = Field(gt=0)
    phase: Number = 0


class SegmentSpec(_Strict):
    """A quintic or step segment: move to `to` over `duration` seconds, or hold."""

    to: Number | None = None
    duration: Number | None = Field(default=None, gt=0)
    hold: Number | None = Field(default=None, gt=0)

    @model_validator(mode="after")
    def _one_kind(self) -> "SegmentSpec":
        moving = self.to is not None or self.duration is not None
        if moving and self.hold is not None:
            raise ValueError("a segment is either {to, duration} or {hold}, not both")
        if not moving and self.hold is None:
            raise ValueError("a segment needs {to, duration} or {hold}")
        if moving and (self.to is None or self.duration is None):
            raise ValueError("a moving segment needs both 'to' and 'duration'")
        return self


class ReferenceSpec(_Strict):
    """The reference trajectory y_m."""

    type: Literal["sines", "quintic", "steps"]
    terms: list[SineTerm] | None = None
    segments: list[SegmentSpec] | None = None
    scale: Number = 1
    plus: list["ReferenceSpec"] = Field(default_factory=list)
    # issue 11 (anysys): the unit of the sines' periods; "samples" keeps every older file's meaning,
    # "seconds" divides by the run's sampling period T (a discrete case's T is 1)
    period_unit: Literal["samples", "seconds"] = "samples"

    @model_validator(mode="after")
    def _fields_for_type(self) -> "ReferenceSpec":
        if self.type == "sines" and not self.terms:
            raise ValueError("a 'sines' reference needs a non-empty 'terms' list")
        if self.type != "sines" and "period_unit" in self.model_fields_set:
            raise ValueError(f"'period_unit' applies to a 'sines' reference; {self.type} durations are always in seconds")
        if self.type in ("quintic", "steps") and not self.segments:
            raise ValueError(f"a '{self.type}' reference needs a non-empty 'segments' list")
        return self


class EstimatorSpec(_Strict):
    """Parameter estimator: multi-output RLS (eqs 2.8-2.9) or projection (eq 5.14)."""

    type: EstimatorName
    P0: ScalarOrMatrix = 100
    R: ScalarOrMatrix = 1
    gain: Number = Field(default=1.0, gt=0, lt=2)
    offset: Number = Field(default=1.0, gt=0)
    initial: dict[Name, Number] = Field(default_factory=dict)


class ScenarioSpec(_Strict):
    """One closed-loop run."""

    controller: ControllerName
    plant: PlantName = "discrete"
    steps: StrictInt = Field(gt=0, le=10_000_000)
    truth: dict[Name, Number] = Field(default_factory=dict)
    design: dict[Name, Number] = Field(default_factory=dict)
    initial: dict[Name, Number] = Field(default_factory=dict)
    x0: dict[Name, Number] = Field(default_factory=dict)
    kp: Number | list[Number] | None = None  # MIMO (issue 17): a list, one gain per joint
    kd: Number | list[Number] | None = None
    reference: ReferenceSpec | list[ReferenceSpec] | None = None  # MIMO (issue 17): a list, one per output
    plant_case: StrictStr | None = None
    plant_states: dict[Name, Name] = Field(default_factory=dict)
    testbed: TestbedSpec | None = None
    observer: ObserverSpec | None = None  # issue 15: over the case's, key by key

    @model_validator(mode="after")
    def _plant_case_needs_a_model_plant(self) -> "ScenarioSpec":
        if self.plant_case is None and self.plant_states:
            raise ValueError("'plant_states' maps the states of a 'plant_case': give the plant_case too")
        if self.plant_case is not None and self.plant not in ("discrete", "zoh"):
            raise ValueError("a 'plant_case' is simulated as plant: zoh or plant: discrete")
        return self


# --- interop: units of the signals (issue 14) ---
UnitText = Annotated[StrictStr, Field(max_length=40)]
"""A unit written as text, e.g. ``rad``, ``N m``, ``m/s``."""


class UnitsSpec(_Strict):
    """Units of the signals, used on the axes of reports and in tables.

    Only labels: dtctl never converts between units.
    """

    time: UnitText | None = None
    states: dict[Name, UnitText] = Field(default_factory=dict)
    input: UnitText | None = None
    outputs: dict[Name, UnitText] = Field(default_factory=dict)


class CaseSpec(_Strict):
    """A whole case file (CASE_FORMAT.md)."""

    name: Annotated[StrictStr, Field(pattern=r"^[a-z0-9]+(-[a-z0-9]+)*$")]
    title: StrictStr = ""
    kind: Literal["discrete", "continuous"]
    states: list[Name] = Field(min_length=1)
    input: Name | None = None
    inputs: list[Name] | None = Field(default=None, min_length=1)  # MIMO (issue 17); SISO cases give `input`
    parameters: dict[Name, ParameterSpec] = Field(default_factory=dict)
    constants: dict[Name, Number] = Field(default_factory=dict)
    design: dict[Name, Number] = Field(default_factory=dict)
    definitions: dict[Name, ExprText] = Field(default_factory=dict)
    dynamics: dict[Name, ExprText] | None = None
    mechanics: MechanicsSpec | None = None
    discretization: DiscretizationSpec | None = None
    output: Union[ExprText, list[ExprText]]  # MIMO (issue 17): a list, one expression per input
    outputs: dict[Name, ExprText] = Field(default_factory=dict)
    internal: list[ExprText] | None = None
    # issue 11 (anysys): values may be expressions in parameters, constants and design symbols, and
    # the input's name gives the equilibrium input u_eq (default 0)
    equilibrium: dict[Name, ExprText] = Field(default_factory=dict)
    tracking: TrackingSpec
    lyapunov: LyapunovSpec = Field(default_factory=LyapunovSpec)
    published: dict[str, Any] | None = None
    reference: ReferenceSpec | list[ReferenceSpec] | None = None  # MIMO (issue 17): a list, one per output
    estimator: EstimatorSpec | None = None
    testbed: TestbedSpec | None = None
    observer: ObserverSpec | None = None  # issue 15: every scenario's observer
    scenarios: dict[ScenarioName, ScenarioSpec] = Field(default_factory=dict)
    units: UnitsSpec | None = None  # interop (issue 14)

    @model_validator(mode="after")
    def _units_name_signals(self) -> "CaseSpec":
        if self.units is None:
            return self
        unknown = [f"units.states.{n}" for n in self.units.states if n not in self.states]
        signals = {"y", *self.outputs}
        unknown += [f"units.outputs.{n}" for n in self.units.outputs if n not in signals]
        if unknown:
            raise ValueError(
                f"{', '.join(unknown)}: units name the case's states ({', '.join(self.states)}) "
                f"and outputs (y{''.join(', ' + n for n in self.outputs)})"
            )
        return self

    @model_validator(mode="after")
    def _model_form(self) -> "CaseSpec":
        if (self.dynamics is None) == (self.mechanics is None):
            raise ValueError("give exactly one of 'dynamics' or 'mechanics'")
        if self.mechanics is not None and self.kind != "continuous":
            raise ValueError("'mechanics' describes a continuous plant: it needs kind: continuous")
        if self.kind == "continuous" and self.discretization is None:
            raise ValueError("kind: continuous needs a 'discretization' block (method, period)")
        if self.kind == "discrete" and self.discretization is not None:
            raise ValueError("'discretization' applies only to kind: continuous")
        return self

    @model_validator(mode="after")
    def _inputs_and_outputs(self) -> "CaseSpec":
        """SISO (`input`, one `output`) or MIMO (issue 17: `inputs`, lists per output); docs/mimo.md."""
        from dtctl.case.mimo_schema import check_mimo_shape

        check_mimo_shape(self)
        return self
