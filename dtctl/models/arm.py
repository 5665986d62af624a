"""A planar multi-link arm, rigid or with assumed clamped-free modes, as a MIMO case (issue 17).

What is computed
----------------
``sympy.physics.mechanics`` does the derivation: the kinematics of every
point of every link (reference frames rotated by the joint angles and, for a
flexible link, by the tip slope of the link before it), the Lagrangian and
Lagrange's equations (``LagrangesMethod``) with the joint torques applied
between neighbouring frames.  dtctl only integrates the kinetic energy
density along each link and writes the case.

A point at distance x along link i (frame A_i, origin O_i) sits at
O_i + x A_i.x + w_i(x) A_i.y, with w_i = sum_j phi_j(x) delta_ij (the
assumed modes of Appendix C, eq C.1; rigid links have none).  Its squared
speed is a polynomial in x and the phi_j(x), of degree 2, so that

    T_i = 1/2 int_0^L rhoA |v|^2 dx

needs only the moments int rhoA x^a dx (a <= 2: m_i, m_i l_i / 2,
m_i l_i^2 / 3, written symbolically), int rhoA phi_j dx, int rhoA x phi_j dx
(numbers, from :func:`dtctl.models.flexlink.mode_shapes`) and
int rhoA phi_j phi_k dx = rhoA delta_jk (the normalization int phi^2 dx = 1).
The elastic energy is 1/2 sum_j EI k_j^4 delta_ij^2 (int phi_j'' phi_k'' dx =
k_j^4 delta_jk for clamped-free shapes normalized to int phi^2 = 1).

Also in the Lagrangian: the hub inertia J1 of joint 1, the elbow motor as a
point mass m_h with rotary inertia J2 at the root of each further link, and
the payload M_L (the unknown parameter) as a point mass at the tip of the
last link.  Joint torques tau_i act between frame A_i and the tip frame of
link i - 1 (the ground for i = 1), with viscous joint damping D_i; modal
damping Dm delta_ij' is added to the generalized forces.  The arm moves in a
horizontal plane (no gravity), so x = 0, u = 0 is an equilibrium.

Outputs (eq 4.4 per link): y_i = q_i + beta_i delta_i1 with a design symbol
beta_i for each flexible link, y_i = q_i for a rigid one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy
import yaml
from sympy.physics.mechanics import LagrangesMethod, Point, ReferenceFrame, dynamicsymbols, msubs

from dtctl.case.expr import to_text

__all__ = ["ArmParameters", "arm_case", "arm_case_yaml", "arm_equations"]


@dataclass(frozen=True)
class ArmParameters:
    """Physical data of a planar arm (defaults: a small laboratory two-link arm).

    Parameters
    ----------
    lengths : tuple of float
        Link lengths l_i [m].
    masses : tuple of float
        Link masses m_i [kg] (uniform links, rhoA = m_i / l_i).
    EI : tuple of float
        Flexural rigidity of each link [N m^2] (used for flexible links).
    hub_inertia : float
        J1, rotary inertia of the first joint's hub [kg m^2].
    elbow_mass : float
        m_h, point mass of each further joint's motor [kg].
    elbow_inertia : float
        J2, rotary inertia of each further joint's motor [kg m^2].
    joint_damping : float
        D_i, viscous damping of every joint [N m s].
    modal_damping : float
        Dm, damping of every modal coordinate.
    """

    lengths: tuple = (0.6, 0.5)
    masses: tuple = (1.0, 0.8)
    EI: tuple = (6.0, 3.0)
    hub_inertia: float = 0.05
    elbow_mass: float = 0.5
    elbow_inertia: float = 0.01
    joint_damping: float = 0.2
    modal_damping: float = 0.4


@dataclass(frozen=True)
class ArmEquations:
    """M(x) qdd + F(x) = G u of the arm, in plain (case-file) symbols.

    Attributes
    ----------
    positions, velocities : tuple of sympy.Symbol
        Joint angles first, then modal coordinates; their rates in the same order.
    inputs : tuple of sympy.Symbol
        The joint torques.
    mass, forces, input_map : sympy.Matrix
        M (size x size), F (size x 1), G (size x links).
    constants : dict
        Constant name -> value (the symbols in M and F other than states and ML).
    flexible : tuple of int
        Indices (0-based) of the flexible links.
    """

    positions: tuple
    velocities: tuple
    inputs: tuple
    mass: sympy.Matrix
    forces: sympy.Matrix
    input_map: sympy.Matrix
    constants: dict
    flexible: tuple


def _digits(value: float) -> float:
    return float(f"{value:.12g}")


def arm_equations(links: int = 2, flexible: int = 0, modes: int = 1, params: ArmParameters | None = None) -> ArmEquations:
    """Derive the arm's equations with ``sympy.physics.mechanics`` (module docstring).

    Parameters
    ----------
    links : int
        Number of links (2 for the shipped cases).
    flexible : int
        How many links, counted from the tip, are flexible (0 .. links).
    modes : int
        Assumed modes per flexible link.
    params : ArmParameters, optional

    Returns
    -------
    ArmEquations
    """
    params = ArmParameters() if params is None else params
    if links < 1 or len(params.lengths) < links or len(params.masses) < links:
        raise ValueError(f"need lengths and masses for {links} links")
    if not 0 <= flexible <= links:
        raise ValueError(f"flexible must lie in 0..{links}, found {flexible}")
    if modes < 1:
        raise ValueError(f"modes must be >= 1, found {modes}")
    flex = tuple(range(links - flexible, links))
    shapes = {}
    if flex:
        from dtctl.models.flexlink import _integral, mode_shapes

    constants: dict = {}
    lengths = [sympy.Symbol(f"l{i + 1}", real=True) for i in range(links)]
    masses = [sympy.Symbol(f"m{i + 1}", real=True) for i in range(links)]
    for i in range(links):
        constants[lengths[i]] = float(params.lengths[i])
        constants[masses[i]] = float(params.masses[i])
    J1, mh, J2 = (sympy.Symbol(n, real=True) for n in ("J1", "mh", "J2"))
    Dj, Dm = sympy.Symbol("Dj", real=True), sympy.Symbol("Dm", real=True)
    constants.update({J1: params.hub_inertia, Dj: params.joint_damping})
    if links > 1:
        constants.update({mh: params.elbow_mass, J2: params.elbow_inertia})
    if flex:
        constants[Dm] = params.modal_damping
    ML = sympy.Symbol("ML", real=True)

    q = [dynamicsymbols(f"q{i + 1}") for i in range(links)]
    taus = [sympy.Symbol(f"tau{i + 1}", real=True) for i in range(links)]
    deltas: dict = {}
    phi_sym: dict = {}
    x = sympy.Symbol("s_along", real=True)
    moments: dict = {}
    elastic = sympy.Integer(0)
    for i in flex:
        length = float(params.lengths[i])
        shapes[i] = mode_shapes(modes, length)
        rho = params.masses[i] / length
        deltas[i] = [dynamicsymbols(f"e{i + 1}_{j + 1}") for j in range(modes)]
        phi_sym[i] = [sympy.Symbol(f"phi{i + 1}_{j + 1}", real=True) for j in range(modes)]
        for j, shape in enumerate(shapes[i]):
            tag = f"{i + 1}_{j + 1}"
            S, U, P, dP, K = (sympy.Symbol(f"{n}{tag}", real=True) for n in ("S", "U", "P", "dP", "K"))
            constants[S] = _digits(rho * _integral(shape, length))
            constants[U] = _digits(rho * _integral(lambda s, shape=shape: s * shape(s), length))
            constants[P] = _digits(shape.phi_L)
            constants[dP] = _digits(shape.dphi_L)
            constants[K] = _digits(params.EI[i] * shape.k**4)
            moments[i, j] = (S, U, P, dP)
            elastic += K * deltas[i][j] ** 2 / 2

    N = ReferenceFrame("N")
    origin = Point("O")
    origin.set_vel(N, 0)
    frames, tips, tip_frames = [], [], []
    base, base_frame = origin, N
    kinetic = J1 * sympy.diff(q[0], dynamicsymbols._t) ** 2 / 2
    forcelist = []
    for i in range(links):
        A = base_frame.orientnew(f"A{i + 1}", "Axis", [q[i], base_frame.z])
        frames.append(A)
        torque = taus[i] - Dj * sympy.diff(q[i], dynamicsymbols._t)
        forcelist.append((A, torque * N.z))
        if i > 0:
            forcelist.append((base_frame, -torque * N.z))
            # the motor at the root of link i: point mass and rotary inertia
            kinetic += mh * base.vel(N).dot(base.vel(N)) / 2 + J2 * A.ang_vel_in(N).dot(A.ang_vel_in(N)) / 2
        rho = masses[i] / lengths[i]
        w = sum((phi_sym[i][j] * deltas[i][j] for j in range(modes)), sympy.Integer(0)) if i in flex else sympy.Integer(0)
        point = base.locatenew(f"P{i + 1}", x * A.x + w * A.y)
        v = point.pos_from(origin).dt(N)
        density = sympy.expand(v.dot(v))
        kinetic += _integrate_along(density, x, phi_sym.get(i, []), rho, lengths[i], moments, i) / 2
        # the tip of link i: position and frame (rotated by the tip slope)
        if i in flex:
            w_tip = sum((moments[i, j][2] * deltas[i][j] for j in range(modes)), sympy.Integer(0))
            slope = sum((moments[i, j][3] * deltas[i][j] for j in range(modes)), sympy.Integer(0))
            tip_frame = A.orientnew(f"E{i + 1}", "Axis", [slope, A.z])
        else:
            w_tip = sympy.Integer(0)
            tip_frame = A
        tip = base.locatenew(f"T{i + 1}", lengths[i] * A.x + w_tip * A.y)
        tip.set_vel(N, tip.pos_from(origin).dt(N))
        tips.append(tip)
        tip_frames.append(tip_frame)
        base, base_frame = tip, tip_frame
    tip_velocity = tips[-1].vel(N)
    kinetic += ML * tip_velocity.dot(tip_velocity) / 2

    coordinates = list(q) + [d for i in flex for d in deltas[i]]
    lagrangian = kinetic - elastic
    method = LagrangesMethod(lagrangian, coordinates, forcelist=forcelist, frame=N)
    method.form_lagranges_equations()
    mass = method.mass_matrix
    forcing = method.forcing
    t = dynamicsymbols._t
    pos_syms = [sympy.Symbol(c.func.__name__, real=True) for c in coordinates]
    vel_syms = [sympy.Symbol("w" + s.name[1:] if s.name.startswith("q") else "r" + s.name[1:], real=True) for s in pos_syms]
    rates = {sympy.diff(c, t): v for c, v in zip(coordinates, vel_syms)}
    plain = {c: p for c, p in zip(coordinates, pos_syms)}
    mass = msubs(mass, rates, plain)
    forcing = msubs(forcing, rates, plain)
    G = forcing.jacobian(sympy.Matrix(taus))
    F = -(forcing - G * sympy.Matrix(taus))
    for index, coordinate in enumerate(coordinates):
        if index >= links:
            F[index] += Dm * vel_syms[index]
    simplify = _tidy if not flex else _tidy_fast
    return ArmEquations(
        positions=tuple(pos_syms),
        velocities=tuple(vel_syms),
        inputs=tuple(taus),
        mass=mass.applyfunc(simplify),
        forces=F.applyfunc(simplify),
        input_map=G.applyfunc(simplify),
        constants={s.name: v for s, v in constants.items()},
        flexible=flex,
    )


def _tidy_fast(expr):
    """Expanded and collected in ML, without trigsimp (which costs minutes on flexible links)."""
    return sympy.collect(sympy.expand(expr), [sympy.Symbol("ML", real=True)])


def _tidy(expr):
    from dtctl.symbolic.seeded import repeatable_random

    with repeatable_random():  # trigsimp may factor: sympy's random choices, the same in every process
        return sympy.collect(sympy.expand(sympy.trigsimp(sympy.expand(expr))), [sympy.Symbol("ML", real=True)])


def _integrate_along(density, x, phis, rho, length, moments, link):
    """int_0^l rhoA density dx for a density polynomial (degree <= 2) in x and the phi_j(x)."""
    generators = [x, *phis]
    poly = sympy.Poly(density, *generators)
    total = sympy.Integer(0)
    for powers, coefficient in poly.terms():
        a, rest = powers[0], powers[1:]
        used = [j for j, p in enumerate(rest) for _ in range(p)]
        if not used:
            moment = rho * length ** (a + 1) / (a + 1)
        elif len(used) == 1 and a == 0:
            moment = moments[link, used[0]][0]
        elif len(used) == 1 and a == 1:
            moment = moments[link, used[0]][1]
        elif len(used) == 2 and a == 0:
            moment = rho if used[0] == used[1] else sympy.Integer(0)
        else:
            raise AssertionError(f"internal error: unexpected moment x^{a} phi^{rest}")
        total += coefficient * moment
    return total


def arm_case(
    links: int = 2,
    flexible: int = 0,
    modes: int = 1,
    payload: float = 0.3,
    period: float = 0.01,
    beta: float = -0.5,
    name: str | None = None,
    params: ArmParameters | None = None,
) -> dict:
    """The case file of an arm as a plain mapping (CASE_FORMAT.md with ``inputs``; docs/mimo.md).

    Parameters
    ----------
    links, flexible, modes, params
        As for :func:`arm_equations`.
    payload : float
        M_L [kg], the unknown parameter (bounds [0, 2]).
    period : float
        Default sampling period T [s] (design symbol).
    beta : float
        Default of every output re-definition coefficient beta_i (flexible links).
    name : str, optional
        Case name; default ``arm<links>-rigid`` or ``arm<links>-flexible``.

    Returns
    -------
    dict
    """
    if not 0.0 <= payload <= 2.0:
        raise ValueError(f"the payload must lie in the estimator's box [0, 2] kg, found {payload}")
    if not period > 0:
        raise ValueError(f"the sampling period must be positive, found {period}")
    eq = arm_equations(links, flexible, modes, params)
    name = name or f"arm{links}-{'flexible' if flexible else 'rigid'}"
    design = {"T": float(period)}
    outputs = []
    for i in range(links):
        if i in eq.flexible:
            design[f"beta{i + 1}"] = float(beta)
            outputs.append(f"q{i + 1} + beta{i + 1}*e{i + 1}_1")
        else:
            outputs.append(f"q{i + 1}")
    states = [s.name for s in eq.positions] + [s.name for s in eq.velocities]
    order = len(eq.positions)
    poles = [[0.8, 0.8] for _ in range(links)]
    references = [
        {"type": "sines", "terms": [{"amplitude": 0.3 / (i + 1), "period": 400.0 + 150.0 * i, "phase": 0.0}]} for i in range(links)
    ]
    kind = "flexible" if flexible else "rigid"
    return {
        "name": name,
        "title": f"Planar {links}-link arm, {kind} ({flexible} flexible link(s), {modes if flexible else 0} mode(s) each), joint torques (issue 17)",
        "kind": "continuous",
        "states": states,
        "inputs": [u.name for u in eq.inputs],
        "parameters": {"ML": {"value": float(payload), "unknown": True, "bounds": [0.0, 2.0]}},
        "constants": eq.constants,
        "design": design,
        "mechanics": {
            "positions": [s.name for s in eq.positions],
            "velocities": [s.name for s in eq.velocities],
            "mass": [[to_text(eq.mass[r, c]) for c in range(order)] for r in range(order)],
            "forces": [to_text(eq.forces[r]) for r in range(order)],
            "input_map": [[to_text(eq.input_map[r, c]) for c in range(links)] for r in range(order)],
        },
        "discretization": {"method": "euler", "period": "T"},
        "output": outputs,
        "tracking": {"poles": poles},
        "lyapunov": {"Q": 1},
        "reference": references,
        "estimator": {"type": "rls", "P0": 100, "R": 1, "initial": {"ML": _digits(0.5 * payload) if payload else 0.1}},
        "scenarios": flexible_scenarios(references) if flexible else rigid_scenarios(references, period),
    }


INSIDE_PERIOD = 0.0005
"""T [s] of the flexible arms' ``adaptive-inside`` run: below the zero dynamics' frontier T* = Dm/K (0.674 ms
for the default parameters; docs/mimo.md), where the Euler model's zero dynamics are stable."""


