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

__all__ = ["ObserverLoop", "case_observer_loops", "observer_loop", "scenario_observer_loop", "with_observer_loops"]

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


def _jacobian(step, z0):
    size = z0.size
    J = np.empty((size, size))
    for j in range(size):
        h = FD_STEP * (1.0 + abs(z0[j]))
        e = np.zeros(size)
        e[j] = h
        J[:, j] = (step(z0 + e) - step(z0 - e)) / (2.0 * h)
    return J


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

    def control(x_seen):
        u, _ = law.input(x_seen[None, :], y_m, ctrl_row, np.zeros(1))
        return u

    def full(z):
        x, xh = z[:n], z[n:]
        u = control(xh)
        x_next = model.predict(x[None, :], u, plant_row, T)[0][0]
        pred = model.predict(xh[None, :], u, ctrl_row, T)[0][0]
        return np.concatenate([x_next, pred + K @ (C @ x_next - C @ pred)])

    def plain(x):
        return model.predict(x[None, :], control(x), plant_row, T)[0][0]

    J = _jacobian(full, np.concatenate([x_rest, x_rest]))
    J_plain = _jacobian(plain, x_rest)
    u_rest = control(x_rest)
    A = model.predict(x_rest[None, :], u_rest, ctrl_row, T)[1][0]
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
    values = _start_values(spec, compiled)
    K, kind = _observer_gain(setup, compiled.n, x_rest, values, float(spec.period[0]))
    loop = observer_loop(compiled, setup.model, spec.alpha, K, spec.plant_values[0], values, x_rest, float(spec.period[0]))
    return {**loop.to_dict(), "gain": kind}


def _start_values(spec, compiled) -> np.ndarray:
    """The law's values as the run starts: the controller's, theta-hat(0) in the unknowns' columns when estimating."""
    values = spec.controller_values[0].copy()
    if spec.controller != "nominal":
        values[compiled.unknown_index] = spec.theta0[0]
    return values


def _observer_gain(setup, n, x_rest, values, period) -> tuple[np.ndarray, str]:
    """The run's filter-form gain at rest: ``luenberger`` placed (or dlqe), the EKFs' steady-state dlqe gain.

    The joint EKF's gain is its state block's: at rest its parameter block is
    neutral (no excitation), as the plain loop's verdict freezes the estimates.
    """
    from dtctl.observe.design import kalman_filter_gain, luenberger_gain
    from dtctl.sim.observer import covariance_matrix

    options, model = setup.observer, setup.model
    A = model.predict(np.asarray(x_rest, dtype=float)[None, :], np.zeros(1), values[None, :], np.array([float(period)]))[1][0]
    Q, R = covariance_matrix(options.Q, n), covariance_matrix(options.R, model.r)
    if options.type == "luenberger" and options.poles is not None:
        return luenberger_gain(A, model.measurement_matrix(), poles=options.poles), "placed"
    return kalman_filter_gain(A, model.measurement_matrix(), Q, R)[0], "dlqe"


STATE_OBSERVERS = ("ekf", "joint-ekf", "luenberger")
"""The observer kinds with a state estimate (``filter`` passes the measurement through)."""


def _pairs(values) -> list:
    return [[float(z.real), float(z.imag)] for z in values]


def _loop_entry(loop: ObserverLoop) -> dict:
    return {**loop.to_dict(), "eigenvalues": {
        "loop": _pairs(loop.eigenvalues), "exact_state": _pairs(loop.plain_eigenvalues), "observer_error": _pairs(loop.observer_eigenvalues),
    }}


