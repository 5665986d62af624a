"""The single-link flexible manipulator with m assumed modes (thesis section 4.2, Appendix C).

What is computed
----------------
The link is a uniform clamped-free Euler-Bernoulli beam on a rigid hub with a
point payload M_L (and, optionally, a payload rotary inertia J_p) at the tip.
With w(x, t) = Phi(x)^T delta(t) (eq C.1) the Lagrangian of eq C.8 gives
eq 4.1 / C.10,

    M(delta) [q'', delta''] + [h1 + Fri(q'), h2] + [0, k2 delta] + [D1 q', D2 delta'] = [tau, 0],

with (eq C.11, written for m modes)

    m11 = I0 + J0 + J_p + L^2 M_L + rhoA delta^T delta + M_L (Phi(L)^T delta)^2
    m2  = U + L M_L Phi(L) + J_p Phi'(L)
    M3  = rhoA I + M_L Phi(L) Phi(L)^T + J_p Phi'(L) Phi'(L)^T
    h1  = 2 M_L q' (Phi(L)^T delta)(Phi(L)^T delta') + 2 rhoA q' delta^T delta'
    h2  = -M_L q'^2 Phi(L) Phi(L)^T delta - rhoA q'^2 delta

where rhoA = link mass / L, J0 = rhoA L^3 / 3, U = rhoA int_0^L x Phi dx and
k2 = EI int_0^L Phi'' Phi''^T dx (eq C.7); a prime on q and delta is d/dt,
on Phi d/dx.  (Eq C.10 prints the second row's payload term as
L delta'' Phi(L); it is L q'' Phi(L), the transpose of the L M_L Phi(L)^T delta''
of the first row: M is symmetric.)  The h terms are the Christoffel terms of
this M, which depends on delta through m11 only.

Mode shapes (eq C.13)
---------------------
phi(x) = D [sinh kx - sin kx - s (cosh kx - cos kx)], s = (sin kL + sinh kL)/(cos kL + cosh kL),
with k L the roots of cosh(kL) cos(kL) + 1 = 0 (found with ``brentq``, the
i-th in [(i - 1) pi, i pi], as roots of the bounded cos b + 1/cosh b), and D
such that int_0^L phi^2 dx = 1 (``quad``).  The sign of D is free; it is
chosen so that phi_i(L) > 0 for every mode (the thesis prints phi_1(L) = +2.00).
The shape is evaluated as (1 - s)/2 e^(kx) - (1 + s)/2 e^(-kx) - sin kx + s cos kx,
with 1 - s = (cos kL - sin kL + e^(-kL))/(cos kL + cosh kL), so that no
difference of two large hyperbolic terms is formed.  omega_i = k_i^2 sqrt(EI / rhoA).

Choices
-------
* Normalization int_0^L phi^2 dx = 1 (Appendix C).  Section 4.6's printed
  phi_1(L) = 2.00, r3 = q2 = 4.00 and k2 = 17.45 belong to int phi^2 dx = L
  instead (tests/test_flexlink_builder.py works every printed value out).
  The physics does not depend on the normalization, but the modal coordinate
  delta_1, hence the re-defined output y = x1 + beta1 x3, the damping D2 (a
  number per modal coordinate) and beta1 do.
* J_p = 0 by default.  Section 4.6 calls I0 = 0.27 kg m^2 the "payload moment
  of inertia", but uses it only in r1 = I0 + J0 = 0.9497; as J_p it would also
  enter m12 and m22 through phi_1'(L) (Appendix C): p1 would be 1.59 and q1
  2.84 with the normalization of the printed phi_1(L) = 2, against the printed
  0.9983 and 1.5035.  It is therefore taken as the hub inertia I0 of Appendix C.
* Modal damping D2: one number for every mode, or one per mode.
* Friction ``"sigmoid"``: Fri = 4.77 [2/(1 + exp(-100 x2)) - 1] = 4.77 tanh(50 x2)
  (identical; tanh does not overflow).  ``"asymmetric"`` (section 6.2: 4.8 N m
  for positive and 4.55 N m for negative velocity): with s = tanh(50 x2),
  Fri = s [Fcp (1 + s) + Fcn (1 - s)] / 2, which tends to +Fcp and -Fcn, is
  smooth, and vanishes at x2 = 0 (the origin stays an equilibrium).
* Case constants are rounded to 12 significant digits (the loader turns
  float literals into exact rationals; 12 digits keep them short and make the
  file independent of the last bits of the quadrature).
* ``internal`` is written for m = 1 only (the thesis's eta); for m > 1 dtctl
  constructs it.  ``internal=True`` writes eq 4.13 for any m.  Cost of
  ``dtctl analyze`` (without ``--free``) on these cases: about 1 s for m = 1
  and 2, 3 s for m = 3 (it was 12 s and more than 15 minutes before the
  exact arithmetic of :mod:`dtctl.symbolic.exact`: sympy ``nullspace`` of the
  sampled input direction, the ``cancel`` of the zero-dynamics Jacobian and
  the second derivative of the map in the payload).  ``--free T --free
  beta1`` takes seconds for m >= 2 too: above order 3 the stability
  intervals come from the eigenvalues of the numeric zero-dynamics Jacobian
  (:mod:`dtctl.numeric.eigen_region`; the symbolic Jury conditions took more
  than 25 minutes for m = 2).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass, field

import numpy as np
import yaml
from scipy.integrate import quad
from scipy.optimize import brentq

__all__ = [
    "FRICTION_MODELS",
    "FlexlinkModel",
    "FlexlinkParameters",
    "ModeShape",
    "assemble",
    "flexlink_case",
    "flexlink_case_yaml",
    "mode_shapes",
]

FRICTION_MODELS = ("sigmoid", "asymmetric")
"""Coulomb friction models: section 4.6's sigmoid, section 6.2's asymmetric levels."""

_QUAD = {"epsabs": 1e-13, "epsrel": 1e-13, "limit": 200}
"""Tolerances of every ``quad`` call; the absolute one is scaled by a bound of the integral
(int phi_i'' phi_j'' dx <= k_i^2 k_j^2, int x phi dx <= L^1.5), so that off-diagonal
zeros do not ask for an unreachable accuracy."""

_DIGITS = 12
"""Significant digits of the numbers written into a case file."""

_OFF_DIAGONAL = 1e-9
"""Largest relative off-diagonal entry of int Phi Phi^T and k2 treated as zero (they are diagonal)."""


@dataclass(frozen=True)
class FlexlinkParameters:
    """Physical data of the flexible link (thesis section 4.6, 6.2; Appendix C).

    Parameters
    ----------
    length : float
        L [m], 1.2.
    link_mass : float
        Link mass [kg], 1.42 (rho A = link_mass / length).
    EI : float
        Flexural rigidity [N m^2], 2.44.
    hub_inertia : float
        I0 [kg m^2], 0.27.
    payload : float
        Payload mass M_L [kg], 0.5.
    payload_inertia : float
        Payload rotary inertia J_p [kg m^2], 0 (see the module notes).
    D1 : float
        Viscous hub damping [N m s], 0.59.
    D2 : float or sequence of float
        Modal (structural) damping, 0.4: one number for every mode, or one per
        mode (at least as many as modes are built; the first m are used).
    friction : str
        ``"sigmoid"`` or ``"asymmetric"``.
    coulomb : float
        Level of the sigmoid friction [N m], 4.77.
    coulomb_positive, coulomb_negative : float
        Levels of the asymmetric friction for positive / negative hub
        velocity [N m], 4.8 and 4.55 (section 6.2).
    friction_slope : float
        a in tanh(a x2), 50 (the printed sigmoid has 2/(1 + exp(-100 x2)) - 1 = tanh(50 x2)).
    """

    length: float = 1.2
    link_mass: float = 1.42
    EI: float = 2.44
    hub_inertia: float = 0.27
    payload: float = 0.5
    payload_inertia: float = 0.0
    D1: float = 0.59
    D2: float | tuple = 0.4
    friction: str = "sigmoid"
    coulomb: float = 4.77
    coulomb_positive: float = 4.8
    coulomb_negative: float = 4.55
    friction_slope: float = 50.0

    def __post_init__(self):
        if not isinstance(self.D2, (int, float)):
            object.__setattr__(self, "D2", tuple(float(v) for v in self.D2))
            if not self.D2:
                raise ValueError("D2 must be a number or a non-empty list of numbers")
        if self.friction not in FRICTION_MODELS:
            raise ValueError(f"friction must be one of {FRICTION_MODELS}, found {self.friction!r}")
        for name in ("length", "link_mass", "EI", "friction_slope"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, found {getattr(self, name)}")
        for name in ("hub_inertia", "payload", "payload_inertia"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative, found {getattr(self, name)}")

    @property
    def rhoA(self) -> float:
        """Mass per unit length rho A = link_mass / length [kg/m]."""
        return self.link_mass / self.length

    def modal_damping(self, m: int) -> np.ndarray:
        """The damping D2 of each of the first m modes, shape (m,).

        Parameters
        ----------
        m : int
        """
        if isinstance(self.D2, tuple):
            if len(self.D2) < m:
                raise ValueError(f"D2 gives {len(self.D2)} modal dampings, {m} modes need {m}")
            return np.array(self.D2[:m], dtype=float)
        return np.full(m, float(self.D2))


@dataclass(frozen=True)
class ModeShape:
    """One clamped-free mode shape phi_i(x) of eq C.13, normalized int_0^L phi^2 dx = 1.

    Attributes
    ----------
    index : int
        i = 1, 2, ...
    beta : float
        k_i L, the i-th root of cosh(kL) cos(kL) + 1 = 0.
    length : float
        L [m].
    scale : float
        D of eq C.13 (its sign makes phi_i(L) > 0).
    phi_L, dphi_L : float
        phi_i(L) and phi_i'(L).
    """

    index: int
    beta: float
    length: float
    scale: float
    phi_L: float
    dphi_L: float

    @property
    def k(self) -> float:
        """Wave number k_i = beta / L [1/m]."""
        return self.beta / self.length

    def __call__(self, x, derivative: int = 0):
        """phi_i(x) or its derivative of order ``derivative`` (0 to 4), for scalar or array x."""
        return self.scale * _raw_shape(self.beta, self.length, x, derivative)


def _raw_shape(beta: float, length: float, x, derivative: int = 0):
    """Eq C.13 with D = 1, or its x-derivative, in the cancellation-free form (module notes)."""
    if derivative not in (0, 1, 2, 3, 4):
        raise ValueError(f"derivative must be 0..4, found {derivative}")
    k = beta / length
    z = k * np.asarray(x, dtype=float)
    eb = math.exp(-beta)
    denominator = math.cos(beta) + math.cosh(beta)
    s = (math.sin(beta) + math.sinh(beta)) / denominator
    # (1 - s)/2 e^z, with e^z / cosh(beta) written as e^(z - beta) / ((1 + e^(-2 beta))/2)
    grow = (math.cos(beta) - math.sin(beta) + eb) * np.exp(z - beta) / (2 * math.cos(beta) * eb + 1 + eb * eb)
    decay = (1 + s) / 2 * np.exp(-z)
    sin, cos = np.sin(z), np.cos(z)
    n = derivative % 4
    exponential = grow - decay if n % 2 == 0 else grow + decay
    trig = (-sin + s * cos, -cos - s * sin, sin - s * cos, cos + s * sin)[n]
    value = k**derivative * (exponential + trig)
    return value if np.ndim(value) else float(value)


def _frequency_root(i: int) -> float:
    """The i-th root of cosh(b) cos(b) + 1 = 0, i.e. of cos(b) + 1/cosh(b), in [(i - 1) pi, i pi]."""

    def g(b):
        e = math.exp(-b)
        return math.cos(b) + 2 * e / (1 + e * e)

    return brentq(g, (i - 1) * math.pi, i * math.pi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)


def _integral(function, length: float, scale: float = 1.0) -> float:
    """int_0^length function dx; ``scale`` bounds |integral| (sets the absolute tolerance of zeros)."""
    value, _ = quad(function, 0.0, length, epsabs=_QUAD["epsabs"] * scale, epsrel=_QUAD["epsrel"], limit=_QUAD["limit"])
    return float(value)


def mode_shapes(m: int, length: float = 1.2) -> tuple:
    """The first m clamped-free mode shapes (eq C.13), normalized int_0^L phi_i^2 dx = 1.

    Parameters
    ----------
    m : int
        Number of modes, >= 1.
    length : float
        Link length L [m].

    Returns
    -------
    tuple of ModeShape
    """
    if not isinstance(m, (int, np.integer)) or isinstance(m, bool) or m < 1:
        raise ValueError(f"the number of modes must be an integer >= 1, found {m!r}")
    if not length > 0:
        raise ValueError(f"the length must be positive, found {length}")
    shapes = []
    for i in range(1, int(m) + 1):
        beta = _frequency_root(i)
        norm2 = _integral(lambda x, beta=beta: _raw_shape(beta, length, x) ** 2, length)
        scale = 1.0 / math.sqrt(norm2)
        if _raw_shape(beta, length, length) < 0:
            scale = -scale
        shapes.append(
            ModeShape(
                index=i,
                beta=beta,
                length=float(length),
                scale=scale,
                phi_L=scale * _raw_shape(beta, length, length),
                dphi_L=scale * _raw_shape(beta, length, length, 1),
            )
        )
    return tuple(shapes)


@dataclass(frozen=True)
class FlexlinkModel:
    """The numbers of the m-mode model (eqs C.7, C.10, C.11) and the thesis's names for m = 1.

    Attributes
    ----------
    params : FlexlinkParameters
    modes : tuple of ModeShape
    rhoA : float
        link_mass / length [kg/m].
    J0 : float
        rho A L^3 / 3 [kg m^2].
    gram : ndarray, shape (m, m)
        int_0^L Phi Phi^T dx (the identity, by quadrature).
    U : ndarray, shape (m,)
        rho A int_0^L x Phi dx.
    k2 : ndarray, shape (m, m)
        EI int_0^L Phi'' Phi''^T dx (diagonal EI k_i^4, by quadrature).
    phi_L, dphi_L : ndarray, shape (m,)
        Phi(L), Phi'(L).
    omega : ndarray, shape (m,)
        k_i^2 sqrt(EI / rho A) [rad/s].
    D2 : ndarray, shape (m,)
        Modal damping of each mode.
    """

    params: FlexlinkParameters
    modes: tuple
    rhoA: float
    J0: float
    gram: np.ndarray = field(repr=False)
    U: np.ndarray = field(repr=False)
    k2: np.ndarray = field(repr=False)
    phi_L: np.ndarray = field(repr=False)
    dphi_L: np.ndarray = field(repr=False)
    omega: np.ndarray = field(repr=False)
    D2: np.ndarray = field(repr=False)

    @property
    def m(self) -> int:
        """Number of modes."""
        return len(self.modes)

    @property
    def m11_0(self) -> float:
        """M_L-free, delta-free part of m11: I0 + J0 + J_p."""
        p = self.params
        return p.hub_inertia + self.J0 + p.payload_inertia

    @property
    def m11_ML(self) -> float:
        """Coefficient of M_L in m11 at delta = 0: L^2."""
        return self.params.length**2

    @property
    def m2_0(self) -> np.ndarray:
        """M_L-free part of m2: U + J_p Phi'(L)."""
        return self.U + self.params.payload_inertia * self.dphi_L

    @property
    def m2_ML(self) -> np.ndarray:
        """Coefficient of M_L in m2: L Phi(L)."""
        return self.params.length * self.phi_L

    @property
    def M3_0(self) -> np.ndarray:
        """M_L-free part of M3: rho A int Phi Phi^T + J_p Phi'(L) Phi'(L)^T."""
        return self.rhoA * self.gram + self.params.payload_inertia * np.outer(self.dphi_L, self.dphi_L)

    @property
    def M3_ML(self) -> np.ndarray:
        """Coefficient of M_L in M3: Phi(L) Phi(L)^T."""
        return np.outer(self.phi_L, self.phi_L)

    def mass_matrix(self, delta, ML: float | None = None) -> np.ndarray:
        """M(delta) of eq C.11, shape (m + 1, m + 1).

        Parameters
        ----------
        delta : array_like, shape (m,)
        ML : float, optional
            Payload mass; default the parameters' value.
        """
        ML = self.params.payload if ML is None else ML
        delta = np.asarray(delta, dtype=float)
        tip = float(self.phi_L @ delta)
        out = np.empty((self.m + 1, self.m + 1))
        out[0, 0] = self.m11_0 + self.m11_ML * ML + self.rhoA * float(delta @ delta) + ML * tip**2
        out[0, 1:] = out[1:, 0] = self.m2_0 + ML * self.m2_ML
        out[1:, 1:] = self.M3_0 + ML * self.M3_ML
        return out

    def thesis_names(self) -> dict:
        """Section 4.6's names, from the first mode (m11 = r1 + r2 M_L + (rhoA + r3 M_L) x3^2, ...).

        Returns
        -------
        dict
            r1 = I0 + J0 + J_p, r2 = L^2, r3 = phi1(L)^2, p1 = U1 + J_p phi1'(L),
            p2 = L phi1(L), q1 = rho A int phi1^2 + J_p phi1'(L)^2 (= rho A),
            q2 = phi1(L)^2, phi1L, k2 = EI int phi1''^2, omega1, J0, rhoA.
        """
        phi1 = float(self.phi_L[0])
        return {
            "r1": self.m11_0,
            "r2": self.m11_ML,
            "r3": phi1**2,
            "p1": float(self.m2_0[0]),
            "p2": float(self.m2_ML[0]),
            "q1": float(self.M3_0[0, 0]),
            "q2": float(self.M3_ML[0, 0]),
            "phi1L": phi1,
            "k2": float(self.k2[0, 0]),
            "omega1": float(self.omega[0]),
            "J0": self.J0,
            "rhoA": self.rhoA,
        }


