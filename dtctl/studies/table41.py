"""Thesis Table 4.1: the one-mode adaptive design applied to plants with m = 1, 2, 3 modes.

The tools of ``docs/table4.1.md`` and ``tests/test_table41.py``:

* :func:`controller_case_yaml` - ``cases/flexlink-m1.yaml``: the
  builder's one-mode case with the table's runs (its plants are the
  builder's ``flexlink-m2.yaml`` and ``flexlink-m3.yaml``, by ``plant_case``);
* :func:`table_metrics` - the rows of the table from one recorded run;
* :func:`scan` - closed-loop runs over a grid of sampling periods T and
  output re-definitions beta1 with the batch engine (the last row of the
  table, "conditions for closed-loop instability");
* :func:`closed_loop_at_rest` - the independent small-signal explanation: the
  controller's law linearized at rest (y_m = 0, the estimate at the true
  payload, which is where the estimator rests) closed around the m-mode plant
  linearized at its equilibrium and held over each period (exact ZOH by the
  matrix exponential) or discretized by forward Euler.  Both linearizations
  are exact derivatives (:class:`dtctl.symbolic.exact.ExactPoint`), not finite
  differences of the engine's compiled functions, so they check the engine
  rather than repeat it.

Notation: the controller's case has states x1 = q, x2 = q', x3 = delta1,
x4 = delta1' (the plant's first four states, by name); e1 = y - y_m with the
plant's re-defined output y = x1 + beta1 x3; e_t = y_t - y_m with the plant's
tip output y_t = x1 + w(L)/L (every mode); eta = the controller's internal
coordinates (eta1 = x3, eta2 = x4 - c1 x2) evaluated on the plant's states.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg
import sympy

from dtctl.symbolic.exact import ExactPoint

__all__ = [
    "CONTROLLER_NAME",
    "LinearLoop",
    "LinearPlant",
    "ScanResult",
    "closed_loop_at_rest",
    "controller_case_yaml",
    "first_crossing",
    "law_gain",
    "linear_plant",
    "scan",
    "table_metrics",
    "zero_dynamics_radius",
    "zoh_matrices",
]


def _exact_point(model, values: dict) -> dict:
    """Every valued symbol and the equilibrium as exact rationals (floats at their binary value)."""
    point = {s: sympy.Rational(float(v)) for s, v in values.items()}
    point.update({x: sympy.Rational(float(v)) for x, v in zip(model.states, model.equilibrium)})
    point[model.input] = sympy.Integer(0)
    return point


def _values(model, overrides: dict) -> dict:
    """The case's values with ``overrides`` (name -> value) for the symbols it has."""
    values = dict(model.values)
    for symbol in values:
        if symbol.name in overrides:
            values[symbol] = float(overrides[symbol.name])
    return values


@dataclass(frozen=True)
class LinearPlant:
    """dx/dt = Ac x + Bc u: a continuous plant linearized at its equilibrium (input 0).

    Attributes
    ----------
    Ac : ndarray, shape (n, n)
    Bc : ndarray, shape (n, 1)
    state_names : tuple of str, length n
    """

    Ac: np.ndarray
    Bc: np.ndarray
    state_names: tuple


def linear_plant(case, overrides: dict | None = None) -> LinearPlant:
    """The continuous model of ``case`` linearized at its equilibrium, by exact differentiation.

    Parameters
    ----------
    case : dtctl.case.loader.Case
        A continuous case.
    overrides : dict, optional
        Name -> value of parameters or design symbols (e.g. ``{"ML": 0.5}``).

    Returns
    -------
    LinearPlant
    """
    model = case.model
    if model.continuous_rhs is None:
        raise ValueError(f"{case.name} is not a continuous case")
    point = _exact_point(model, _values(model, overrides or {}))
    variables = (*model.states, model.input)
    exact = ExactPoint(point, variables, ())
    rows = np.array([[float(d) for d in exact.gradient(e)] for e in model.continuous_rhs])
    n = model.n
    return LinearPlant(rows[:, :n], rows[:, n:], tuple(s.name for s in model.states))


