"""``analyze``: the structural analysis of a case, as one frozen result object.

The pieces are computed once per case, on sympy, by the modules of
:mod:`dtctl.symbolic`; the numerical verdicts (eigenvalues, Jury, Lyapunov)
by :mod:`dtctl.numeric`.  ``AnalysisResult.to_dict()`` is what
``dtctl analyze --json`` prints and what reports read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy

from dtctl.case.expr import to_text
from dtctl.case.loader import Case
from dtctl.errors import CaseError, ExpressionError
from dtctl.numeric.jury import (
    characteristic_polynomial,
    jury_condition_labels,
    jury_conditions,
)
from dtctl.numeric.lyapunov import TrackingDesign, design_tracking
from dtctl.numeric.region import Interval, box_points, stability_interval
from dtctl.symbolic import seeded
from dtctl.symbolic.internal import InternalCoordinates, internal_coordinates
from dtctl.symbolic.model import SymbolicModel
from dtctl.symbolic.normal_form import NormalForm, normal_form
from dtctl.symbolic.regressor import Regressor, regressor, regressor_refusal
from dtctl.symbolic.relative_degree import RelativeDegree, relative_degree
from dtctl.symbolic.zero_dynamics import ZeroDynamics, constant_values, zero_dynamics
from dtctl.tolerances import DEFAULT, Tolerances

STEADY_STATE_ASSUMPTIONS = (
    "beta and the bound ||e||^2 <= (beta^2 - 1)/(mu ||Lambda||) follow eqs 2.38-2.40 with alpha1, alpha2 "
    "from the Lyapunov function (||A^k|| <= alpha1 alpha2^k); mu > 0 is the user's choice; they hold under "
    "Assumptions 2.1-2.3 (bounded reference, cone-bounded Gamma, bounded theta) and inequality 2.37, whose "
    "constants l_x, l_z and delta are the user's assumptions and are not computed here"
)

STEADY_STATE_CONSTANTS = {
    "computed": {
        "lambda_min(Q)": "smallest eigenvalue of the case's lyapunov.Q",
        "Lambda": "solution of A'LA - L + I = -Q (eq 2.25); ||Lambda|| its spectral norm",
        "c": "c^2 = K^2 + 1 with K^2 = lambda_max(A' Lambda A)",
        "alpha1, alpha2": "||A^k|| <= alpha1 alpha2^k, derived by dtctl from the Lyapunov function (one valid choice; the thesis leaves them open)",
        "beta": "alpha1 / (c (1 - alpha2)) sqrt(mu lambda_min(Q) / ||Lambda||), eq 2.40",
    },
    "chosen": {
        "mu": "the weight of V2 = ln(1 + mu e' Lambda e) (--mu)",
        "Q, tracking poles": "the case's lyapunov.Q and tracking.poles",
    },
    "assumed": {
        "b": "bound on y_m and its next n - 1 samples (Assumption 2.1)",
        "l_x, l_z": "cone bounds of eqs 2.30-2.32 (Assumption 2.2: Gamma cone-bounded in x, uniform in u)",
        "Theta, delta": "||theta|| <= Theta (Assumption 2.3) and delta = ||T(theta)|| (eq 2.35)",
        "inequality 2.37": "the estimates stay where (delta + ||T(theta_hat)||)^2 obeys eq 2.37, so that dV <= 0",
    },
}
"""Which constants of the steady-state bound dtctl computes, which the user chooses, which are assumed."""

BOX_POINTS_PER_AXIS = 33
"""Grid points per bounded parameter when a stability interval is made robust over the box."""


@dataclass(frozen=True)
class ZeroDynamicsVerdict:
    """Numbers of the zero dynamics at the design defaults and parameter values.

    Attributes
    ----------
    jacobian : ndarray, shape (n - g, n - g)
    eigenvalues : ndarray of complex, shape (n - g,)
    spectral_radius : float
    minimum_phase : bool
        Spectral radius strictly below 1 (exponentially stable zero dynamics).
    """

    jacobian: np.ndarray
    eigenvalues: np.ndarray
    spectral_radius: float
    minimum_phase: bool


@dataclass(frozen=True)
class JuryAnalysis:
    """Jury conditions of the zero-dynamics polynomial in free design symbols.

    Attributes
    ----------
    free : tuple of sympy.Symbol
    polynomial : tuple of sympy.Expr
        Coefficients of det(zI - E), highest first, in the free symbols and parameters.
    conditions : tuple of sympy.Expr
        Each must be > 0.
    labels : tuple of str
    regions : dict
        Free symbol name -> Interval (other free symbols at their defaults,
        robust over the parameters' bounds box).
    method : str
        ``"symbolic"`` (Jury conditions) or ``"eigenvalues"`` (large zero
        dynamics, :mod:`dtctl.numeric.eigen_region`: polynomial, conditions
        and labels are empty).
    note : str
        Why that method was chosen.
    """

    free: tuple
    polynomial: tuple
    conditions: tuple
    labels: tuple
    regions: dict
    method: str = "symbolic"
    note: str = ""


@dataclass(frozen=True)
class AnalysisResult:
    """Everything ``dtctl analyze`` reports for one case.

    Attributes
    ----------
    case : Case
    degree : RelativeDegree
    form : NormalForm or None
        None when the relative degree is not defined at the equilibrium.
    internal : InternalCoordinates or None
    zero : ZeroDynamics or None
        None when there is no internal dynamics (g = n) or no relative degree.
    zero_verdict : ZeroDynamicsVerdict or None
    tracking : TrackingDesign or None
    regressor : Regressor or None
    jury : JuryAnalysis or None
        Present when free symbols were asked for.
    attraction : AttractionResult or None
        The certified region of attraction of the map asked for (the zero
        dynamics or the tracking loop), when asked for.
    """

    case: Case
    degree: RelativeDegree
    form: NormalForm | None
    internal: InternalCoordinates | None
    zero: ZeroDynamics | None
    zero_verdict: ZeroDynamicsVerdict | None
    tracking: TrackingDesign | None
    regressor: Regressor | None
    jury: JuryAnalysis | None
    attraction: object | None = None
    steady_state: object | None = None
    notes: tuple = ()
    """Messages for the user (issue 11): why something asked for or expected is absent, and what would give it."""
    regressor_reason: str | None = None

    @property
    def model(self) -> SymbolicModel:
        """The case's symbolic model."""
        return self.case.model

    def to_dict(self) -> dict:
        """The ``dtctl analyze --json`` object (CASE_FORMAT.md, plus documented extensions)."""
        model = self.model
        g = self.degree.g
        out = {
            "case": self.case.name,
            "n": model.n,
            "relative_degree": g,
            "relative_degree_reason": self.degree.reason or None,
            "linearization": None if g is None else ("full" if g == model.n else "partial"),
            "affine_in_input": None if self.form is None else self.form.affine,
            "xi": [_text(e) for e in (self.form.xi if self.form else self.degree.xi)],
            "A": _text_or_none(self.form.A if self.form else None),
            "B": _text_or_none(self.form.B if self.form else None),
            "S": _text_or_none(self.form.S if self.form and not self.form.affine else None),
            "internal": [] if self.internal is None else [_text(e) for e in self.internal.eta],
            "internal_constructed": None if self.internal is None else self.internal.constructed,
            "internal_input_free": None if self.internal is None else self.internal.input_free,
            "diffeomorphism_rank": None if self.internal is None else self.internal.rank,
            "zero_dynamics": self._zero_dynamics_dict(),
            "tracking": None,
            "lyapunov": None,
            "regressor": None,
        }
        if self.tracking is not None:
            t = self.tracking.to_dict()
            out["tracking"] = {"poles": t["poles"], "alpha": t["alpha"], "schur_stable": t["schur_stable"]}
            out["lyapunov"] = {key: t[key] for key in ("Lambda", "residual", "K2", "c2", "alpha1", "alpha2", "bound_factor", "Q", "A")}
            out["lyapunov"]["lambda_min_Q"] = float(np.min(np.linalg.eigvalsh(self.tracking.Q)))
            out["lyapunov"]["Lambda_norm"] = float(np.linalg.norm(self.tracking.Lambda, 2))
            if self.steady_state is not None:
                out["lyapunov"]["steady_state"] = {
                    **self.steady_state.to_dict(),
                    "assumptions": STEADY_STATE_ASSUMPTIONS,
                    "constants": {group: dict(items) for group, items in STEADY_STATE_CONSTANTS.items()},
                }
        if self.regressor is not None:
            out["regressor"] = {
                "observation": [_text(e) for e in self.regressor.observation],
                "matrix": [[_text(e) for e in row] for row in self.regressor.matrix.tolist()],
                "theta": [s.name for s in model.unknown],
                "source": self.regressor.source,
            }
        if self.jury is not None:
            out["jury"] = {
                "free": [s.name for s in self.jury.free],
                "polynomial": [_text(c) for c in self.jury.polynomial],
                "conditions": [_text(c) for c in self.jury.conditions],
                "labels": list(self.jury.labels),
                "method": self.jury.method,
                "note": self.jury.note,
            }
            out["stability_region"] = {name: interval.to_dict() for name, interval in self.jury.regions.items()}
        elif any(note.startswith("--free") for note in self.notes):  # asked for, nothing to compute (notes say why)
            out["jury"] = None
            out["stability_region"] = None
        if self.attraction is not None:
            out["attraction"] = self.attraction.to_dict()
        if self.regressor is None and self.regressor_reason:
            out["regressor_reason"] = self.regressor_reason
        if self.notes:
            out["notes"] = list(self.notes)
        return out

    def _zero_dynamics_dict(self):
        verdict = self.zero_verdict
        if verdict is None:
            return {"jacobian": None, "eigenvalues": None, "spectral_radius": None, "minimum_phase": None}
        out = {
            "jacobian": verdict.jacobian.tolist(),
            "eigenvalues": [[float(z.real), float(z.imag)] for z in verdict.eigenvalues],
            "spectral_radius": verdict.spectral_radius,
            "minimum_phase": verdict.minimum_phase,
            "jacobian_symbolic": [[_text(e) for e in row] for row in self.zero.jacobian.tolist()],
            "map": None,
        }
        if self.zero.q0 is not None:
            out["map"] = {
                "eta": [s.name for s in self.zero.eta_symbols],
                "next": [_text(e) for e in self.zero.q0],
            }
        return out


def _text(expr) -> str:
    """Case-file syntax; sympy's own notation for what that syntax cannot write.

    Derivatives of min, max, abs or sign produce Heaviside or DiracDelta terms,
    which the case-file grammar has no words for.
    """
    try:
        return to_text(expr)
    except ExpressionError:
        return sympy.sstr(expr)


def _text_or_none(expr):
    return None if expr is None else _text(expr)


def analyze(
    case: Case,
    free=(),
    tolerances: Tolerances = DEFAULT,
    attraction: bool = False,
    mu: float | None = None,
    attraction_map: str = "zero-dynamics",
    frozen: dict | None = None,
) -> AnalysisResult:
    """Analyze a case: relative degree, normal form, internal and zero dynamics, Jury, Lyapunov, regressor.

    Parameters
    ----------
    case : Case
        From :func:`dtctl.case.loader.load_case`.
    free : sequence of str
        Design symbols to leave free: adds the Jury conditions and the
        stability interval of each.
    tolerances : Tolerances
    attraction : bool
        Also certify a region of attraction (:mod:`dtctl.numeric.attraction`;
        an LMI/SOS solve: seconds for a 2-D zero dynamics, 10-40 s for the
        4-coordinate ch3 tracking loop).
    mu : float, optional
        The mu of V2 = ln(1 + mu e' Lambda e): adds beta of eq 2.40 and the
        steady-state error bound to ``lyapunov``.
    attraction_map : {"zero-dynamics", "tracking"}
        Which autonomous map ``attraction`` certifies: the zero dynamics, or
        the tracking-error loop with frozen estimates in the coordinates
        (e(k), ..., e(k+g-1), eta) with y_m = 0
        (:mod:`dtctl.numeric.attraction.closed_loop`).
    frozen : dict, optional
        Unknown parameter name -> frozen estimate of the ``tracking`` map
        (default: the true values, i.e. the nominal loop).

    Returns
    -------
    AnalysisResult

    Raises
    ------
    CaseError
        For inconsistencies only the analysis reveals (number of poles, a
        singular coordinate change, an unknown free symbol).
    AnalysisError
        When no relative degree exists within n steps.
    """
    if getattr(case.model, "inputs", ()):  # several inputs and outputs (issue 17): dtctl/mimo_analysis.py
        from dtctl.mimo_analysis import analyze_mimo

        return analyze_mimo(case, free=free, tolerances=tolerances, attraction=attraction, mu=mu, attraction_map=attraction_map, frozen=frozen)
    model = case.model
    free_symbols = _free_symbols(case, free)
    degree = relative_degree(model, tolerances)
    reg = regressor(model, tolerances)
    reason = regressor_refusal(model, tolerances) if reg is None else None
    notes = [f"regressor: {reason}"] if reason else []
    if degree.g is None:
        if free_symbols or attraction:
            notes.append(f"no relative degree at the equilibrium ({degree.reason}): no zero dynamics, Jury conditions or attraction region to compute")
        return AnalysisResult(case, degree, None, None, None, None, None, reg, None, notes=tuple(notes), regressor_reason=reason)
    form = normal_form(model, degree, tolerances)
    internal = None
    zero = None
    verdict = None
    jury = None
    if degree.g < model.n:
        internal = internal_coordinates(model, form.xi, tolerances)
        _check_internal(case, internal, degree.g)
        zero = zero_dynamics(model, form, internal.eta)
        verdict = _verdict(model, zero.jacobian)
        if free_symbols:
            jury = _jury(model, zero.jacobian, free_symbols)
    elif free_symbols:
        names = ", ".join(s.name for s in free_symbols)
        notes.append(
            f"--free {names}: the relative degree equals n = {model.n}, so there are no zero dynamics and no Jury "
            f"conditions to compute (jury: null); the loop's linear part is the tracking poles, fixed by design. "
            f"To see how {names} acts on the closed loop, sweep it (dtctl sweep CASE --scenario S --grid {free_symbols[0].name}=START:STOP:COUNT; "
            "its analytic verdict is the whole loop at rest)"
        )
    if model.internal and degree.g == model.n:
        raise CaseError.single(case.file, "internal", f"the relative degree equals n = {model.n}: there are no internal coordinates; remove 'internal'")
    tracking = _tracking(case, degree.g)
    region = _attraction(case, form, internal, zero, tracking, attraction_map, frozen) if attraction else None
    if attraction and attraction_map == "zero-dynamics" and internal is None:
        notes.append(
            "--attraction: there are no zero dynamics (g = n), so the zero-dynamics map has no region to certify; "
            "--attraction --attraction-map tracking certifies the region of attraction of the tracking-error loop instead"
        )
    steady = None
    if mu is not None:
        from dtctl.numeric.lyapunov import steady_state_bound

        try:
            steady = steady_state_bound(tracking, mu)
        except ValueError as exc:
            raise CaseError.single(case.file, "", f"--mu: {exc}") from None
    return AnalysisResult(case, degree, form, internal, zero, verdict, tracking, reg, jury, region, steady, tuple(notes), reason)


def _attraction(case: Case, form, internal, zero, tracking, kind: str, frozen):
    """The certified region of the map ``kind`` asked for (``analyze(attraction=True)``)."""
    from dtctl.numeric import attraction as att

    if kind not in att.MAP_KINDS:
        raise CaseError.single(case.file, "", f"--attraction-map {kind}: expected one of {', '.join(att.MAP_KINDS)}")
    if frozen and kind != "tracking":
        raise CaseError.single(case.file, "", "--frozen sets the estimates of the tracking loop: use it with --attraction-map tracking")
    model = case.model
    eta = internal.eta if internal is not None else ()
    if kind == "zero-dynamics":
        if zero is not None and zero.q0 is not None:
            return att.attraction_of_zero_dynamics(zero, model.values)
        return att.certify_loop(att.zero_dynamics_loop(model, form, eta, jacobian=zero.jacobian if zero is not None else None))
    try:
        loop = att.tracking_loop(model, form, eta, tracking.alpha, frozen, jacobian=zero.jacobian if zero is not None else None,
                                 poles=tracking.poles)
    except ValueError as exc:
        raise CaseError.single(case.file, "parameters", str(exc)) from None
    return att.certify_loop(loop)


def _free_symbols(case: Case, free) -> tuple:
    by_name = {s.name: s for s in case.model.design}
    unknown = [name for name in free if name not in by_name]
    if unknown:
        raise CaseError.single(
            case.file,
            "design",
            f"--free {unknown[0]}: not a design symbol of this case; design symbols are {sorted(by_name) or 'none'}",
        )
    return tuple(dict.fromkeys(by_name[name] for name in free))


def _check_internal(case: Case, internal: InternalCoordinates, g: int) -> None:
    n = case.model.n
    if len(internal.eta) != n - g:
        raise CaseError.single(
            case.file, "internal", f"expected n - g = {n} - {g} = {n - g} coordinates, found {len(internal.eta)}"
        )
    if internal.rank < n:
        path = "internal" if not internal.constructed else ""
        raise CaseError.single(
            case.file,
            path,
            f"the map x -> (xi, eta) is singular at the equilibrium (Jacobian rank {internal.rank} < n = {n}); "
            "choose internal coordinates that complete xi to a coordinate change",
        )


def _numeric_matrix(matrix: sympy.Matrix, model: SymbolicModel) -> np.ndarray:
    values = {s: sympy.Float(v, 30) for s, v in model.values.items()}
    return np.array(matrix.xreplace(values).evalf(30).tolist(), dtype=float)


def _verdict(model: SymbolicModel, jacobian: sympy.Matrix) -> ZeroDynamicsVerdict:
    numeric = _numeric_matrix(jacobian, model)
    eigenvalues = np.linalg.eigvals(numeric)
    radius = float(np.max(np.abs(eigenvalues)))
    return ZeroDynamicsVerdict(numeric, eigenvalues, radius, bool(radius < 1.0))


def _tracking(case: Case, g: int) -> TrackingDesign:
    poles = case.spec.tracking.poles
    if len(poles) != g:
        raise CaseError.single(
            case.file, "tracking.poles", f"expected g = {g} poles (one per step of the relative degree), found {len(poles)}"
        )
    Q = np.asarray(case.spec.lyapunov.Q, dtype=float)
    if Q.ndim == 2 and Q.shape != (g, g):
        raise CaseError.single(case.file, "lyapunov.Q", f"expected a number or a {g}x{g} matrix, found shape {Q.shape}")
    try:
        return design_tracking(poles, Q if Q.ndim == 2 else float(Q))
    except ValueError as exc:
        raise CaseError.single(case.file, "lyapunov.Q", str(exc)) from None


def _jury(model: SymbolicModel, jacobian: sympy.Matrix, free: tuple) -> JuryAnalysis:
    from dtctl.numeric.eigen_region import eigenvalue_regions, needs_numeric_path

    numeric, note = needs_numeric_path(jacobian)
    if numeric:
        return JuryAnalysis(free, (), (), (), eigenvalue_regions(model, jacobian, free, BOX_POINTS_PER_AXIS), "eigenvalues", note)
    fixed = {s: sympy.Rational(repr(model.values[s])) for s in model.design if s not in free}
    fixed.update(constant_values(model))
    matrix = jacobian.xreplace(fixed).applyfunc(sympy.cancel)
    polynomial = tuple(seeded.factor(c) for c in characteristic_polynomial(matrix))  # repeatable, bounded (dtctl.symbolic.seeded)
    conditions = tuple(seeded.factor(sympy.cancel(c)) for c in jury_conditions(list(polynomial)))
    labels = tuple(jury_condition_labels(len(polynomial) - 1))
    regions = {s.name: _region(model, conditions, s, free) for s in free}
    return JuryAnalysis(free, polynomial, conditions, labels, regions, "symbolic", note)


def _boxed_conditions(model: SymbolicModel, conditions, symbols, fixed_design: dict, per_axis: int):
    """Compile the conditions as numpy functions of ``symbols`` and the bounded parameters.

    Unbounded parameters and ``fixed_design`` are substituted by their values.

    Parameters
    ----------
    model : SymbolicModel
    conditions : sequence of sympy.Expr
    symbols : tuple of sympy.Symbol
        The free symbols, first arguments of every function.
    fixed_design : dict
        Symbol -> value for the free symbols held at their defaults.
    per_axis : int
        Grid points per bounded parameter.

    Returns
    -------
    functions : list of callable
        ``fn(*symbol_values, *box_point) -> value`` (each > 0 when the condition holds).
    box : ndarray, shape (P, q)
        Points of the bounded parameters' box, corners included.
    """
    boxed = [p for p in model.parameters if p in model.bounds]
    fixed = {p: model.values[p] for p in model.parameters if p not in model.bounds}
    fixed.update(fixed_design)
    substitution = {k: sympy.Float(v, 17) for k, v in fixed.items()}
    functions = [
        sympy.lambdify((*symbols, *boxed), sympy.sympify(c, strict=True).xreplace(substitution), modules="numpy", cse=True)  # safe: sympy objects
        for c in conditions
    ]
    return functions, box_points([model.bounds[p] for p in boxed], per_axis=per_axis)


def _region(model: SymbolicModel, conditions, symbol, free) -> Interval:
    """Interval of ``symbol`` where every condition holds over the parameters' bounds box.

    The other free symbols sit at their defaults; unbounded parameters at
    their values; bounded ones range over a grid of the box (corners
    included) - see README, "Stability intervals".
    """
    others = {s: model.values[s] for s in free if s != symbol}
    functions, box = _boxed_conditions(model, conditions, (symbol,), others, BOX_POINTS_PER_AXIS)

    def margin(values: np.ndarray) -> np.ndarray:
        s = np.asarray(values, dtype=float)[:, None]
        columns = [box[None, :, j] for j in range(box.shape[1])]
        with np.errstate(all="ignore"):
            stacked = [np.broadcast_to(np.asarray(fn(s, *columns), dtype=float), (s.shape[0], box.shape[0])) for fn in functions]
        worst = np.min(np.stack(stacked), axis=(0, 2))
        return np.where(np.isfinite(worst), worst, -np.inf)

    return stability_interval(margin, model.values[symbol])


def jury_map(result: AnalysisResult, x_name: str, x_grid, y_name: str, y_grid, per_axis: int = 9) -> np.ndarray:
    """Where the Jury conditions hold on a grid of two free design symbols, robust over the bounds box.

    Parameters
    ----------
    result : AnalysisResult
        Analyzed with both symbols free (``analyze(case, free=[x_name, y_name])``).
    x_name, y_name : str
        The two free design symbols.
    x_grid : ndarray, shape (X,)
    y_grid : ndarray, shape (Y,)
    per_axis : int
        Grid points per bounded parameter.

    Returns
    -------
    ndarray of bool, shape (Y, X)
    """
    model = result.model
    x_sym, y_sym = model.symbol(x_name), model.symbol(y_name)
    if result.jury.method == "eigenvalues":
        from dtctl.numeric.eigen_region import eigenvalue_stable_map

        return eigenvalue_stable_map(model, result.zero.jacobian, result.jury.free, x_sym, x_grid, y_sym, y_grid, per_axis)
    others = {s: model.values[s] for s in result.jury.free if s not in (x_sym, y_sym)}
    functions, box = _boxed_conditions(model, result.jury.conditions, (x_sym, y_sym), others, per_axis)
    X, Y = np.meshgrid(np.asarray(x_grid, dtype=float), np.asarray(y_grid, dtype=float))
    stable = np.ones(X.shape, dtype=bool)
    for fn in functions:
        for point in box:
            with np.errstate(all="ignore"):
                value = np.broadcast_to(np.asarray(fn(X, Y, *point), dtype=float), X.shape)
            stable &= np.isfinite(value) & (value > 0)
    return stable
