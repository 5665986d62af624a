"""The observer component of the numpy engine (issue 15): measurement -> observer -> state estimate.

:class:`ObserverSlot` holds, per run of a batch, the observer's prediction and
covariance (batch-last, in the controller's dtype) and sequences the step
functions of :mod:`dtctl.sim.step.observers`; :func:`dtctl.sim.engine.run_batch`
calls it between the plant's measurement and the law and estimator
(:meth:`ObserverSlot.update`), and after the plant's step with the input the
plant received (:meth:`ObserverSlot.predict`).  The prediction model
(``spec.observer.model``: the case's map or the RK4 ZOH with its tangent
Jacobians, :mod:`dtctl.observe.model`) is compiled once per case, like the
case's own functions.

Kinds (``spec.observer.observer.type``, :data:`dtctl.sim.registry.OBSERVERS`):

* ``filter``: the measurement as is (the test-bed's derivative filters): no slot state;
* ``ekf``: extended Kalman filter; the estimator's theta-hat enters its model;
* ``joint-ekf``: the EKF on (x, theta), theta a random walk: it estimates theta itself;
* ``luenberger``: a fixed filter-form gain K (pole placement, or the steady-state
  Kalman gain of the model linearized at the initial state: python-control ``dlqe``),
  computed once for the batch at run 0's initial state and estimate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["KERNEL_KINDS", "ObserverSlot", "covariance_matrix", "kalman_workspace", "kernel_observer"]

KERNEL_KINDS = {"filter": 0, "ekf": 1, "joint-ekf": 2, "luenberger": 3}
"""Observer type -> the integer the compiled kernels read (:data:`dtctl.sim.registry.OBSERVERS` codes)."""


def kalman_workspace(n: int, r: int, batch: int, dtype=np.float64) -> tuple:
    """The workspaces of :func:`dtctl.sim.step.observers.kalman_update`: (HP, S, Kt, IKH, A, KR).

    Parameters
    ----------
    n, r : int
    batch : int
        B (0: no batch axis, one run of the numba binding).
    dtype : numpy float type

    Returns
    -------
    tuple of ndarray
    """
    tail = (batch,) if batch else ()
    return tuple(np.zeros(shape + tail, dtype) for shape in ((r, n), (r, r), (r, n), (n, n), (n, n), (n, r)))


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
        For a wrong shape or a negative or non-finite entry on the diagonal.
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


def _tiled(matrix: np.ndarray, batch: int, dtype) -> np.ndarray:
    return np.ascontiguousarray(np.repeat(np.asarray(matrix, dtype=float)[..., None], batch, axis=-1)).astype(dtype)


class ObserverSlot:
    """The observer of a batch: its state, covariance and workspaces, and the two calls per sample.

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
        With ``spec.observer`` (a :class:`dtctl.observe.spec.ObserverSetup`).
    compiled : dtctl.numeric.compile.CompiledModel
    ops : types.SimpleNamespace
        The step functions bound to numpy in the controller's dtype (the engine's).
    dtype : numpy float type
        The controller's arithmetic (float32 on a single-precision board).
    model_ops : types.SimpleNamespace
        The step functions bound to numpy in float64 with the case's functions: the
        fixed-gain observer predicts with the one ``rk4_step`` / ``discrete_step``
        (the Kalman filters with the RK4 tangent recursion of their model, which
        gives the Jacobians too).

    Attributes
    ----------
    kind : str
    joint : bool
        Whether the observer estimates theta (``joint-ekf``).
    source_measured : bool
        Whether the estimator's regressor reads the measurement (else the estimate).
    """

    def __init__(self, spec, compiled, ops, dtype, model_ops=None):
        setup = spec.observer
        options = setup.observer
        self.kind = options.type
        self.joint = self.kind == "joint-ekf"
        self.source_measured = self.kind == "filter" or setup.estimation.source == "measured"
        self.ops, self.dtype, self.model_ops = ops, dtype, model_ops
        if self.kind == "filter":
            return
        model = setup.model
        if model is None:
            raise ValueError(f"observer {self.kind!r} needs its prediction model (ObserverSetup.model)")
        B, n = spec.batch, compiled.n
        p = len(compiled.unknown_index)
        self.model, self.n, self.p, self.r = model, n, p, model.r
        self.na = na = n + p if self.joint else n
        # what is measured: the states x[measured], or outputs y = C x (C = H[:, :n], observer_update's ``outputs``)
        self.outputs = model.output_rows is not None
        self.measured = np.zeros(self.r, np.int64) if self.outputs else np.asarray(model.measured, dtype=np.int64)
        self.period = np.asarray(spec.period, dtype=float)
        Q = np.zeros((na, na))
        Q[:n, :n] = covariance_matrix(options.Q, n, "observer.Q")
        P0 = np.zeros((na, na))
        P0[:n, :n] = covariance_matrix(options.P0, n, "observer.P0")
        if self.joint:
            Q[n:, n:] = options.parameter_Q * np.eye(p)
            P0[n:, n:] = options.parameter_P0 * np.eye(p)
        R = covariance_matrix(options.R, self.r, "observer.R")
        H = np.zeros((self.r, na))
        H[:, :n] = model.measurement_matrix()
        self.H, self.Q, self.R = _tiled(H, B, dtype), _tiled(Q, B, dtype), _tiled(R, B, dtype)
        self.z_pred = np.zeros((na, B), dtype)
        self.z_pred[:n] = np.asarray(spec.x0, dtype=float).T
        for column, value in options.x0:  # the observer's own initial estimate (observer.x0 of the case)
            self.z_pred[column] = value
        if self.joint:
            self.z_pred[n:] = np.asarray(spec.theta0, dtype=float).T
        self.P_pred = _tiled(P0, B, dtype)
        self.z_post = self.z_pred.copy()
        self.P_post = np.zeros_like(self.P_pred)
        self.innovation = np.zeros((self.r, B), dtype)
        self.work = kalman_workspace(na, self.r, B, dtype)
        self.JP = np.zeros((na, na, B), dtype)
        self.J = np.zeros((na, na, B), dtype)
        if self.joint:
            for i in range(p):
                self.J[n + i, n + i] = 1.0
        self.gain = np.zeros((n, self.r, B), dtype)
        from dtctl.sim.step import numpy_backend

        # the prediction's arithmetic: float64 numpy over the case's functions and the model's model_tangent
        self.predictor = numpy_backend({**compiled.functions, "tangent": model.functions["tangent"]})
        self.x_post, self.x_next = np.zeros((n, B)), np.zeros((n, B))
        self.phi, self.gamma = np.zeros((n, n, B)), np.zeros((n, p, B))
        self.predict_work = [np.zeros(shape + (B,)) for shape in ((n,), (n,), (n,), (n, n), (n, n), (n, n), (n, p), (n, p), (n, p), (n + n * n + n * p,),
                                                                  (n,), (n,), (n,), (n,))]
        if self.kind == "luenberger":
            from dtctl.observe.design import luenberger_gain  # python-control: place / dlqe

            values0 = spec.controller_values if spec.controller == "nominal" else compiled.values_with(spec.controller_values, np.asarray(spec.theta0, dtype=float))
            _, Jx, _ = model.predict(np.asarray(spec.x0, dtype=float), np.zeros(B), values0, self.period)
            gain = luenberger_gain(Jx[0], model.measurement_matrix(), poles=options.poles, Q=Q[:n, :n], R=R)
            self.gain = _tiled(gain, B, dtype)

    def update(self, x_seen: np.ndarray) -> np.ndarray:
        """The measurement update at this sample: the state estimate the law (and estimator) read.

        Parameters
        ----------
        x_seen : ndarray, shape (B, n)
            The plant's measurement (the measured states' columns are read, every column
            when an output y = C x is measured).

        Returns
        -------
        ndarray, shape (B, n), float64
        """
        if self.kind == "filter":
            return x_seen
        x_meas = np.asarray(x_seen.T, dtype=self.dtype)
        y = np.empty((self.r, x_meas.shape[1]), self.dtype)
        self.ops.observer_update(KERNEL_KINDS[self.kind], self.outputs, x_meas, self.z_pred, self.P_pred, self.H, self.R, self.gain, self.measured, y,
                                 self.innovation, self.z_post, self.P_post, *self.work, self.n, self.na, self.r)
        return np.array(self.z_post[: self.n].T, dtype=float)  # a copy: the next update writes z_post in place (a float64 view would alias x_seen_prev)

    def theta(self, alive: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The joint EKF's parameter estimate (B, p) where ``alive``, ``theta`` elsewhere."""
        return np.where(alive[:, None], np.asarray(self.z_post[self.n:].T, dtype=float), theta)

    def predict(self, u_applied: np.ndarray, values: np.ndarray, alive: np.ndarray) -> None:
        """The prediction to the next sample under the input the plant received, with the law's values.

        Parameters
        ----------
        u_applied : ndarray, shape (B,)
        values : ndarray, shape (B, V)
            The values the law used (the controller's, with theta-hat in the unknown
            parameters' columns for an estimating controller).
        alive : ndarray of bool, shape (B,)
            Runs still going (unused: a stopped run goes on predicting, and the engine masks its estimate).
        """
        if self.kind == "filter":
            return
        period = self.period / self.model.substeps
        w = self.predict_work
        self.predictor.observer_predict(KERNEL_KINDS[self.kind], self.model.kind == "zoh", self.z_post, np.asarray(u_applied, dtype=float),
                                        np.ascontiguousarray(np.asarray(values, dtype=float).T), period, int(self.model.substeps),
                                        self.n, self.p, self.na, self.x_post, self.x_next, self.phi, self.gamma, *w, self.z_pred, self.J)
        if self.kind == "luenberger":
            return
        self.ops.covariance_predict(self.J, self.P_post, self.Q, self.P_pred, self.JP, self.na)