def assemble(params: FlexlinkParameters | None = None, m: int = 1) -> FlexlinkModel:
    """Compute the numbers of the m-mode flexible-link model (Appendix C).

    Parameters
    ----------
    params : FlexlinkParameters, optional
        Default: the thesis's data.
    m : int
        Number of assumed modes.

    Returns
    -------
    FlexlinkModel
    """
    params = FlexlinkParameters() if params is None else params
    L = params.length
    modes = mode_shapes(m, L)
    rhoA = params.rhoA
    gram = np.empty((m, m))
    k2 = np.empty((m, m))
    for i, a in enumerate(modes):
        for j, b in enumerate(modes[: i + 1]):
            gram[i, j] = gram[j, i] = _integral(lambda x, a=a, b=b: a(x) * b(x), L)
            k2[i, j] = k2[j, i] = params.EI * _integral(lambda x, a=a, b=b: a(x, 2) * b(x, 2), L, (a.k * b.k) ** 2)
    U = np.array([rhoA * _integral(lambda x, a=a: x * a(x), L, L**1.5) for a in modes])
    return FlexlinkModel(
        params=params,
        modes=modes,
        rhoA=rhoA,
        J0=rhoA * L**3 / 3,
        gram=gram,
        U=U,
        k2=k2,
        phi_L=np.array([a.phi_L for a in modes]),
        dphi_L=np.array([a.dphi_L for a in modes]),
        omega=np.array([a.k**2 * math.sqrt(params.EI / rhoA) for a in modes]),
        D2=params.modal_damping(m),
    )


