"""The ``testbed:`` block of a case file: the emulated DSP test-bed of thesis Chapter 6.

A ``testbed:`` block may stand at case level and in a scenario; a
scenario's block overrides, key by key (nested blocks too), the case's.
Every value has the thesis's default (section 6 "Specifications of the
test-bed components" and section 6.1), so ``testbed: {}`` is the thesis's
board:

* sampling ``period`` 1/200 s (it sets the case's period symbol for the run);
* D/A 16 bits over +/-3 V; amplifier 2 A/V, +/-6 A; motor 0.1175 N m/A;
  gear 1:50, so the hub torque saturates at 0.1175 x 6 x 50 = 35.25 N m
  (the thesis prints 32.25, an arithmetic slip: 0.705 x 50 = 35.25);
* incremental encoder on the motor shaft, 2000 counts per revolution after
  x4 decoding, a 16-bit counter (wrap-around decoded in software);
* camera: tip deflection +/-25 cm full scale to +/-3 V, 16-bit A/D,
  error +/-0.25 cm within +/-10 cm rising to +/-1 cm at 25 cm, saturation
  beyond;
* velocities from the derivative filter of section 6.1 (``printed``: the
  recursion with the printed 9.09091 and 0.9802; ``tustin``: the Tustin
  discretization of a s/(s + a); see :mod:`dtctl.sim.filters`);
* controller and estimator arithmetic in float32, no computation delay,
  noise seed 0, the board's 33.3 MFLOPS.

This module only checks shapes and ranges; names of states and constants
are checked against the case when a run is built
(:func:`dtctl.sim.testbed.resolve_testbed`).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    model_validator,
)

__all__ = [
    "AmplifierSpec", "CameraSpec", "ComputeSpec", "DacSpec", "EncoderSpec", "FilterSpec",
    "MotorSpec", "TestbedSpec", "merge_testbed",
]

_Number = Union[StrictInt, StrictFloat]
_Positive = Annotated[_Number, Field(gt=0)]
_Name = Annotated[StrictStr, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")]
_Bits = Annotated[StrictInt, Field(ge=2, le=32)]


class _Block(BaseModel):
    """Base of the test-bed blocks: unknown keys are errors, blocks are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)  # built on first use (start-up, docs/speed.md)


class DacSpec(_Block):
    """The board's D/A converter: ``bits`` over +/- ``volts``."""

    bits: _Bits = 16
    volts: _Positive = 3.0


class AmplifierSpec(_Block):
    """The transconductance servo amplifier: i = ``gain`` v [A/V], saturating at +/- ``limit`` [A]."""

    gain: _Positive = 2.0
    limit: _Positive = 6.0


class MotorSpec(_Block):
    """The DC motor's torque constant [N m/A] and the speed reducer's ratio (hub torque = ratio x motor torque)."""

    constant: _Positive = 0.1175
    gear: _Positive = 50.0


class EncoderSpec(_Block):
    """The incremental encoder on the motor shaft: ``counts`` per motor revolution (after x4 decoding), a ``bits`` counter.

    ``state`` is the hub angle's state (link side; the encoder turns ``gear`` times faster).
    """

    state: _Name = "x1"
    counts: Annotated[StrictInt, Field(gt=0)] = 2000
    bits: _Bits = 16


class CameraSpec(_Block):
    """The tip-deflection camera and its A/D channel.

    The camera sees the tip deflection w(L) = ``tip_factor`` x ``state`` [m]
    (``tip_factor``: a number or a constant of the case, phi_1(L) for one
    mode); +/- ``range`` maps to +/- ``volts`` through a ``bits`` A/D and
    saturates beyond.  Measurement error: uniform within +/- ``noise_near``
    for |w| <= ``noise_knee``, its bound rising linearly to ``noise_far`` at
    |w| = ``range``.
    """

    state: _Name = "x3"
    tip_factor: Union[_Name, _Number] = "phi1L"
    range: _Positive = 0.25
    volts: _Positive = 3.0
    bits: _Bits = 16
    noise_near: Annotated[_Number, Field(ge=0)] = 0.0025
    noise_knee: _Positive = 0.10
    noise_far: Annotated[_Number, Field(ge=0)] = 0.01

    @model_validator(mode="after")
    def _knee_inside_range(self) -> "CameraSpec":
        if self.noise_knee > self.range:
            raise ValueError(f"noise_knee ({self.noise_knee}) must not exceed the camera's range ({self.range})")
        return self


class FilterSpec(_Block):
    """How the velocities are computed from the measured positions (thesis section 6.1).

    ``printed``: v(k) = ``gain`` (x(k) - x(k-1)) + ``pole`` v(k-1) with the
    printed 9.09091 and 0.9802; ``tustin``: the Tustin discretization of
    a s/(s + a) with a = ``bandwidth`` [rad/s] at the run's period;
    ``backward``: (x(k) - x(k-1))/T; ``none``: the true velocities (an ideal
    sensor, for attributing errors).
    """

    type: Literal["printed", "tustin", "backward", "none"] = "printed"
    bandwidth: _Positive = 10.0
    gain: _Number = 9.09091
    pole: Annotated[_Number, Field(gt=-1, lt=1)] = 0.9802


class ComputeSpec(_Block):
    """The board's speed and the controller's compute budget.

    ``mflops``: the TMS320C30's 33.3 MFLOPS; ``budget``: floating-point
    operations allowed per sample (default: all of the board's, mflops x
    1e6 x T).
    """

    mflops: _Positive = 33.3
    budget: _Positive | None = None


class TestbedSpec(_Block):
    """The ``testbed:`` block (case level, overridable per scenario)."""

    __test__ = False  # not a pytest test class

    period: _Positive = 0.005
    substeps: Annotated[StrictInt, Field(ge=1, le=1000)] = 5
    dac: DacSpec = Field(default_factory=DacSpec)
    amplifier: AmplifierSpec = Field(default_factory=AmplifierSpec)
    motor: MotorSpec = Field(default_factory=MotorSpec)
    encoder: EncoderSpec = Field(default_factory=EncoderSpec)
    camera: CameraSpec = Field(default_factory=CameraSpec)
    velocities: dict[_Name, _Name] = Field(default_factory=lambda: {"x2": "x1", "x4": "x3"})
    filter: FilterSpec = Field(default_factory=FilterSpec)
    noise: StrictBool = True
    float32: StrictBool = True
    delay: StrictBool = False
    seed: Annotated[StrictInt, Field(ge=0)] = 0
    compute: ComputeSpec = Field(default_factory=ComputeSpec)


def _deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override``'s keys replacing its own, nested dicts merged key by key."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "velocities":
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def merge_testbed(case_block: TestbedSpec | None, scenario_block: TestbedSpec | None) -> TestbedSpec:
    """The test-bed settings of a scenario: its own block over the case's, over the defaults.

    Parameters
    ----------
    case_block : TestbedSpec or None
        The case-level ``testbed:`` block.
    scenario_block : TestbedSpec or None
        The scenario's ``testbed:`` block; the keys it sets (nested ones too)
        replace the case's.  ``velocities`` is replaced as a whole.

    Returns
    -------
    TestbedSpec
    """
    merged: dict[str, Any] = {}
    for block in (case_block, scenario_block):
        if block is not None:
            merged = _deep_merge(merged, block.model_dump(exclude_unset=True))
    return TestbedSpec.model_validate(merged)
