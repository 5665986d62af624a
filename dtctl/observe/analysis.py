"""The observer loop at rest, linearized: law + observer + plant, and the separation check.

The loop state is (x, x_hat): the plant state and the observer's filtered
estimate (filter form, fixed gain K: a Luenberger observer, or the EKF at
its steady-state gain at rest, python-control ``dlqe``).  One sample:

    u       = law(x_hat, y_rest)                       (the controller's values)
    x+      = f(x, u)                                  (the true values)
    x_pred  = f_hat(x_hat, u)                          (the controller's values)
    x_hat+  = x_pred + K (C x+ - C x_pred)

For a model the observer knows exactly, the linearization at rest is block
triangular in (x, e = x - x_hat): its eigenvalues are those of the loop with
exact states (the tracking poles and the zero dynamics) and those of the
observer error, eig(A - K C A).  :func:`observer_loop` computes the
Jacobian by central differences (as ``dtctl.numeric.loop`` of the ``anysys``
helper does for the plain loop) and matches its eigenvalues against the
union; a mismatch means the observer and the law interact (wrong controller
values, a model mismatch), and the spectral radius of the full Jacobian is
the verdict.  The joint EKF's parameter adds an eigenvalue at 1 at rest (no
excitation: the estimate does not move), neutral, as in the plain loop's
verdict.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ObserverLoop", "observer_gain_at_rest", "observer_loop", "scenario_observer_loop", "start_values"]

FD_STEP = 1e-6
"""Relative central-difference step: h_j = FD_STEP (1 + |z_j|)."""



@dataclass(frozen=True)
class ObserverLoop:
    """The linearized observer loop at rest.

    Attributes
    ----------
    jacobian : ndarray, shape (2n, 2n)
        Of (x, x_hat) -> (x+, x_hat+).
    radius : float
        Its spectral radius (< 1: the observer loop is stable at rest).
    plain_radius : float
        The loop with exact states (no observer).
    observer_radius : float
        Spectral radius of the observer error matrix A - K C A.
    separation_mismatch : float
        Largest distance between the loop's eigenvalues and the union of the
        plain loop's and the observer's, matched one to one.
    eigenvalues, plain_eigenvalues, observer_eigenvalues : ndarray of complex
        The loop's (2n), the exact-state loop's (n) and the observer error's,
        eig(A - K C A) (n).
    """

    jacobian: np.ndarray
    radius: float
    plain_radius: float
    observer_radius: float
    separation_mismatch: float
    eigenvalues: np.ndarray = None
    plain_eigenvalues: np.ndarray = None
    observer_eigenvalues: np.ndarray = None

    def to_dict(self) -> dict:
        """Plain numbers for --json and reports."""
        return {
            "radius": self.radius,
            "plain_radius": self.plain_radius,
            "observer_radius": self.observer_radius,
            "separation_mismatch": self.separation_mismatch,
            "stable": bool(self.radius < 1.0),
        }


def _perturbed(z0):
    """The central-difference points of ``z0``: the steps h_j = FD_STEP (1 + |z0_j|) and the rows z0 + h_j e_j, then z0 - h_j e_j.

    Parameters
    ----------
    z0 : ndarray, shape (size,)

    Returns
    -------
    h : ndarray, shape (size,)
    rows : ndarray, shape (2 size, size)
    """
    h = FD_STEP * (1.0 + np.abs(z0))
    offsets = np.diag(h)
    return h, np.concatenate([z0 + offsets, z0 - offsets])


def _differences(images, h):
    """The Jacobian from the images of :func:`_perturbed`'s rows: column j = (f(z0 + h_j e_j) - f(z0 - h_j e_j)) / (2 h_j).

    Parameters
    ----------
    images : ndarray, shape (2 size, m)
    h : ndarray, shape (size,)

    Returns
    -------
    ndarray, shape (m, size)
    """
    size = h.size
    return ((images[:size] - images[size:]) / (2.0 * h[:, None])).T


def observer_loop(compiled, model, alpha, gain, plant_values, controller_values, x_rest, period) -> ObserverLoop:
    """Linearize the observer loop at the rest point ``x_rest`` and check separation.

    Parameters
    ----------
    compiled : dtctl.numeric.compile.CompiledModel
    model : dtctl.observe.model.ObserverModel
        The prediction model (also the plant here: ``map`` or ``zoh``).
    alpha : ndarray, shape (g,)
    gain : ndarray, shape (n, r)
        The observer's filter-form gain K.
    plant_values, controller_values : ndarray, shape (V,)
    x_rest : ndarray, shape (n,)
        An equilibrium of the plant under the law (the case's equilibrium).
    period : float

    Returns
    -------
    ObserverLoop
    """
    from scipy.optimize import linear_sum_assignment

    from dtctl.sim.controllers import LinearizingLaw

    n = compiled.n
    law = LinearizingLaw(compiled, np.asarray(alpha, dtype=float))
    plant_row = np.asarray(plant_values, dtype=float)[None, :]
    ctrl_row = np.asarray(controller_values, dtype=float)[None, :]
    T = np.array([float(period)])
    x_rest = np.asarray(x_rest, dtype=float)
    y_rest = float(compiled.output(x_rest[None, :], plant_row)[0])
    y_m = np.full((1, compiled.g + 1), y_rest)
    C = model.measurement_matrix()
    K = np.asarray(gain, dtype=float)

    # Every point the linearization needs in one call of the law and one of the model (the step
    # functions are element-wise over the batch: a call of a few dozen rows costs about what one row
    # does, and each row's arithmetic is the one-row call's). Rows: the loop's perturbed (x, x_hat),
    # as the plant (x, true values) and as the observer's prediction (x_hat, the law's values); the
    # exact-state loop's perturbed x; the rest point, whose Jacobian A gives the observer error.
    h_loop, loop_points = _perturbed(np.concatenate([x_rest, x_rest]))
    h_plain, plain_points = _perturbed(x_rest)
    m_loop, m_plain = loop_points.shape[0], plain_points.shape[0]
    seen = np.concatenate([loop_points[:, n:], plain_points, x_rest[None, :]])  # what the law sees
    u, _ = law.input(seen, np.repeat(y_m, seen.shape[0], axis=0), np.repeat(ctrl_row, seen.shape[0], axis=0), np.zeros(seen.shape[0]))
    u_loop = u[:m_loop]
    states = np.concatenate([loop_points[:, :n], loop_points[:, n:], plain_points, x_rest[None, :]])
    inputs = np.concatenate([u_loop, u_loop, u[m_loop:]])
    value_rows = np.concatenate([np.repeat(plant_row, m_loop, axis=0), np.repeat(ctrl_row, m_loop, axis=0),
                                 np.repeat(plant_row, m_plain, axis=0), ctrl_row])
    images, jacobians, _ = model.predict(states, inputs, value_rows, np.repeat(T, states.shape[0]))
    x_next, pred = images[:m_loop], images[m_loop:2 * m_loop]
    loop_images = np.stack([np.concatenate([xn, p + K @ (C @ xn - C @ p)]) for xn, p in zip(x_next, pred)])  # the gain row by row
    J = _differences(loop_images, h_loop)
    J_plain = _differences(images[2 * m_loop:2 * m_loop + m_plain], h_plain)
    A = jacobians[-1]
    E = A - K @ C @ A
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(J_plain)) and np.all(np.isfinite(E))):
        nan = np.full(n, np.nan + 0j)
        return ObserverLoop(J, np.inf, np.inf, np.inf, np.inf, np.concatenate([nan, nan]), nan, nan)
    loop_eigs = np.linalg.eigvals(J)
    plain_eigs, observer_eigs = np.linalg.eigvals(J_plain), np.linalg.eigvals(E)
    union = np.concatenate([plain_eigs, observer_eigs])
    cost = np.abs(loop_eigs[:, None] - union[None, :])
    rows, cols = linear_sum_assignment(cost)
    return ObserverLoop(
        jacobian=J,
        radius=float(np.max(np.abs(loop_eigs))),
        plain_radius=float(np.max(np.abs(plain_eigs))),
        observer_radius=float(np.max(np.abs(observer_eigs))),
        separation_mismatch=float(np.max(cost[rows, cols])),
        eigenvalues=loop_eigs,
        plain_eigenvalues=plain_eigs,
        observer_eigenvalues=observer_eigs,
    )


def scenario_observer_loop(spec, compiled) -> dict | None:
    """The observer loop at rest of a RunSpec with a state observer (``ekf`` or ``luenberger``), as plain numbers.

    The gain is the observer's own (``luenberger``: its placed or dlqe gain) or,
    for the EKF, its steady-state gain at rest (python-control ``dlqe`` on the
    model's Jacobian there, with the observer's Q and R); the plant is the
    observer's model with the true values, the law and the observer use the
    controller's values with theta-hat(0).  The rest point is the run's initial state.

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
    compiled : dtctl.numeric.compile.CompiledModel

    Returns
    -------
    dict or None
        :meth:`ObserverLoop.to_dict` and ``gain`` (``placed``, ``dlqe``); None without
        a state observer (``filter``, ``joint-ekf``: its parameter adds a neutral
        eigenvalue at 1 at rest; not analysed here).
    """
    setup = getattr(spec, "observer", None)
    if setup is None or setup.observer.type not in ("ekf", "luenberger"):
        return None
    x_rest = np.asarray(spec.x0[0], dtype=float)
    values = start_values(spec, compiled)
    K, kind = observer_gain_at_rest(setup, compiled.n, x_rest, values, float(spec.period[0]))
    loop = observer_loop(compiled, setup.model, spec.alpha, K, spec.plant_values[0], values, x_rest, float(spec.period[0]))
    return {**loop.to_dict(), "gain": kind}


def start_values(spec, compiled) -> np.ndarray:
    """The law's values as the run starts: the controller's, theta-hat(0) in the unknowns' columns when estimating.

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
    compiled : dtctl.numeric.compile.CompiledModel

    Returns
    -------
    ndarray, shape (V,)
        Of run 0.
    """
    values = spec.controller_values[0].copy()
    if spec.controller != "nominal":
        values[compiled.unknown_index] = spec.theta0[0]
    return values


def observer_gain_at_rest(setup, n, x_rest, values, period) -> tuple[np.ndarray, str]:
    """The run's filter-form gain at rest: ``luenberger`` placed (or dlqe), the EKFs' steady-state dlqe gain.

    The joint EKF's gain is its state block's: at rest its parameter block is
    neutral (no excitation), as the plain loop's verdict freezes the estimates.

    Parameters
    ----------
    setup : dtctl.observe.spec.ObserverSetup
    n : int
    x_rest : ndarray, shape (n,)
    values : ndarray, shape (V,)
        The observer's model's values (the law's).
    period : float

    Returns
    -------
    (ndarray of shape (n, r), str)
        The filter-form gain and how it was made (``placed``, ``dlqe``).
    """
    from dtctl.observe.design import kalman_filter_gain, luenberger_gain
    from dtctl.sim.observer import covariance_matrix

    options, model = setup.observer, setup.model
    A = model.predict(np.asarray(x_rest, dtype=float)[None, :], np.zeros(1), values[None, :], np.array([float(period)]))[1][0]
    Q, R = covariance_matrix(options.Q, n), covariance_matrix(options.R, model.r)
    if options.type == "luenberger" and options.poles is not None:
        return luenberger_gain(A, model.measurement_matrix(), poles=options.poles), "placed"
    return kalman_filter_gain(A, model.measurement_matrix(), Q, R)[0], "dlqe"
