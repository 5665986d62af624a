"""The emulated DSP test-bed of thesis Chapter 6: ``plant: testbed``.

The controller and the estimator run as on the TMS320C30 board, against the
continuous flexible link behind a zero-order hold:

* every sample the board reads the encoder (hub angle, quantized to
  6.28e-5 rad, 16-bit counter unwrapped in software) and the camera (tip
  deflection with its seeded measurement error, saturation and 16-bit A/D;
  delta_1 = w(L)/phi_1(L)), and forms the velocities with the derivative
  filter of section 6.1 (:mod:`dtctl.sim.filters`); this is the state the
  controller and the estimator see (:meth:`TestbedPlant.measure`);
* the commanded hub torque goes through the D/A, the amplifier, the motor and
  the gear (:class:`dtctl.sim.sensors.Actuator`: 16 bits over +/-3 V, 2 A/V,
  +/-6 A, 0.1175 N m/A, 1:50, so at most 35.25 N m at the hub);
* the link moves under the held torque, RK4 with ``substeps`` steps per period
  (the case's continuous model: :class:`dtctl.sim.plants.ZohPlant`);
* optionally the torque computed at sample k reaches the D/A only at k + 1
  (``delay``); controller and estimator arithmetic is float32 by default
  (``float32``: :func:`law_input_float32`, :func:`rls_update_float32`).

The plant's state ``xp`` (B, n_p) holds the true link state (the first n
columns, in the controller's coordinates), the sample index, the encoder's
last reading and running count, the filters' last positions and outputs,
and two saturation counters.  Randomness is a table of unit noise drawn once
from ``numpy.random.default_rng(seed)``: a run is repeatable bit for bit, and
every run of a batch sees the same noise sequence (common random numbers).  The
compiled loop draws the same sequence window by window (:func:`noise_stream`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import sympy

from dtctl.errors import CaseError
from dtctl.numeric.compile import CompiledModel
from dtctl.sim.controllers import (
    NEWTON_ITERATIONS,
    LinearizingLaw,
    PDLaw,
)
from dtctl.sim.estimators import RLSState, rls_step
from dtctl.sim.filters import (
    DerivativeFilter,
    backward_difference,
    printed_filter,
    tustin_filter,
)
from dtctl.sim.plants import PlantInterface, ZohPlant
from dtctl.sim.sensors import HARDWARE, Actuator, Camera, Encoder, Quantizer
from dtctl.sim.step import numpy_backend

__all__ = [
    "TestbedConfig", "TestbedPlant", "law_input_float32", "make_testbed_plant", "operation_count",
    "pd_input_float32", "resolve_testbed", "rls_flops", "rls_operations", "rls_update_float32", "sensor_constants", "sliding_loop_radius",
    "testbed_noise", "noise_stream",
]


@dataclass(frozen=True)
class TestbedConfig:
    """The test-bed of one scenario, resolved against its case (plain data).

    Attributes
    ----------
    period : float
        Sampling period, s (1/200).
    substeps : int
        RK4 steps per period.
    actuator : Actuator
    encoder : Encoder
    camera : Camera
    hub : int
        State column the encoder measures.
    mode : int
        State column the camera measures.
    tip_factor : float
        w(L) = tip_factor x state[mode] (phi_1(L)).
    velocities : tuple of (int, int)
        (velocity column, position column) pairs; positions are ``hub`` or ``mode``.
    filter_type : str
        ``printed``, ``tustin``, ``backward`` or ``none``.
    filter_bandwidth, filter_gain, filter_pole : float
    noise, float32, delay : bool
    seed : int
    mflops : float
    budget : float or None
        Operations allowed per sample (None: the board's capacity).
    """

    __test__ = False  # not a pytest test class

    period: float = 0.005
    substeps: int = 5
    actuator: Actuator = field(default_factory=Actuator)
    encoder: Encoder = field(default_factory=Encoder)
    camera: Camera = field(default_factory=Camera)
    hub: int = 0
    mode: int = 2
    tip_factor: float = 2.0
    velocities: tuple = ((1, 0), (3, 2))
    filter_type: str = "printed"
    filter_bandwidth: float = 10.0
    filter_gain: float = 9.09091
    filter_pole: float = 0.9802
    noise: bool = True
    float32: bool = True
    delay: bool = False
    seed: int = 0
    mflops: float = 33.3
    budget: float | None = None

    def derivative_filter(self, period) -> DerivativeFilter | None:
        """The velocity filter at the runs' periods (None for ``filter: none``).

        Parameters
        ----------
        period : float or ndarray, shape (B,)

        Returns
        -------
        DerivativeFilter or None
        """
        if self.filter_type == "printed":
            return printed_filter(self.filter_gain, self.filter_pole)
        if self.filter_type == "tustin":
            return tustin_filter(self.filter_bandwidth, period)
        if self.filter_type == "backward":
            return backward_difference(period)
        return None

    def capacity(self, period) -> np.ndarray:
        """Floating-point operations the board can do in one sample: mflops x 1e6 x T (166,500 at 1/200 s)."""
        return self.mflops * 1e6 * np.asarray(period, dtype=float)


def _resolve_state(names: list[str], name: str, file: str, where: str) -> int:
    if name not in names:
        raise CaseError.single(file, where, f"'{name}' is not a state; the states are {', '.join(names)}")
    return names.index(name)


def resolve_testbed(block, case, where: str = "testbed") -> TestbedConfig:
    """Resolve a ``testbed:`` block against its case: state columns, the tip factor's value.

    Parameters
    ----------
    block : dtctl.case.testbed_spec.TestbedSpec
        The merged block of a scenario.
    case : dtctl.case.loader.Case
    where : str
        Key path for error messages (e.g. ``scenarios.fig6.9.testbed``).

    Returns
    -------
    TestbedConfig

    Raises
    ------
    CaseError
        For a state or constant the case does not have, or a velocity whose
        position has no sensor.
    """
    file = case.file
    names = [s.name for s in case.model.states]
    hub = _resolve_state(names, block.encoder.state, file, f"{where}.encoder.state")
    mode = _resolve_state(names, block.camera.state, file, f"{where}.camera.state")
    if hub == mode:
        raise CaseError.single(file, f"{where}.camera.state", "the camera and the encoder measure the same state")
    factor = block.camera.tip_factor
    if isinstance(factor, str):
        values = {s.name: v for s, v in case.model.values.items()}
        if factor not in values:
            raise CaseError.single(file, f"{where}.camera.tip_factor", f"'{factor}' is not a constant or parameter of the case")
        factor = values[factor]
    factor = float(factor)
    if factor == 0.0:
        raise CaseError.single(file, f"{where}.camera.tip_factor", "the tip factor must not be zero (delta = w / tip_factor)")
    velocities = []
    for velocity, position in block.velocities.items():
        v = _resolve_state(names, velocity, file, f"{where}.velocities")
        p = _resolve_state(names, position, file, f"{where}.velocities.{velocity}")
        if p not in (hub, mode):
            raise CaseError.single(file, f"{where}.velocities.{velocity}", f"'{position}' has no sensor: velocities come from the encoder's ({names[hub]}) or the camera's ({names[mode]}) state")
        if v in (hub, mode):
            raise CaseError.single(file, f"{where}.velocities", f"'{velocity}' is measured by a sensor; it cannot also be a filtered velocity")
        velocities.append((v, p))
    gear = float(block.motor.gear)
    return TestbedConfig(
        period=float(block.period),
        substeps=int(block.substeps),
        actuator=Actuator(Quantizer(float(block.dac.volts), int(block.dac.bits)), float(block.amplifier.gain), float(block.amplifier.limit), float(block.motor.constant), gear),
        encoder=Encoder(int(block.encoder.counts), gear, int(block.encoder.bits)),
        camera=Camera(float(block.camera.range), Quantizer(float(block.camera.volts), int(block.camera.bits)), float(block.camera.noise_near), float(block.camera.noise_knee), float(block.camera.noise_far)),
        hub=hub,
        mode=mode,
        tip_factor=factor,
        velocities=tuple(velocities),
        filter_type=block.filter.type,
        filter_bandwidth=float(block.filter.bandwidth),
        filter_gain=float(block.filter.gain),
        filter_pole=float(block.filter.pole),
        noise=bool(block.noise),
        float32=bool(block.float32),
        delay=bool(block.delay),
        seed=int(block.seed),
        mflops=float(block.compute.mflops),
        budget=None if block.compute.budget is None else float(block.compute.budget),
    )


@dataclass(frozen=True)
class TestbedPlant(PlantInterface):
    """The flexible link behind the board's converters and sensors.

    Build it with :func:`make_testbed_plant`.

    Attributes
    ----------
    compiled : CompiledModel
    config : TestbedConfig
    period : ndarray, shape (B,)
    noise : ndarray, shape (steps + 1,)
        Unit camera noise (uniform in [-1, 1]) of each sample; zeros without noise.
    """

    __test__ = False  # not a pytest test class

    compiled: CompiledModel
    config: TestbedConfig
    period: np.ndarray
    noise: np.ndarray = field(repr=False)
    name: str = "testbed"

    @property
    def width(self) -> int:
        """Columns of the plant state: n + 3 + 2 x (number of velocities) + 2."""
        return self.compiled.n + 3 + 2 * len(self.config.velocities) + 2

    def _columns(self):
        n, m = self.compiled.n, len(self.config.velocities)
        sample, register, total = n, n + 1, n + 2
        previous = np.arange(n + 3, n + 3 + m)
        output = np.arange(n + 3 + m, n + 3 + 2 * m)
        return sample, register, total, previous, output, n + 3 + 2 * m, n + 4 + 2 * m

    @cached_property
    def _zoh(self) -> ZohPlant:
        return ZohPlant(self.compiled, self.period, self.config.substeps)

    @cached_property
    def _board(self):
        """The sensor step functions in the board's arithmetic (float32 or float64), numpy batch backend."""
        return numpy_backend(None, np.float32 if self.config.float32 else np.float64)

    @cached_property
    def constants(self) -> dict:
        """The converters' factors the sensor step functions take (:func:`sensor_constants`)."""
        return sensor_constants(self.config, self.period)

    def initial(self, x0: np.ndarray) -> np.ndarray:
        """Plant state at sample 0: the link at ``x0``, the encoder reading its angle, filters at rest.

        The software is given the initial hub angle (its position reference), so
        the running count starts at the count of ``x0``.
        """
        x0 = np.asarray(x0, dtype=float)
        c = self.constants
        sample, register, total, _previous, _output, _dac, _camera = self._columns()
        xp = np.zeros((x0.shape[0], self.width))
        xp[:, : self.compiled.n] = x0
        count = HARDWARE.encoder_count(x0[:, self.config.hub], c["per_turn"], c["two_pi"])
        xp[:, register] = HARDWARE.wrap(count, c["modulus"])
        xp[:, total] = count
        xp[:, sample] = 0.0
        return xp

    def view(self, xp: np.ndarray) -> np.ndarray:
        """The true link state: shape (B, n)."""
        return xp[:, : self.compiled.n]

    def guarded(self, xp: np.ndarray) -> np.ndarray:
        """The link state (the divergence guard ignores counters and filter memories): shape (B, n)."""
        return xp[:, : self.compiled.n]

    def _sample(self, xp: np.ndarray):
        """The board's reading of sample k = xp[:, sample]: (x_seen (B, n), sensor columns).

        The arithmetic is :mod:`dtctl.sim.step.sensors` (hardware in float64,
        the board's software in its float type).
        """
        cfg, c, board = self.config, self.constants, self._board
        n = self.compiled.n
        F = np.float32 if cfg.float32 else np.float64
        sample, register_col, total_col, previous, output, _dac, _camera = self._columns()
        x = xp[:, :n]
        k = xp[:, sample].astype(np.int64)
        first = k == 0
        register = HARDWARE.encoder_register(x[:, cfg.hub], c["per_turn"], c["two_pi"], c["modulus"])
        total = HARDWARE.encoder_unwrap(register, xp[:, register_col], xp[:, total_col], c["half"], c["modulus"])
        hub_angle = board.scaled_reading(total, F(c["encoder_resolution"]))
        unit = self.noise[np.clip(k, 0, self.noise.shape[0] - 1)]
        code = HARDWARE.camera_code(cfg.tip_factor * x[:, cfg.mode], unit, *camera_arguments(c))
        mode_value = board.scaled_reading(code, F(c["camera_resolution"]))
        positions = {cfg.hub: hub_angle, cfg.mode: mode_value}
        seen = np.array(x, dtype=float, copy=True)
        seen[:, cfg.hub] = hub_angle
        seen[:, cfg.mode] = mode_value
        gain, pole = np.asarray(c["filter_gain"]).astype(F), np.asarray(c["filter_pole"]).astype(F)
        new_previous = np.empty((xp.shape[0], len(cfg.velocities)))
        new_output = np.empty_like(new_previous)
        for j, (velocity, position) in enumerate(cfg.velocities):
            now = positions[position]
            if cfg.filter_type == "none":
                value = x[:, velocity].astype(F)
            else:
                value = board.velocity_filter(now, xp[:, previous[j]].astype(F), xp[:, output[j]].astype(F), first, gain, pole)
            seen[:, velocity] = value
            new_previous[:, j] = now
            new_output[:, j] = value
        return seen, (register, total, new_previous, new_output)

    def measure(self, xp: np.ndarray, k: int) -> np.ndarray:
        """What the board computes at sample ``k``: encoder angle, camera deflection / tip factor, filtered velocities (B, n).

        ``k`` is also held in the plant state (the engine's k for every live run).
        """
        return self._sample(xp)[0]

    def actuate(self, u: np.ndarray) -> np.ndarray:
        """The hub torque for a commanded ``u``: D/A, amplifier, motor, gear (quantized, at most 35.25 N m)."""
        c = self.constants
        code = HARDWARE.dac_code(np.asarray(u, dtype=float), *dac_code_arguments(c))
        return HARDWARE.dac_torque(code, *dac_torque_arguments(c))

    def step(self, xp: np.ndarray, u: np.ndarray, values: np.ndarray) -> np.ndarray:
        """One period: the board's sensor memories of sample k, then the link under the held torque ``u``.

        Parameters
        ----------
        xp : ndarray, shape (B, n_p)
        u : ndarray, shape (B,)
            The hub torque applied over the period (from :meth:`actuate`).
        values : ndarray, shape (B, V)
            The plant's values.

        Returns
        -------
        ndarray, shape (B, n_p)
        """
        cfg, c = self.config, self.constants
        n = self.compiled.n
        sample, register_col, total_col, previous, output, dac_col, camera_col = self._columns()
        _seen, (register, total, new_previous, new_output) = self._sample(xp)
        out = np.empty_like(xp)
        out[:, :n] = self._zoh.step(xp[:, :n], u, values)
        out[:, sample] = xp[:, sample] + 1.0
        out[:, register_col] = register
        out[:, total_col] = total
        out[:, previous] = new_previous
        out[:, output] = new_output
        at_limit = HARDWARE.dac_at_limit(u, *dac_code_arguments(c), c["amp_gain"], c["amp_limit"])  # u is a D/A output: its codes are exact
        out[:, dac_col] = xp[:, dac_col] + at_limit
        out[:, camera_col] = xp[:, camera_col] + HARDWARE.camera_beyond_range(cfg.tip_factor * xp[:, cfg.mode], c["camera_range"])
        return out

    def diagnostics(self, xp: np.ndarray) -> dict:
        """Per-run counts: samples with the torque at the D/A or amplifier limit, samples with the tip beyond the camera's range."""
        *_, dac_col, camera_col = self._columns()
        return {
            "dac_saturated_steps": xp[:, dac_col].astype(int),
            "camera_saturated_steps": xp[:, camera_col].astype(int),
        }


def make_testbed_plant(compiled: CompiledModel, config: TestbedConfig, period: np.ndarray, steps: int) -> TestbedPlant:
    """The test-bed plant of a batch, with its noise table drawn from the seed.

    Parameters
    ----------
    compiled : CompiledModel
        Needs the continuous model (``rhs``).
    config : TestbedConfig
    period : ndarray, shape (B,)
    steps : int
        The horizon: noise is drawn for samples 0..steps.

    Returns
    -------
    TestbedPlant
    """
    if "rhs" not in compiled.functions:
        raise ValueError("plant: testbed needs a continuous case (its model behind the zero-order hold)")
    return TestbedPlant(compiled, config, np.asarray(period, dtype=float), testbed_noise(config, steps))


def testbed_noise(config: TestbedConfig, steps: int) -> np.ndarray:
    """The unit camera noise of samples 0..steps: uniform in [-1, 1] from ``default_rng(seed)``, zeros without noise.

    Parameters
    ----------
    config : TestbedConfig
    steps : int

    Returns
    -------
    ndarray, shape (steps + 1,)
        ``noise_stream(config)(steps + 1)``: the same values as any consecutive draws of the stream.
    """
    return noise_stream(config)(steps + 1)


def noise_stream(config: TestbedConfig):
    """The unit camera noise as a stream: ``draw(count)`` gives the next ``count`` samples' values.

    Consecutive draws of one stream are, bit for bit, one draw of their total length
    (:func:`testbed_noise`): numpy's ``Generator.uniform`` turns each 64-bit output of the
    PCG64 bit generator into one double, so where a draw is cut does not change the sequence
    (tests/test_testbed_windows.py).  The compiled test-bed loop draws one window at a time
    (:func:`dtctl.sim.testbed_kernel.run_testbed_compiled`), so the noise never spans the horizon.

    Parameters
    ----------
    config : TestbedConfig

    Returns
    -------
    callable
        ``draw(count) -> ndarray (count,)``; zeros without noise.
    """
    if not config.noise:
        return lambda count: np.zeros(count)
    generator = np.random.default_rng(config.seed)
    return lambda count: generator.uniform(-1.0, 1.0, size=count)


def sensor_constants(config: TestbedConfig, period) -> dict:
    """The factors the sensor step functions (:mod:`dtctl.sim.step.sensors`) take, computed once from a configuration.

    Parameters
    ----------
    config : TestbedConfig
    period : float or ndarray, shape (B,)
        The runs' periods (a Tustin or backward filter depends on them).

    Returns
    -------
    dict
        Plain floats (``filter_gain``, ``filter_pole``: float or (B,) arrays;
        both 0 for ``filter: none``).  The resolutions are in double: the
        drivers round them to the board's float type.
    """
    encoder, camera, act = config.encoder, config.camera, config.actuator
    filt = config.derivative_filter(period)
    dac_low, dac_high = act.dac.code_range
    adc_low, adc_high = camera.adc.code_range
    return {
        "per_turn": float(encoder.counts * encoder.gear), "two_pi": 2.0 * np.pi,
        "modulus": float(encoder.modulus), "half": float(encoder.modulus // 2),
        "encoder_resolution": encoder.resolution, "camera_resolution": camera.resolution / config.tip_factor,
        "noise_near": camera.noise_near, "noise_knee": camera.noise_knee, "noise_span": camera.span, "noise_far": camera.noise_far,
        "volts_per_metre": camera.adc.full_scale / camera.range, "adc_lsb": camera.adc.lsb,
        "adc_low": float(adc_low), "adc_high": float(adc_high), "camera_range": camera.range,
        "nmpv": act.newton_metres_per_volt, "dac_lsb": act.dac.lsb, "dac_low": float(dac_low), "dac_high": float(dac_high),
        "amp_gain": act.amplifier_gain, "amp_limit": act.amplifier_limit, "gear_kt": act.gear * act.motor_constant,
        "filter_gain": 0.0 if filt is None else filt.gain, "filter_pole": 0.0 if filt is None else filt.pole,
    }


def camera_arguments(c: dict) -> tuple:
    """The constant arguments of :func:`dtctl.sim.step.sensors.camera_code` after (deflection, unit)."""
    return (c["noise_near"], c["noise_knee"], c["noise_span"], c["noise_far"], c["volts_per_metre"], c["adc_lsb"], c["adc_low"], c["adc_high"])


def dac_code_arguments(c: dict) -> tuple:
    """The constant arguments of :func:`dtctl.sim.step.sensors.dac_code` after u."""
    return (c["nmpv"], c["dac_lsb"], c["dac_low"], c["dac_high"])


def dac_torque_arguments(c: dict) -> tuple:
    """The constant arguments of :func:`dtctl.sim.step.sensors.dac_torque` after the code."""
    return (c["dac_lsb"], c["amp_gain"], c["amp_limit"], c["gear_kt"])


# --- float32 arithmetic of the board ------------------------------------------------------------

def law_input_float32(law: LinearizingLaw, x, y_m_ahead, values, u_previous):
    """The linearizing input of :class:`LinearizingLaw` computed in float32, as on the TMS320C30.

    The one law (:func:`dtctl.sim.step.law.linearizing_input`) in a float32
    namespace: the compiled functions run on float32 rows and every operation
    after them is float32.

    Parameters
    ----------
    law : LinearizingLaw
    x : ndarray, shape (B, n)
    y_m_ahead : ndarray, shape (B, g + 1)
    values : ndarray, shape (B, V)
    u_previous : ndarray, shape (B,)

    Returns
    -------
    u : ndarray of float64 holding float32 values, shape (B,)
    held : ndarray of bool, shape (B,)
    """
    return replace(law, dtype=np.float32).input(x, y_m_ahead, values, u_previous)


def pd_input_float32(pd: PDLaw, error, error_previous) -> np.ndarray:
    """u = kp e + kd (e(k) - e(k-1))/T in float32 (:class:`PDLaw` with ``dtype=np.float32``).

    Parameters
    ----------
    pd : PDLaw
    error, error_previous : ndarray, shape (B,)
        e = y_m - y now and one sample before.

    Returns
    -------
    ndarray of float64 holding float32 values, shape (B,)
    """
    return replace(pd, dtype=np.float32).input(error, error_previous)


def rls_update_float32(state: RLSState, psi_t, Y, weight, active) -> RLSState:
    """One multi-output RLS step (thesis eqs 2.8-2.9) in float32 (the one RLS in a float32 namespace).

    Parameters
    ----------
    state : RLSState
    psi_t : ndarray, shape (B, r, p)
    Y : ndarray, shape (B, r)
    weight : dtctl.sim.estimators.RLSWeight
        The validated R (r, r).
    active : ndarray of bool, shape (B,)
        Runs to update; the others keep their rows bit for bit.

    Returns
    -------
    RLSState
    """
    return rls_step(state, np.asarray(psi_t, dtype=float), np.asarray(Y, dtype=float), weight.matrix, np.asarray(active, dtype=bool), np.float32)


# --- the controller's operation count --------------------------------------------------------

def _expression_operations(expressions) -> int:
    """Operations of a list of expressions after common-subexpression elimination (sympy count_ops)."""
    expressions = [sympy.sympify(e, strict=True) for e in expressions]  # safe: sympy objects built by dtctl
    if not expressions:
        return 0
    replacements, reduced = sympy.cse(expressions)
    return int(sum(sympy.count_ops(e) for _, e in replacements) + sum(sympy.count_ops(e) for e in reduced))


def rls_operations(p: int, r: int) -> dict:
    """Floating-point operations of one RLS step as :func:`dtctl.sim.step.estimators.rls_update` performs them, by type.

    P Psi (p r sums of p products from 0), S = Psi' P Psi + R (r^2), the
    innovation Y - Psi' theta (r), the L D L' solve of ``spd_solve`` for
    1 + p right-hand sides (factor: r(r-1)/2 divisions, r(r-1) + r(r-1)(r-2)/3
    products, r(r-1)/2 + r(r-1)(r-2)/6 subtractions; per right-hand side
    r(r-1) products and subtractions and r divisions), the theta update (p),
    P - P Psi S^-1 Psi' P (p^2) and the symmetrization (p(p+1)/2 sums and halvings).
    The selects that keep inactive runs are not counted.

    Parameters
    ----------
    p : int
    r : int

    Returns
    -------
    dict
        ``add`` (additions and subtractions), ``mul``, ``div``.
    """
    pairs, triples = r * (r - 1) // 2, r * (r - 1) * (r - 2) // 6
    c = 1 + p
    mul = p * p * r + r * r * p + r * p + (2 * pairs + 2 * triples) + c * r * (r - 1) + p * r + p * p * r + p * (p + 1) // 2
    add = (p * p * r) + (r * r * p + r * r) + (r * p + r) + (pairs + triples) + c * r * (r - 1) + (p * r + p) + (p * p * r + p * p) + p * (p + 1) // 2
    div = pairs + c * r
    return {"add": int(add), "mul": int(mul), "div": int(div)}


def rls_flops(p: int, r: int) -> int:
    """Floating-point operations of one RLS step (eqs 2.8-2.9) as implemented: the sum of :func:`rls_operations`.

    The solve is the L D L' of ``spd_solve`` (the one definition, bound by every
    backend: numpy, numba and the generated C).

    Parameters
    ----------
    p : int
    r : int

    Returns
    -------
    int
    """
    return int(sum(rls_operations(p, r).values()))


def operation_count(compiled: CompiledModel, controller: str, estimator: str | None, config: TestbedConfig, period: float) -> dict:
    """The controller's floating-point operations per sample, against the board's capacity.

    Counted with sympy's ``count_ops`` on the compiled expressions after
    common-subexpression elimination (as lambdify evaluates them; a function
    call such as tanh counts as one operation, although the C30's run-time
    library spends tens on it): the law's y(k), ..., y(k+g-1) and A, B (or
    y(k+g) and its derivative for each Newton step) plus 2g + 2 for v-hat and
    u = (v - A)/B; PD: the output and 6; the estimator's observation and
    regressor plus :func:`rls_flops` (projection: 4p + 3); the sensors: 4 per
    filtered velocity, 1 per position, 1 for the D/A.

    Parameters
    ----------
    compiled : CompiledModel
    controller : str
    estimator : str or None
        ``rls``, ``projection`` or None (no estimation).
    config : TestbedConfig
    period : float
        The sampling period, s.

    Returns
    -------
    dict
        ``operations_per_sample``, ``breakdown`` (law, estimator, sensors),
        ``board_mflops``, ``capacity_per_sample``, ``budget_per_sample``,
        ``utilization`` (of the capacity) and ``within_budget``.
    """
    expressions = lambda name: list(compiled.functions[name].expressions) if name in compiled.functions else []  # noqa: E731
    g = compiled.g
    if controller == "pd":
        law = _expression_operations(expressions("output")) + 6
    elif compiled.affine:
        law = _expression_operations(expressions("xi") + expressions("law")) + 2 * g + 2
    else:
        law = _expression_operations(expressions("xi")) + 2 * g + NEWTON_ITERATIONS * (_expression_operations(expressions("y_ahead")) + 3)
    p = len(compiled.unknown_index)
    r = max(compiled.regressor_rows, 1)
    estimation = 0
    if estimator is not None and p > 0:
        estimation = _expression_operations(expressions("observation") + expressions("regressor"))
        estimation += rls_flops(p, r) if estimator == "rls" else 4 * p + 3
    sensors = 4 * len(config.velocities) + 2 + 1
    total = law + estimation + sensors
    capacity = float(config.capacity(period))
    budget = capacity if config.budget is None else float(config.budget)
    return {
        "operations_per_sample": int(total),
        "breakdown": {"law": int(law), "estimator": int(estimation), "sensors": int(sensors)},
        "board_mflops": config.mflops,
        "capacity_per_sample": capacity,
        "budget_per_sample": budget,
        "utilization": total / capacity,
        "within_budget": bool(total <= budget),
    }


# --- small-signal stability of the loop while the hub slides -----------------------------------

def sliding_loop_radius(law: LinearizingLaw, config: TestbedConfig, values, speed: float, *, delay: bool | None = None, step: float = 1e-7) -> float:
    """Spectral radius of the closed loop's Jacobian while the hub slides at ``speed``.

    The loop is the board's (law in float64, velocity filters of ``config``,
    the link behind the ZOH, optionally the one-sample delay) without
    quantization, saturation or noise, frozen at the state x = 0 except the
    hub velocity ``speed``, with the filters settled on that ramp and a
    reference ramping at the same speed.  Sliding, the Coulomb friction is
    saturated (its slope vanishes), so this is the small-signal stability
    of the loop in motion; at rest the friction's slope (about 234 N m s)
    damps everything.  Central differences with ``step``.

    Parameters
    ----------
    law : LinearizingLaw
        The controller (its compiled model needs ``rhs``).
    config : TestbedConfig
        Filters, period, substeps, state columns (and ``delay`` unless given).
    values : ndarray, shape (V,)
        Every valued symbol (true = controller's; design period = config.period).
    speed : float
        Hub velocity, rad/s (nonzero: friction saturated).
    delay : bool, optional
        Override ``config.delay``.
    step : float
        Finite-difference step.

    Returns
    -------
    float
        > 1: the loop is unstable in motion.
    """
    compiled = law.compiled
    n = compiled.n
    delay = config.delay if delay is None else delay
    period = np.array([config.period])
    zoh = ZohPlant(compiled, period, config.substeps)
    filt = config.derivative_filter(period)
    row = np.asarray(values, dtype=float)[None, :]
    pairs = config.velocities
    m = len(pairs)
    hub_velocity = [v for v, p in pairs if p == config.hub]
    y_m = np.array([[speed * config.period * i for i in range(compiled.g + 1)]])

    def loop(z):
        x = z[None, :n]
        seen = x.copy()
        outputs = np.empty(m)
        for j, (velocity, position) in enumerate(pairs):
            if filt is None:
                outputs[j] = x[0, velocity]
            else:
                outputs[j] = filt.step(x[:, position], z[None, n + j], z[None, n + m + j])[0]
            seen[0, velocity] = outputs[j]
        u, _ = law.input(seen, y_m, row, np.zeros(1))
        applied = z[None, n + 2 * m] if delay else u
        x_next = zoh.step(x, applied, row)[0]
        positions = [x[0, position] for _, position in pairs]
        return np.concatenate([x_next, positions, outputs, u])

    z0 = np.zeros(n + 2 * m + 1)
    gain = 1.0 if filt is None else float(np.asarray(filt.ramp_gain(config.period)).reshape(-1)[0])
    for velocity in hub_velocity:
        z0[velocity] = speed
    for j, (velocity, position) in enumerate(pairs):
        if position == config.hub:
            z0[n + j] = -speed * config.period
            z0[n + m + j] = gain * speed
    size = z0.size
    jacobian = np.empty((size, size))
    for i in range(size):
        e = np.zeros(size)
        e[i] = step
        jacobian[:, i] = (loop(z0 + e) - loop(z0 - e)) / (2.0 * step)
    return float(np.max(np.abs(np.linalg.eigvals(jacobian))))
