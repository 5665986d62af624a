"""The ``c`` engine: the generated C controller against dtctl's plants (software in the loop).

Python drives the plant (discrete map, ZOH, a plant_case, the test-bed's link,
encoder counter, camera and D/A) and calls the compiled ``step`` once per
sample through ctypes; the metrics, guards and recording are those of
:func:`dtctl.sim.engine.run_batch`, in its order, so that a run of the
``c`` engine differs from the numpy engine's only by what the C computes.

On the test-bed the C reads what the board's hardware gives (the encoder
counter register, the camera's A/D code) and returns the code it writes to
the D/A; the plant side turns that code into the hub torque with the
actuator's own arithmetic.

With an observer (issue 15) the C runs it too (measurement update, prediction,
covariance); ``out.x_seen`` is the estimate the law read, recorded as
``x_hat``, and the joint EKF's theta is read from the first sample on, as the
numpy engine shows it.

With ``hooks=True`` (the default of :func:`run_batch_c`) the library is
built with ``-DDT_SIL_HOOKS`` and its transcendental calls use numpy's
ufuncs (:func:`dtctl.codegen.build.install_numpy_hooks`): the trajectories
then equal the numpy engine's bit for bit.  With ``hooks=False`` the code
calls <math.h> as it would on a board; the differences are those of glibc's
``tanhf``/``tanh`` against numpy's (their last bit, for about a third of the
float32 arguments here); on fig6.9 they move u(k) by at most 8 float32 ulps
and the D/A absorbs them (``tests/test_codegen_sil.py``).

Speed: a Python loop; one ctypes call of ``step`` costs 3-4 us, the plant's
numpy step dominates the loop (``benchmarks/bench_c.py``).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from dtctl.codegen.build import compile_shared, install_numpy_hooks
from dtctl.codegen.generate import GeneratedController
from dtctl.sim.engine import BatchResult, RunSpec, Trajectories, _plant
from dtctl.sim.sensors import HARDWARE
from dtctl.sim.testbed import dac_torque_arguments

__all__ = ["CController", "load_controller", "run_batch_c"]

_CTYPES = {"long": ctypes.c_long, "double": ctypes.c_double}


def _structure(name: str, fields: dict, dtype) -> type:
    real = ctypes.c_float if np.dtype(dtype) == np.float32 else ctypes.c_double
    members = []
    for key, (kind, length, _unit, _text) in fields.items():
        base = real if kind == "real" else _CTYPES[kind]
        members.append((key, base * length if length is not None else base))
    return type(name, (ctypes.Structure,), {"_fields_": members})


@dataclass
class CController:
    """A loaded controller library.

    Attributes
    ----------
    generated : GeneratedController
    library : ctypes.CDLL
    State, Inputs, Outputs : type
        ctypes structures of the header's structs.
    hooks : bool
        Built with the SIL math hooks (numpy's elementary functions).
    """

    generated: GeneratedController
    library: ctypes.CDLL
    State: type
    Inputs: type
    Outputs: type
    hooks: bool

    def new(self):
        """(state, inputs, outputs) structures, the state initialized by ``init``."""
        state, inputs, outputs = self.State(), self.Inputs(), self.Outputs()
        self.init(ctypes.byref(state))
        return state, inputs, outputs

    @property
    def init(self):
        """The library's ``<prefix>_init``."""
        return getattr(self.library, f"{self.generated.prefix}_init")

    @property
    def step(self):
        """The library's ``<prefix>_step``."""
        return getattr(self.library, f"{self.generated.prefix}_step")


def load_controller(generated: GeneratedController, *, hooks: bool = True, directory=None) -> CController:
    """Compile (cached by content) and load a generated controller.

    Parameters
    ----------
    generated : GeneratedController
    hooks : bool
        Build with ``-DDT_SIL_HOOKS`` and point the hooks at numpy.
    directory : path, optional
        Build folder.

    Returns
    -------
    CController

    Raises
    ------
    dtctl.codegen.build.CompileError
    """
    path = compile_shared(generated.source, generated.header, generated.prefix, defines=("DT_SIL_HOOKS",) if hooks else (), directory=directory)
    library = ctypes.CDLL(str(path))
    if hooks:
        install_numpy_hooks(library, generated.dtype)
    state_f, input_f, output_f = generated.layout
    State = _structure("State", state_f, generated.dtype)
    Inputs = _structure("Inputs", input_f, generated.dtype)
    Outputs = _structure("Outputs", output_f, generated.dtype)
    for name in ("init", "step"):
        getattr(library, f"{generated.prefix}_{name}").restype = None
    return CController(generated, library, State, Inputs, Outputs, hooks)


def run_batch_c(spec: RunSpec, compiled, reference_values, controller: CController, progress=None) -> BatchResult:
    """One closed-loop run (B = 1) with the C controller and the numpy engine's plant, metrics and guards.

    Parameters
    ----------
    spec : RunSpec
        B = 1 (the constants of the generated code are run 0's).
    compiled : dtctl.numeric.compile.CompiledModel
    reference_values : callable
        As for :func:`dtctl.sim.engine.run_batch`.
    controller : CController
        ``load_controller(generate_controller(case, analysis, compiled, spec))``.
    progress : callable, optional
        ``progress(step)`` every 250 steps.

    Returns
    -------
    BatchResult

    Raises
    ------
    ValueError
        For a batch of more than one run.
    """
    if spec.batch != 1:
        raise ValueError(f"the c engine runs one run at a time (its constants are one run's); got a batch of {spec.batch}")
    n, g = compiled.n, compiled.g
    p = len(compiled.unknown_index)
    q = len(compiled.output_names)
    plant = _plant(spec, compiled)
    board = spec.testbed if spec.plant == "testbed" else None
    estimating = spec.controller in ("adaptive", "direct-adaptive") and spec.estimator is not None and p > 0
    setup = getattr(spec, "observer", None)
    joint = estimating and setup is not None and setup.observer.type == "joint-ekf"  # theta from the observer, from k = 0
    if setup is not None and (setup.estimation.type == "none" or joint):
        estimating = False
    values = spec.plant_values
    state, inputs, outputs = controller.new()
    step = controller.step
    refs = (ctypes.byref(state), ctypes.byref(inputs), ctypes.byref(outputs))
    xp = plant.initial(np.asarray(spec.x0, dtype=float))
    K = spec.steps
    record = spec.record
    if record:
        tr_x = np.full((K + 1, 1, n), np.nan)
        tr_y = np.full((K + 1, 1), np.nan)
        tr_ym = np.full((K + 1, 1), np.nan)
        tr_u = np.full((K + 1, 1), np.nan)
        tr_theta = np.full((K + 1, 1, p), np.nan)
        tr_out = np.full((K + 1, 1, q), np.nan)
        tr_xhat = np.full((K + 1, 1, n), np.nan) if setup is not None else None
    alive, unstable_at, held_steps = True, -1, 0
    max_error = steady_error = max_input = 0.0
    out_max = np.zeros((1, q))
    out_steady = np.zeros((1, q))
    steady_from = K - max(1, K // 10)
    lookahead = np.arange(g + 1)
    bound = spec.divergence_bound
    theta = np.array(spec.theta0, dtype=float, copy=True)
    u_prev = 0.0
    for k in range(K + 1):
        y_m_ahead = reference_values(k + lookahead)
        for i in range(g + 1):
            inputs.y_m[i] = float(y_m_ahead[0, i])
        if board is not None:
            x = xp[:, :n]
            encoder, camera = board.encoder, board.camera
            inputs.encoder_register = int(encoder.register(encoder.count(x[0, board.hub])))
            unit = plant.noise[min(k, plant.noise.shape[0] - 1)]
            inputs.camera_code = int(camera.code(board.tip_factor * x[0, board.mode], unit))
        else:
            seen = plant.measure(xp, k)
            for i in range(n):
                inputs.x[i] = float(seen[0, i])
        step(*refs)
        if (estimating and k > 0) or joint:  # the engine shows theta0 as given until the first update
            theta = np.array([[outputs.theta[j] for j in range(p)]])
        y, named = plant.outputs(xp, values)
        error = abs(float(y[0] - y_m_ahead[0, 0]))
        max_error = max(max_error, error) if not np.isnan(error) else error
        if q:
            named_error = np.abs(named - y_m_ahead[:, :1])
            out_max = np.maximum(out_max, named_error)
        if k >= steady_from:
            steady_error = max(steady_error, error) if not np.isnan(error) else error
            if q:
                out_steady = np.maximum(out_steady, named_error)
        if record:
            tr_x[k] = plant.view(xp)
            tr_y[k] = y
            tr_ym[k] = y_m_ahead[:, 0]
            tr_theta[k] = theta
            if q:
                tr_out[k] = named
            if tr_xhat is not None:  # the state the law read (the observer's estimate)
                tr_xhat[k] = [outputs.x_seen[i] for i in range(n)]
        if k == K:
            if record:
                tr_u[k] = u_prev
            break
        u = float(outputs.u)
        held_steps += int(outputs.held)
        if board is not None:
            applied = HARDWARE.dac_torque(np.array([outputs.dac_code]), *dac_torque_arguments(plant.constants))
        else:
            applied = plant.actuate(np.array([u]))
        x_next = plant.step(xp, applied, values)
        checked = plant.guarded(x_next)
        within = bool(np.all(np.isfinite(checked)) and np.isfinite(u) and np.max(np.abs(checked)) <= bound and abs(u) <= bound)
        if record:
            tr_u[k] = u
        if not within:
            alive, unstable_at = False, k
            break
        max_input = max(max_input, abs(u))
        xp = x_next
        u_prev = u
        if progress is not None and k % 250 == 0:
            progress(k)
    theta_true = values[:, compiled.unknown_index]
    estimation_error = np.linalg.norm(theta - theta_true, axis=1) if estimating or joint else None
    nan = np.nan
    if estimation_error is not None and not alive:
        estimation_error = np.array([nan])
    dead = lambda a: np.array([a if alive else nan])  # noqa: E731
    if record:  # the engine records y_m at every sample, also after a run stopped
        tr_ym = np.asarray(reference_values(np.arange(K + 1)), dtype=float).T.copy()
    trajectories = Trajectories(tr_x, tr_y, tr_ym, tr_u, tr_theta, tr_out, tr_xhat) if record else None
    return BatchResult(
        stable=np.array([alive]),
        unstable_at=np.array([unstable_at]),
        max_error=dead(max_error),
        steady_state_error=dead(steady_error),
        max_input=dead(max_input),
        estimation_error=estimation_error,
        held_steps=np.array([held_steps]),
        output_max_error=out_max if alive else np.full((1, q), nan),
        output_steady_state_error=out_steady if alive else np.full((1, q), nan),
        trajectories=trajectories,
        diagnostics=plant.diagnostics(xp),
    )
