"""Closed-loop runs of a case with several inputs, on the numpy batch backend (issue 17; docs/mimo.md).

The components are the one definition of :mod:`dtctl.sim.step`: the plant
steps (``discrete_step``, ``rk4_step``), multi-output RLS (``rls_update``,
eqs 2.8-2.9 with a vector Y), the divergence guard and running maxima
(``within_bound``, ``running_max``) of the ``loop`` helper's package, and the
m-input laws of :mod:`dtctl.sim.step.mimo_law`.  They are bound here to
numpy (batch-last arrays) over the case's MIMO model functions, whose input
argument ``u`` is the vector (m,) of inputs instead of a scalar (the step
functions pass ``u`` through untouched, so the plant steps serve unchanged).
This module only sequences the calls and keeps the bookkeeping; the setup
(:func:`prepare_mimo`) and the metrics (:func:`mimo_result`) serve the numba
kernel of :mod:`dtctl.sim.mimo_kernel` too.  A dynamically extended case runs
its extended model (the delayed inputs are states).

Controllers: ``nominal`` (decoupling law with the parameters' values),
``adaptive`` (certainty equivalence with RLS estimates), ``pd`` (per joint).
Plants: ``discrete`` (the case's discrete map) and ``zoh`` (the continuous
model, RK4 behind a zero-order hold).

Long runs in bounded memory (issue 13 item 6): both engines evaluate the
references one window of :data:`REFERENCE_WINDOW` steps at a time
(:func:`reference_windows`), compute the metrics online
(:mod:`dtctl.sim.step.mimo_metrics`: the running maxima that ``nanmax`` over
the recorded trajectories gave) and record the signals at k = 0, N, 2N, ...
only when ``record_every`` is N, so a decimated run holds its recorded rows
and one window, whatever the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy

from dtctl.numeric.compile import lambdify_rows

from dtctl.sim.step.constants import DECOUPLING_RCOND, DIVERGENCE_BOUND, REFERENCE_WINDOW, RK4_SUBSTEPS, steady_state_start

__all__ = ["DECOUPLING_RCOND", "REFERENCE_WINDOW", "MimoCompiled", "MimoRun", "MimoSetup", "compile_mimo", "mimo_backend", "mimo_result",
           "mimo_step_functions", "prepare_mimo", "reference_functions", "reference_table", "reference_windows", "simulate_mimo"]



@dataclass(frozen=True)
class MimoCompiled:
    """Numeric functions of a MIMO case (batch-vectorized, from :func:`dtctl.numeric.compile.lambdify_rows`).

    Attributes
    ----------
    n, m : int
    degrees : ndarray of int, shape (m,)
    value_symbols : tuple of sympy.Symbol
        Order of the values vector.
    unknown_index : ndarray of int, shape (p,)
    nominal_values : ndarray, shape (V,)
    functions : dict
        ``map``, ``rhs`` (continuous cases), ``xi``, ``law``, ``output``,
        ``observation``, ``regressor`` (when the case has one).
    regressor_rows : int
        r, the rows of Y.
    period : float
        The sampling period (design default) or 1 for a discrete case.
    built : dict
        The compiled kernel once built (``"kernel"``), owned by this object.
    """

    n: int
    m: int
    degrees: np.ndarray
    value_symbols: tuple
    unknown_index: np.ndarray
    nominal_values: np.ndarray
    functions: dict
    regressor_rows: int
    period: float
    built: dict = field(default_factory=dict, repr=False, compare=False)
    """Objects built from these functions and kept as long as they are (the numba kernel, :mod:`dtctl.sim.mimo_kernel`)."""


def compile_mimo(analysis) -> MimoCompiled:
    """Compile the model functions of a MIMO analysis (``dtctl.mimo_analysis.analyze_mimo``).

    Parameters
    ----------
    analysis : MimoAnalysisResult
        Of a case with a vector relative degree and y(k+g) affine in u.  A dynamically extended
        case compiles its extended model (``analysis.model``: the delayed inputs are the states
        ``z<i>_<input>``, z(k+1) = the new input, which the law drives): a discrete map.

    Returns
    -------
    MimoCompiled

    Raises
    ------
    ValueError
        When the case is not affine in the inputs.
    """
    model = analysis.model
    if analysis.decoupling is None or not analysis.decoupling.affine:
        raise ValueError("the decoupling law needs y(k+g) affine in the inputs")
    values = (*model.parameters, *model.constants, *model.design)
    x, u = tuple(model.states), tuple(model.inputs)
    dec = analysis.decoupling
    functions = {
        "map": lambdify_rows((*x, *u, *values), list(model.f)),
        "xi": lambdify_rows((*x, *values), list(analysis.degree.flat_xi)),
        "law": lambdify_rows((*x, *values), [*dec.A, *dec.matrix]),
        "output": lambdify_rows((*x, *values), list(model.controlled)),
    }
    if model.continuous_rhs is not None:
        functions["rhs"] = lambdify_rows((*x, *u, *values), list(model.continuous_rhs))
    rows = 0
    if analysis.regressor is not None:
        reg = analysis.regressor
        nxt = tuple(reg.next_symbols)
        functions["observation"] = lambdify_rows((*x, *u, *nxt, *values), list(reg.observation))
        functions["regressor"] = lambdify_rows((*x, *u, *nxt, *values), list(reg.matrix))  # row-major r x p
        rows = reg.observation.rows
    index = {s: i for i, s in enumerate(values)}
    period = 1.0 if model.period is None else float(sympy.sympify(model.period, strict=True).xreplace(model.values))  # safe: sympy object
    return MimoCompiled(
        n=model.n,
        m=model.m,
        degrees=np.array(analysis.degree.degrees, dtype=np.int64),
        value_symbols=values,
        unknown_index=np.array([index[s] for s in model.unknown], dtype=np.int64),
        nominal_values=np.array([float(model.values[s]) for s in values]),
        functions=functions,
        regressor_rows=rows,
        period=period,
    )


def _model_functions(functions: dict) -> dict:
    """``model_*(x, u, x_next, values, out)`` on batch-last arrays, ``u`` of shape (m, B)."""

    def writer(fn, kind):
        if kind == "input":
            return lambda x, u, x_next, values, out: _write(out, fn(*x, *u, *values))
        if kind == "state":
            return lambda x, u, x_next, values, out: _write(out, fn(*x, *values))
        return lambda x, u, x_next, values, out: _write(out, fn(*x, *u, *x_next, *values))

    kinds = {"map": "input", "rhs": "input", "xi": "state", "law": "state", "output": "state", "observation": "transition", "regressor": "transition"}
    return {f"model_{name}": writer(fn, kinds[name]) for name, fn in functions.items()}


def _write(out, rows):
    out[...] = np.moveaxis(rows, -1, 0).reshape(out.shape)


def mimo_backend(compiled: MimoCompiled, dtype=np.float64):
    """The step functions (loop's package and :mod:`dtctl.sim.step.mimo_law`) bound to numpy over the case.

    Parameters
    ----------
    compiled : MimoCompiled
    dtype : numpy float type

    Returns
    -------
    types.SimpleNamespace
    """
    from dtctl.sim.step.lang import bind, numpy_namespace

    space = {**numpy_namespace(dtype), "DECOUPLING_RCOND": DECOUPLING_RCOND, **_model_functions(compiled.functions)}
    return bind(mimo_step_functions(), space)


def mimo_step_functions() -> tuple:
    """The components of the MIMO loop (:mod:`dtctl.sim.step`), the one list every backend binds.

    Returns
    -------
    tuple of function
    """
    from dtctl.sim.step import estimators, metrics, mimo_estimators, mimo_law, mimo_metrics, plants

    return (
        mimo_law.mimo_external_input,
        mimo_law.decoupling_input,
        mimo_law.joint_pd_input,
        estimators.spd_solve,
        estimators.rls_update,
        mimo_estimators.mimo_projection_update,
        plants.discrete_step,
        plants.rk4_step,
        metrics.running_max,
        metrics.within_bound,
        mimo_metrics.running_nanmax,
        mimo_metrics.tracking_errors,
        mimo_metrics.input_maxima,
    )


@dataclass(frozen=True)
class MimoRun:
    """The result of :func:`simulate_mimo` (batch-last: B runs).

    The signals are recorded at k = 0, N, 2N, ... (``record_every`` N; 1: every sample):
    R = K // N + 1 rows of the samples k <= K, and R_u = ceil(K / N) rows of the steps k < K.
    The metrics are over every sample whatever N (computed online).

    Attributes
    ----------
    y, ym : ndarray, shape (R, m, B)
        Outputs and references.
    x : ndarray, shape (R, n, B)
        States (a run stopped by the divergence guard keeps its last finite state).
    u : ndarray, shape (R_u, m, B)
        NaN from the step a run was stopped at.
    theta : ndarray, shape (R, p, B)
        Estimates (constant for nominal and PD).
    held : ndarray of bool, shape (R_u, B)
    stable : ndarray of bool, shape (B,)
    unstable_at : ndarray of int, shape (B,)
        The step a run was stopped at, -1 when stable.
    max_error, steady_state_error : ndarray, shape (m, B)
        Per output: max over k = 0..K of |y - y_m| (and over the steady window).
    max_input : ndarray, shape (m, B)
        Per input: max |u| over the steps the run is alive.
    estimation_error : ndarray, shape (B,)
        Final ||theta_hat - theta|| (NaN without an estimator).
    held_steps : ndarray of int, shape (B,)
        Steps whose input was held (every step, not only the recorded ones).
    final_theta : ndarray, shape (p, B)
        The estimates after the last step (``theta[-1]`` when K is a multiple of N).
    record_every : int
        N.
    """

    y: np.ndarray
    ym: np.ndarray
    x: np.ndarray
    u: np.ndarray
    theta: np.ndarray
    held: np.ndarray
    stable: np.ndarray
    unstable_at: np.ndarray
    max_error: np.ndarray
    steady_state_error: np.ndarray
    max_input: np.ndarray
    estimation_error: np.ndarray
    held_steps: np.ndarray
    final_theta: np.ndarray
    record_every: int = 1


def reference_functions(references, period: float) -> tuple:
    """One function ``k -> y_m,i(k)`` (float64, elementwise in the integer samples k) per output.

    Parameters
    ----------
    references : sequence
        One per output: a ``ReferenceSpec`` (:func:`dtctl.sim.reference.make_reference`) or a
        callable of the integer sample array.
    period : float

    Returns
    -------
    tuple of callable
    """
    from dtctl.sim.reference import make_reference

    out = []
    for ref in references:
        function = ref if callable(ref) else make_reference(ref, period).values
        out.append(lambda k, function=function: np.asarray(function(k), dtype=float))
    return tuple(out)


def reference_windows(steps: int, window: int, max_degree: int):
    """The windows of steps of the MIMO engines and the reference samples each reads.

    Parameters
    ----------
    steps : int
        The horizon: samples k = 0, ..., steps.
    window : int
        Steps per window (>= 1).
    max_degree : int
        The largest relative degree: the law at step k reads y_m(k), ..., y_m(k + g_i).

    Yields
    ------
    start, stop : int
        The window's samples ``start <= k < stop`` (``stop <= steps + 1``).
    length : int
        ``stop - start + max_degree``: its table holds y_m(start), ..., y_m(stop - 1 + max g),
        at most y_m(steps + max g) (the horizon's table of before).
    """
    for start in range(0, steps + 1, window):
        stop = min(start + window, steps + 1)
        yield start, stop, stop - start + max_degree


def reference_table(references, steps: int, degrees, period: float) -> np.ndarray:
    """y_m,i(k) for k = 0 .. steps + max g, one row per output: shape (m, steps + max g + 1).

    Parameters
    ----------
    references : sequence
        One per output: a ``ReferenceSpec`` (:func:`dtctl.sim.reference.make_reference`) or a
        callable of the integer sample array.
    steps : int
    degrees : sequence of int
    period : float

    Returns
    -------
    ndarray
    """
    k = np.arange(steps + int(max(degrees)) + 1)
    return np.stack([function(k) for function in reference_functions(references, period)])


def simulate_mimo(
    compiled: MimoCompiled,
    alpha,
    references,
    steps: int,
    controller: str = "nominal",
    plant: str = "discrete",
    truth=None,
    initial=None,
    x0=None,
    P0=100.0,
    R=1.0,
    kp=None,
    kd=None,
    substeps: int = RK4_SUBSTEPS,
    bound: float = DIVERGENCE_BOUND,
    controller_values=None,
    period: float | None = None,
    progress=None,
    estimator: str = "rls",
    gain: float = 1.0,
    offset: float = 1.0,
    record_every: int = 1,
    window: int | None = None,
) -> MimoRun:
    """Run the MIMO closed loop for a batch of B runs (numpy backend).

    Parameters
    ----------
    compiled : MimoCompiled
    alpha : sequence of sequence of float
        Tracking polynomial coefficients per output (``TrackingDesign.alpha``).
    references : sequence
        One reference per output (see :func:`reference_table`).
    steps : int
    controller : {"nominal", "adaptive", "pd"}
    plant : {"discrete", "zoh"}
    truth : ndarray, shape (V,) or (V, B), optional
        The plant's values (default: the nominal values).
    initial : ndarray, shape (p,) or (p, B), optional
        Initial estimates (adaptive; default: the nominal values).
    x0 : ndarray, shape (n,) or (n, B), optional
        Initial state (default 0).
    P0, R : float or array_like
        RLS initial covariance and output weight: a positive number (times the identity) or an SPD
        matrix, (p, p) and (r, r) (checked by :func:`dtctl.sim.estimators.rls_init` and ``rls_weight``).
    kp, kd : array_like, shape (m,) or (m, B)
        PD gains per joint (one column per run: a sweep over gains in one call).
    substeps : int
        RK4 steps per period for ``plant="zoh"``.
    bound : float
        Divergence bound on |x| and |u|.
    controller_values : ndarray, shape (V,) or (V, B), optional
        The values the law uses (default: the nominal values), one set for every run or one column
        per run (a sweep over design symbols in one call); the adaptive
        controller replaces the unknown ones by its estimates.
    period : float, optional
        The sampling period of the references and the zoh plant (default
        ``compiled.period``; give it when the values' T is not the default).
    progress : callable, optional
        ``progress(k)`` after every step.
    estimator : {"rls", "projection"}
        The adaptive controller's estimator: multi-output RLS (eqs 2.8-2.9) or
        the multi-output normalized projection (eq 5.14,
        :mod:`dtctl.sim.step.mimo_estimators`) with ``gain`` a and ``offset`` c.
    gain, offset : float
        a in (0, 2) and c > 0 of the projection.
    record_every : int
        Record the signals at k = 0, N, 2N, ... only (N >= 1; 1: every sample): the run then
        holds K / N rows, not K.  The metrics are over every sample either way.
    window : int, optional
        Steps per reference window (default :data:`REFERENCE_WINDOW`); the result does not
        depend on it (tests/test_mimo_windows.py).

    Returns
    -------
    MimoRun
    """
    setup = prepare_mimo(compiled, alpha, references, steps, controller=controller, plant=plant, truth=truth, initial=initial, x0=x0,
                         P0=P0, R=R, kp=kp, kd=kd, substeps=substeps, bound=bound, controller_values=controller_values, period=period,
                         estimator=estimator, gain=gain, offset=offset, record_every=record_every)
    return _numpy_loop(compiled, setup, progress, window)


@dataclass(frozen=True)
class MimoSetup:
    """The checked arguments of a MIMO run as arrays (batch-last), shared by the numpy and numba drivers.

    Attributes
    ----------
    n, m, p, r, B, steps, total_g : int
        States, inputs, unknowns, regressor rows, runs, samples, sum of the relative degrees.
    controller, plant, estimator : str
    degrees : ndarray of int, shape (m,)
    unknown : ndarray of int, shape (p,)
    plant_values, controller_values : ndarray, shape (V, B)
        The plant's values and the law's (the unknown rows replaced by the estimates at every step).
    x0 : ndarray, shape (n, B)
    theta0 : ndarray, shape (p, B)
    P0 : ndarray, shape (p, p, B)
    R : ndarray, shape (r, r)
    alpha : ndarray, shape (sum g,)
        The tracking coefficients, output by output.
    references : tuple of callable
        y_m,i(k) per output (:func:`reference_functions`); :meth:`reference_window` evaluates them.
    kp, kd : ndarray, shape (m, B)
        PD gains per joint and run.
    period, h, bound, gain, offset : float
        T, the RK4 step T / substeps, the divergence bound, the projection's a and c.
    substeps : int
    record_every : int
        Record the signals at k = 0, N, 2N, ... (N >= 1).
    """

    n: int
    m: int
    p: int
    r: int
    B: int
    steps: int
    total_g: int
    controller: str
    plant: str
    estimator: str
    degrees: np.ndarray
    unknown: np.ndarray
    plant_values: np.ndarray
    controller_values: np.ndarray
    x0: np.ndarray
    theta0: np.ndarray
    P0: np.ndarray
    R: np.ndarray
    alpha: np.ndarray
    references: tuple
    kp: np.ndarray
    kd: np.ndarray
    period: float
    h: float
    bound: float
    gain: float
    offset: float
    substeps: int
    record_every: int = 1

    def reference_window(self, start: int, length: int) -> np.ndarray:
        """y_m,i(start), ..., y_m,i(start + length - 1) per output: shape (m, length), C-contiguous float64.

        The references are elementwise in k, so a window's columns are those of one table over
        the horizon (:func:`reference_table`) bit for bit.
        """
        k = np.arange(start, start + length)
        table = np.empty((self.m, length))
        for i, function in enumerate(self.references):
            table[i] = function(k)
        return table

    def recorded_rows(self) -> tuple[int, int]:
        """(rows of the samples k <= K, rows of the steps k < K) recorded at k = 0, N, 2N, ..."""
        every = self.record_every
        return self.steps // every + 1, -(-self.steps // every)

    def reference_recorder(self):
        """``(ym (R, m), record(table, start, stop))``: the recorded y_m, filled from each window's table."""
        every = self.record_every
        ym = np.full((self.recorded_rows()[0], self.m), np.nan)

        def record(table, start, stop):
            ks = np.arange(-(-start // every) * every, stop, every)
            ym[ks // every] = table[:, ks - start].T

        return ym, record


def prepare_mimo(compiled: MimoCompiled, alpha, references, steps: int, *, controller="nominal", plant="discrete", truth=None, initial=None,
                 x0=None, P0=100.0, R=1.0, kp=None, kd=None, substeps=RK4_SUBSTEPS, bound=DIVERGENCE_BOUND, controller_values=None,
                 period=None, estimator="rls", gain=1.0, offset=1.0, record_every=1) -> MimoSetup:
    """Check the arguments of :func:`simulate_mimo` and build its arrays.

    Parameters
    ----------
    compiled, alpha, references, steps, controller, plant, truth, initial, x0, P0, R, kp, kd, substeps, bound, controller_values, period, estimator, gain, offset, record_every
        As :func:`simulate_mimo`.

    Returns
    -------
    MimoSetup

    Raises
    ------
    ValueError
        An unknown controller, plant or estimator, a zoh plant on a discrete case, an adaptive
        controller without regressor, projection settings outside eq 5.24, PD without gains, a P0 or R
        that is not a positive number or an SPD matrix of the right size, a negative horizon, or
        ``record_every < 1``.
    """
    if int(steps) < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    if int(record_every) < 1:
        raise ValueError(f"record_every must be >= 1, got {record_every}")
    if controller not in ("nominal", "adaptive", "pd"):
        raise ValueError(f"controller must be nominal, adaptive or pd, found {controller!r}")
    if plant not in ("discrete", "zoh"):
        raise ValueError(f"plant must be discrete or zoh, found {plant!r}")
    if plant == "zoh" and "rhs" not in compiled.functions:
        raise ValueError("plant zoh needs a continuous case")
    if controller == "adaptive" and "regressor" not in compiled.functions:
        raise ValueError("the adaptive controller needs a regressor (unknown parameters the model is linear in)")
    if estimator not in ("rls", "projection"):
        raise ValueError(f"estimator must be rls or projection, found {estimator!r}")
    if estimator == "projection" and not (0.0 < gain < 2.0 and offset > 0.0):
        raise ValueError(f"the projection needs 0 < gain < 2 and offset > 0 (eq 5.24), found {gain}, {offset}")
    if controller == "pd" and (kp is None or kd is None):
        raise ValueError("the pd controller needs kp and kd")
    n, m, degrees = compiled.n, compiled.m, compiled.degrees
    if len(references) != m:
        raise ValueError(f"one reference per output: {m} needed, found {len(references)}")
    V = compiled.nominal_values.size
    unknown = compiled.unknown_index
    p = unknown.size
    truth = np.asarray(compiled.nominal_values if truth is None else truth, dtype=float)
    B = truth.shape[1] if truth.ndim == 2 else 1
    if x0 is not None and np.ndim(x0) == 2:
        B = max(B, np.shape(x0)[1])
    if initial is not None and np.ndim(initial) == 2:
        B = max(B, np.shape(initial)[1])
    for per_run in (controller_values, kp, kd):  # one set per run (a sweep over design symbols or gains: one call per batch)
        if per_run is not None and np.ndim(per_run) == 2:
            B = max(B, np.shape(per_run)[1])
    plant_values = np.broadcast_to(truth.reshape(V, -1) if truth.ndim == 2 else truth.reshape(V, 1), (V, B)).copy()  # V may be 0
    x = np.zeros((n, B)) if x0 is None else np.broadcast_to(np.asarray(x0, dtype=float).reshape(n, -1), (n, B)).copy()
    base = np.asarray(compiled.nominal_values if controller_values is None else controller_values, dtype=float)
    cv = np.broadcast_to(base if base.ndim == 2 else base.reshape(V, 1), (V, B)).copy()  # V may be 0
    theta = cv[unknown].copy()
    if initial is not None and controller == "adaptive":
        theta = np.broadcast_to(np.asarray(initial, dtype=float).reshape(p, -1), (p, B)).copy()
    period = compiled.period if period is None else float(period)
    total_g = int(degrees.sum())
    flat_alpha = np.concatenate([np.asarray(a, dtype=float) for a in alpha])
    if flat_alpha.shape != (total_g,):
        raise ValueError(f"alpha must give g_i coefficients per output ({total_g} in all), found {flat_alpha.size}")
    r = compiled.regressor_rows
    P_batch = np.broadcast_to(np.eye(p).reshape(p, p, 1), (p, p, B)).copy()
    R_matrix = np.eye(r) if r else np.zeros((0, 0))
    if controller == "adaptive" and estimator == "rls" and p and r:
        from dtctl.sim.estimators import rls_init, rls_weight

        P_batch = np.ascontiguousarray(np.moveaxis(rls_init(np.zeros(p), P0, B).P, 0, -1))  # a number: P0 I; or an SPD (p, p) matrix
        R_matrix = rls_weight(R, r).matrix
    return MimoSetup(
        n=n, m=m, p=p, r=r, B=B, steps=int(steps), total_g=total_g, controller=controller, plant=plant, estimator=estimator,
        degrees=np.asarray(degrees, dtype=np.int64), unknown=np.asarray(unknown, dtype=np.int64), plant_values=plant_values,
        controller_values=cv, x0=x, theta0=theta, P0=P_batch, R=R_matrix, alpha=flat_alpha, references=reference_functions(references, period),
        kp=_per_run(kp, m, B), kd=_per_run(kd, m, B),
        period=period, h=period / substeps, bound=float(bound), gain=float(gain), offset=float(offset), substeps=int(substeps),
        record_every=int(record_every),
    )


def _per_run(gains, m: int, B: int) -> np.ndarray:
    """PD gains as (m, B): one vector for every run, or one column per run (zeros when not given)."""
    array = np.zeros(m) if gains is None else np.asarray(gains, dtype=float)
    return np.broadcast_to(array if array.ndim == 2 else array.reshape(m, 1), (m, B)).copy()


def _numpy_loop(compiled: MimoCompiled, setup: MimoSetup, progress=None, window: int | None = None) -> MimoRun:
    """The loop over steps on the numpy backend (every run of the batch in each array operation), window by window."""
    be = mimo_backend(compiled)
    n, m, p, r, B, steps, total_g = setup.n, setup.m, setup.p, setup.r, setup.B, setup.steps, setup.total_g
    degrees, unknown, controller = setup.degrees, setup.unknown, setup.controller
    plant_values, x, theta, P, cv = setup.plant_values, setup.x0.copy(), setup.theta0.copy(), setup.P0.copy(), setup.controller_values.copy()
    flat_alpha = setup.alpha.reshape(total_g, 1)
    window = _window(window)
    work = {
        "xi": np.zeros((total_g, B)), "ad": np.zeros((m + m * m, B)), "v": np.zeros((m, B)), "N": np.zeros((m, m, B)),
        "w": np.zeros((m, 1, B)), "held": np.zeros((1, B), dtype=bool), "y": np.zeros((m, B)), "err": np.zeros((m, B)),
        "xn": np.zeros((n, B)), "xs": np.zeros((n, B)), "k1": np.zeros((n, B)), "k2": np.zeros((n, B)),
        "k3": np.zeros((n, B)), "k4": np.zeros((n, B)), "psi": np.zeros((r * p, B)), "Y": np.zeros((r, B)),
        "P_psi": np.zeros((p, r, B)), "S": np.zeros((r, r, B)), "M": np.zeros((r, 1 + p, B)),
    }
    u = np.zeros((m, B))
    u_prev = np.zeros((m, B))
    ym_flat = np.zeros((total_g + m, B))
    every = setup.record_every
    rows, input_rows = setup.recorded_rows()
    ys = np.full((rows, m, B), np.nan)
    us = np.full((input_rows, m, B), np.nan)
    thetas = np.full((rows, p, B), np.nan)
    xs = np.full((rows, n, B), np.nan)
    helds = np.zeros((input_rows, B), dtype=bool)
    ym, record_reference = setup.reference_recorder()
    metrics = _Metrics.empty(m, B)
    steady_from = steady_state_start(steps)
    alive = np.ones(B, dtype=bool)
    unstable_at = np.full(B, -1)
    with np.errstate(all="ignore"):
        for start, stop, length in reference_windows(steps, window, int(degrees.max(initial=0))):
            table = setup.reference_window(start, length)
            record_reference(table, start, stop)
            for k in range(start, stop):
                c = k - start  # the window's column of y_m(k)
                cv[unknown] = theta
                _output(compiled, x, plant_values, work["y"])
                be.tracking_errors(work["y"], table[:, c, None], m, k >= steady_from, metrics.max_error, metrics.steady_error)
                recording = k % every == 0
                at = k // every
                if recording:
                    ys[at] = work["y"]
                    thetas[at] = theta
                    xs[at] = x
                if k == steps:
                    break
                at_ym = 0  # not ``offset``: that is the projection's c
                for i in range(m):
                    g = int(degrees[i])
                    ym_flat[at_ym : at_ym + g + 1] = table[i, c : c + g + 1, None]
                    at_ym += g + 1
                if controller == "pd":
                    be.joint_pd_input(x, table[:, c, None], cv, work["err"], k == 0, setup.kp, setup.kd, setup.period, m, work["y"], work["err"], u)
                    work["held"][0] = False
                else:
                    be.decoupling_input(x, ym_flat, cv, flat_alpha, u_prev, degrees, m, work["xi"], work["ad"], work["v"], work["N"], work["w"], u, work["held"])
                if setup.plant == "discrete":
                    be.discrete_step(x, u, plant_values, work["xn"])
                else:
                    be.rk4_step(x, u, plant_values, setup.h, setup.substeps, n, work["xn"], work["xs"], work["k1"], work["k2"], work["k3"], work["k4"])
                ok = np.ones(B, dtype=bool)
                for j in range(m):
                    ok = ok & be.within_bound(work["xn"], n, u[j], setup.bound)
                newly = alive & ~ok
                unstable_at[newly] = k
                alive = alive & ok
                if controller == "adaptive":
                    fn = compiled.functions
                    work["psi"][...] = np.moveaxis(fn["regressor"](*x, *u, *work["xn"], *cv), -1, 0).reshape(r * p, B)
                    work["Y"][...] = np.moveaxis(fn["observation"](*x, *u, *work["xn"], *cv), -1, 0).reshape(r, B)
                    if setup.estimator == "rls":
                        be.rls_update(theta, P, work["psi"], work["Y"], setup.R, p, r, work["P_psi"], work["S"], work["M"], alive)
                    else:
                        be.mimo_projection_update(theta, work["psi"], work["Y"], setup.gain, setup.offset, p, r, work["M"][:, 0], alive)
                be.input_maxima(u, m, alive, metrics.max_input)
                held = work["held"][0] & alive
                metrics.held_steps[:] += held
                if recording:
                    us[at] = np.where(alive, u, np.nan)
                    helds[at] = held
                x = np.where(alive, work["xn"], x)
                u_prev = np.where(alive, u, u_prev)
                if progress is not None:
                    progress(k + 1)
    return mimo_result(setup, ys, xs, us, thetas, helds, ym, alive, unstable_at, metrics, theta)


def _window(window) -> int:
    """The steps per reference window (default :data:`REFERENCE_WINDOW`), checked."""
    window = REFERENCE_WINDOW if window is None else int(window)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    return window


@dataclass(frozen=True)
class _Metrics:
    """The online metrics of B runs (updated in place by both engines; batch-last as the numpy loop's arrays)."""

    max_error: np.ndarray
    steady_error: np.ndarray
    max_input: np.ndarray
    held_steps: np.ndarray

    @classmethod
    def empty(cls, m: int, B: int) -> "_Metrics":
        """NaN maxima (nanmax of no sample) and no held step."""
        return cls(np.full((m, B), np.nan), np.full((m, B), np.nan), np.full((m, B), np.nan), np.zeros(B, dtype=np.int64))


def mimo_result(setup: MimoSetup, ys, xs, us, thetas, helds, ym, alive, unstable_at, metrics, theta) -> MimoRun:
    """The :class:`MimoRun` of the recorded trajectories (batch-last), the online metrics and the runs' fates, as both drivers assemble it.

    Parameters
    ----------
    setup : MimoSetup
    ys : ndarray, shape (R, m, B)
    xs : ndarray, shape (R, n, B)
    us : ndarray, shape (R_u, m, B)
        NaN once a run is stopped.
    thetas : ndarray, shape (R, p, B)
    helds : ndarray of bool, shape (R_u, B)
    ym : ndarray, shape (R, m)
        The recorded references.
    alive : ndarray of bool, shape (B,)
    unstable_at : ndarray of int, shape (B,)
    metrics : _Metrics
        max |e| per output (and over the steady window), max |u| per input, held steps.
    theta : ndarray, shape (p, B)
        The final estimates.

    Returns
    -------
    MimoRun
    """
    B = setup.B
    with np.errstate(all="ignore"):
        true_theta = setup.plant_values[setup.unknown]
        est = np.linalg.norm(theta - true_theta, axis=0) if setup.controller == "adaptive" else np.full(B, np.nan)
    return MimoRun(
        y=ys, ym=ym[:, :, None] * np.ones((1, 1, B)), x=xs, u=us, theta=thetas, held=helds, stable=alive, unstable_at=unstable_at,
        max_error=metrics.max_error, steady_state_error=metrics.steady_error, max_input=metrics.max_input, estimation_error=est,
        held_steps=metrics.held_steps, final_theta=theta, record_every=setup.record_every,
    )


def _output(compiled: MimoCompiled, x, values, out) -> None:
    """The true outputs y = h(x) at the plant's values (for the metrics)."""
    _write(out, compiled.functions["output"](*x, *values))