def case_observer_loops(case, analysis, compiled=None, *, free=()) -> list[dict]:
    """The observer loop at rest of every scenario with a state observer: ``dtctl analyze``'s ``observer_loops``.

    Per scenario (``ekf``, ``joint-ekf``, ``luenberger``; ``filter`` has no
    observer state): the gain at rest (:func:`scenario_observer_loop`'s), the
    linearized law + observer + plant loop at the case's equilibrium with the
    law's values as the run starts (theta-hat(0)) and at the true values
    (``loop``, ``loop_true``), each with its spectral radius, its eigenvalues
    split into the exact-state loop's and the observer error's eig(A - K C A),
    and the separation mismatch; the plain loop's verdict of
    :func:`dtctl.numeric.loop.loop_verdict` (``plain_verdict``; not computed on
    the test-bed); and the verdict ``stable`` (the loop at theta-hat(0), and at
    the truth when the law estimates, as the plain verdict).  The joint EKF is
    analysed with its parameters frozen (their p eigenvalues at 1 at rest are
    neutral: ``parameter_eigenvalues_at_one``); ``parameter_jacobian_at_rest``,
    max |d f/d theta| there, says whether that is exact (0: the augmented
    linearization is block triangular, theta unobservable and unmoved at rest).

    With ``free`` design symbols, the separation check over each: the
    intervals of the symbol around its value where the exact-state loop is
    stable (``plain``), where the observer error eig(A - K C A) is
    (``observer_error``; the gain kept at the run's, designed at the case's
    value) and where the whole observer loop is (``observer``), the symbol set
    in the plant's and the law's values (and as the period when it is the
    case's period), by :func:`dtctl.numeric.region.stability_interval`'s scan
    and refinement (tolerance 1e-6), at theta-hat(0) (``start``) and at the
    true values (``true``).  ``intact``: the observer poles leave the
    exact-state loop's interval intact (the error's interval contains it; by
    separation the observer loop's interval is then the plain one at the true
    values).  The ``observer`` interval shows the coupling at theta-hat(0);
    near a frontier where the law's gain 1/S_u grows its central differences
    lose digits (the test-bed link at beta1 = 1.749: 3.7e-3 mismatch at the
    true values), hence the verdict on the error's interval.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel, optional
        Compiled here when not given.
    free : sequence of str
        Design symbols (``dtctl analyze --free``).

    Returns
    -------
    list of dict
        Empty for a case without a state observer.
    """
    from dtctl.numeric.loop import loop_verdict
    from dtctl.observe.setup import check_scenario_observer
    from dtctl.sim.scenario import build_run, scenario_testbed

    names = []
    for name in case.spec.scenarios:
        testbed, _design = scenario_testbed(case, name)
        options = check_scenario_observer(case, name, testbed=testbed)
        if options is not None and options[0].type in STATE_OBSERVERS:
            names.append(name)
    if not names:
        return []
    if compiled is None:
        from dtctl.numeric.compile import compile_model

        compiled = compile_model(analysis)
    model = analysis.model
    x_rest = np.asarray(model.equilibrium, dtype=float) if len(model.equilibrium) else np.zeros(model.n)
    symbols = [s.name for s in model.values]
    out, memo = [], {}  # scenarios sharing a loop (same gain, values, period) share its intervals
    for name in names:
        spec = build_run(case, analysis, compiled, name)
        setup, period = spec.observer, float(spec.period[0])
        start = _start_values(spec, compiled)
        truth = spec.controller_values[0].copy()
        truth[compiled.unknown_index] = spec.plant_values[0][compiled.unknown_index]
        K, kind = _observer_gain(setup, compiled.n, x_rest, start, period)
        loops = {key: observer_loop(compiled, setup.model, spec.alpha, K, spec.plant_values[0], values, x_rest, period) for key, values in (("loop", start), ("loop_true", truth))}
        estimating = spec.controller in ("adaptive", "direct-adaptive")
        stable = loops["loop"].radius < 1.0 and (not estimating or loops["loop_true"].radius < 1.0)
        entry = {
            "scenario": name,
            "observer": setup.observer.type,
            "measured": list(setup.observer.measured) if setup.observer.measured else None,
            "gain": kind,
            "rest": x_rest.tolist(),
            "loop": _loop_entry(loops["loop"]),
            "loop_true": _loop_entry(loops["loop_true"]),
            "plain_verdict": loop_verdict(spec, compiled, x_rest, model=model).run_dict(0),
            "stable": bool(stable),
            "parameter_eigenvalues_at_one": len(compiled.unknown_index) if setup.observer.type == "joint-ekf" else 0,
        }
        if setup.observer.type == "joint-ekf":  # freezing theta is exact when d f/d theta vanishes at rest (no excitation)
            _, _, Jt = setup.model.predict(x_rest[None, :], np.zeros(1), start[None, :], np.array([period]))
            entry["parameter_jacobian_at_rest"] = float(np.max(np.abs(Jt))) if Jt.size else 0.0
        if free:
            entry["intervals"] = {}
            for symbol in free:
                at_start = _separation_interval(compiled, spec, setup, K, start, x_rest, period, symbols, symbol, model, memo)
                at_truth = at_start if np.array_equal(start, truth) else _separation_interval(compiled, spec, setup, K, truth, x_rest, period, symbols, symbol, model, memo)
                entry["intervals"][symbol] = {"start": at_start, "true": at_truth}
        out.append(entry)
    return out