def zoh_matrices(Ac: np.ndarray, Bc: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization: Ad = e^(Ac T), Bd = int_0^T e^(Ac s) ds Bc.

    Parameters
    ----------
    Ac : ndarray, shape (n, n)
    Bc : ndarray, shape (n, 1)
    T : float

    Returns
    -------
    Ad : ndarray, shape (n, n)
    Bd : ndarray, shape (n, 1)
    """
    n = Ac.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = Ac
    block[:n, n:] = Bc
    exponential = scipy.linalg.expm(block * T)
    return exponential[:n, :n], exponential[:n, n:]


def law_gain(analysis, overrides: dict | None = None) -> np.ndarray:
    """du/dx of the linearizing law at rest: u = (v - A(x))/B(x), v = -alpha1 y(k+1) - alpha2 y(k) (y_m = 0).

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
        Of the controller's case (affine, g = len(alpha)).
    overrides : dict, optional
        Name -> value: the estimate (e.g. ``{"ML": 0.5}``) and the design values.

    Returns
    -------
    ndarray, shape (n,)
        K with u = K x to first order.
    """
    form = analysis.form
    if form is None or not form.affine:
        raise ValueError("the law is linearized for affine normal forms y(k+g) = A + B u only")
    model = analysis.model
    point = _exact_point(model, _values(model, overrides or {}))
    exact = ExactPoint(point, model.states, ())
    alpha = np.asarray(analysis.tracking.alpha, dtype=float)
    g = form.g
    if abs(float(exact.value(form.A))) > 1e-12:
        raise ValueError("A(x) does not vanish at the equilibrium: the law is not at rest there")
    gain = np.zeros(model.n)
    for i in range(1, g + 1):  # v = sum alpha_i (y_m(k+g-i) - xi_(g-i)), y_m = 0
        gain -= alpha[i - 1] * np.array([float(d) for d in exact.gradient(form.xi[g - i])])
    gain -= np.array([float(d) for d in exact.gradient(form.A)])
    return gain / float(exact.value(form.B))


@dataclass(frozen=True)
class LinearLoop:
    """The closed loop at rest: x_p(k+1) = (Ad + Bd K S) x_p(k).

    Attributes
    ----------
    matrix : ndarray, shape (n_p, n_p)
    eigenvalues : ndarray of complex, shape (n_p,)
    spectral_radius : float
    """

    matrix: np.ndarray = field(repr=False)
    eigenvalues: np.ndarray
    spectral_radius: float

    def to_dict(self) -> dict:
        """``{eigenvalues: [[re, im], ...], spectral_radius}``."""
        return {
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "spectral_radius": self.spectral_radius,
        }


def closed_loop_at_rest(
    controller,
    plant_case,
    T: float,
    beta1: float,
    ML: float | None = None,
    plant: str = "zoh",
    estimate: float | None = None,
    overrides: dict | None = None,
) -> LinearLoop:
    """The controller's linearized law closed around the plant linearized at rest.

    Parameters
    ----------
    controller : dtctl.analysis.AnalysisResult
        The controller case's analysis (design symbols T and beta1).
    plant_case : dtctl.case.loader.Case or LinearPlant
        The plant (continuous); it shares the payload ML and the design
        symbols, and its states are matched to the controller's by name.  A
        :class:`LinearPlant` (from :func:`linear_plant` at the same ML and overrides) saves
        linearizing it again in a scan.
    T, beta1 : float
    ML : float, optional
        True payload; default the controller case's value.
    plant : {"zoh", "euler"}
        The plant held over each period (exact), or its forward-Euler model.
    estimate : float, optional
        The controller's payload estimate (at rest the estimator has no
        excitation and stays where it is); default the true payload.
    overrides : dict, optional
        Other values for the plant and the law alike, e.g. ``{"Fc": 0.0}``:
        the Coulomb friction's slope at rest (238.5 N m s) gone, as while
        the hub moves and the friction is saturated.

    Returns
    -------
    LinearLoop
    """
    model = controller.model
    ML = model.values[model.symbol("ML")] if ML is None else ML
    overrides = {**(overrides or {}), "T": T, "beta1": beta1, "ML": ML}
    linear = plant_case if isinstance(plant_case, LinearPlant) else linear_plant(plant_case, overrides)
    Ac, Bc = linear.Ac, linear.Bc
    if plant == "zoh":
        Ad, Bd = zoh_matrices(Ac, Bc, T)
    elif plant == "euler":
        Ad, Bd = np.eye(Ac.shape[0]) + T * Ac, T * Bc
    else:
        raise ValueError(f"plant must be 'zoh' or 'euler', found {plant!r}")
    names = list(linear.state_names)
    select = np.zeros((model.n, len(names)))
    for i, s in enumerate(model.states):
        select[i, names.index(s.name)] = 1.0
    gain = law_gain(controller, {**overrides, "ML": ML if estimate is None else estimate})
    matrix = Ad + Bd @ (gain @ select)[None, :]
    eigenvalues = np.linalg.eigvals(matrix)
    return LinearLoop(matrix, eigenvalues, float(np.max(np.abs(eigenvalues))))


def first_crossing(radius, lower: float, upper: float, points: int = 200, tolerance: float = 1e-6) -> float | None:
    """The smallest value in [lower, upper] where ``radius`` reaches 1, to ``tolerance``.

    A grid of ``points`` brackets the first crossing, which bisection refines;
    None when the radius stays below 1 on the grid.

    Parameters
    ----------
    radius : callable
        float -> spectral radius.
    lower, upper : float
    points : int
    tolerance : float

    Returns
    -------
    float or None
    """
    grid = np.linspace(lower, upper, points)
    values = [radius(v) for v in grid]
    if values[0] >= 1.0:
        return float(grid[0])
    for a, b, ra in zip(grid[:-1], grid[1:], values[1:]):
        if ra >= 1.0:
            lo, hi = a, b
            while hi - lo > tolerance:
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if radius(mid) >= 1.0 else (mid, hi)
            return float(hi)
    return None


def zero_dynamics_radius(compiled, overrides: dict) -> float:
    """Spectral radius of a case's zero-dynamics Jacobian (its own Euler design) at the given values.

    Parameters
    ----------
    compiled : dtctl.numeric.compile.CompiledModel
    overrides : dict
        Name -> value (e.g. ``{"T": 0.005, "beta1": 1.0}``).

    Returns
    -------
    float
    """
    values = compiled.nominal_values.copy()
    for i, s in enumerate(compiled.value_symbols):
        if s.name in overrides:
            values[i] = float(overrides[s.name])
    return float(compiled.zero_dynamics_radius(values[None, :])[0])


def table_metrics(result) -> dict:
    """The rows of Table 4.1 from a recorded run (module notation).

    Parameters
    ----------
    result : dtctl.sim.scenario.ScenarioResult
        B = 1, recorded (``simulate``).

    Returns
    -------
    dict
        ``stable``, ``max_e1``, ``max_et``, ``max_u``, ``max_eta1``,
        ``max_eta2``, ``max_x1``, ``max_x3`` (maxima of absolute values over
        the run), ``steady_state_e1`` (max |e1| over the last tenth),
        ``final_estimate`` and ``held_steps``.  Magnitudes are None for a
        diverged run.
    """
    run = result.run_dict()
    trajectories = result.batch.trajectories
    eta = result.eta_trajectory
    stable = run["stable"]

    def peak(values):
        return float(np.nanmax(np.abs(values))) if stable else None

    return {
        "stable": stable,
        "unstable_at": run["unstable_at"],
        "max_e1": run["max_error"],
        "max_et": run["outputs"]["yt"]["max_error"],
        "max_u": run["max_input"],
        "max_eta1": peak(eta[:, 0, 0]),
        "max_eta2": peak(eta[:, 0, 1]),
        "max_x1": peak(trajectories.x[:, 0, 0]),
        "max_x3": peak(trajectories.x[:, 0, 2]),
        "steady_state_e1": run["steady_state_error"],
        "final_estimate": float(trajectories.theta[-1, 0, 0]) if stable else None,
        "held_steps": run["held_steps"],
    }


@dataclass(frozen=True)
class ScanResult:
    """Closed-loop runs over a grid of (T, beta1).

    Attributes
    ----------
    T, beta1 : ndarray, shape (R,)
        The grid, one run per entry.
    stable : ndarray of bool, shape (R,)
        The engine's divergence guard did not fire (|x|, |u| <= 1e6, finite).
    unstable_at : ndarray of int, shape (R,)
        Step of divergence, -1 when stable.
    max_error, steady_state_error, max_input : ndarray, shape (R,)
        max |e1|, max |e1| over the last tenth, max |u| (nan when diverged).
    seconds : float
        Horizon of every run.
    windows : tuple of (float, float)
        Time windows [t0, t1) in seconds.
    window_error : ndarray, shape (R, len(windows))
        max |e1| over each window (nan once diverged).
    """

    T: np.ndarray
    beta1: np.ndarray
    stable: np.ndarray
    unstable_at: np.ndarray
    max_error: np.ndarray
    steady_state_error: np.ndarray
    max_input: np.ndarray
    seconds: float
    windows: tuple = ()
    window_error: np.ndarray | None = None

    def settles(self, ratio: float = 0.7, floor: float = 1e-9) -> np.ndarray:
        """Stable runs whose error still shrinks, or is already negligible.

        Max |e1| over the last window below ``ratio`` times the one before,
        or below ``floor`` (an error at rounding level cannot shrink further).
        A small-signal instability at rest that the friction saturates into a
        limit cycle keeps the ratio near 1 (docs/table4.1.md).

        Parameters
        ----------
        ratio : float
        floor : float
            In the output's unit (rad).

        Returns
        -------
        ndarray of bool, shape (R,)
        """
        if self.window_error is None or self.window_error.shape[1] < 2:
            raise ValueError("settles() needs at least two error windows (scan(..., windows=...))")
        last, before = self.window_error[:, -1], self.window_error[:, -2]
        with np.errstate(invalid="ignore"):
            return self.stable & ((last < ratio * before) | (last < floor))

    def to_dict(self) -> dict:
        """Plain lists, one entry per run."""
        def as_list(a):
            return [None if isinstance(v, float) and not np.isfinite(v) else v for v in np.asarray(a).tolist()]

        return {
            "seconds": self.seconds,
            "T": as_list(self.T),
            "beta1": as_list(self.beta1),
            "stable": as_list(self.stable),
            "unstable_at": as_list(self.unstable_at),
            "max_error": as_list(self.max_error),
            "steady_state_error": as_list(self.steady_state_error),
            "max_input": as_list(self.max_input),
            "windows": [list(w) for w in self.windows],
            "window_error": None if self.window_error is None else [as_list(row) for row in self.window_error],
        }


def scan(
    case, analysis, compiled, scenario: str, T_values, beta1_values, seconds: float, windows=(), controller: str | None = None, progress=None
) -> ScanResult:
    """Run scenario ``scenario`` once per (T, beta1) pair, batched by period.

    Runs sharing a period go in one batch (``run_batch``); each lasts
    ``seconds`` (round(seconds / T) steps).  The design values go to the
    plant and the controller alike, as a scenario's ``design`` does.  With
    ``windows`` the runs are recorded and max |e1| is kept per window.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    scenario : str
    T_values, beta1_values : sequence of float, same length R
    seconds : float
    windows : sequence of (float, float)
        Time windows [t0, t1) in seconds for :attr:`ScanResult.window_error`.
    controller : str, optional
        Replace the scenario's controller, e.g. ``"nominal"``: the same law
        with the true payload and no estimator, which separates the loop's
        own stability from the estimator's transients.
    progress : callable, optional
        ``progress(done_runs, total_runs)`` after each batch.

    Returns
    -------
    ScanResult
    """
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import build_run, reference_function

    T_values = np.asarray(T_values, dtype=float)
    beta1_values = np.asarray(beta1_values, dtype=float)
    if T_values.shape != beta1_values.shape or T_values.ndim != 1:
        raise ValueError("T_values and beta1_values must be 1-D and of the same length")
    column = {s.name: i for i, s in enumerate(compiled.value_symbols)}
    R = len(T_values)
    stable = np.zeros(R, dtype=bool)
    unstable_at = np.full(R, -1, dtype=int)
    max_error = np.full(R, np.nan)
    steady = np.full(R, np.nan)
    max_input = np.full(R, np.nan)
    windows = tuple((float(a), float(b)) for a, b in windows)
    window_error = np.full((R, len(windows)), np.nan) if windows else None
    done = 0
    for T in np.unique(T_values):
        rows = np.flatnonzero(T_values == T)
        spec = build_run(case, analysis, compiled, scenario, batch=len(rows), record=bool(windows))
        plant_values = spec.plant_values.copy()
        controller_values = spec.controller_values.copy()
        for values in (plant_values, controller_values):
            values[:, column["T"]] = T
            values[:, column["beta1"]] = beta1_values[rows]
        spec = replace(
            spec,
            controller=spec.controller if controller is None else controller,
            plant_values=plant_values,
            controller_values=controller_values,
            period=np.full(len(rows), T),
            steps=round(float(seconds) / float(T)),
        )
        result = run_batch(spec, compiled, reference_function(case, spec))
        stable[rows] = result.stable
        unstable_at[rows] = result.unstable_at
        max_error[rows] = result.max_error
        steady[rows] = result.steady_state_error
        max_input[rows] = result.max_input
        if windows:
            error = np.abs(result.trajectories.y - result.trajectories.y_m)  # (K + 1, B), nan once diverged
            time = np.arange(error.shape[0]) * T
            for j, (start, stop) in enumerate(windows):
                inside = (time >= start) & (time < stop)
                with np.errstate(invalid="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # all-nan columns of diverged runs
                    window_error[rows, j] = np.nanmax(error[inside], axis=0) if inside.any() else np.nan
        done += len(rows)
        if progress is not None:
            progress(done, R)
    return ScanResult(T_values, beta1_values, stable, unstable_at, max_error, steady, max_input, float(seconds), windows, window_error)



CONTROLLER_NAME = "flexlink-m1"
"""Name of the controller case (the builder's m = 1 case with the runs of Table 4.1)."""

_RUNS = """\
published:
  table: "4.1"
  # Thesis Table 4.1 (beta1 = 1, T = 0.005, ZOH; the controller designed with m = 1).  The thesis's
  # delta1 is normalized int phi^2 dx = L, this case's int phi^2 dx = 1: its x3, eta1 and eta2 are
  # sqrt(L) = 1.0954 times the thesis's, its beta1 is the thesis's / 1.0954 (docs/table4.1.md).
  m1: {max_error: 4.98e-4, max_tip_error: 0.5645, max_input: 18.2609, max_eta1: 0.847, max_eta2: 4.0247, max_x1: 1.4058, max_x3: 0.7764, unstable: "T >= 0.02, beta1 >= 1.4"}
  m2: {max_error: 4.723e-4, max_tip_error: 0.6437, max_input: 19.163, max_eta1: 0.938, max_eta2: 4.3316, max_x1: 1.4386, max_x3: 0.938, unstable: "T >= 0.02, beta1 >= 1.3"}
  m3: {max_error: 2.557e-4, max_tip_error: 0.5916, max_input: 16.2616, max_eta1: 0.8417, max_eta2: 3.3882, max_x1: 1.2081, max_x3: 0.8417, unstable: "T >= 0.01, beta1 >= 1.2"}
  checks:
    - {quantity: minimum_phase, published: true, note: "the design model at T = 0.005, beta1 = 1 (radius 0.9991)"}
    - {scenario: table4.1-m1, metric: stable, published: true}
    - {scenario: table4.1-m2, metric: stable, published: true}
    - {scenario: table4.1-m3, metric: stable, published: true}
    - {scenario: table4.1-m1, metric: max_error, published: 4.98e-4, rel: 0.5, expect: differ, note: "reference amplitudes and P0 not printed: 5.0e-5 here"}
    - {scenario: table4.1-m2, metric: max_error, published: 4.723e-4, rel: 0.5, expect: differ, note: "4.6e-5 here, below m = 1 as in the printed table (the text says higher)"}
    - {scenario: table4.1-m3, metric: max_error, published: 2.557e-4, rel: 0.5, expect: differ, note: "4.6e-5 here"}
    - {scenario: table4.1-m1, metric: outputs.yt.max_error, published: 0.5645, rel: 0.5, expect: differ, note: "3 s moves of 1 rad: 0.084; 2 s moves give 0.42"}
    - {scenario: table4.1-m2, metric: outputs.yt.max_error, published: 0.6437, rel: 0.5, expect: differ, note: "0.091, above m = 1 as printed"}
    - {scenario: table4.1-m3, metric: outputs.yt.max_error, published: 0.5916, rel: 0.5, expect: differ, note: "0.091, above m = 1 as printed"}
    - {scenario: table4.1-m1, metric: max_input, published: 18.2609, rel: 0.5, expect: differ, note: "6.5 with 3 s moves, 23 with 2 s moves"}
    - {scenario: table4.1-m2, metric: max_input, published: 19.163, rel: 0.5, expect: differ, note: "6.5"}
    - {scenario: table4.1-m3, metric: max_input, published: 16.2616, rel: 0.5, expect: differ, note: "6.5; with 2 s moves 20.3, below m = 1 as printed"}
    - {scenario: m1-beta1-1.4, metric: stable, published: false, expect: differ, note: "diverges from beta1 = 1.44 here (1.58 in the thesis's normalization)"}
    - {scenario: m2-beta1-1.3, metric: stable, published: false}
    - {scenario: m3-beta1-1.2, metric: stable, published: false, expect: differ, note: "a bounded oscillation; every run diverges from 1.24"}
    - {scenario: m1-T0.02, metric: stable, published: false, expect: differ, note: "a bounded stick-slip oscillation (the loop at rest is unstable for T > 0.0182)"}
    - {scenario: m2-T0.02, metric: stable, published: false, expect: differ, note: "a bounded oscillation from T = 0.006; the nominal law diverges from 0.0175"}
    - {scenario: m3-T0.01, metric: stable, published: false, expect: differ, note: "a bounded oscillation from T = 0.0065; the nominal law diverges from 0.015"}
reference:
  # as cases/flexlink.yaml: "three quintic functions whose fundamental frequency is around
  # 2 pi/6 rad/s" (section 4.6), amplitudes not printed: rest-to-rest moves of 3 s, then a 1 s hold
  type: quintic
  segments:
    - {to: 1.0, duration: 3.0}
    - {to: 0.0, duration: 3.0}
    - {to: 1.0, duration: 3.0}
    - {hold: 1.0}
estimator:
  type: rls
  # P0 is not printed in the thesis.  With cases/flexlink.yaml's P0 = 10 the estimate dips, within
  # 0.3 s, to the payload where B-hat = 0 (m22 - beta1 m12 = 0 at M_L = -0.26 kg for beta1 = 1) on
  # the two-mode plant: a 1089 N m input spike and a final estimate of -0.02 kg.  P0 = 1 keeps the
  # start-up of every plant clear of it (docs/table4.1.md has both).
  P0: 1
  R: 1
  initial: {ML: 0.1}   # M_L-hat(0) = 0.1 (Figures 4.4-4.15)
scenarios:
  # Table 4.1 (beta1 = 1, T = 0.005): this case's own model (m = 1), and the builder's plants
  # with 2 and 3 modes (flexlink-m2.yaml, flexlink-m3.yaml), all behind a zero-order hold
  table4.1-m1: {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.0}}
  table4.1-m2: {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.0}, plant_case: flexlink-m2.yaml}
  table4.1-m3: {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.0}, plant_case: flexlink-m3.yaml}
  # the last row, "conditions for closed-loop instability", at the thesis's values
  m1-beta1-1.4: {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.4}}
  m2-beta1-1.3: {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.3}, plant_case: flexlink-m2.yaml}
  m3-beta1-1.2: {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.2}, plant_case: flexlink-m3.yaml}
  m1-T0.02: {controller: adaptive, plant: zoh, steps: 500, design: {T: 0.02, beta1: 1.0}}
  m2-T0.02: {controller: adaptive, plant: zoh, steps: 500, design: {T: 0.02, beta1: 1.0}, plant_case: flexlink-m2.yaml}
  m3-T0.01: {controller: adaptive, plant: zoh, steps: 1000, design: {T: 0.01, beta1: 1.0}, plant_case: flexlink-m3.yaml}
  # the table's runs followed by a 20 s hold (30 s): whether the error settles at rest or a
  # friction-saturated oscillation persists (the scans of docs/table4.1.md vary T and beta1 in these)
  hold-m1: {controller: adaptive, plant: zoh, steps: 6000, design: {T: 0.005, beta1: 1.0}, reference: {type: quintic, segments: [{to: 1.0, duration: 3.0}, {to: 0.0, duration: 3.0}, {to: 1.0, duration: 3.0}, {hold: 21.0}]}}
  hold-m2: {controller: adaptive, plant: zoh, steps: 6000, design: {T: 0.005, beta1: 1.0}, reference: {type: quintic, segments: [{to: 1.0, duration: 3.0}, {to: 0.0, duration: 3.0}, {to: 1.0, duration: 3.0}, {hold: 21.0}]}, plant_case: flexlink-m2.yaml}
  hold-m3: {controller: adaptive, plant: zoh, steps: 6000, design: {T: 0.005, beta1: 1.0}, reference: {type: quintic, segments: [{to: 1.0, duration: 3.0}, {to: 0.0, duration: 3.0}, {to: 1.0, duration: 3.0}, {hold: 21.0}]}, plant_case: flexlink-m3.yaml}
"""


def controller_case_yaml() -> str:
    """The controller case of Table 4.1: the builder's m = 1 case (T = 0.005) with the table's runs.

    Returns
    -------
    str
        YAML text of ``cases/flexlink-m1.yaml`` (deterministic).
    """
    from dtctl.models.flexlink import flexlink_case_yaml

    base = flexlink_case_yaml(modes=1, design_T=0.005, beta1=1.0, name=CONTROLLER_NAME)
    lines = base.splitlines()
    header = [
        "# Generated by dtctl.studies.table41.controller_case_yaml(); regenerate rather than edit.",
        "# The model is `dtctl case flexlink --modes 1 --period 0.005` (the builder's one-mode case);",
        "# the runs below are thesis Table 4.1: this one-mode design applied to plants with 1, 2, 3 modes.",
    ]
    body = [line for line in lines if not line.startswith("# Generated by") and not line.startswith("# (dtctl.models")]
    return "\n".join(header + body) + "\n" + _RUNS