def flexible_scenarios(references) -> dict:
    """The shipped runs of a flexible arm (docs/mimo.md): the adaptive loop inside and outside the zero dynamics' region.

    ``adaptive-inside`` runs at T = :data:`INSIDE_PERIOD` with references ten
    times slower in samples (the same motion in seconds at a twentieth of
    the period, about); ``adaptive-outside`` at the case's T (10 ms), where
    the zero dynamics are unstable (|z| = 1.006 to 1.023).  Both estimate a
    1 kg payload from the estimator's start.

    Parameters
    ----------
    references : list of dict
        One ``sines`` reference per joint, as :func:`arm_case` writes them.

    Returns
    -------
    dict
    """
    slow = [{"type": "sines", "terms": [{**term, "period": 10 * term["period"]} for term in ref["terms"]]} for ref in references]
    return {
        "adaptive-inside": {"controller": "adaptive", "steps": 1200, "design": {"T": INSIDE_PERIOD}, "truth": {"ML": 1.0}, "reference": slow},
        "adaptive-outside": {"controller": "adaptive", "steps": 1200, "truth": {"ML": 1.0}},
    }


def rigid_scenarios(references, period: float) -> dict:
    """The shipped runs of a rigid arm (docs/mimo.md): nominal from a consistent start, adaptive, PD.

    ``nominal`` starts on the reference (q(0) = y_m(0) = 0 and, Euler model,
    q(1) = T w(0) = y_m(1)), so with exact parameters it tracks every joint to
    rounding; ``nominal-heavy`` keeps the law's M_L while the payload is 1 kg;
    ``adaptive`` estimates that payload from the estimator's wrong start;
    ``pd`` is the per-joint PD baseline on the same plant.

    Parameters
    ----------
    references : list of dict
        One ``sines`` reference per joint, as :func:`arm_case` writes them.
    period : float
        T [s].

    Returns
    -------
    dict
    """
    links = len(references)
    x0 = {}
    for i, ref in enumerate(references):
        first = sum(t["amplitude"] * math.sin(2 * math.pi / t["period"] + t["phase"]) - t["amplitude"] * math.sin(t["phase"]) for t in ref["terms"])
        x0[f"w{i + 1}"] = first / period
    heavy = lambda: {"ML": 1.0}  # noqa: E731 - a new mapping per scenario (no YAML anchors)
    return {
        "nominal": {"controller": "nominal", "steps": 2000, "x0": x0},
        "nominal-heavy": {"controller": "nominal", "steps": 2000, "truth": heavy()},
        "adaptive": {"controller": "adaptive", "steps": 2000, "truth": heavy()},
        "pd": {"controller": "pd", "steps": 2000, "truth": heavy(), "kp": [20.0 / (i + 1) for i in range(links)], "kd": [2.0 / (i + 1) for i in range(links)]},
    }