# ---------------------------------------------------------------- case file


def _round(value: float) -> float:
    return float(f"{float(value):.{_DIGITS}g}")


def _check_diagonal(matrix: np.ndarray, what: str) -> None:
    d = np.sqrt(np.abs(np.diag(matrix)))
    off = matrix - np.diag(np.diag(matrix))
    worst = float(np.max(np.abs(off) / np.outer(d, d))) if matrix.size > 1 else 0.0
    if worst > _OFF_DIAGONAL:
        raise ArithmeticError(f"{what} is not diagonal (relative off-diagonal {worst:.3g}): quadrature failed")


def _mass_name(a: int, b: int, size: int) -> str:
    return f"m{a}{b}" if size < 10 else f"m{a}_{b}"


def _internal_definitions(m: int, size: int) -> dict:
    """c = -M3^-1 m2 (Cramer's rule on the definition names m22, m23, ...), for eta of eq 4.13."""
    import sympy

    from dtctl.case.expr import to_text

    M3 = sympy.Matrix(m, m, lambda i, j: sympy.Symbol(_mass_name(min(i, j) + 2, max(i, j) + 2, size)))
    m2 = sympy.Matrix(m, 1, lambda i, _: sympy.Symbol(_mass_name(1, i + 2, size)))
    if m == 1:
        return {"c1": to_text(-m2[0] / M3[0, 0])}
    out = {"detM3": to_text(M3.det())}
    numerators = -(M3.adjugate() * m2)
    for i in range(m):
        out[f"c{i + 1}"] = f"({to_text(sympy.expand(numerators[i]))})/detM3"
    return out


