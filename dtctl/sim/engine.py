"""The batch-first closed-loop engine: B runs at once, arrays of shape (B, n).

The engine owns the loop, the batch axis and the guards; plants,
estimators and controllers are small objects with pure steps.

Guards
------
* Singular input gain: when |B_hat(x)| is numerically zero (typically in the
  first RLS steps, or with a poor initial estimate) the previous input is
  held; each such step is counted in ``held_steps`` of the run.
* Divergence: a run whose state or input becomes non-finite or exceeds
  ``divergence_bound`` in absolute value is stopped there, marked unstable
  with the step, and frozen; the other runs of the batch go on (the state
  checked is the plant's ``guarded`` part: the test-bed's counters are not).

The test-bed (``plant: testbed``, :mod:`dtctl.sim.testbed`) adds, on its
configuration's request: controller and estimator arithmetic in float32,
and a one-sample computation delay (the input computed at k reaches the
plant at k + 1; the D/A holds 0 before the first one).  The estimator is
given the input the plant received over the last period (the commanded one
for every other plant, which applies it as computed).

An observer (``RunSpec.observer``, issue 15; :mod:`dtctl.sim.observer`) sits
between the measurement and the law: its measurement update gives the state
estimate the law reads (and the estimator, with ``source: observer``), its
prediction follows the plant's step under the applied input; the joint EKF
supplies theta-hat itself.  The estimator's options (``filtered-rls``: the
regressor's low-pass before the one RLS; forgetting factor and covariance
resetting after it) come with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dtctl.numeric.compile import CompiledModel, unguarded
from dtctl.sim import registry
from dtctl.sim.estimators import check_projection, rls_init, rls_weight
from dtctl.sim.observer import ObserverSlot
from dtctl.sim.plant_model import ModelPlant
from dtctl.sim.plants import DiscretePlant, ReferenceZohPlant, ZohPlant
from dtctl.sim.step import numpy_backend, traced_numpy_backend
from dtctl.sim.step.constants import DIVERGENCE_BOUND, PROGRESS_EVERY, RK4_SUBSTEPS, steady_state_start
from dtctl.sim.testbed import make_testbed_plant


@dataclass(frozen=True)
class RunSpec:
    """A batch of closed-loop runs of one scenario (plain data).

    Attributes
    ----------
    controller : str
        ``adaptive``, ``nominal``, ``pd`` or ``direct-adaptive``.
    plant : str
        ``discrete``, ``zoh``, ``zoh-reference`` (solve_ivp) or ``testbed``.
    steps : int
    x0 : ndarray, shape (B, n)
    plant_values : ndarray, shape (B, V)
        True values of every valued symbol (the plant's).
    controller_values : ndarray, shape (B, V)
        The controller's values (nominal parameters, same design symbols).
    theta0 : ndarray, shape (B, p)
        Initial estimates of the unknown parameters.
    period : ndarray, shape (B,)
        Sampling period of each run (1 for a discrete case).
    alpha : ndarray, shape (g,)
    estimator : str or None
        ``rls`` or ``projection`` (None: no estimation).
    P0, R : ndarray
        RLS initial covariance (p, p) and weight (r, r).
    gain, offset : float
        Projection a and c.
    kp, kd : float or None
    substeps : int
        RK4 steps per period of the ZOH plant.
    divergence_bound : float
    record : bool or int
        Keep the signals (for CSVs and plots): ``True`` (or 1) every step, an
        int N every N-th step (k = 0, N, 2N, ...: bounded memory for long runs),
        ``False`` (or 0) none.  The metrics are online either way.
    plant_model : dtctl.sim.plant_model.PlantModel, optional
        A plant from another case file (``plant_case``): its state, constants and
        output; this spec's values give it the shared parameters and design symbols.
    testbed : dtctl.sim.testbed.TestbedConfig, optional
        The emulated DSP test-bed's configuration (``plant: testbed``).
    reference : dtctl.case.schema.ReferenceSpec, optional
        The scenario's own reference (None: the case's).
    observer : dtctl.observe.spec.ObserverSetup, optional
        An observer between the measurement and the law, with the estimator's
        options (every engine; None: the law reads the measurement).
    """

    controller: str
    plant: str
    steps: int
    x0: np.ndarray
    plant_values: np.ndarray
    controller_values: np.ndarray
    theta0: np.ndarray
    period: np.ndarray
    alpha: np.ndarray
    estimator: str | None = None
    P0: np.ndarray | None = None
    R: np.ndarray | None = None
    gain: float = 1.0
    offset: float = 1.0
    kp: float | None = None
    kd: float | None = None
    substeps: int = RK4_SUBSTEPS
    divergence_bound: float = DIVERGENCE_BOUND
    record: bool | int = True
    plant_model: object | None = None
    testbed: object | None = None
    reference: object | None = None
    observer: object | None = None

    @property
    def batch(self) -> int:
        """Number of runs B."""
        return self.x0.shape[0]


@dataclass(frozen=True)
class Trajectories:
    """Signals of every step, arrays with a leading time axis of length steps + 1.

    Attributes
    ----------
    x : (K+1, B, n); y, y_m, u : (K+1, B); theta : (K+1, B, p); outputs : (K+1, B, q)
        u[k] is the input applied at step k (the last row repeats the previous one).
        With a recording interval N (``RunSpec.record``) the rows are the steps
        0, N, 2N, ..., K // N * N.
    x_hat : (K+1, B, n) or None
        The state the law read (the observer's estimate) when the run has an observer.
    """

    x: np.ndarray
    y: np.ndarray
    y_m: np.ndarray
    u: np.ndarray
    theta: np.ndarray
    outputs: np.ndarray
    x_hat: np.ndarray | None = None


@dataclass(frozen=True)
class BatchResult:
    """Outcome of a batch of runs.

    Attributes
    ----------
    stable : ndarray of bool, shape (B,)
    unstable_at : ndarray of int, shape (B,)
        Step at which a diverging run was stopped, -1 for a stable run.
    max_error, steady_state_error, max_input : ndarray, shape (B,)
    estimation_error : ndarray, shape (B,) or None
    held_steps : ndarray of int, shape (B,)
    output_max_error, output_steady_state_error : ndarray, shape (B, q)
    trajectories : Trajectories or None
    max_error_before_divergence, max_input_before_divergence : ndarray, shape (B,), or None
        A diverged run's max |e| and max |u| up to its divergence (the input of the step that crossed
        the guard included when finite); NaN for a run that did not diverge (see ``max_error``).
    diagnostics : dict or None
        The plant's per-run counts (the test-bed's saturated samples), arrays of shape (B,).
    """

    stable: np.ndarray
    unstable_at: np.ndarray
    max_error: np.ndarray
    steady_state_error: np.ndarray
    max_input: np.ndarray
    estimation_error: np.ndarray | None
    held_steps: np.ndarray
    output_max_error: np.ndarray
    output_steady_state_error: np.ndarray
    trajectories: Trajectories | None = field(default=None, repr=False)
    diagnostics: dict | None = field(default=None, repr=False)
    max_error_before_divergence: np.ndarray | None = field(default=None, repr=False)
    max_input_before_divergence: np.ndarray | None = field(default=None, repr=False)


def _plant(spec: RunSpec, compiled: CompiledModel):
    if spec.plant_model is not None and spec.plant in ("discrete", "zoh"):
        return ModelPlant(compiled, spec.plant_model, spec.period, spec.substeps, hold=spec.plant == "zoh")
    if spec.plant == "discrete":
        return DiscretePlant(compiled)
    if spec.plant == "zoh":
        return ZohPlant(compiled, spec.period, spec.substeps)
    if spec.plant == "zoh-reference":
        return ReferenceZohPlant(compiled, spec.period)
    if spec.plant == "testbed":
        if spec.testbed is None:
            raise ValueError("plant: testbed needs the RunSpec's testbed configuration (build_run makes it)")
        return make_testbed_plant(compiled, spec.testbed, spec.period, spec.steps)
    raise ValueError(f"unknown plant {spec.plant!r}; expected discrete, zoh, zoh-reference or testbed")


def recording_interval(record) -> int:
    """The step interval of a RunSpec's ``record`` (0: no recording).

    Parameters
    ----------
    record : bool or int

    Returns
    -------
    int

    Raises
    ------
    ValueError
        For a negative interval.
    """
    every = int(record)
    if every < 0:
        raise ValueError(f"record must be a bool or an interval >= 0, got {record!r}")
    return every


class _ReferenceBlocks:
    """y_m(k), ..., y_m(k + g) of every run, evaluated for ``BLOCK`` steps at a time (one call, not one per step).

    The reference is elementwise in k, so a block's columns are the values a
    per-step call would give.  Blocks bound the memory (B x (BLOCK + g) values).
    """

    BLOCK = 256

    def __init__(self, reference_values, steps: int, g: int):
        self.values, self.steps, self.g = reference_values, steps, g
        self.start, self.table = None, None

    def __call__(self, k: int) -> np.ndarray:
        """Shape (B, g + 1): a view of the current block."""
        start = k - k % self.BLOCK
        if start != self.start:
            stop = min(start + self.BLOCK, self.steps + 1)
            self.table = np.asarray(self.values(np.arange(start, stop + self.g)))
            self.start = start
        offset = k - start
        return self.table[:, offset:offset + self.g + 1]


def _controller_dtype(spec: RunSpec):
    """float32 for a test-bed whose board computes in single precision, else float64."""
    board = spec.testbed if spec.plant == "testbed" else None
    return np.float32 if board is not None and board.float32 else np.float64


def run_batch(spec: RunSpec, compiled: CompiledModel, reference_values, progress=None) -> BatchResult:
    """Run B closed loops for ``spec.steps`` samples.

    The arithmetic of every component is the step functions of
    :mod:`dtctl.sim.step` bound to numpy on batch-last arrays (views of this
    loop's batch-first arrays); the controller side in float32 when the
    test-bed's board asks for it (the same functions in a float32 namespace).

    Parameters
    ----------
    spec : RunSpec
    compiled : CompiledModel
    reference_values : callable
        ``reference_values(k) -> ndarray (B, len(k))``: y_m at the sample indices ``k`` (1-D int array).
    progress : callable, optional
        Called as ``progress(done_steps)`` every few hundred steps.

    Returns
    -------
    BatchResult
    """
    with np.errstate(all="ignore"):  # numba's error_model="numpy": x/0 is inf or nan, no exception
        return _run_batch(spec, compiled, reference_values, progress)


def _run_batch(spec: RunSpec, compiled: CompiledModel, reference_values, progress) -> BatchResult:
    if spec.controller not in registry.CONTROLLERS:
        raise ValueError(f"unknown controller {spec.controller!r}; expected one of {', '.join(registry.CONTROLLERS)}")
    B, n, g = spec.batch, compiled.n, compiled.g
    p = len(compiled.unknown_index)
    plant = _plant(spec, compiled)
    dtype = _controller_dtype(spec)
    F = np.dtype(dtype).type
    # the controller's and the estimator's arithmetic: the model functions without their own errstate
    # (run_batch holds one), the estimators and the guard as traced programs kept with the model
    programs = compiled.built.setdefault("numpy_programs", {})
    models = unguarded(compiled.functions)
    ctl = traced_numpy_backend(models, dtype, programs, base=numpy_backend(models, dtype))
    metrics = traced_numpy_backend(models, np.float64, programs, names=("within_bound",), base=numpy_backend(models))
    alpha = np.asarray(spec.alpha, dtype=float).astype(dtype)
    pd = spec.controller == "pd"
    if pd:
        kp, kd = (np.asarray(a, dtype=float).astype(dtype) for a in (spec.kp, spec.kd))
        period_c = np.asarray(spec.period, dtype=float).astype(dtype)
    slot = ObserverSlot(spec, compiled, ctl, dtype, metrics) if spec.observer is not None else None
    estimation = spec.observer.estimation if slot is not None else None
    estimating = registry.CONTROLLERS[spec.controller].estimates and spec.estimator is not None and p > 0
    joint = estimating and slot is not None and slot.joint  # the joint EKF estimates theta itself
    if slot is not None and (estimation.type == "none" or joint):
        estimating = False
    rls_options = estimating and spec.estimator == "rls" and slot is not None and (estimation.forgetting != 1.0 or estimation.reset_trace > 0)
    filtered = estimating and slot is not None and estimation.type == "filtered-rls"
    theta_true = spec.plant_values[:, compiled.unknown_index]
    board = spec.testbed if spec.plant == "testbed" else None
    delay = board is not None and board.delay
    r = max(compiled.regressor_rows, 1)

    xp = plant.initial(np.asarray(spec.x0, dtype=float))
    theta = np.array(spec.theta0, dtype=float, copy=True)
    if estimating and spec.estimator == "rls":
        rls = rls_init(theta, spec.P0, B)
        weight = rls_weight(spec.R, r).matrix.astype(dtype)
        theta_c = np.array(rls.theta.T, dtype=dtype)  # (p, B)
        P_c = np.array(np.transpose(rls.P, (1, 2, 0)), dtype=dtype)  # (p, p, B)
        P_psi, S, M = np.empty((p, r, B), dtype), np.empty((r, r, B), dtype), np.empty((r, 1 + p, B), dtype)
        if rls_options:
            P_reset, forgetting, reset_trace = P_c.copy(), F(estimation.forgetting), F(estimation.reset_trace)
    elif estimating:
        check_projection(float(spec.gain), float(spec.offset))
        theta_c = np.array(theta.T, dtype=dtype)
        gain, offset = F(spec.gain), F(spec.offset)
    obs = np.empty((r, B), dtype)
    psi = np.empty((r * max(p, 1), B), dtype)
    if filtered:
        first, second = np.zeros((r + r * p, B), dtype), np.zeros((r + r * p, B), dtype)
        pole = F(np.exp(-estimation.bandwidth * float(spec.period[0])))
    xi_w, ab_w, y_w, err_w = np.empty((g, B), dtype), np.empty((2, B), dtype), np.empty((1, B), dtype), np.empty((1, B), dtype)
    held_w = np.zeros((1, B), dtype=bool)
    u_prev = np.zeros(B)
    u_applied_prev = u_prev  # the input the plant received over the last period
    pending = np.zeros(B)  # with a computation delay: what the D/A outputs next
    error_prev = np.zeros(B, dtype)
    alive = np.ones(B, dtype=bool)
    unstable_at = np.full(B, -1, dtype=int)
    held_steps = np.zeros(B, dtype=int)
    q = len(compiled.output_names)
    max_error = np.zeros(B)
    steady_error = np.zeros(B)
    max_input = np.zeros(B)
    out_max = np.zeros((B, q))
    out_steady = np.zeros((B, q))
    steady_from = steady_state_start(spec.steps)
    every = recording_interval(spec.record)
    if every:
        rows = spec.steps // every + 1
        tr_x = np.full((rows, B, n), np.nan)
        tr_y = np.full((rows, B), np.nan)
        tr_ym = np.full((rows, B), np.nan)
        tr_u = np.full((rows, B), np.nan)
        tr_theta = np.full((rows, B, p), np.nan)
        tr_out = np.full((rows, B, q), np.nan)
        tr_xhat = np.full((rows, B, n), np.nan) if slot is not None else None
    bound = spec.divergence_bound
    running_max = metrics.running_max

    specialized = {}  # the traced programs for this run's call signatures, taken once

    def traced_step(backend, name, *args):
        function = specialized.get(name)
        if function is None:
            function = specialized[name] = getattr(backend, name).specialize(*args)
        return function(*args)

    def estimator_step(name, *args):
        return traced_step(ctl, name, *args)

    reference = _ReferenceBlocks(reference_values, spec.steps, g)

    x_seen_prev = None
    for k in range(spec.steps + 1):
        x_seen = plant.measure(xp, k)
        x_law = x_seen  # the state the law reads: the measurement, or the observer's estimate
        if slot is not None:
            x_law = slot.update(x_seen)
            if joint:
                theta = slot.theta(alive, theta)
            if not slot.source_measured:
                x_seen = x_law  # the estimator's regressor from the estimate
        if estimating and k > 0:
            # eqs 2.8-2.9 / 5.14 on the last transition, as the controller measured it
            args = (np.asarray(x_seen_prev.T, dtype=dtype), np.asarray(u_applied_prev, dtype=dtype),
                    np.asarray(np.where(alive[:, None], x_seen, x_seen_prev).T, dtype=dtype),
                    np.asarray(spec.controller_values.T, dtype=dtype))
            ctl.model_observation(*args, obs)
            ctl.model_regressor(*args, psi)
            usable = alive & np.all(np.isfinite(obs), axis=0) & np.all(np.isfinite(psi), axis=0)
            if filtered:  # both sides of Y = Psi' theta through the same low-pass (a stopped run's zeros)
                obs[:, ~usable], psi[:, ~usable] = 0.0, 0.0
                estimator_step("regressor_lowpass", obs, psi, first, second, pole, r, r * p)
            if spec.estimator == "rls":
                estimator_step("rls_update", theta_c, P_c, psi, obs, weight, p, r, P_psi, S, M, usable)
                if rls_options:
                    estimator_step("rls_options", P_c, P_reset, forgetting, reset_trace, p, usable)
            else:
                estimator_step("projection_update", theta_c, psi, obs[0], gain, offset, p, usable)
            theta = theta_c.T.astype(float)
        y_m_ahead = reference(k)
        y, named = plant.outputs(xp, spec.plant_values)
        error = y - y_m_ahead[:, 0]
        named_error = np.abs(named - y_m_ahead[:, :1]) if q else named
        abs_error = np.where(alive, np.abs(error), 0.0)
        max_error = running_max(max_error, abs_error)
        if q:
            out_max = running_max(out_max, np.where(alive[:, None], named_error, 0.0))
        if k >= steady_from:
            steady_error = running_max(steady_error, abs_error)
            if q:
                out_steady = running_max(out_steady, np.where(alive[:, None], named_error, 0.0))
        record = every > 0 and k % every == 0
        at = k // max(every, 1)
        if record:
            tr_x[at] = np.where(alive[:, None], plant.view(xp), np.nan)
            tr_y[at] = np.where(alive, y, np.nan)
            tr_ym[at] = y_m_ahead[:, 0]
            tr_theta[at] = np.where(alive[:, None], theta, np.nan)
            if q:
                tr_out[at] = np.where(alive[:, None], named, np.nan)
            if slot is not None:
                tr_xhat[at] = np.where(alive[:, None], x_law, np.nan)
        if k == spec.steps:
            if record:
                tr_u[at] = np.where(alive, u_prev, np.nan)
            break

        x_c = np.asarray(x_law.T, dtype=dtype)
        ym_c = np.asarray(y_m_ahead.T, dtype=dtype)
        if pd:
            cv = np.asarray(spec.controller_values.T, dtype=dtype)
            u = ctl.pd_input(x_c, ym_c[0], cv, error_prev, k == 0, kp, kd, period_c, y_w, err_w)
            error_prev = err_w[0].copy()
            held = np.zeros(B, dtype=bool)
        else:
            values = compiled.values_with(spec.controller_values, theta) if spec.controller != "nominal" else spec.controller_values
            cv = np.asarray(values.T, dtype=dtype)
            u = ctl.linearizing_input(x_c, ym_c, cv, alpha, np.asarray(u_prev, dtype=dtype), g, bool(compiled.affine), xi_w, ab_w, held_w)
            held = held_w[0].copy()
        u = np.where(alive, np.asarray(u, dtype=float), 0.0)
        held_steps += held & alive
        u_applied = plant.actuate(u)
        if delay:
            u_applied, pending = pending, u_applied
        x_next = plant.step(xp, u_applied, spec.plant_values)
        checked = plant.guarded(x_next)
        within = traced_step(metrics, "within_bound", checked.T, checked.shape[1], u, bound)
        newly_dead = alive & ~within
        unstable_at[newly_dead] = k
        alive = alive & within
        max_input = running_max(max_input, np.where(alive | (newly_dead & np.isfinite(u)), np.abs(u), 0.0))
        if record:
            tr_u[at] = np.where(alive | newly_dead, u, np.nan)

        xp = np.where(alive[:, None], x_next, xp)
        if slot is not None:  # the observer's model with the law's values (theta-hat for an estimating law)
            slot.predict(u_applied, spec.controller_values if spec.controller == "nominal" else compiled.values_with(spec.controller_values, theta), alive)
        x_seen_prev = x_seen
        u_prev = u
        u_applied_prev = u_applied
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k)

    estimation_error = np.linalg.norm(theta - theta_true, axis=1) if estimating or joint else None
    if estimation_error is not None:
        estimation_error = np.where(alive, estimation_error, np.nan)
    nan_if_dead = lambda a: np.where(alive, a, np.nan)  # noqa: E731
    trajectories = Trajectories(tr_x, tr_y, tr_ym, tr_u, tr_theta, tr_out, tr_xhat) if every else None
    return BatchResult(
        stable=alive.copy(),
        unstable_at=unstable_at,
        max_error=nan_if_dead(max_error),
        steady_state_error=nan_if_dead(steady_error),
        max_input=nan_if_dead(max_input),
        estimation_error=estimation_error,
        held_steps=held_steps,
        output_max_error=np.where(alive[:, None], out_max, np.nan),
        output_steady_state_error=np.where(alive[:, None], out_steady, np.nan),
        trajectories=trajectories,
        diagnostics=plant.diagnostics(xp),
        max_error_before_divergence=np.where(alive, np.nan, max_error),
        max_input_before_divergence=np.where(alive, np.nan, max_input),
    )
