"""``analyze`` for a case with several inputs and outputs (issue 17; docs/mimo.md).

The vector relative degree and the decoupling matrix
(:mod:`dtctl.symbolic.mimo`), a dynamic extension when the decoupling matrix
is singular at the equilibrium (:mod:`dtctl.symbolic.mimo_extension`),
internal coordinates and the zero dynamics' Jacobian
(:mod:`dtctl.symbolic.mimo_internal`), Jury conditions and stability
intervals in ``--free`` symbols (the SISO machinery of :mod:`dtctl.analysis`
on that Jacobian), the tracking design per channel and for the stacked
error, and the multi-output regressor.  ``to_dict`` is what
``dtctl analyze --json`` prints for such a case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from dtctl.errors import CaseError
from dtctl.numeric.lyapunov import TrackingDesign, _decay_constants, design_tracking
from dtctl.symbolic.internal import InternalCoordinates
from dtctl.symbolic.mimo import Decoupling, VectorRelativeDegree, decoupling, vector_relative_degree
from dtctl.symbolic.mimo_extension import Extension, dynamic_extension
from dtctl.symbolic.mimo_internal import mimo_internal_coordinates, mimo_zero_dynamics_jacobian
from dtctl.symbolic.mimo_model import MimoModel
from dtctl.symbolic.regressor import regressor as mimo_regressor  # one input is its case m = 1
from dtctl.tolerances import DEFAULT, Tolerances


@dataclass(frozen=True)
class StackedTracking:
    """The tracking design of every channel and of the stacked error e = (e_1, ..., e_m).

    Attributes
    ----------
    channels : tuple of TrackingDesign
        One per output (thesis eqs 2.18, 2.25 with g = g_i).
    A, Lambda, Q : ndarray, shape (sum g, sum g)
        Block-diagonal companion matrix, Lyapunov solution and weight of the stacked error.
    residual : float
        max |A' Lambda A - Lambda + I + Q| of the stacked equation.
    K2, c2, alpha1, alpha2 : float
        As in :class:`dtctl.numeric.lyapunov.TrackingDesign`, for the stacked error.
    """

    channels: tuple
    A: np.ndarray
    Lambda: np.ndarray
    Q: np.ndarray
    residual: float
    K2: float
    c2: float
    alpha1: float
    alpha2: float


def stacked_tracking(poles, Q) -> StackedTracking:
    """Per-channel designs and the stacked one (its Lyapunov equation solved by scipy, independently).

    Parameters
    ----------
    poles : sequence of sequence of float
        The tracking poles of each output.
    Q : float
        Weight (times the identity) of every channel.

    Returns
    -------
    StackedTracking
    """
    channels = tuple(design_tracking(p, Q) for p in poles)
    A = scipy.linalg.block_diag(*(c.A for c in channels))
    weight = scipy.linalg.block_diag(*(c.Q for c in channels))
    W = weight + np.eye(A.shape[0])
    Lambda = scipy.linalg.solve_discrete_lyapunov(A.T, W)
    Lambda = 0.5 * (Lambda + Lambda.T)
    residual = float(np.max(np.abs(A.T @ Lambda @ A - Lambda + W)))
    K2 = float(np.max(np.linalg.eigvalsh(A.T @ Lambda @ A)))
    alpha1, alpha2 = _decay_constants(Lambda, W)
    return StackedTracking(channels, A, Lambda, weight, residual, K2, K2 + 1.0, alpha1, alpha2)


@dataclass(frozen=True)
class MimoAnalysisResult:
    """Everything ``dtctl analyze`` reports for a MIMO case.

    Attributes
    ----------
    case : Case
    model : MimoModel
        The model analyzed: the case's, or its dynamic extension.
    degree : VectorRelativeDegree
    decoupling : Decoupling or None
        None when some g_i is undefined.
    extension : Extension or None
        The dynamic extension applied, if any.
    original_decoupling : Decoupling or None
        The singular decoupling of the case's own model when extended.
    internal : InternalCoordinates or None
    zero_jacobian : sympy.Matrix or None
        Symbolic in parameters and design symbols.
    zero_verdict : ZeroDynamicsVerdict or None
    tracking : StackedTracking or None
    regressor : Regressor or None
    jury : JuryAnalysis or None
    frontiers : dict or None
        With free symbols: name -> the zero dynamics' stable/unstable crossings along it
        (:func:`dtctl.numeric.mimo_region.stability_frontiers`, bisected on the numeric
        Jacobian, robust over the bounded parameters' box), whether or not the default is stable.
    attraction : AttractionResult or None
        ``--attraction --attraction-map tracking``: the certified region of the stacked
        tracking-error loop (:func:`mimo_attraction`).
    steady_state : SteadyStateBound or None
        ``--mu``: beta and the bound of eq 2.40 for the stacked error.
    """

    case: object
    model: MimoModel
    degree: VectorRelativeDegree
    decoupling: Decoupling | None
    extension: Extension | None
    original_decoupling: Decoupling | None
    internal: InternalCoordinates | None
    zero_jacobian: object | None
    zero_verdict: object | None
    tracking: StackedTracking | None
    regressor: object | None
    jury: object | None
    frontiers: dict | None = None
    attraction: object | None = None
    steady_state: object | None = None

    form = None
    """No SISO normal form (code written for one input reads it and finds none: no SISO runs)."""

    @property
    def zero(self):
        """None: the SISO zero-dynamics object (the MIMO Jacobian is ``zero_jacobian``)."""
        return None

    def to_dict(self) -> dict:
        """The ``dtctl analyze --json`` object of a MIMO case (docs/mimo.md)."""
        from dtctl.analysis import _text

        model = self.model
        degrees = list(self.degree.degrees)
        dec = self.decoupling
        defined = self.degree.defined
        out = {
            "case": self.case.name,
            "n": model.n,
            "m": model.m,
            "inputs": [u.name for u in model.inputs],
            "relative_degree": degrees,
            "relative_degree_reason": self.degree.reason or None,
            "linearization": None if not defined else ("full" if self.degree.total == model.n else "partial"),
            "affine_in_input": None if dec is None else dec.affine,
            "xi": [_text(e) for e in self.degree.flat_xi],
            "xi_per_output": [[_text(e) for e in row] for row in self.degree.xi],
            "A": None,
            "B": None,
            "A_vector": None if dec is None or dec.A is None else [_text(e) for e in dec.A],
            "decoupling_matrix": None if dec is None else [[_text(e) for e in row] for row in dec.matrix.tolist()],
            "decoupling_rank": None if dec is None else dec.rank,
            "decoupling_at_equilibrium": None if dec is None else dec.at_equilibrium.tolist(),
            "decoupling_condition": None if dec is None or not np.isfinite(dec.condition) else dec.condition,
            "dynamic_extension": None,
            "internal": [] if self.internal is None else [_text(e) for e in self.internal.eta],
            "internal_constructed": None if self.internal is None else self.internal.constructed,
            "internal_input_free": None if self.internal is None else self.internal.input_free,
            "diffeomorphism_rank": None if self.internal is None else self.internal.rank,
            "zero_dynamics": self._zero_dict(),
            "tracking": None,
            "lyapunov": None,
            "regressor": None,
        }
        if self.extension is not None:
            out["dynamic_extension"] = {
                "delayed": list(self.extension.delayed),
                "states": [s.name for s in model.states[len(self.case.model.states):]],
                "message": self.extension.message,
                "original_rank": self.original_decoupling.rank,
            }
        if self.tracking is not None:
            t = self.tracking
            out["tracking"] = {
                "poles": [[float(p) for p in c.poles] for c in t.channels],
                "alpha": [[float(a) for a in c.alpha] for c in t.channels],
                "schur_stable": all(c.schur_stable for c in t.channels),
            }
            out["lyapunov"] = {
                "Lambda": t.Lambda.tolist(),
                "residual": t.residual,
                "K2": t.K2,
                "c2": t.c2,
                "alpha1": t.alpha1,
                "alpha2": t.alpha2,
                "A": t.A.tolist(),
                "Q": t.Q.tolist(),
                "lambda_min_Q": float(np.min(np.linalg.eigvalsh(t.Q))),
                "Lambda_norm": float(np.linalg.norm(t.Lambda, 2)),
                "channels": [c.to_dict() for c in t.channels],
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
        if self.frontiers is not None:
            out["stability_frontiers"] = self.frontiers
        if self.steady_state is not None and out["lyapunov"] is not None:
            from dtctl.analysis import STEADY_STATE_ASSUMPTIONS, STEADY_STATE_CONSTANTS

            out["lyapunov"]["steady_state"] = {
                **self.steady_state.to_dict(),
                "error": "stacked e = (e_1, ..., e_m), Lambda the stacked design's",
                "assumptions": STEADY_STATE_ASSUMPTIONS,
                "constants": {group: dict(items) for group, items in STEADY_STATE_CONSTANTS.items()},
            }
        if self.attraction is not None:
            out["attraction"] = self.attraction.to_dict()
        return out

    def _zero_dict(self) -> dict:
        from dtctl.analysis import _text

        verdict = self.zero_verdict
        if verdict is None:
            return {"jacobian": None, "eigenvalues": None, "spectral_radius": None, "minimum_phase": None}
        return {
            "jacobian": verdict.jacobian.tolist(),
            "eigenvalues": [[float(z.real), float(z.imag)] for z in verdict.eigenvalues],
            "spectral_radius": verdict.spectral_radius,
            "minimum_phase": verdict.minimum_phase,
            "jacobian_symbolic": None if self.zero_jacobian is None else [[_text(e) for e in row] for row in self.zero_jacobian.tolist()],
            "method": "symbolic" if self.zero_jacobian is not None else "numeric (dtctl/numeric/mimo_region.py)",
            "map": None,
        }


def analyze_mimo(case, free=(), tolerances: Tolerances = DEFAULT, attraction: bool = False, mu=None, zero_dynamics: bool = True,
                 attraction_map: str = "zero-dynamics", frozen=None, **_ignored) -> MimoAnalysisResult:
    """Analyze a MIMO case (module docstring).

    Parameters
    ----------
    case : Case
        With a :class:`MimoModel`.
    free : sequence of str
        Design symbols to leave free (Jury conditions of the zero dynamics, stability intervals).
    tolerances : Tolerances
    attraction : bool
        Certify a region of attraction of ``attraction_map`` (:func:`mimo_attraction`:
        the stacked tracking-error loop of the nominal law when sum g = n; the other
        maps are refused with what is missing, exit 2).
    mu : float, optional
        Adds beta and the steady-state bound of eq 2.40 for the stacked error.
    attraction_map : {"zero-dynamics", "tracking"}
    frozen : dict, optional
        Frozen estimates of the tracking loop (only the true values are available).
    zero_dynamics : bool
        False skips the symbolic zero-dynamics Jacobian (32 s for the
        elbow-flexible arm): enough for the closed loop
        (:func:`dtctl.sim.mimo_batch.compile_mimo`); the numeric route per
        design point is :mod:`dtctl.numeric.mimo_region`.

    Returns
    -------
    MimoAnalysisResult

    Raises
    ------
    CaseError
        For inconsistencies only the analysis reveals (number of poles, singular coordinates).
    AnalysisError
        When a relative degree does not exist, or the decoupling matrix is
        singular and no dynamic extension helps.
    """
    from dtctl.analysis import _free_symbols, _jury, _verdict

    model = case.model
    free_symbols = _free_symbols(case, free)
    linearizations: dict = {}  # linearize_model once per model (the precheck, the numeric zero dynamics, the frontiers)
    if attraction:  # the cheap linear verdict first, before anything symbolic (exit 2 with the radius)
        _attraction_precheck(case, model, attraction_map, linearizations)
    degree = vector_relative_degree(model, tolerances)
    reg = mimo_regressor(model, tolerances)
    if not degree.defined:
        return MimoAnalysisResult(case, model, degree, None, None, None, None, None, None, None, reg, None)
    dec = decoupling(model, degree, tolerances)
    extension = original = None
    if not dec.nonsingular:
        extension = dynamic_extension(model, tolerances, dec.rank)
        original = dec
        model = extension.model
        degree = vector_relative_degree(model, tolerances)
        dec = decoupling(model, degree, tolerances)
    if degree.total > model.n:
        raise CaseError.single(case.file, "output", f"the relative degrees {list(degree.degrees)} add up to more than n = {model.n}")
    internal = jacobian = verdict = jury = None
    tracking = _tracking(case, degree)
    if degree.total < model.n:
        internal = mimo_internal_coordinates(model, degree.flat_xi, tolerances)
        _check_internal(case, model, internal, degree.total)
        if attraction:  # the refusals by name, before the symbolic zero dynamics
            _attraction_refusals(case, model, dec, extension, True, attraction_map, frozen)
        if dec.affine and zero_dynamics and len(internal.eta) > SYMBOLIC_MAX_ORDER:
            verdict, jury = _numeric_zero_dynamics(model, internal.eta, free_symbols, linearizations)
        elif dec.affine and zero_dynamics:
            jacobian = mimo_zero_dynamics_jacobian(model, degree.degrees, internal.eta)
            verdict = _verdict(model, jacobian)
            if free_symbols:
                jury = _jury(model, jacobian, free_symbols)
    elif model.internal:
        raise CaseError.single(case.file, "internal", f"the relative degrees add up to n = {model.n}: there are no internal coordinates; remove 'internal'")
    frontiers = None
    if free_symbols and zero_dynamics and dec.affine and internal is not None and internal.eta:
        frontiers = _frontiers(model, free_symbols, linearizations)
    region = mimo_attraction(case, model, degree, dec, extension, internal, tracking, attraction_map, frozen) if attraction else None
    steady = None
    if mu is not None:
        from dtctl.numeric.lyapunov import steady_state_bound

        try:
            steady = steady_state_bound(tracking, mu)  # the stacked design has Lambda, c2, alpha1, alpha2, Q
        except ValueError as exc:
            raise CaseError.single(case.file, "", f"--mu: {exc}") from None
    return MimoAnalysisResult(case, model, degree, dec, extension, original, internal, jacobian, verdict, tracking, reg, jury, frontiers,
                              region, steady)


def mimo_attraction(case, model, degree, dec, extension, internal, tracking, kind: str, frozen):
    """The certified region of attraction of a MIMO loop, or a refusal naming what is missing (exit 2).

    Available with the true values (the nominal decoupling law) and the reference at rest:

    * sum g = n, ``tracking``: the law makes y_i(k+g_i) = v_i exactly wherever D(x) is
      nonsingular, so the stacked error e = (y_1(k), ..., y_m(k+g_m-1)) obeys e(k+1) = A e
      with A the block-diagonal companion matrix: a linear map, certified by
      :func:`dtctl.numeric.attraction.certify_map` (``linear``: the whole space).
    * sum g < n (zero dynamics), ``tracking`` (the loop in (e, eta)) or ``zero-dynamics`` (its
      restriction to e = 0): the map of :func:`dtctl.numeric.attraction.mimo_loop.mimo_loop_map`,
      certified by :func:`dtctl.numeric.attraction.mimo_certify.certify_mimo_loop` (docs/mimo.md).

    The loop with frozen estimates other than the true values is refused.

    Parameters
    ----------
    case : Case
    model : MimoModel
    degree : VectorRelativeDegree
    dec : Decoupling
    extension : Extension or None
    internal : InternalCoordinates or None
    tracking : StackedTracking
    kind : {"zero-dynamics", "tracking"}
    frozen : dict or None

    Returns
    -------
    AttractionResult

    Raises
    ------
    CaseError
    """
    from dataclasses import replace

    import sympy

    from dtctl.numeric.attraction import certify_map

    has_eta = internal is not None and bool(internal.eta)
    _attraction_refusals(case, model, dec, extension, has_eta, kind, frozen)
    if has_eta:
        from dtctl.numeric.attraction.mimo_certify import certify_mimo_loop
        from dtctl.numeric.attraction.mimo_loop import mimo_loop_map

        try:
            loop = mimo_loop_map(model, degree, dec, internal.eta, tracking, kind)
        except ValueError as exc:
            raise CaseError.single(case.file, "--attraction", f"the loop map in (e, eta) could not be built: {exc}") from None
        if not loop.radius < 1.0:
            raise CaseError.single(case.file, "--attraction", f"the linearization of the {kind} map at the equilibrium is not stable "
                                   f"(spectral radius {loop.radius:.6g} >= 1): there is no region of attraction to certify")
        return replace(certify_mimo_loop(loop), frozen=dict(frozen or {}) if kind == "tracking" else None)
    A = tracking.A
    e = sympy.symbols(f"e0:{A.shape[0]}", real=True)
    q0 = [sum((sympy.Float(A[i, j]) * e[j] for j in range(A.shape[1]) if A[i, j] != 0), sympy.Integer(0)) for i in range(A.shape[0])]
    result = certify_map(q0, e, method="linear")
    labels = tuple(f"y{i + 1}(k+{s})" for i, row in enumerate(tracking.channels) for s in range(len(row.poles)))
    return replace(result, map_kind="tracking", coordinates=labels, frozen=dict(frozen or {}))


def _attraction_refusals(case, model, dec, extension, has_eta: bool, kind: str, frozen) -> None:
    """What ``--attraction`` of a MIMO case cannot do, refused by name (CaseError, exit 2)."""
    file = case.file
    if kind not in ("zero-dynamics", "tracking"):
        raise CaseError.single(file, "--attraction-map", f"{kind}: expected zero-dynamics or tracking")
    if kind == "zero-dynamics" and not has_eta:
        raise CaseError.single(file, "--attraction", "there are no zero dynamics (sum g = n): no region to certify; "
                               "--attraction --attraction-map tracking certifies the tracking-error loop of the nominal law")
    if frozen and kind != "tracking":
        raise CaseError.single(file, "--frozen", "--frozen sets the estimates of the tracking loop: use it with --attraction-map tracking")
    if extension is not None or not dec.affine:
        raise CaseError.single(file, "--attraction-map", f"{kind}: the decoupling law needs y(k+g) affine in the inputs without a dynamic extension")
    unknown = {s.name: s for s in model.unknown}
    for name, value in (frozen or {}).items():
        if name not in unknown:
            raise CaseError.single(file, "--frozen", f"{name}: not an unknown parameter; the unknown ones are {sorted(unknown) or 'none'}")
        if float(value) != float(model.values[unknown[name]]):
            raise CaseError.single(file, "--frozen", f"{name} = {value:g}: with estimates other than the true values the loop of several "
                                   "inputs is not constructed yet; only the nominal loop (true values) is available")


def _linearization(model, cache: dict):
    """:func:`dtctl.numeric.mimo_region.linearize_model` of ``model``, built once per ``cache`` (one analysis)."""
    from dtctl.numeric.mimo_region import linearize_model

    if id(model) not in cache:
        cache[id(model)] = (model, linearize_model(model))  # the model kept alive: its id stays its own
    return cache[id(model)][1]


def _attraction_precheck(case, model, kind: str, linearizations: dict) -> None:
    """Refuse (exit 2) when the loop's linearization at the equilibrium is not stable, from the compiled numeric
    linearization only (:func:`dtctl.numeric.mimo_region.linearize_model`, no symbolic relative degree): the
    spectral radius of :func:`dtctl.numeric.mimo_loop.loop_matrix` for ``tracking`` (the tracking poles and the
    zero dynamics') or of :func:`dtctl.numeric.mimo_region.zero_dynamics_radius`.  Silent where the numeric
    route does not apply (no relative degree, a singular D at rest, poles that do not match the degrees): the
    symbolic analysis then reports what it finds, and :func:`mimo_attraction` checks the map's radius again."""
    from dtctl.numeric.mimo_loop import loop_radius
    from dtctl.numeric.mimo_region import vector_degrees, zero_dynamics_radius

    if kind not in ("zero-dynamics", "tracking"):
        return
    try:
        lin = _linearization(model, linearizations)
        values = lin.defaults
        degrees = vector_degrees(*lin.discrete(values), lin.step_matrix(values))
    except (ValueError, TypeError, ZeroDivisionError, np.linalg.LinAlgError):
        return
    poles = case.spec.tracking.poles
    if len(poles) != len(degrees) or any(len(row) != g for row, g in zip(poles, degrees)):
        return
    if kind == "tracking":
        try:
            alpha = [design_tracking(row, 1.0).alpha for row in poles]  # alpha does not depend on Q
        except ValueError:
            return
        radius = loop_radius(lin, values, values, "nominal", alpha=alpha)
        what = "the nominal tracking loop (tracking poles and zero dynamics)"
    else:
        radius = zero_dynamics_radius(lin, values)
        what = "the zero dynamics"
    if math.isfinite(radius) and radius >= 1.0:
        raise CaseError.single(case.file, "--attraction", f"the linearization of {what} at the equilibrium is not stable (spectral radius "
                               f"{radius:.6g} >= 1): there is no region of attraction to certify")


def _frontiers(model, free_symbols, linearizations: dict) -> dict:
    """Name -> :func:`dtctl.numeric.mimo_region.stability_frontiers` along each free symbol (docs/mimo.md)."""
    from dtctl.numeric.mimo_region import stability_frontiers

    lin = _linearization(model, linearizations)
    bounded = {s.name: tuple(float(b) for b in model.bounds[s]) for s in model.parameters if s in model.bounds}
    return {s.name: stability_frontiers(lin, s.name, bounded, NUMERIC_BOX_POINTS) for s in free_symbols}


SYMBOLIC_MAX_ORDER = 2
"""Largest zero-dynamics order whose Jacobian is built symbolically (order 2: 16-38 s for the elbow-flexible
arm; order 4, two flexible links: unfinished); above, the numeric route of :mod:`dtctl.numeric.mimo_region`."""

NUMERIC_BOX_POINTS = 5
"""Grid points per bounded parameter of the numeric route's stability intervals (the symbolic route's 33
would cost minutes: each point is an eigenvalue problem of the linearization)."""


def _numeric_zero_dynamics(model, eta, free_symbols, linearizations: dict):
    """(verdict, jury) of the zero dynamics from the numeric linearization at the case's values (docs/mimo.md)."""
    import sympy

    from dtctl.analysis import JuryAnalysis, ZeroDynamicsVerdict
    from dtctl.numeric.mimo_region import stability_regions, zero_dynamics_in_coordinates

    lin = _linearization(model, linearizations)
    point = dict(zip(model.states, (sympy.Float(x) for x in model.equilibrium)))
    eta_jacobian = sympy.Matrix(list(eta)).jacobian(list(model.states)).xreplace(point)
    E = np.array(eta_jacobian.xreplace({s: sympy.Float(lin.defaults[i]) for i, s in enumerate(lin.value_symbols)}).evalf().tolist(), dtype=float)
    J = zero_dynamics_in_coordinates(lin, E, lin.defaults)
    eigenvalues = np.linalg.eigvals(J)
    radius = float(np.max(np.abs(eigenvalues)))
    verdict = ZeroDynamicsVerdict(J, eigenvalues, radius, bool(radius < 1.0))
    if not free_symbols:
        return verdict, None
    bounded = {s.name: tuple(float(b) for b in model.bounds[s]) for s in model.parameters if s in model.bounds}
    regions = stability_regions(lin, [s.name for s in free_symbols], bounded, NUMERIC_BOX_POINTS)
    note = (f"zero dynamics of order {len(eta)} > {SYMBOLIC_MAX_ORDER}: eigenvalues of the numeric linearization per design point "
            f"(dtctl/numeric/mimo_region.py), robust over {NUMERIC_BOX_POINTS} points per bounded parameter")
    return verdict, JuryAnalysis(tuple(free_symbols), (), (), (), regions, "eigenvalues", note)


def _check_internal(case, model, internal, total: int) -> None:
    n = model.n
    if len(internal.eta) != n - total:
        raise CaseError.single(case.file, "internal", f"expected n - sum g = {n} - {total} = {n - total} coordinates, found {len(internal.eta)}")
    if internal.rank < n:
        raise CaseError.single(
            case.file,
            "internal" if not internal.constructed else "",
            f"the map x -> (xi, eta) is singular at the equilibrium (Jacobian rank {internal.rank} < n = {n}); "
            "choose internal coordinates that complete xi to a coordinate change",
        )


def _tracking(case, degree: VectorRelativeDegree) -> StackedTracking:
    poles = case.spec.tracking.poles
    for i, (row, g) in enumerate(zip(poles, degree.degrees)):
        if len(row) != g:
            raise CaseError.single(
                case.file, f"tracking.poles[{i}]", f"expected g_{i + 1} = {g} poles (the relative degree of output {i + 1}), found {len(row)}"
            )
    Q = np.asarray(case.spec.lyapunov.Q, dtype=float)
    if Q.ndim != 0:
        raise CaseError.single(case.file, "lyapunov.Q", "for several outputs give a number (times the identity of every channel)")
    try:
        return stacked_tracking(poles, float(Q))
    except ValueError as exc:
        raise CaseError.single(case.file, "lyapunov.Q", str(exc)) from None


__all__ = ["MimoAnalysisResult", "StackedTracking", "TrackingDesign", "analyze_mimo", "stacked_tracking"]