def _case_document(
    modes: int,
    payload: float,
    design_T: float,
    beta1: float,
    friction: str | None,
    name: str | None,
    params: FlexlinkParameters | None,
    internal: bool | None = None,
) -> tuple[dict, dict]:
    """The case as a plain mapping, and comments keyed by (section, key) for the YAML text."""
    params = FlexlinkParameters() if params is None else params
    if friction is not None and friction != params.friction:
        params = dataclasses.replace(params, friction=friction)
    if payload is None:
        payload = params.payload
    if not 0.0 <= payload <= 2.0:
        raise ValueError(f"the payload must lie in the estimator's box [0, 2] kg, found {payload}")
    if not design_T > 0:
        raise ValueError(f"the sampling period must be positive, found {design_T}")
    model = assemble(params, modes)
    _check_diagonal(model.gram, "int Phi Phi^T dx")
    _check_diagonal(model.k2, "k2")
    m = model.m
    size = m + 1
    jp = params.payload_inertia != 0
    pos = [f"x{2 * i + 1}" for i in range(size)]  # x1 = q, x3 = delta1, ...
    vel = [f"x{2 * i + 2}" for i in range(size)]
    dpos, dvel = pos[1:], vel[1:]
    comments: dict = {}

    constants = {"Llink": _round(params.length), "rhoA": _round(model.rhoA)}
    comments["constants", "Llink"] = "link length L [m]"
    comments["constants", "rhoA"] = f"rho A = link mass / L = {params.link_mass:g}/{params.length:g} [kg/m]"
    constants["r1"] = _round(model.m11_0)
    comments["constants", "r1"] = (
        f"I0 + J0 + J_p = {params.hub_inertia:g} + {_round(model.J0):g} + {params.payload_inertia:g}"
        " (J0 = rho A L^3/3) [kg m^2]"
    )
    constants["r2"] = _round(model.m11_ML)
    comments["constants", "r2"] = "L^2, multiplies M_L in m11 [m^2]"
    if jp:
        constants["Jp"] = _round(params.payload_inertia)
        comments["constants", "Jp"] = "payload rotary inertia J_p [kg m^2]"
    constants["D1"] = _round(params.D1)
    comments["constants", "D1"] = "viscous hub damping"
    uniform_damping = not isinstance(params.D2, tuple)
    if uniform_damping:
        constants["D2"] = _round(params.D2)
        comments["constants", "D2"] = "modal damping, every mode"
    for i, shape in enumerate(model.modes, start=1):
        tag = " (thesis phi1(L) = 2.00 is for int phi^2 = L)" if i == 1 else ""
        constants[f"phi{i}L"] = _round(model.phi_L[i - 1])
        comments["constants", f"phi{i}L"] = f"phi_{i}(L), int phi_{i}^2 dx = 1, k_{i} L = {shape.beta:.6f}{tag}"
        if jp:
            constants[f"dphi{i}L"] = _round(model.dphi_L[i - 1])
            comments["constants", f"dphi{i}L"] = f"phi_{i}'(L)"
        constants[f"U{i}"] = _round(model.U[i - 1])
        comments["constants", f"U{i}"] = f"rho A int x phi_{i} dx" + (" (thesis p1)" if i == 1 else "")
        constants[f"k2_{i}"] = _round(model.k2[i - 1, i - 1])
        comments["constants", f"k2_{i}"] = (
            f"EI int phi_{i}''^2 dx = omega_{i}^2 rho A, omega_{i} = {model.omega[i - 1]:.4f} rad/s"
        )
        if not uniform_damping:
            constants[f"D2_{i}"] = _round(model.D2[i - 1])
            comments["constants", f"D2_{i}"] = f"modal damping of mode {i}"
    if params.friction == "sigmoid":
        constants["Fc"] = _round(params.coulomb)
        comments["constants", "Fc"] = "Coulomb friction level [N m] (section 4.6)"
    else:
        constants["Fcp"] = _round(params.coulomb_positive)
        constants["Fcn"] = _round(params.coulomb_negative)
        comments["constants", "Fcp"] = "Coulomb friction for x2 > 0 [N m] (section 6.2)"
        comments["constants", "Fcn"] = "Coulomb friction for x2 < 0 [N m] (section 6.2)"

    tip = " + ".join(f"phi{i}L*{x}" for i, x in enumerate(dpos, start=1))
    tip_rate = " + ".join(f"phi{i}L*{v}" for i, v in enumerate(dvel, start=1))
    squares = " + ".join(f"{x}**2" for x in dpos)
    products = " + ".join(f"{x}*{v}" for x, v in zip(dpos, dvel))
    group = (lambda text: f"({text})") if m > 1 else (lambda text: text)
    definitions = {"wL": tip, "wLdot": tip_rate}
    comments["definitions", "wL"] = "Phi(L)^T delta: tip deflection w(L, t) (eq C.1)"
    comments["definitions", "wLdot"] = "Phi(L)^T d(delta)/dt"
    m11 = f"r1 + r2*ML + rhoA*{group(squares)} + ML*wL**2"
    definitions[_mass_name(1, 1, size)] = m11
    comments["definitions", _mass_name(1, 1, size)] = "eq C.11: I0 + J0 + J_p + L^2 M_L + rhoA delta^T delta + M_L (Phi(L)^T delta)^2"
    for i in range(1, size):
        entry = f"U{i} + Llink*phi{i}L*ML"
        if jp:
            entry += f" + Jp*dphi{i}L"
        definitions[_mass_name(1, i + 1, size)] = entry
    comments["definitions", _mass_name(1, 2, size)] = "m2 = U + L M_L Phi(L) + J_p Phi'(L)"
    for i in range(1, size):
        for j in range(i, size):
            terms = ["rhoA"] if i == j else []
            terms.append(f"ML*phi{i}L**2" if i == j else f"ML*phi{i}L*phi{j}L")
            if jp:
                terms.append(f"Jp*dphi{i}L**2" if i == j else f"Jp*dphi{i}L*dphi{j}L")
            definitions[_mass_name(i + 1, j + 1, size)] = " + ".join(terms)
    comments["definitions", _mass_name(2, 2, size)] = "M3 = rhoA I + M_L Phi(L) Phi(L)^T + J_p Phi'(L) Phi'(L)^T"
    definitions["h1"] = f"2*ML*x2*wL*wLdot + 2*rhoA*x2*{group(products)}"
    comments["definitions", "h1"] = "eq C.11: 2 M_L q' (Phi(L)^T delta)(Phi(L)^T delta') + 2 rhoA q' delta^T delta'"
    for i, x in enumerate(dpos, start=1):
        definitions[f"h{i + 1}"] = f"-ML*x2**2*phi{i}L*wL - rhoA*x2**2*{x}"
    comments["definitions", "h2"] = "eq C.11: h2 = -M_L q'^2 Phi(L) Phi(L)^T delta - rhoA q'^2 delta"
    slope = f"{params.friction_slope:g}"
    if params.friction == "sigmoid":
        definitions["fri"] = f"Fc*tanh({slope}*x2)"
        comments["definitions", "fri"] = "4.77 [2/(1 + exp(-100 x2)) - 1], written as the identical tanh form"
    else:
        s = f"tanh({slope}*x2)"
        definitions["fri"] = f"{s}*(Fcp*(1 + {s}) + Fcn*(1 - {s}))/2"
        comments["definitions", "fri"] = "-> +Fcp for x2 > 0, -> -Fcn for x2 < 0, 0 at x2 = 0"
    give_internal = (m == 1) if internal is None else bool(internal)
    if give_internal:
        definitions.update(_internal_definitions(m, size))
        comments["definitions", "c1"] = (
            "section 4.6 (eq 4.13): c1 = -m12/m22" if m == 1 else "c = -M3^-1 m2 (eq 4.13 for m modes)"
        )

    mass = [[_mass_name(min(a, b), max(a, b), size) for b in range(1, size + 1)] for a in range(1, size + 1)]
    forces = ["h1 + D1*x2 + fri"]
    for i, (x, v) in enumerate(zip(dpos, dvel), start=1):
        damping = "D2" if uniform_damping else f"D2_{i}"
        forces.append(f"h{i + 1} + {damping}*{v} + k2_{i}*{x}")

    case_name = name if name is not None else f"flexlink-m{m}"
    plural = "mode" if m == 1 else "modes"
    doc = {
        "name": case_name,
        "title": (
            f"Single-link flexible manipulator, {m} clamped-free assumed {plural} (Appendix C), "
            "Euler model Sigma1 (thesis section 4.2)"
        ),
        "kind": "continuous",
        "states": [x for pair in zip(pos, vel) for x in pair],
        "input": "u",
        "parameters": {"ML": {"value": float(payload), "unknown": True, "bounds": [0.0, 2.0]}},
        "constants": constants,
        "design": {"T": float(design_T), "beta1": float(beta1)},
        "definitions": definitions,
        "mechanics": {
            "positions": pos,
            "velocities": vel,
            "mass": mass,
            "forces": forces,
            "input_map": [1] + [0] * m,
        },
        "discretization": {"method": "euler", "period": "T"},
        "output": "x1 + beta1*x3",
        "outputs": {"yt": "x1 + wL/Llink"},
    }
    if give_internal:
        doc["internal"] = list(dpos) + [f"-c{i}*x2 + {v}" for i, v in enumerate(dvel, start=1)]
        comments["top", "internal"] = (
            "thesis section 4.6 (eq 4.13 with m = 1)" if m == 1
            else "eq 4.13: eta = (delta, d delta/dt - c dq/dt), input-free since M^-1 e1 ~ (1, -M3^-1 m2)"
        )
    doc["tracking"] = {"poles": [0.45, 0.5]}
    doc["lyapunov"] = {"Q": 1}
    comments["top", "states"] = (
        "x1 = q (hub angle), x2 = dq/dt, "
        + ", ".join(f"{x} = delta{i}, {v} = d delta{i}/dt" for i, (x, v) in enumerate(zip(dpos, dvel), start=1))
    )
    comments["top", "output"] = "re-defined output y = x1 + beta1 x3 (first mode, section 4.6)"
    comments["top", "outputs"] = "yt: normalized tip position (eq 4.4, alpha = 1)"
    comments["parameters", "ML"] = "payload mass [kg]"
    comments["design", "T"] = "sampling period [s]"
    comments["design", "beta1"] = "output re-definition y = x1 + beta1 x3"
    comments["discretization", "method"] = "thesis eq 4.5 (Sigma1)"
    return doc, comments