def _separation_interval(compiled, spec, setup, K, values, x_rest, period, symbols, symbol, model, memo) -> dict:
    """The stability intervals of ``symbol``: the exact-state loop's, the observer error's (fixed gain K), the observer loop's."""
    from dtctl.numeric.region import stability_interval

    key = (symbol, id(setup.model), K.tobytes(), values.tobytes(), spec.plant_values[0].tobytes(), float(period), x_rest.tobytes())
    if key in memo:
        return memo[key]

    column = symbols.index(symbol)
    is_period = getattr(model.period, "name", None) == symbol  # the sampling period of a continuous case
    cache = {}

    def loop_at(s):
        if s not in cache:
            plant, ctrl = spec.plant_values[0].copy(), values.copy()
            plant[column] = ctrl[column] = s
            T = s if is_period else period
            if is_period and not s > 0:
                cache[s] = None
            else:
                cache[s] = observer_loop(compiled, setup.model, spec.alpha, K, plant, ctrl, x_rest, T)
        return cache[s]

    def margin(kind):
        def f(points):
            out = []
            for s in np.atleast_1d(points):
                loop = loop_at(float(s))
                radius = None if loop is None else {"plain": loop.plain_radius, "error": loop.observer_radius, "observer": loop.radius}[kind]
                out.append(-np.inf if radius is None else 1.0 - radius)
            return np.array(out)
        return f

    default = float(values[column])
    scan = dict(decades=2, points_per_decade=8, tol=1e-6)  # a few dozen loops per symbol: the verdict's resolution, not the last digit
    plain = stability_interval(margin("plain"), default, **scan).to_dict()
    error = stability_interval(margin("error"), default, **scan).to_dict()
    observer = stability_interval(margin("observer"), default, **scan).to_dict()

    def covers(outer, inner):
        # the observer error's interval contains the exact-state loop's (to the refinement's tolerance)
        if not inner["contains_default"]:
            return True
        if not outer["contains_default"]:
            return False
        slack = 2.0 * scan["tol"] * max(1.0, abs(default))
        lower = outer["lower"] is None or (inner["lower"] is not None and outer["lower"] <= inner["lower"] + slack)
        upper = outer["upper"] is None or (inner["upper"] is not None and outer["upper"] >= inner["upper"] - slack)
        return lower and upper

    intact = covers(error, plain)
    memo[key] = {"plain": plain, "observer_error": error, "observer": observer, "intact": bool(intact)}
    return memo[key]


def with_observer_loops(result, data: dict, free=()) -> dict:
    """``data`` (``result.to_dict()``) with ``observer_loops`` when the case has a state observer.

    A case without an ``observer:`` block gets ``data`` back unchanged (the same
    object: ``dtctl analyze --json`` of such a case does not change).

    Parameters
    ----------
    result : dtctl.analysis.AnalysisResult
    data : dict
    free : sequence of str
        ``dtctl analyze --free`` symbols (the separation intervals).

    Returns
    -------
    dict
    """
    from dtctl.observe.setup import has_observer_blocks

    case = getattr(result, "case", None)
    if case is None or not has_observer_blocks(case):
        return data
    loops = case_observer_loops(case, result, free=free)
    return {**data, "observer_loops": loops} if loops else data
