"""The observer-based adaptive loop on a batch of runs (numpy), on any plant of the engine.

TO BE FOLDED INTO THE ENGINE: this loop is today's :func:`dtctl.sim.engine.run_batch`
order of operations with one more component, the observer, between the
plant's measurement and the law.  When ``dtctl/sim/step/`` (issue 12) lands,
the observer and estimator steps of :mod:`dtctl.observe.steps` become
components of the one closed-loop definition and this module goes away; the
wiring the engine needs is listed in ``docs/observers.md``.

Each sample k:

1. the plant's measurement (the test-bed: encoder angle, camera deflection
   and the derivative filters' velocities);
2. the observer's measurement update with y = the measured positions
   (``ekf``, ``joint-ekf``: Kalman update; ``luenberger``: fixed gain;
   ``filter``: the derivative filters' state as is, today's runs);
3. the estimator on the last transition: ``rls`` or ``filtered-rls`` (both
   sides of Y = Psi' theta through one low-pass) from the measurements or
   from the state estimate; the joint EKF's theta is its own;
4. the linearizing law on the state estimate with the parameter estimate;
5. the plant's step under the actuated input, then the observer's
   prediction with that input (its model with the current theta).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dtctl.numeric.compile import CompiledModel
from dtctl.observe.design import luenberger_gain
from dtctl.observe.model import ObserverModel, to_batch_first, to_batch_last
from dtctl.observe.spec import EstimatorOptions, ObserverOptions
from dtctl.observe.steps import bound_steps, kalman_workspace, rls_workspace
from dtctl.sim.controllers import LinearizingLaw
from dtctl.sim.engine import RunSpec, _plant
from dtctl.sim.testbed import law_input_float32

__all__ = ["ObserverRun", "covariance_matrix", "run_observer_batch", "run_observer_scenario"]


def covariance_matrix(value, size: int, name: str = "covariance") -> np.ndarray:
    """A number (times I), a diagonal (length ``size``) or a (size, size) matrix, as a matrix.

    Parameters
    ----------
    value : float or sequence
    size : int
    name : str
        For messages.

    Returns
    -------
    ndarray, shape (size, size)

    Raises
    ------
    ValueError
        For a wrong shape or a negative diagonal.
    """
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        matrix = float(array) * np.eye(size)
    elif array.shape == (size,):
        matrix = np.diag(array)
    elif array.shape == (size, size):
        matrix = 0.5 * (array + array.T)
    else:
        raise ValueError(f"{name} must be a number, {size} diagonal entries or a {size}x{size} matrix, got shape {array.shape}")
    if np.any(np.diag(matrix) < 0) or not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite with a non-negative diagonal")
    return matrix


@dataclass(frozen=True)
class ObserverRun:
    """Signals and metrics of a batch of observer-based runs.

    Attributes
    ----------
    stable : ndarray of bool, shape (B,)
    theta : ndarray, shape (K+1, B, p)
        The parameter estimate used at each sample.
    x : ndarray, shape (K+1, B, n)
        The true state.
    x_hat : ndarray, shape (K+1, B, n)
        The state the law used (estimate or measurement).
    y, y_m, u : ndarray, shape (K+1, B)
        The true output, the reference and the commanded input.
    held_steps : ndarray of int, shape (B,)
    diagnostics : dict
        The plant's counts (test-bed saturations).
    """

    stable: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    y: np.ndarray
    y_m: np.ndarray
    u: np.ndarray
    held_steps: np.ndarray
    diagnostics: dict = field(default=None, repr=False)

    def max_error(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """max |y - y_m| over samples [start, stop): shape (B,)."""
        return np.nanmax(np.abs(self.y[start:stop] - self.y_m[start:stop]), axis=0)

    def final_theta(self) -> np.ndarray:
        """The estimate at the last sample: shape (B, p)."""
        return self.theta[-1]


def run_observer_batch(spec: RunSpec, compiled: CompiledModel, model: ObserverModel | None, reference_values, observer: ObserverOptions, estimator: EstimatorOptions) -> ObserverRun:
    """Run B observer-based closed loops for ``spec.steps`` samples.

    Parameters
    ----------
    spec : RunSpec
        An adaptive or nominal scenario (from :func:`dtctl.sim.scenario.build_run`).
    compiled : CompiledModel
    model : ObserverModel or None
        The observer's prediction model (None for ``observer.type == "filter"``).
    reference_values : callable
        ``reference_values(k) -> (B, len(k))``.
    observer : ObserverOptions
    estimator : EstimatorOptions

    Returns
    -------
    ObserverRun

    Raises
    ------
    ValueError
        For a controller other than adaptive or nominal, or a missing model.
    """
    if spec.controller not in ("adaptive", "nominal"):
        raise ValueError(f"the observer loop runs the adaptive or nominal law, not {spec.controller!r}")
    if observer.type != "filter" and model is None:
        raise ValueError(f"observer {observer.type!r} needs an ObserverModel")
    B, n, g = spec.batch, compiled.n, compiled.g
    p = len(compiled.unknown_index)
    plant = _plant(spec, compiled)
    law = LinearizingLaw(compiled, np.asarray(spec.alpha, dtype=float))
    board = spec.testbed if spec.plant == "testbed" else None
    single = board is not None and board.float32
    delay = board is not None and board.delay
    obs_dtype = np.float32 if (observer.float32 if observer.float32 is not None else single) else np.float64
    est_dtype = np.float32 if single else np.float64
    joint = observer.type == "joint-ekf"
    estimating = spec.controller == "adaptive" and p > 0 and (joint or estimator.type != "none")
    if joint and estimator.type != "none":
        raise ValueError("the joint EKF estimates theta itself: use estimator type 'none' with it")

    xp = plant.initial(np.asarray(spec.x0, dtype=float))
    theta = np.array(spec.theta0, dtype=float, copy=True)
    T = np.asarray(spec.period, dtype=float)

    # --- observer set-up (batch-last arrays for the step functions)
    obs_steps = bound_steps(obs_dtype, B)
    if model is not None:
        na = n + p if joint else n
        r = model.r
        Hm = np.zeros((r, na))
        Hm[:, :n] = model.measurement_matrix()
        H = np.repeat(Hm[:, :, None], B, axis=2).astype(obs_dtype)
        Qm = np.zeros((na, na))
        Qm[:n, :n] = covariance_matrix(observer.Q, n, "observer.Q")
        P0m = np.zeros((na, na))
        P0m[:n, :n] = covariance_matrix(observer.P0, n, "observer.P0")
        if joint:
            Qm[n:, n:] = observer.parameter_Q * np.eye(p)
            P0m[n:, n:] = observer.parameter_P0 * np.eye(p)
        Q = np.repeat(Qm[:, :, None], B, axis=2).astype(obs_dtype)
        Rm = covariance_matrix(observer.R, r, "observer.R")
        R = np.repeat(Rm[:, :, None], B, axis=2).astype(obs_dtype)
        z_pred = np.zeros((na, B), dtype=obs_dtype)
        z_pred[:n] = to_batch_last(np.asarray(spec.x0, dtype=float))
        if joint:
            z_pred[n:] = to_batch_last(theta)
        P_pred = np.repeat(P0m[:, :, None], B, axis=2).astype(obs_dtype)
        z_post = np.zeros_like(z_pred)
        P_post = np.zeros_like(P_pred)
        kalman_work = kalman_workspace(na, r, B, obs_dtype)
        predict_work = np.zeros((na, na, B), dtype=obs_dtype)
        if observer.type == "luenberger":
            values0 = compiled.values_with(spec.controller_values, theta)
            _, Jx, _ = model.predict(np.asarray(spec.x0, dtype=float), np.zeros(B), values0, T)
            K = luenberger_gain(Jx[0], model.measurement_matrix(), poles=observer.poles, Q=Qm[:n, :n], R=Rm)
            K_b = np.repeat(K[:, :, None], B, axis=2)

    # --- estimator set-up
    est_steps = bound_steps(est_dtype, B)
    rows = max(compiled.regressor_rows, 1)
    if estimating and not joint:
        P0_value = estimator.P0 if estimator.P0 is not None else spec.P0
        R_value = estimator.R if estimator.R is not None else spec.R
        P0e = covariance_matrix(P0_value, p, "estimator.P0")
        Re = covariance_matrix(R_value, rows, "estimator.R")
        theta_b = to_batch_last(theta).astype(est_dtype)
        P_b = np.repeat(P0e[:, :, None], B, axis=2).astype(est_dtype)
        P0_b = P_b.copy()
        R_b = np.repeat(Re[:, :, None], B, axis=2).astype(est_dtype)
        theta_new = np.zeros_like(theta_b)
        P_new = np.zeros_like(P_b)
        count = rows + rows * p
        first = np.zeros((count, B), dtype=est_dtype)
        second = np.zeros((count, B), dtype=est_dtype)
        pole = est_dtype(np.exp(-estimator.bandwidth * float(T[0])))
        rls_work = rls_workspace(p, rows, B, est_dtype)

    u_prev = np.zeros(B)
    u_applied_prev = u_prev
    pending = np.zeros(B)
    alive = np.ones(B, dtype=bool)
    held_steps = np.zeros(B, dtype=int)
    K_steps = spec.steps
    tr_theta = np.full((K_steps + 1, B, p), np.nan)
    tr_x = np.full((K_steps + 1, B, n), np.nan)
    tr_xh = np.full((K_steps + 1, B, n), np.nan)
    tr_y = np.full((K_steps + 1, B), np.nan)
    tr_ym = np.full((K_steps + 1, B), np.nan)
    tr_u = np.full((K_steps + 1, B), np.nan)
    lookahead = np.arange(g + 1)
    bound = spec.divergence_bound
    source_prev = None

    for k in range(K_steps + 1):
        seen = plant.measure(xp, k)
        # 2. the observer's measurement update
        if model is None:
            x_hat = seen
        else:
            y = to_batch_last(seen[:, list(model.measured)]).astype(obs_dtype)
            innovation = y - z_pred[:n][list(model.measured)]
            if observer.type == "luenberger":
                z_post = z_pred + np.einsum("irb,rb->ib", K_b, innovation).astype(obs_dtype)
            else:
                with np.errstate(all="ignore"):
                    obs_steps.kalman_update(z_pred, P_pred, H, innovation, R, z_post, P_post, *kalman_work, na, r)
            x_hat = to_batch_first(z_post[:n]).astype(float)
            if joint and estimating:
                theta = np.where(alive[:, None], to_batch_first(z_post[n:]).astype(float), theta)
        # 3. the estimator on the last transition
        source = seen if (model is None or estimator.source == "measured") else x_hat
        if estimating and not joint and k > 0:
            cast = (lambda a: np.asarray(a).astype(np.float32)) if single else (lambda a: a)
            obs, psi_t = compiled.regressor(cast(source_prev), cast(u_applied_prev), cast(np.where(alive[:, None], source, source_prev)), cast(spec.controller_values))
            usable = alive & np.all(np.isfinite(obs), axis=1) & np.all(np.isfinite(psi_t), axis=(1, 2))
            obs = np.where(usable[:, None], obs, 0.0)
            psi_t = np.where(usable[:, None, None], psi_t, 0.0)
            Y_b = to_batch_last(obs).astype(est_dtype)
            psi_b = to_batch_last(psi_t).astype(est_dtype)
            if estimator.type == "filtered-rls":
                raw = np.concatenate([Y_b, psi_b.reshape(rows * p, B)], axis=0)
                est_steps.lowpass_step(first, second, raw, pole, count)
                Y_b = second[:rows].copy()
                psi_b = second[rows:].reshape(rows, p, B).copy()
            with np.errstate(all="ignore"):
                est_steps.rls_step(theta_b, P_b, psi_b, Y_b, R_b, est_dtype(estimator.forgetting), P0_b, est_dtype(estimator.reset_trace), usable, theta_new, P_new, *rls_work, p, rows)
            theta_b, theta_new = theta_new, theta_b
            P_b, P_new = P_new, P_b
            theta = to_batch_first(theta_b).astype(float)
        source_prev = source
        # 4. the law on the estimate
        y_m_ahead = reference_values(k + lookahead)
        y_true, _named = plant.outputs(xp, spec.plant_values)
        tr_theta[k] = np.where(alive[:, None], theta, np.nan)
        tr_x[k] = np.where(alive[:, None], plant.view(xp), np.nan)
        tr_xh[k] = np.where(alive[:, None], x_hat, np.nan)
        tr_y[k] = np.where(alive, y_true, np.nan)
        tr_ym[k] = y_m_ahead[:, 0]
        if k == K_steps:
            tr_u[k] = np.where(alive, u_prev, np.nan)
            break
        values = compiled.values_with(spec.controller_values, theta) if spec.controller == "adaptive" else spec.controller_values
        if single:
            u, held = law_input_float32(law, x_hat, y_m_ahead, values, u_prev)
        else:
            u, held = law.input(x_hat, y_m_ahead, values, u_prev)
        u = np.where(alive & np.isfinite(u), u, 0.0)
        held_steps += held & alive
        u_applied = plant.actuate(u)
        if delay:
            u_applied, pending = pending, u_applied
        x_next = plant.step(xp, u_applied, spec.plant_values)
        checked = plant.guarded(x_next)
        finite = np.all(np.isfinite(checked), axis=1)
        within = finite & (np.max(np.abs(np.where(finite[:, None], checked, 0.0)), axis=1) <= bound)
        alive = alive & within
        tr_u[k] = np.where(alive, u, np.nan)
        xp = np.where(alive[:, None], x_next, xp)
        # 5. the observer's prediction under the applied input
        if model is not None:
            model_values = compiled.values_with(spec.controller_values, theta)
            x_post = to_batch_first(z_post[:n]).astype(float)
            x_next_hat, Jx, Jt = model.predict(x_post, u_applied, model_values, T)
            ok = alive & np.all(np.isfinite(x_next_hat), axis=1)
            x_next_hat = np.where(ok[:, None], x_next_hat, x_post)
            z_pred = z_post.copy()
            z_pred[:n] = to_batch_last(x_next_hat).astype(obs_dtype)
            if observer.type != "luenberger":
                J = np.zeros((B, na, na))
                J[:, :n, :n] = Jx
                if joint:
                    J[:, :n, n:] = Jt
                    J[:, n:, n:] = np.eye(p)
                J = np.where(ok[:, None, None], J, np.eye(na))
                obs_steps.covariance_predict(to_batch_last(J).astype(obs_dtype), P_post, Q, P_pred, predict_work, na)
        u_prev = u
        u_applied_prev = u_applied

    return ObserverRun(
        stable=alive.copy(), theta=tr_theta, x=tr_x, x_hat=tr_xh, y=tr_y, y_m=tr_ym, u=tr_u,
        held_steps=held_steps, diagnostics=plant.diagnostics(xp),
    )


def run_observer_scenario(case, analysis, compiled, name: str, observer: ObserverOptions, estimator: EstimatorOptions, *, initial=None, seeds=None, steps=None, model=None) -> list:
    """Run a case's scenario with an observer: one batch per seed, one run per initial estimate.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : CompiledModel
    name : str
        A scenario of the case (adaptive or nominal).
    observer : ObserverOptions
    estimator : EstimatorOptions
    initial : sequence of float, optional
        Initial estimates of the (single) unknown parameter, one run each (default: the scenario's).
    seeds : sequence of int, optional
        Test-bed noise seeds, one batch each (default: the scenario's).
    steps : int, optional
        Override the horizon.
    model : ObserverModel, optional
        A prediction model already compiled (default: built from ``observer``;
        measured states default to the test-bed's encoder and camera states).

    Returns
    -------
    list of ObserverRun
        One per seed.
    """
    from dataclasses import replace

    from dtctl.observe.model import build_observer_model
    from dtctl.sim.scenario import build_run, reference_function

    batch = 1 if initial is None else len(initial)
    base = build_run(case, analysis, compiled, name, batch=batch)
    if steps is not None:
        base = replace(base, steps=int(steps))
    if initial is not None:
        base = replace(base, theta0=np.array(initial, dtype=float).reshape(batch, -1))
    if observer.type != "filter" and model is None:
        measured = observer.measured
        if measured is None:
            names = [s.name for s in case.model.states]
            measured = [names[base.testbed.hub], names[base.testbed.mode]] if base.testbed is not None else names
        substeps = base.testbed.substeps if base.testbed is not None else base.substeps
        model = build_observer_model(analysis, list(measured), observer.model, substeps=substeps)
    runs = []
    for seed in (seeds if seeds is not None else [None]):
        spec = base if seed is None or base.testbed is None else replace(base, testbed=replace(base.testbed, seed=int(seed)))
        runs.append(run_observer_batch(spec, compiled, model if observer.type != "filter" else None, reference_function(case, spec), observer, estimator))
    return runs