def flexlink_case(
    modes: int = 1,
    payload: float = 0.5,
    design_T: float = 0.01,
    beta1: float = 1.0,
    friction: str = "sigmoid",
    name: str | None = None,
    params: FlexlinkParameters | None = None,
    internal: bool | None = None,
) -> dict:
    """The flexible-link case file (CASE_FORMAT.md) with ``modes`` assumed modes, as a plain mapping.

    Parameters
    ----------
    modes : int
        Number of assumed modes m (states x1 = q, x2 = dq/dt, x3 = delta1, x4 = d delta1/dt, ...).
    payload : float
        Value of the unknown parameter ML [kg], in its box [0, 2].
    design_T : float
        Default sampling period T [s].
    beta1 : float
        Default output re-definition coefficient (y = x1 + beta1 x3).
    friction : str
        ``"sigmoid"`` or ``"asymmetric"``; overrides ``params.friction`` (pass
        ``params.friction`` to keep it).
    name : str, optional
        Case name; default ``flexlink-m<modes>``.
    params : FlexlinkParameters, optional
        The physical data; default the thesis's.
    internal : bool, optional
        Write ``internal`` (eq 4.13: eta = (delta, d delta/dt - c dq/dt), c = -M3^-1 m2).
        Default (None): for m = 1 only, so that dtctl constructs eta for m > 1.

    Returns
    -------
    dict
        Keys in case-file order.
    """
    return _case_document(modes, payload, design_T, beta1, friction, name, params, internal)[0]