def arm_case_yaml(
    links: int = 2,
    flexible: int = 0,
    modes: int = 1,
    payload: float = 0.3,
    period: float = 0.01,
    beta: float = -0.5,
    name: str | None = None,
) -> str:
    """:func:`arm_case` as YAML text with a header (deterministic; ``yaml.safe_load`` gives the mapping back).

    Parameters
    ----------
    links, flexible, modes, payload, period, beta, name
        As for :func:`arm_case`.

    Returns
    -------
    str
    """
    kwargs = {"links": links, "flexible": flexible, "modes": modes, "payload": payload, "period": period, "beta": beta}
    if name is not None:
        kwargs["name"] = name
    doc = arm_case(**kwargs)
    flags = f"--links {links} --flexible {flexible}" + (f" --modes {modes}" if flexible else "")
    call = ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
    header = [
        f"# Generated by `dtctl case arm {flags}` (dtctl.models.arm.arm_case({call})); regenerate rather than edit.",
        "# Lagrange's equations by sympy.physics.mechanics (dtctl/models/arm.py); outputs y_i = q_i (+ beta_i e_i_1, eq 4.4).",
    ]
    text = "\n".join(header) + "\n" + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100000)
    if yaml.safe_load(text) != doc:
        raise AssertionError("internal error: the YAML text does not read back as the case")
    if not all(math.isfinite(v) for v in doc["constants"].values()):
        raise AssertionError("internal error: a constant is not finite")
    return text
