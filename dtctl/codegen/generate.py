"""The C99 library of a scenario's controller side: header, source, harness, Makefile.

:func:`generate_controller` resolves a scenario (its RunSpec, the case's
analysis and compiled model) into compile-time constants, prints the model
functions (:mod:`dtctl.codegen.cprint`), transpiles the step functions
(:mod:`dtctl.codegen.steps` through :mod:`dtctl.codegen.transpile`) and
assembles::

    <prefix>.h      types, the documented state/inputs/outputs structs, init/step
    <prefix>.c      constants, model functions, step functions
    example_main.c  runs the controller on a recorded input file
    Makefile

What it refuses (:class:`Unsupported`, with the reason): a plant_case scenario
is fine (the controller is the case's), but the ``zoh-reference`` plant is
only a plant; a test-bed with ``filter: none`` (the emulation reads the true
velocities, which a board cannot) or with a state no sensor or filter gives;
models with Piecewise, Min/Max or functions beyond <math.h>'s.

With an observer (issue 15) its components are transpiled too
(:data:`OBSERVER_COMPONENTS`): the measurement update and covariance in
``dt_real``, the prediction model in double (``dt_model64_<name>``), as the
numpy engine's ObserverSlot computes them.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from dtctl.codegen import loop_steps, steps
from dtctl.codegen.cprint import UnsupportedModel, double_model_functions, model_functions, plant_model_functions
from dtctl.codegen.transpile import MATH_FUNCTIONS, Scope, TranspileError, c_literal, transpile_function
from dtctl.sim.controllers import NEWTON_ITERATIONS, SINGULAR_GAIN

__all__ = ["CONTROLLERS", "LOOP_PLANTS", "GeneratedController", "Unsupported", "generate_controller"]

CONTROLLERS = {"adaptive": 0, "nominal": 1, "pd": 2, "direct-adaptive": 3}
"""Controller kinds the generated code implements (all of dtctl's)."""

_ESTIMATORS = {None: 0, "rls": 1, "projection": 2}

COMPONENTS = {
    "clip": {"a": "double", "low": "double", "high": "double"},
    "wrap": {"a": "double", "modulus": "double"},
    "quantize": {"volts": "double", "lsb": "double", "low": "double", "high": "double"},
    "encoder_unwrap": {"reading": "double", "reading_prev": "double", "total_prev": "double", "half": "double", "modulus": "double"},
    "scaled_reading": {"code": "double", "resolution": "real"},
    "velocity_filter": {"now": "real", "previous": "real", "output": "real", "first": "long", "gain": "real", "pole": "real"},
    "dac_code": {"u": "double", "nmpv": "double", "lsb": "double", "low": "double", "high": "double"},
    "dac_torque": {"code": "double", "lsb": "double", "amp_gain": "double", "amp_limit": "double", "gear_kt": "double"},
    "external_input": {"xi": "real[G]", "ym": "real[G+1]", "alpha": "real[G]", "g": "long"},
    "pd_law": {"e": "real", "e_prev": "real", "kp": "real", "kd": "real", "period": "real"},
    "linearizing_input": {"x": "real[N]", "ym": "real[G+1]", "cv": "real[V]", "alpha": "real[G]", "u_prev": "real", "g": "long",
                          "affine": "long", "xi": "real[G]", "ab": "real[2]", "held": "long[1]"},
    "pd_input": {"x": "real[N]", "y_m": "real", "cv": "real[V]", "error_prev": "real", "first": "long", "kp": "real", "kd": "real",
                 "period": "real", "y": "real[1]", "error": "real[1]"},
    "spd_solve": {"S": "real[R,R]", "M": "real[R,C1]", "r": "long", "c": "long"},
    "rls_update": {"theta": "real[P]", "P": "real[P,P]", "psi": "real[R*P]", "Y": "real[R]", "R": "real[R,R]", "p": "long", "r": "long",
                   "P_psi": "real[P,R]", "S": "real[R,R]", "M": "real[R,C1]", "active": "long"},
    "projection_update": {"theta": "real[P]", "psi": "real[R*P]", "y": "real", "a": "real", "c": "real", "p": "long", "active": "long"},
    "rls_options": {"P": "real[P,P]", "P0": "real[P,P]", "forgetting": "real", "reset_trace": "real", "p": "long", "active": "long"},
    "regressor_lowpass": {"Y": "real[R]", "psi": "real[R*P]", "first": "real[R+R*P]", "second": "real[R+R*P]", "pole": "real", "r": "long", "rp": "long"},
    "estimator_step": {"code": "long", "lowpass": "long", "options": "long", "x_prev": "real[N]", "u": "real", "x": "real[N]", "values": "real[V]",
                       "obs": "real[R]", "psi": "real[R*P]", "theta": "real[P]", "P": "real[P,P]", "R": "real[R,R]", "P_psi": "real[P,R]", "S": "real[R,R]",
                       "M": "real[R,C1]", "P0": "real[P,P]", "forgetting": "real", "reset_trace": "real", "first": "real[R+R*P]", "second": "real[R+R*P]",
                       "pole": "real", "gain": "real", "offset": "real", "p": "long", "r": "long"},
}
"""The closed-loop components the generated step calls, with the C types of their parameters (callees first)."""

_KALMAN = {"x": "real[NA]", "P": "real[NA,NA]", "H": "real[RO,NA]", "innovation": "real[RO]", "R": "real[RO,RO]", "x_out": "real[NA]",
           "P_out": "real[NA,NA]", "HP": "real[RO,NA]", "S": "real[RO,RO]", "Kt": "real[RO,NA]", "IKH": "real[NA,NA]", "A": "real[NA,NA]",
           "KR": "real[NA,RO]", "n": "long", "r": "long"}
_CORRECT = {"kind": "long", "z_pred": "real[NA]", "P_pred": "real[NA,NA]", "H": "real[RO,NA]", "R": "real[RO,RO]", "gain": "real[N,RO]",
            "innovation": "real[RO]", "z_post": "real[NA]", "P_post": "real[NA,NA]", **{k: _KALMAN[k] for k in ("HP", "S", "Kt", "IKH", "A", "KR")},
            "n": "long", "na": "long", "r": "long"}
_UPDATE = {**_CORRECT, "outputs": "long", "x_meas": "real[N]", "measured": "long[RO]", "y": "real[RO]"}
_TANGENT = {"xn": "double[N]", "phi": "double[N,N]", "gamma": "double[N,P]", "xs": "double[N]", "kx": "double[N]", "ax": "double[N]",
            "ps": "double[N,N]", "D": "double[N,N]", "AD": "double[N,N]", "gs": "double[N,P]", "E": "double[N,P]", "AE": "double[N,P]",
            "rows": "double[W]", "x": "double[N]", "u": "double", "v": "double[V]", "h": "double", "substeps": "long", "n": "long", "p": "long"}

OBSERVER_COMPONENTS = (
    # (name, signature, literal kind): dtctl.sim.step.observers (and spd_solve for the Kalman gain's shapes), callees first.
    # The measurement update and the covariance in dt_real (the board's float type), the prediction model in double
    # (ObserverSlot's float64 predictor, the kernels' too).
    ("spd_solve", {"S": "real[RO,RO]", "M": "real[RO,NA]", "r": "long", "c": "long"}, "real"),
    ("matrix_product", {"a": "real[NA,NA]", "b": "real[NA,NA]", "out": "real[NA,NA]", "n": "long", "m": "long", "l": "long"}, "real"),
    ("symmetrize", {"P": "real[NA,NA]", "n": "long"}, "real"),
    ("covariance_predict", {"J": "real[NA,NA]", "P": "real[NA,NA]", "Q": "real[NA,NA]", "out": "real[NA,NA]", "JP": "real[NA,NA]", "n": "long"}, "real"),
    ("measured_innovation", {"y": "real[RO]", "x": "real[NA]", "measured": "long[RO]", "innovation": "real[RO]", "r": "long"}, "real"),
    ("output_innovation", {"y": "real[RO]", "x": "real[NA]", "C": "real[RO,NA]", "innovation": "real[RO]", "n": "long", "r": "long"}, "real"),
    ("kalman_update", _KALMAN, "real"),
    ("luenberger_update", {"x": "real[NA]", "K": "real[N,RO]", "innovation": "real[RO]", "x_out": "real[NA]", "n": "long", "r": "long"}, "real"),
    ("observer_correct", _CORRECT, "real"),
    ("observer_update", _UPDATE, "real"),
    ("observer_sample", {**_UPDATE, "xl": "real[N]", "seen": "real[N]", "theta": "real[P]", "source_measured": "long", "joint": "long", "p": "long"}, "real"),
    ("discrete_step", {"x": "double[N]", "u": "double", "v": "double[V]", "xn": "double[N]"}, "double"),
    ("rk4_step", {"x": "double[N]", "u": "double", "v": "double[V]", "h": "double", "substeps": "long", "n": "long", "xn": "double[N]",
                  "xs": "double[N]", "k1": "double[N]", "k2": "double[N]", "k3": "double[N]", "k4": "double[N]"}, "double"),
    ("map_tangent_step", {k: _TANGENT[k] for k in ("x", "u", "v", "n", "p", "xn", "phi", "gamma", "rows")}, "double"),
    ("tangent_stage", {"xs": "double[N]", "u": "double", "v": "double[V]", "ps": "double[N,N]", "gs": "double[N,P]", "kx": "double[N]",
                       "D": "double[N,N]", "E": "double[N,P]", "rows": "double[W]", "n": "long", "p": "long"}, "double"),
    ("rk4_tangent_step", _TANGENT, "double"),
    ("observer_predict", {**_TANGENT, "kind": "long", "zoh": "long", "z_post": "real[NA]", "na": "long", "x_post": "double[N]", "x_next": "double[N]",
                          "w1": "double[N]", "w2": "double[N]", "w3": "double[N]", "w4": "double[N]", "z_pred": "real[NA]", "J": "real[NA,NA]"}, "double"),
)
"""The observer's components (:mod:`dtctl.sim.step.observers`, the one definition), with their C types."""

_DOUBLE_MODELS = ("map", "rhs", "tangent")
"""The model functions the observer's float64 prediction calls (``dt_model64_<name>``)."""

_DRIVER = ("init", "measure_testbed", "estimate", "observe", "predict", "step")


def component_source():
    """The closed-loop components: ``dtctl.sim.step``'s law and estimators (the one definition).

    Returns
    -------
    (str, dict)
        The label ``"dtctl.sim.step"`` and name -> function.
    """
    from dtctl.sim.step import estimators, law, observers, plants, sensors

    modules = {name: estimators for name in estimators.__all__}
    modules.update({name: sensors for name in sensors.__all__})
    modules.update({name: observers for name in observers.__all__})
    modules.update({name: plants for name in plants.__all__})
    names = [*COMPONENTS, *(name for name, _sig, _kind in OBSERVER_COMPONENTS)]
    return "dtctl.sim.step", {name: getattr(modules.get(name, law), name) for name in names}


class Unsupported(ValueError):
    """What the C generator cannot generate for this scenario (the message says what and why)."""


@dataclass(frozen=True)
class GeneratedController:
    """The generated files of one scenario and what they cost.

    Attributes
    ----------
    prefix : str
    dtype : numpy dtype
        What ``dt_real`` is.
    header, source, example, makefile : str
        ``<prefix>.h``, ``<prefix>.c``, ``example_main.c``, ``Makefile``.
    sizes : dict
        N, G, P, R, V, M (velocities) of the generated arrays.
    operations : dict
        Operations per sample by type (``add``, ``mul``, ``div``, ``tanh``...), worst path.
    static_bytes : int
        Bytes of the constant tables (``static const``).
    state_bytes, inputs_bytes, outputs_bytes : int
    testbed : bool
    layout : tuple
        The state, inputs and outputs fields.
    runtime : dict
    """

    prefix: str
    dtype: object
    header: str
    source: str
    example: str
    makefile: str
    sizes: dict
    operations: dict = field(default_factory=dict)
    static_bytes: int = 0
    state_bytes: int = 0
    inputs_bytes: int = 0
    outputs_bytes: int = 0
    testbed: bool = False
    layout: tuple = field(default=(), repr=False)
    runtime: dict = field(default_factory=dict, repr=False)
    """The C loop's run-time constants (``loop=True``): name -> (kind, value) of the globals ``DT_<name>`` the
    source declares without a value; :mod:`dtctl.codegen.cloop` sets them before ``init`` (empty otherwise)."""

    def files(self) -> dict:
        """File name -> text."""
        return {f"{self.prefix}.h": self.header, f"{self.prefix}.c": self.source, "example_main.c": self.example, "Makefile": self.makefile}


def _fields(n, g, p, m, testbed, angle="rad", na=0, lowpass=0):
    """The struct fields: name -> (kind, length or None, unit, description).

    ``na``: the observer's state (n, or n + p for the joint EKF; 0 without an observer);
    ``lowpass``: the filtered regressor's section length (r + r p; 0 without it).
    """
    state = {
        "k": ("long", None, "samples", "sample index of the next step"),
        "x_prev": ("real", n, "state units", "state the controller saw at the previous sample"),
        "u_prev": ("real", None, "input units", "previous input (held when the law is singular)"),
        "u_applied_prev": ("double", None, "input units (N m on the test-bed)", "input the plant received over the last period"),
        "error_prev": ("real", None, "output units", "previous PD error h(x) - y_m"),
        "theta": ("real", max(p, 1), "parameter units", "parameter estimates theta-hat"),
        "Pm": ("real", max(p, 1) ** 2, "parameter units squared", "RLS covariance P, row-major"),
        "reg_prev": ("double", None, "counts", "previous encoder counter reading"),
        "total": ("double", None, "counts", "running encoder count (wrap-around accumulated; exact integers below 2^53)"),
        "filt_prev": ("real", max(m, 1), "rad or m", "velocity filters: previous positions"),
        "filt_out": ("real", max(m, 1), "rad/s or m/s", "velocity filters: previous outputs"),
        "pending": ("double", None, "N m", "computation delay: torque written at the next sample"),
        "pending_code": ("double", None, "D/A codes", "computation delay: code written at the next sample"),
        "held_steps": ("long", None, "samples", "samples whose input was held (singular gain)"),
    }
    if lowpass:
        state["lp_first"] = ("real", lowpass, "observation and regressor units", "filtered regressor: first low-pass sections (Y, then Psi')")
        state["lp_second"] = ("real", lowpass, "observation and regressor units", "filtered regressor: second low-pass sections")
    if na:
        state["z_pred"] = ("real", na, "state units (then parameter units)", "observer: predicted estimate of this sample")
        state["z_post"] = ("real", na, "state units (then parameter units)", "observer: filtered estimate")
        state["P_pred"] = ("real", na * na, "squared state units", "observer: predicted covariance, row-major")
        state["P_post"] = ("real", na * na, "squared state units", "observer: filtered covariance, row-major")
        state["J"] = ("real", na * na, "state units per state unit", "observer: Jacobian of the prediction, row-major")
        state["theta_d"] = ("double", max(p, 1), "parameter units", "observer: the estimates in double, the prediction model's values")
    inputs = {"y_m": ("double", g + 1, "output units", "reference y_m(k), ..., y_m(k+g)")}
    unused = "" if testbed else " (unused: not a test-bed scenario)"
    inputs["encoder_register"] = ("long", None, "counts", "encoder counter chip reading, 0 .. 2^bits - 1" + unused)
    inputs["camera_code"] = ("long", None, "A/D codes", "camera channel A/D code (tip deflection)" + unused)
    inputs["x"] = ("double", n, "state units", "measured state x(k)" + (" (unused on the test-bed: the sensors give it)" if testbed else ""))
    outputs = {
        "u": ("double", None, "input units (N m at the hub on the test-bed)", "commanded input u(k)"),
        "held": ("long", None, "flag", "1 when the previous input was held (singular gain or failed inversion)"),
        "theta": ("double", max(p, 1), "parameter units", "estimates after this sample's update"),
        "dac_code": ("double", None, "D/A codes", "code written to the D/A this sample (test-bed; 0 otherwise)"),
        "torque": ("double", None, "N m (test-bed) or input units", "input the plant receives this sample"),
        "x_seen": ("double", n, "state units", "the state the law computed with (the observer's estimate with an observer)"),
    }
    return state, inputs, outputs


_C = {"real": "dt_real", "double": "double", "long": "long"}
_BYTES = {"double": 8, "long": 8}


def _struct(name, fields, dtype):
    lines = [f"/** {name} */", "typedef struct {"]
    size = 0
    for key, (kind, length, unit, text) in fields.items():
        suffix = f"[{length}]" if length is not None else ""
        lines.append(f"    {_C[kind]} {key}{suffix};  /**< {text} [{unit}] */")
        size += (np.dtype(dtype).itemsize if kind == "real" else _BYTES[kind]) * (length or 1)
    lines.append(f"}} dt_{name};")
    return "\n".join(lines), size


def _constants(spec, compiled, analysis, testbed, dtype, b: int = 0):
    """cfg constants of run ``b`` of ``spec``: name -> (kind, value)."""
    n, g = compiled.n, compiled.g
    p = len(compiled.unknown_index)
    r = max(compiled.regressor_rows, 1)
    single = np.dtype(dtype) == np.float32
    estimator = spec.estimator if spec.controller in ("adaptive", "direct-adaptive") and p > 0 else None
    setup = getattr(spec, "observer", None)
    if setup is not None and (setup.estimation.type == "none" or setup.observer.type == "joint-ekf"):
        estimator = None  # the joint EKF estimates theta itself (the numpy engine's rule)
    c = {
        "N": ("long", n), "G": ("long", g), "P": ("long", max(p, 1)), "R": ("long", r), "C1": ("long", 1 + max(p, 1)),
        "V": ("long", len(compiled.value_symbols)),
        "CONTROLLER": ("long", CONTROLLERS[spec.controller]), "AFFINE": ("long", int(bool(compiled.affine))),
        "ESTIMATOR": ("long", _ESTIMATORS[estimator]), "TESTBED": ("long", int(testbed is not None)),
        "DELAY": ("long", int(testbed is not None and testbed.delay)),
        "NOMINAL": ("real", np.asarray(spec.controller_values[b], dtype=float)),
        "UNKNOWN": ("long", np.asarray(compiled.unknown_index, dtype=int) if p else np.zeros(1, dtype=int)),
        "ALPHA": ("real", np.asarray(spec.alpha, dtype=float) if g else np.zeros(1)),
        "SINGULAR_GAIN": ("double", SINGULAR_GAIN),
        "NEWTON_TOLERANCE": ("double", 64.0 * float(np.finfo(np.float32).eps) if single else 1e-9),
        "NEWTON_ITERATIONS": ("long", NEWTON_ITERATIONS),
        "KP": ("real", float(spec.kp) if spec.controller == "pd" else 0.0),
        "KD": ("real", float(spec.kd) if spec.controller == "pd" else 0.0),
        "PERIOD": ("real", float(spec.period[b])),
        "GAIN_A": ("real", float(spec.gain)), "OFFSET_C": ("real", float(spec.offset)),
    }
    from dtctl.sim.estimators import rls_init, rls_weight

    if estimator == "rls":
        state = rls_init(spec.theta0[b:b + 1], spec.P0, 1)
        c["P0"] = ("real", np.asarray(state.P[0], dtype=float).reshape(-1))
        c["RW"] = ("real", rls_weight(spec.R, r).matrix.reshape(-1))
    else:
        c["P0"] = ("real", np.eye(max(p, 1)).reshape(-1))
        c["RW"] = ("real", np.eye(r).reshape(-1))
    c["THETA0"] = ("real", np.asarray(spec.theta0[b], dtype=float) if p else np.zeros(1))
    c.update(_observer_constants(spec, compiled, dtype, b, estimator))
    m = 0
    if testbed is not None:
        if testbed.filter_type == "none":
            raise Unsupported("testbed filter: none reads the true velocities, which the board cannot; choose printed, tustin or backward")
        covered = {testbed.hub, testbed.mode, *(v for v, _ in testbed.velocities)}
        if covered != set(range(n)):
            missing = sorted(set(range(n)) - covered)
            raise Unsupported(f"states {missing} have no sensor or velocity filter on the test-bed: the board could not compute the law")
        from dtctl.sim.sensors import HARDWARE
        from dtctl.sim.testbed import sensor_constants

        k = sensor_constants(testbed, spec.period[b:b + 1])
        gain = np.broadcast_to(np.asarray(k["filter_gain"], dtype=float), (1,))[0]
        pole = np.broadcast_to(np.asarray(k["filter_pole"], dtype=float), (1,))[0]
        m = len(testbed.velocities)
        x0 = np.asarray(spec.x0[b], dtype=float)
        count0 = float(HARDWARE.encoder_count(x0[testbed.hub], k["per_turn"], k["two_pi"]))
        c.update({
            "M": ("long", m), "HUB": ("long", testbed.hub), "MODE": ("long", testbed.mode),
            "HALF": ("double", k["half"]), "MODULUS": ("double", k["modulus"]),
            "COUNT0": ("double", count0), "REG0": ("double", float(HARDWARE.wrap(count0, k["modulus"]))),
            "ENC_RES": ("real", k["encoder_resolution"]), "CAM_RES": ("real", k["camera_resolution"]),
            "POS_IS_HUB": ("long", np.array([int(pos == testbed.hub) for _, pos in testbed.velocities])),
            "VEL_COL": ("long", np.array([v for v, _ in testbed.velocities])),
            "FGAIN": ("real", np.full(m, gain)), "FPOLE": ("real", np.full(m, pole)),
            "NMPV": ("double", k["nmpv"]), "LSB": ("double", k["dac_lsb"]),
            "DAC_LOW": ("double", k["dac_low"]), "DAC_HIGH": ("double", k["dac_high"]),
            "AMP_GAIN": ("double", k["amp_gain"]), "AMP_LIMIT": ("double", k["amp_limit"]),
            "GEAR_KT": ("double", k["gear_kt"]),
        })
    else:
        c.update({k: ("long", 0) for k in ("M", "HUB", "MODE")})
        c.update({"HALF": ("double", 1.0), "MODULUS": ("double", 2.0), "COUNT0": ("double", 0.0), "REG0": ("double", 0.0)})
        c.update({k: ("real", 0.0) for k in ("ENC_RES", "CAM_RES")})
        c.update({"POS_IS_HUB": ("long", np.zeros(1, dtype=int)), "VEL_COL": ("long", np.zeros(1, dtype=int)),
                  "FGAIN": ("real", np.zeros(1)), "FPOLE": ("real", np.zeros(1))})
        c.update({k: ("double", 0.0) for k in ("NMPV", "LSB", "DAC_LOW", "DAC_HIGH", "AMP_GAIN", "AMP_LIMIT", "GEAR_KT")})
    return c, estimator, m


def _observer_constants(spec, compiled, dtype, b, estimator) -> dict:
    """cfg constants of the observer and the estimation options of run ``b``: name -> (kind, value).

    The arrays are :func:`dtctl.sim.observer.kernel_observer`'s (the numpy engine's
    ObserverSlot built them): initial estimate and covariance, H, Q, R, the fixed gain.
    """
    from dtctl.sim.observer import kernel_observer

    setup = getattr(spec, "observer", None)
    obs = kernel_observer(spec, compiled, dtype)
    n, p = compiled.n, len(compiled.unknown_index)
    kind = int(obs["kind"])
    na = int(obs["z"].shape[1]) if kind else n
    ro = int(obs["measured"].shape[0])
    rls = estimator == "rls"
    c = {
        "OBSERVER": ("long", kind), "OBS_OUTPUTS": ("long", int(bool(obs["outputs"]))), "JOINT": ("long", int(kind == 2)), "SOURCE_MEASURED": ("long", int(bool(obs["source_measured"]))),
        "NA": ("long", na), "RO": ("long", ro), "PA": ("long", p), "W": ("long", n + n * n + n * p),
        "LOWPASS": ("long", int(bool(obs["filtered"]) and estimator is not None)), "POLE": ("real", float(obs["pole"])),
        "RLS_OPTIONS": ("long", int(bool(obs["options"]) and rls)),
        "FORGETTING": ("real", float(obs["forgetting"])), "RESET_TRACE": ("real", float(obs["reset_trace"])),
    }
    if kind:
        model = setup.model
        c.update({
            "OBS_ZOH": ("long", int(bool(obs["zoh"]))), "OBS_SUBSTEPS": ("long", int(obs["substeps"])),
            "OBS_STEP": ("double", float(np.asarray(spec.period, dtype=float).reshape(-1)[b]) / int(model.substeps)),
            "MEASURED": ("long", np.asarray(obs["measured"], dtype=int)),
            "OBS_H": ("real", np.asarray(obs["H"], dtype=float).reshape(-1)), "OBS_Q": ("real", np.asarray(obs["Q"], dtype=float).reshape(-1)),
            "OBS_R": ("real", np.asarray(obs["R"], dtype=float).reshape(-1)), "OBS_GAIN": ("real", np.asarray(obs["gain"], dtype=float).reshape(-1)),
            "Z0": ("real", np.asarray(obs["z"][b], dtype=float)), "PZ0": ("real", np.asarray(obs["P"][b], dtype=float).reshape(-1)),
            "NOMINAL64": ("double", np.asarray(spec.controller_values[b], dtype=float)),
            "THETA64": ("double", np.asarray(spec.theta0[b], dtype=float) if p else np.zeros(1)),
        })
    return c


_PRELUDE = """\
#include <math.h>

#ifdef DT_FLOAT32
typedef float dt_real;
#define DT_MATH(name) name##f
#else
typedef double dt_real;
#define DT_MATH(name) name
#endif
"""

_MACROS = """\
/* <math.h> in dt_real precision; under DT_SIL_HOOKS the transcendental ones call through
   pointers a software-in-the-loop harness sets (dtctl points them at numpy's ufuncs). */
#define DT_SQRT DT_MATH(sqrt)
#define DT_FABS DT_MATH(fabs)
#define DT_FLOOR DT_MATH(floor)
#define DT_RINT DT_MATH(rint)
#define DT_FMIN DT_MATH(fmin)
#define DT_FMAX DT_MATH(fmax)
/* the same in double (DD_): the observer's prediction model runs in float64 beside a float32 board */
#define DD_SQRT sqrt
#define DD_FABS fabs
#ifdef DT_SIL_HOOKS
{hooks}
#else
{plain}
#endif
"""


LOOP_COMPONENTS = (
    # (name, signature): the hardware side of the test-bed and the metrics (dtctl.sim.step), in double, for the C loop
    ("encoder_count", {"angle": "double", "per_turn": "double", "two_pi": "double"}),
    ("encoder_register", {"angle": "double", "per_turn": "double", "two_pi": "double", "modulus": "double"}),
    ("camera_error_bound", {"deflection": "double", "near": "double", "knee": "double", "span": "double", "far": "double"}),
    ("camera_code", {"deflection": "double", "unit": "double", "near": "double", "knee": "double", "span": "double", "far": "double",
                     "volts_per_metre": "double", "lsb": "double", "low": "double", "high": "double"}),
    ("camera_beyond_range", {"deflection": "double", "camera_range": "double"}),
    ("dac_at_limit", {"torque": "double", "nmpv": "double", "lsb": "double", "low": "double", "high": "double", "amp_gain": "double",
                      "amp_limit": "double"}),
    ("running_max", {"current": "double", "value": "double"}),
    ("within_bound", {"x": "double[NP]", "m": "long", "u": "double", "bound": "double"}),
    ("output_metrics", {"x": "double[NP]", "v": "double[VP]", "y_m": "double", "steady": "long", "q": "long", "y": "double[1]", "named": "double[Q1]",
                        "errors": "double[2]", "out_max": "double[Q1]", "out_steady": "double[Q1]"}),
    ("rk4_step", {"x": "double[NP]", "u": "double", "v": "double[VP]", "h": "double", "substeps": "long", "n": "long", "xn": "double[NP]",
                  "xs": "double[NP]", "k1": "double[NP]", "k2": "double[NP]", "k3": "double[NP]", "k4": "double[NP]"}),
    ("discrete_step", {"x": "double[NP]", "u": "double", "v": "double[VP]", "xn": "double[NP]"}),
)
"""The plant side of the C loop (``generate_controller(..., loop=True)``): components of ``dtctl.sim.step``, callees first."""

LOOP_PLANTS = ("testbed", "zoh", "discrete")
"""The plants the C loop runs: the case's own model, or a ``plant_case`` behind a ZOH or as its map (not the
``zoh-reference`` plant)."""

_LOOP_HARDWARE = ("per_turn", "two_pi", "noise_near", "noise_knee", "noise_span", "noise_far", "volts_per_metre", "adc_lsb", "adc_low", "adc_high",
                  "camera_range")


def _loop_constants(spec, compiled, testbed, constants, b: int = 0) -> dict:
    """cfg constants of the C loop's driver (:func:`dtctl.codegen.loop_steps.run_loop`) for run ``b``: name -> (kind, value)."""
    from dtctl.sim.engine import recording_interval
    from dtctl.sim.step.constants import steady_state_start
    from dtctl.sim.testbed import sensor_constants

    steps, g, q = int(spec.steps), compiled.g, len(compiled.output_names)
    every = recording_interval(spec.record)
    substeps = int(testbed.substeps if testbed is not None else spec.substeps)
    plant_model = getattr(spec, "plant_model", None)
    values = np.asarray(spec.plant_values[b], dtype=float)
    if plant_model is None:
        n_p, view, pv = compiled.n, np.arange(compiled.n), values
    else:  # the plant case's own state and values, the shared ones from the run (ModelPlant.initial and _values)
        n_p, view = plant_model.n, np.asarray(plant_model.view_index, dtype=int)
        pv = np.array(plant_model.nominal_values, dtype=float)
        source, target = plant_model.shared
        pv[target] = values[source]
    joint = constants["JOINT"][1] == 1
    c = {
        "STEPS": ("long", steps), "EVERY": ("long", every), "ROWS": ("long", steps // every + 1 if every else 1),
        "YM": ("long", steps + g + 1), "NOISE": ("long", steps + 1), "SUBSTEPS": ("long", substeps),
        "ZOH": ("long", int(spec.plant != "discrete")),
        "H": ("double", float(spec.period[b]) / substeps), "BOUND": ("double", float(spec.divergence_bound)),
        "STEADY_FROM": ("long", steady_state_start(steps)), "Q": ("long", q), "Q1": ("long", max(q, 1)),
        "NP": ("long", n_p), "VP": ("long", len(pv)), "VIEW": ("long", view), "PV": ("double", pv),
        "TIP": ("double", float(testbed.tip_factor) if testbed is not None else 0.0),
        "SHOW_THETA": ("long", int(constants["ESTIMATOR"][1] != 0 or joint)),
    }
    k = sensor_constants(testbed, spec.period[b:b + 1]) if testbed is not None else {}
    c.update({name.upper(): ("double", float(k.get(name, 0.0))) for name in _LOOP_HARDWARE})
    return c


_RUNTIME_LONGS = frozenset({"STEPS", "STEADY_FROM", "ROWS", "YM", "NOISE"})
"""The C loop's integer constants set per run (the horizon): they only bound loops and size the caller's arrays."""


def _structure_key(constants: dict, runtime: frozenset) -> tuple:
    """What a C loop's source text depends on: the compile-time constants' values and the run-time ones' shapes."""
    items = []
    for name, (kind, value) in sorted(constants.items()):
        shown = np.shape(value) if name in runtime else tuple(np.asarray(value).reshape(-1).tolist())
        items.append((name, kind, shown))
    return tuple(items)


def _runtime_values(constants: dict, declared: dict) -> dict:
    """This run's values of the run-time constants the cached source declares."""
    return {name: constants[name] for name in declared}


def _printed(compiled, key: tuple, make) -> dict:
    """The case's model functions printed as C once per compiled model (``compiled.built``): sympy's CSE and
    printing cost about 0.1 s a call, and ``dtctl simulate`` of a test-bed case generates a controller per run."""
    entry = ("c-printed", *key)
    found = compiled.built.get(entry)
    if found is None:
        found = compiled.built[entry] = make()
    return found


def _transpile_plant(analysis, compiled, spec, scope, transpiled, memo) -> dict:
    """Transpile the C loop's plant side and driver into ``transpiled``; the link's model functions (name -> ModelFunction).

    The plant's ``model_map``, ``model_rhs``, ``model_output`` and ``model_outputs`` are ``dt_plant_<name>``
    in double, over its own state (``cfg.NP``: a ``plant_case`` has its own) and values (``cfg.PV``);
    the components are named ``dt_plant_<name>`` so that they never meet the observer's own
    ``rk4_step`` (on its prediction model).
    """
    from dtctl.sim.step import metrics, plants, sensors

    try:
        plant_model = getattr(spec, "plant_model", None)
        plant_key = ("plant",) if plant_model is None else ("plant", plant_model.file, plant_model.state_names)
        plant64 = dict(_printed(compiled, plant_key, lambda: plant_model_functions(analysis, compiled, plant_model)))
    except UnsupportedModel as exc:
        raise Unsupported(str(exc)) from None
    n, V, q1 = scope.constants["NP"][1], scope.constants["VP"][1], max(len(compiled.output_names), 1)  # the plant's state and values
    if scope.constants["ZOH"][1] == 1 and "rhs" not in plant64:
        raise Unsupported(f"plant: {'testbed' if scope.constants['TESTBED'][1] else 'zoh'} needs the case's continuous model")
    if "outputs" not in plant64:  # called only under q > 0: a branch the compiler removes
        plant64["outputs"] = _nan_model("dt_plant_outputs", "double", q1, np.float64)
    saved = dict(scope.functions)
    for name, count in {"map": n, "rhs": n, "output": 1, "outputs": q1}.items():
        scope.functions[f"model_{name}"] = {
            "params": [("x", "double", (n,), True), ("u", "double", None, True), ("xn", "double", (n,), True), ("v", "double", (V,), True),
                       ("out", "double", (count,), False)],
            "returns": None, "c_name": f"dt_plant_{name}",
        }
    modules = {name: module for module in (sensors, metrics, plants) for name in module.__all__}
    for name, signature in LOOP_COMPONENTS:
        c_name = f"dt_plant_{name}"
        transpiled[c_name] = transpile_function(getattr(modules[name], name), scope, signature=signature, c_name=c_name, literal_kind="double", memo=memo)
    transpiled["dt_run_loop"] = transpile_function(loop_steps.run_loop, scope, c_name="dt_run_loop", literal_kind="double", memo=memo)
    scope.functions.clear()
    scope.functions.update(saved)  # the controller's names as they were
    return plant64


def _math_block(dtype_name):
    from dtctl.codegen.build import HOOKED

    hooks = []
    for name in HOOKED:
        args = "dt_real, dt_real" if name == "pow" else "dt_real"
        hooks.append(f"dt_real (*dt_hook_{name})({args}) = 0;")
        hooks.append(f"#define DT_{name.upper()} dt_hook_{name}")
        hooks.append(f"double (*dt_hook64_{name})({args.replace('dt_real', 'double')}) = 0;")
        hooks.append(f"#define DD_{name.upper()} dt_hook64_{name}")
    plain = [f"#define DT_{name.upper()} DT_MATH({name})" for name in HOOKED] + [f"#define DD_{name.upper()} {name}" for name in HOOKED]
    return _MACROS.format(hooks="\n".join(hooks), plain="\n".join(plain))


def _define(name, kind, value, dtype):
    if np.ndim(value) == 0:
        return f"#define DT_{name} {c_literal(value, kind, dtype)}", 0
    flat = np.asarray(value).reshape(-1)
    if flat.size == 0:  # ISO C has no empty arrays: one unused element (a case without values)
        flat = np.zeros(1)
    items = ", ".join(c_literal(v, kind, dtype) for v in flat)
    ctype = _C[kind]
    count = int(flat.size)
    nbytes = count * (np.dtype(dtype).itemsize if kind == "real" else 8)
    return f"static const {ctype} DT_{name}[{count}] = {{{items}}};", nbytes


def _reachable(functions, root_names):
    """The C names reachable from ``root_names`` in ``functions`` (C name -> CFunction)."""
    seen, stack = set(), list(root_names)
    while stack:
        name = stack.pop()
        if name in seen or name not in functions:
            continue
        seen.add(name)
        stack.extend(functions[name].c_calls)
    return seen


def _nan_model(c_name, ctype, rows_out, dtype):
    """A model function the case lacks, named by a branch the compiler removes: NaN rows."""
    from dtctl.codegen.cprint import ModelFunction

    kind = "real" if ctype == "dt_real" else "double"
    lines = ["    (void)x; (void)u; (void)xn; (void)v;"] + [f"    out[{i}] = {c_literal(math.nan, kind, dtype)};" for i in range(rows_out)]
    head = f"static void {c_name}(const {ctype} *x, {ctype} u, const {ctype} *xn, const {ctype} *v, {ctype} *out)"
    return ModelFunction(c_name, rows_out, head + "\n{\n" + "\n".join(lines) + "\n}\n", Counter())


def generate_controller(case, analysis, compiled, spec, *, dtype=None, prefix: str = "dtctl_controller", run: int = 0,
                        loop: bool = False) -> GeneratedController:
    """Generate the C library of a scenario's controller side.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    spec : dtctl.sim.engine.RunSpec
        ``build_run(case, analysis, compiled, scenario)``.
    dtype : numpy dtype, optional
        float32 or float64; default: the scenario's arithmetic (the test-bed's
        ``float32`` key, float64 otherwise).
    prefix : str
        C identifier prefix and file stem.
    run : int
        Which run of the spec the constants are taken from.
    loop : bool
        Also the plant and the driver of the whole run (:data:`LOOP_PLANTS`, or a ``plant_case``):
        ``long <prefix>_run(...)``, :func:`dtctl.codegen.loop_steps.run_loop` (the ``c`` engine's loop,
        :mod:`dtctl.codegen.cloop`); not part of what a board runs.

    Returns
    -------
    GeneratedController

    Raises
    ------
    Unsupported
        For what the generator does not cover (the message says what).
    """
    if not prefix.isidentifier():
        raise Unsupported(f"prefix {prefix!r} is not a C identifier")
    if spec.plant == "zoh-reference":
        raise Unsupported("the zoh-reference plant is a plant, not a controller: generate the scenario's own plant (discrete, zoh, testbed)")
    testbed = spec.testbed if spec.plant == "testbed" else None
    if dtype is None:
        dtype = np.float32 if testbed is not None and testbed.float32 else np.float64
    dtype = np.dtype(dtype)
    if spec.controller not in CONTROLLERS:
        raise Unsupported(f"controller {spec.controller!r}; supported: {', '.join(CONTROLLERS)}")
    if spec.controller in ("adaptive", "direct-adaptive", "nominal") and analysis.form is None:
        raise Unsupported("no relative degree: no linearizing law to generate")
    if loop and spec.plant not in LOOP_PLANTS:
        raise Unsupported(f"the C loop runs the {', '.join(LOOP_PLANTS)} plants, not plant: {spec.plant}")
    plant_model = getattr(spec, "plant_model", None)
    if loop and plant_model is not None and spec.plant == "testbed":
        raise Unsupported("the C loop's test-bed is the case's own link, not a plant_case")
    if loop and plant_model is not None and not plant_model.symbols[0]:
        raise Unsupported("this plant_case model carries no symbols to print (build it with compile_plant_model)")
    constants, estimator, m = _constants(spec, compiled, analysis, testbed, dtype, run)
    runtime = frozenset()
    if loop:
        constants.update(_loop_constants(spec, compiled, testbed, constants, run))
        # every number that is not a size nor a structural switch is a global set per run: runs that differ only
        # in them share one source text, so one compilation (compile_shared caches by content) and one generation
        runtime = frozenset(name for name, (kind, _v) in constants.items() if kind != "long") | _RUNTIME_LONGS
        observer = getattr(spec, "observer", None)
        model_key = None if observer is None or observer.model is None else observer.model.key
        plant_key = None if plant_model is None else (plant_model.file, plant_model.state_names)
        key = ("c-loop", prefix, dtype.str, spec.controller, getattr(case, "name", None), model_key, plant_key, _structure_key(constants, runtime))
        done = compiled.built.get(key)
        if done is not None:
            return replace(done, runtime=_runtime_values(constants, done.runtime))
    n, g, p, r, V = compiled.n, compiled.g, max(len(compiled.unknown_index), 1), max(compiled.regressor_rows, 1), len(compiled.value_symbols)
    try:
        models = dict(_printed(compiled, ("controller", dtype.str), lambda: model_functions(analysis, compiled, dtype)))
    except UnsupportedModel as exc:
        raise Unsupported(str(exc)) from None
    observing = constants["OBSERVER"][1] != 0
    lowpass = r + r * p if constants["LOWPASS"][1] else 0
    state_f, input_f, output_f = _fields(n, g, p, m, testbed is not None, na=constants["NA"][1] if observing else 0, lowpass=lowpass)
    structs = {
        "s": {k: (kind, length) for k, (kind, length, _u, _t) in state_f.items()},
        "inp": {k: (kind, length) for k, (kind, length, _u, _t) in input_f.items()},
        "out": {k: (kind, length) for k, (kind, length, _u, _t) in output_f.items()},
    }
    structs["sensors"] = structs["inp"]  # the loop driver's name of the inputs it writes
    scope = Scope(constants=constants, structs=structs, dtype=dtype, runtime=runtime)
    memo = compiled.built.setdefault(("c-transpiled",), {})  # the step functions' C per scope, kept with the case's compiled model
    rows = {"map": n, "rhs": n, "output": 1, "outputs": max(len(compiled.output_names), 1), "xi": max(g, 1), "law": 2, "y_ahead": 2, "observation": r, "regressor": r * p}
    for name, count in rows.items():
        scope.functions[f"model_{name}"] = {
            "params": [("x", "real", (n,), True), ("u", "real", None, True), ("xn", "real", (n,), True), ("v", "real", (V,), True), ("out", "real", (count,), False)],
            "returns": None, "c_name": f"dt_model_{name}",
        }
    transpiled = {}  # C name -> CFunction
    origin, components = component_source()
    models64, rows64 = {}, {}
    try:
        for name, signature in COMPONENTS.items():
            transpiled[f"dt_{name}"] = transpile_function(components[name], scope, signature=signature, c_name=f"dt_{name}", memo=memo)
        if observing:
            try:
                model64 = spec.observer.model
                models64 = dict(_printed(compiled, ("observer", model64.key), lambda: double_model_functions(analysis, compiled, model64)))
            except UnsupportedModel as exc:
                raise Unsupported(str(exc)) from None
            rows64 = {"map": n, "rhs": n, "tangent": n + n * n + n * len(compiled.unknown_index)}
            for name in _DOUBLE_MODELS:  # the prediction's model functions: double, dt_model64_<name>
                scope.functions[f"model_{name}"] = {
                    "params": [("x", "double", (n,), True), ("u", "double", None, True), ("xn", "double", (n,), True), ("v", "double", (V,), True),
                               ("out", "double", (rows64[name],), False)],
                    "returns": None, "c_name": f"dt_model64_{name}",
                }
            for name, signature, kind in OBSERVER_COMPONENTS:
                c_name = "dt_spd_solve_observer" if name == "spd_solve" else f"dt_{name}"  # the Kalman gain's shapes
                transpiled[c_name] = transpile_function(components[name], scope, signature=signature, c_name=c_name, literal_kind=kind, memo=memo)
        for name in _DRIVER:
            if name in ("observe", "predict") and not observing:
                continue
            transpiled[f"dt_{name}"] = transpile_function(getattr(steps, name), scope, c_name=f"dt_{name}", memo=memo)
        if loop:
            plant64 = _transpile_plant(analysis, compiled, spec, scope, transpiled, memo)
    except TranspileError as exc:
        raise Unsupported(f"step function outside the step language: {exc}") from None
    used = _reachable(transpiled, ["dt_init", "dt_step", *(["dt_run_loop"] if loop else [])])
    called = {c for name in used for c in transpiled[name].c_calls}
    needed_models = sorted(c[len("dt_model_"):] for c in called if c.startswith("dt_model_"))
    needed64 = sorted(c[len("dt_model64_"):] for c in called if c.startswith("dt_model64_"))
    # the structural branches the compiler removes still name their model functions: provide them all
    for name in needed_models:
        if name not in models:
            models[name] = _nan_model(f"dt_model_{name}", "dt_real", rows[name], dtype)
    for name in needed64:
        if name not in models64:
            models64[name] = _nan_model(f"dt_model64_{name}", "double", rows64[name], np.float64)
    defines, static_bytes = [], 0
    functions_text = "\n".join([*(models[name].source for name in needed_models), *(models64[name].source for name in needed64),
                                 *(fn.source for c_name, fn in transpiled.items() if c_name in used)])
    declared = {}
    for name, (kind, value) in constants.items():
        if np.ndim(value) and not re.search(rf"\bDT_{name}\b", functions_text):
            continue  # a table of a branch not generated (an unused static const is a warning under -Werror); every #define stays
        if name in runtime:
            size = max(int(np.size(value)), 1)
            defines.append(f"{_C[kind]} DT_{name}{f'[{size}]' if np.ndim(value) else ''};  /* set per run (dtctl.codegen.cloop) */")
            declared[name] = (kind, value)
            continue
        text, nbytes = _define(name, kind, value, dtype)
        defines.append(text)
        static_bytes += nbytes
    structs_text = []
    sizes_bytes = {}
    for label, fields in (("state", state_f), ("inputs", input_f), ("outputs", output_f)):
        text, nbytes = _struct(label, fields, dtype)
        structs_text.append(text)
        sizes_bytes[label] = nbytes
    api = (f"void {prefix}_init(dt_state *s);\n"
           f"void {prefix}_step(dt_state *s, const dt_inputs *inp, dt_outputs *out);\n")
    guard = f"{prefix.upper()}_H"
    precision = "float32" if dtype == np.float32 else "float64"
    header = "\n".join([
        f"/* {prefix}.h: the controller side ({spec.controller}, plant {spec.plant}) of case '{getattr(case, 'name', 'case')}', generated by dtctl codegen.",
        f"   Arithmetic: dt_real = {precision} (compile with -DDT_FLOAT32 for float32; the generated literals are {precision}).",
        "   One init() then one step() per sample; no allocation, no recursion, nothing beyond <math.h>. */",
        f"#ifndef {guard}", f"#define {guard}",
        *([f"#define DT_FLOAT32 1"] if dtype == np.float32 else []),
        _PRELUDE, *structs_text,
        f"/** Reset the controller: estimates theta0 and P0, encoder count, filters at rest. */",
        f"void {prefix}_init(dt_state *s);",
        f"/** One sample: reads inp (the sensors of sample k, y_m(k..k+g)), writes out (u(k)), updates s. */",
        f"void {prefix}_step(dt_state *s, const dt_inputs *inp, dt_outputs *out);",
        f"#endif", "",
    ])
    del api
    body = [f"/* {prefix}.c: generated by dtctl codegen from case '{getattr(case, 'name', 'case')}'. */", f'#include "{prefix}.h"', "", _math_block(precision), *defines, ""]
    body += [models[name].source for name in needed_models]  # the plant's own (map, rhs, outputs) stay out
    if needed64:
        body.append("/* the observer's prediction model, in double */")
        body += [models64[name].source for name in needed64]
    if loop:
        body.append("/* the emulated link, in double (the C loop) */")
        body += [fn.source for name, fn in plant64.items() if f"dt_plant_{name}" in called]
    body.append(f"/* components: {origin} */")
    body += [fn.source for c_name, fn in transpiled.items() if c_name in used]
    body += [f"void {prefix}_init(dt_state *s)\n{{\n    dt_init(s);\n}}\n",
             f"void {prefix}_step(dt_state *s, const dt_inputs *inp, dt_outputs *out)\n{{\n    dt_step(s, inp, out);\n}}\n"]
    if loop:
        head, _, _ = transpiled["dt_run_loop"].prototype.partition("(")
        params = transpiled["dt_run_loop"].prototype[len(head) + 1:-1]
        names = ", ".join(part.split()[-1].lstrip("*") for part in params.split(", "))
        body.append(f"long {prefix}_run({params});\nlong {prefix}_run({params})\n{{\n    return dt_run_loop({names});\n}}\n")
    source = "\n".join(body)
    operations = _operation_count(models, constants, estimator, testbed, spec.controller)
    if observing:  # the observer's path, counted on its step functions with the printed double model's costs
        from dtctl.codegen.opcount import observer_operations

        model = spec.observer.model
        parts = observer_operations(constants["OBSERVER"][1], model.kind == "zoh", model.substeps, n, len(compiled.unknown_index), model.r,
                                    {f"model_{name}": fn.operations for name, fn in models64.items()}, outputs=bool(constants["OBS_OUTPUTS"][1]))
        operations = dict(sorted((Counter(operations) + parts["update"] + parts["prediction"] + parts["covariance"]).items()))
    sizes = {"N": n, "G": g, "P": p, "R": r, "V": V, "M": m}
    generated = GeneratedController(
        prefix=prefix, dtype=dtype, header=header, source=source, example=_example(prefix, testbed is not None, g, n),
        makefile=_makefile(prefix), sizes=sizes, operations=operations, static_bytes=static_bytes,
        state_bytes=sizes_bytes["state"], inputs_bytes=sizes_bytes["inputs"], outputs_bytes=sizes_bytes["outputs"],
        testbed=testbed is not None, layout=(state_f, input_f, output_f), runtime=declared,
    )
    if loop:
        compiled.built[key] = generated
    return generated


def _operation_count(models, constants, estimator, testbed, controller) -> dict:
    """Operations per sample by type: the printed model calls on the step's path plus the step's own arithmetic."""
    total = Counter()
    g = constants["G"][1]
    p, r = constants["P"][1], constants["R"][1]
    if controller == "pd":
        total += models["output"].operations
        total.update({"add": 3, "mul": 2, "div": 1})
    else:
        total += models["xi"].operations
        total.update({"add": 2 * g, "mul": g})
        if constants["AFFINE"][1]:
            total += models["law"].operations
            total.update({"add": 4, "mul": 1, "div": 1, "fabs": 3, "compare": 1})
        else:
            for _ in range(NEWTON_ITERATIONS + 1):
                total += models["y_ahead"].operations
            total.update({"add": 2 * NEWTON_ITERATIONS + 3, "div": NEWTON_ITERATIONS, "mul": 1, "compare": 1})
    if estimator is not None:
        total += models["observation"].operations
        total += models["regressor"].operations
        if estimator == "rls":  # the operations rls_update and its L D L' spd_solve execute (tests/test_testbed.py counts them)
            from dtctl.sim.testbed import rls_operations

            total.update(rls_operations(p, r))
        else:
            total.update({"mul": 3 * p + 1, "add": 3 * p, "div": 1})
        from dtctl.codegen.opcount import typed_operations

        if constants["LOWPASS"][1]:  # the filtered regressor's two sections per entry (regressor_lowpass)
            total += typed_operations("regressor_lowpass", (r,), (r * p,), (r + r * p,), (r + r * p,), 0.9, structural=(r, r * p))
        if constants["RLS_OPTIONS"][1]:  # forgetting / covariance resetting (rls_options)
            total += typed_operations("rls_options", (p, p), (p, p), 1.0, 0.0, p, True)
    if testbed is not None:
        m = constants["M"][1]
        # dtctl.sim.step.sensors on the board: encoder_unwrap (5 add, 1 mul, 1 div, 1 floor), two scaled_reading
        # (2 mul), m velocity_filter (2 add, 2 mul, 2 selects; 1 select of the position), dac_code (2 div, 1 rint,
        # clip: 2 compares), dac_torque (3 mul, clip: 2 compares)
        total.update({"add": 5 + 2 * m, "mul": 6 + 2 * m, "div": 3, "rint": 1, "floor": 1, "compare": 4 + 3 * m})
    return dict(sorted(total.items()))


def _example(prefix: str, testbed: bool, g: int, n: int) -> str:
    reads = ["scanf_long(&inp.encoder_register)", "scanf_long(&inp.camera_code)"] if testbed else [f"scanf_double(&inp.x[{i}])" for i in range(n)]
    reads += [f"scanf_double(&inp.y_m[{i}])" for i in range(g + 1)]
    columns = ("encoder_register camera_code" if testbed else " ".join(f"x{i}" for i in range(n))) + " " + " ".join(f"y_m{i}" for i in range(g + 1))
    return f"""/* example_main.c: runs the generated controller on a recorded input file.
   Input: one sample per line, whitespace-separated: {columns}
   Output: one line per sample: k u held dac_code torque theta0 */
#include <stdio.h>
#include "{prefix}.h"

static FILE *source;

static int scanf_double(double *value)
{{
    return fscanf(source, "%lf", value) == 1;
}}

static int scanf_long(long *value)
{{
    return fscanf(source, "%ld", value) == 1;
}}

int main(int argc, char **argv)
{{
    static dt_state state;
    dt_inputs inp;
    dt_outputs out;
    long k = 0;
    source = argc > 1 ? fopen(argv[1], "r") : stdin;
    if (source == NULL) {{
        fprintf(stderr, "cannot open %s\\n", argv[1]);
        return 2;
    }}
    {prefix}_init(&state);
    while ({' && '.join(reads)}) {{
        {prefix}_step(&state, &inp, &out);
        printf("%ld %.17g %ld %.17g %.17g %.17g\\n", k, out.u, out.held, out.dac_code, out.torque, out.theta[0]);
        k++;
    }}
    return 0;
}}
"""


def _makefile(prefix: str) -> str:
    return f"""# Build the generated controller and its harness.  Cross-compiling: make CC=arm-none-eabi-gcc
# (or your DSP's compiler; the code is C99 with <math.h> only).
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror -pedantic
LDLIBS ?= -lm

all: example_main lib{prefix}.a

{prefix}.o: {prefix}.c {prefix}.h
\t$(CC) $(CFLAGS) -c {prefix}.c -o $@

lib{prefix}.a: {prefix}.o
\t$(AR) rcs $@ $^

example_main: example_main.c {prefix}.o
\t$(CC) $(CFLAGS) example_main.c {prefix}.o -o $@ $(LDLIBS)

clean:
\trm -f {prefix}.o lib{prefix}.a example_main

.PHONY: all clean
"""


del MATH_FUNCTIONS  # imported for the reader: the functions the step language calls