def flexlink_case_yaml(
    modes: int = 1,
    payload: float = 0.5,
    design_T: float = 0.01,
    beta1: float = 1.0,
    friction: str = "sigmoid",
    name: str | None = None,
    params: FlexlinkParameters | None = None,
    internal: bool | None = None,
) -> str:
    """The case of :func:`flexlink_case` as YAML text with explanatory comments (deterministic).

    Parameters
    ----------
    modes, payload, design_T, beta1, friction, name, params, internal
        As for :func:`flexlink_case`.

    Returns
    -------
    str
        Loads with :func:`dtctl.case.loader.load_case`; ``yaml.safe_load`` of it
        equals :func:`flexlink_case` of the same arguments.
    """
    doc, comments = _case_document(modes, payload, design_T, beta1, friction, name, params, internal)
    call = (
        f"flexlink_case_yaml(modes={modes}, payload={payload!r}, design_T={design_T!r}, "
        f"beta1={beta1!r}, friction={friction!r}"
        + (f", name={name!r}" if name is not None else "")
        + (", params=<custom>" if params is not None else "")
        + (f", internal={internal!r}" if internal is not None else "")
        + ")"
    )
    lines = [
        f"# Generated by `dtctl case flexlink --modes {modes}`",
        f"# (dtctl.models.flexlink.{call}); regenerate rather than edit.",
        "# Thesis Appendix C (eqs C.1-C.13) with m assumed modes; physical data of section 4.6.",
        "# Mode shapes normalized int_0^L phi_i^2 dx = 1 (Appendix C), so phi1(L) = 2/sqrt(L), not the",
        "# printed 2.00 (which is int phi^2 dx = L); constants rounded to 12 significant digits.",
    ]
    if modes >= 2:
        lines.append(
            f"# n = {2 * modes + 2}: `dtctl analyze` and `--free T --free beta1` take seconds"
            " (stability intervals from eigenvalues: zero dynamics of order > 3)."
        )
    for key, value in doc.items():
        lines.extend(_render_top(key, value, comments))
    text = "\n".join(lines) + "\n"
    if yaml.safe_load(text) != doc:  # the renderer is small; never ship a file that reads differently
        raise AssertionError("internal error: the YAML text does not read back as the case")
    return text