def _batch_first(array: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.moveaxis(array, -1, 0))


def kernel_observer(spec, compiled, dtype) -> dict:
    """What the compiled kernels need of a spec's observer: flags, per-run batch-first arrays, constants.

    The same initial state, covariances, measurement matrix and fixed gain as
    :class:`ObserverSlot` (built by it), laid out batch-first (run b's arrays are
    ``a[b]``) for the kernels' loop over runs; with no observer (``spec.observer``
    None) the kind is 0 and the arrays are placeholders of the right rank.

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
    compiled : dtctl.numeric.compile.CompiledModel or None
        (None: only with no observer.)
    dtype : numpy float type
        The controller's arithmetic.

    Returns
    -------
    dict
        ``kind`` (:data:`KERNEL_KINDS`), ``zoh``, ``substeps``, ``source_measured``,
        ``record``, ``filtered``, ``pole``, ``options`` (forgetting or resetting),
        ``forgetting``, ``reset_trace``, ``estimates`` (whether RLS / projection
        runs beside the observer), ``outputs`` (outputs y = C x measured, C = H[:, :n],
        else the states ``measured``), ``measured`` (r,), ``H`` (r, na), ``Q`` (na, na),
        ``R`` (r, r), ``gain`` (n, r), and per run ``z`` (B, na), ``P`` (B, na, na).
    """
    F = np.dtype(dtype).type
    B = spec.batch
    n = np.asarray(spec.x0).reshape(B, -1).shape[1]
    setup = spec.observer
    out = {"kind": 0, "outputs": False, "zoh": False, "substeps": 1, "source_measured": True, "record": setup is not None, "filtered": False,
           "pole": F(0.0), "options": False, "forgetting": F(1.0), "reset_trace": F(0.0), "estimates": True,
           "measured": np.zeros(1, np.int64), "H": np.zeros((1, n), dtype), "Q": np.zeros((n, n), dtype), "R": np.zeros((1, 1), dtype),
           "gain": np.zeros((n, 1), dtype), "z": np.zeros((B, n), dtype), "P": np.zeros((B, n, n), dtype)}
    if setup is None:
        return out
    estimation = setup.estimation
    out["estimates"] = estimation.type != "none" and setup.observer.type != "joint-ekf"
    out["filtered"] = estimation.type == "filtered-rls"
    out["pole"] = F(np.exp(-estimation.bandwidth * float(np.asarray(spec.period, dtype=float).reshape(-1)[0])))
    out["options"] = estimation.forgetting != 1.0 or estimation.reset_trace > 0
    out["forgetting"], out["reset_trace"] = F(estimation.forgetting), F(estimation.reset_trace)
    slot = ObserverSlot(spec, compiled, None, dtype)
    out["source_measured"] = slot.source_measured
    out["kind"] = KERNEL_KINDS[slot.kind]
    if slot.kind == "filter":
        return out
    out.update(outputs=slot.outputs, zoh=slot.model.kind == "zoh", substeps=int(slot.model.substeps), measured=np.ascontiguousarray(slot.measured),
               H=np.ascontiguousarray(slot.H[..., 0]), Q=np.ascontiguousarray(slot.Q[..., 0]), R=np.ascontiguousarray(slot.R[..., 0]),
               z=_batch_first(slot.z_pred), P=_batch_first(slot.P_pred))
    if slot.kind == "luenberger":
        out["gain"] = np.ascontiguousarray(slot.gain[..., 0])
    return out