_PLAIN = re.compile(r"^[A-Za-z0-9_(\-][A-Za-z0-9_ +\-*/().]*$")


def _scalar(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"not a finite number: {value}")
        text = repr(value)
        if "e" in text and "." not in text.split("e")[0]:
            mantissa, exponent = text.split("e")
            text = f"{mantissa}.0e{exponent}"
        return text
    text = str(value)
    if _PLAIN.match(text) and not text.endswith(" ") and yaml.safe_load(text) == text:
        return text
    return json.dumps(text)


def _flow(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    return _scalar(value)


def _with_comment(text: str, comment: str | None) -> str:
    return f"{text}   # {comment}" if comment else text


def _render_top(key: str, value, comments: dict) -> list:
    top = comments.get(("top", key))
    if not isinstance(value, dict):
        if top and key == "states":
            return [f"# {top}", f"{key}: {_flow(value)}"]
        return [_with_comment(f"{key}: {_flow(value)}", top)]
    lines = [_with_comment(f"{key}:", top)]
    for sub, item in value.items():
        comment = comments.get((key, sub))
        if isinstance(item, list) and item and isinstance(item[0], (list, str)) and key == "mechanics" and sub in ("mass", "forces"):
            lines.append(f"  {sub}:")
            lines.extend(f"    - {_flow(row)}" for row in item)
        else:
            lines.append(_with_comment(f"  {sub}: {_flow(item)}", comment))
    return lines
