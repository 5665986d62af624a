"""Generated case families: real case files for systems a user might write (issue 11).

A :class:`GeneratedCase` holds a plant twice: as the YAML text dtctl reads,
and as numeric terms that evaluate with numpy (complex-safe, for the
complex-step oracles of :mod:`dtctl.testing.oracles`).  Both come from the
same small term tree (:class:`Term`), so they cannot disagree, while neither
goes through sympy or dtctl's expression parser on the numeric side.

Construction (thesis Definition 2.1, "by construction")
-------------------------------------------------------
In shifted coordinates z = x - x_e (x_e the equilibrium, input 0 at rest):

* z_i(k+1) = c_i z_{i+1} + phi_i(z_1, ..., z_i) for i < g (c_i away from 0):
  the input cannot reach y = x_1 before step g;
* z_g(k+1) = a(z) + b(z) u (+ a non-affine term in u), b(x_e) != 0: it does at g;
* z_j(k+1) = lambda_j z_j + kappa_j z_1 (+ mu z_{j-1} + a nonlinear term + e_j u)
  for j > g: the internal dynamics (none when g = n).

Continuous cases use the same rows as derivatives (``euler`` keeps g,
``taylor2`` may lower it - the oracle decides), and mechanical cases write
M(q) qdd + F(q, v) = G u.  The terms phi, a, b are drawn from polynomial,
rational and trigonometric families; A(x) = y(k+g)|u=0 and B(x) come out
zero, constant or state-dependent; unknown parameters enter linearly (a
coefficient) or not (u/m); a design symbol can be left free.  Deliberately
ill-posed variants (an input that never reaches the output, or whose gain
vanishes at the equilibrium) check that dtctl refuses them clearly.

The hypothesis strategies (:func:`case_strategy`) draw the builder's
arguments; :func:`chain_case` and :func:`mechanics_case` are plain
functions a benchmark can call.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import yaml

# ---------------------------------------------------------------- terms


@dataclass(frozen=True)
class Term:
    """An expression as case-file text and as a numpy function of an environment.

    Attributes
    ----------
    text : str
        Case-file syntax (fully parenthesized where it matters).
    fn : callable
        ``fn(env) -> value``; env maps names to numbers or (complex) arrays.
    symbol : str or None
        The name, when the term is a bare symbol (taylor2 treats those apart).
    """

    text: str
    fn: Callable = field(repr=False, compare=False)
    symbol: str | None = None

    def __add__(self, other):
        other = lift(other)
        if is_zero(other):
            return self
        if is_zero(self):
            return other
        return Term(f"{self.text} + {other.text}", lambda e, a=self.fn, b=other.fn: a(e) + b(e))

    def __sub__(self, other):
        other = lift(other)
        return Term(f"{self.text} - ({other.text})", lambda e, a=self.fn, b=other.fn: a(e) - b(e))

    def __mul__(self, other):
        other = lift(other)
        if is_zero(self) or is_zero(other):
            return ZERO
        return Term(f"({self.text})*({other.text})", lambda e, a=self.fn, b=other.fn: a(e) * b(e))

    def __truediv__(self, other):
        other = lift(other)
        return Term(f"({self.text})/({other.text})", lambda e, a=self.fn, b=other.fn: a(e) / b(e))

    def __pow__(self, k: int):
        return Term(f"({self.text})**{int(k)}", lambda e, a=self.fn, k=int(k): a(e) ** k)


def const(value: float) -> Term:
    """A number, rounded to 9 decimals (readable files) and written with repr (exact round trip)."""
    value = round(float(value), 9) + 0.0
    return Term(repr(value) if value >= 0 else f"({value!r})", lambda e, v=value: v)


def var(name: str) -> Term:
    """A declared name."""
    return Term(name, lambda e, n=name: e[n], symbol=name)


def lift(value) -> Term:
    """A Term from a Term or a number."""
    return value if isinstance(value, Term) else const(value)


ZERO = Term("0", lambda e: 0.0)


def is_zero(term: Term) -> bool:
    """Whether the term is the literal zero."""
    return term.text == "0"


def function(name: str, argument: Term) -> Term:
    """``name(argument)`` for sin, cos, tanh, exp."""
    numeric = {"sin": np.sin, "cos": np.cos, "tanh": np.tanh, "exp": np.exp}[name]
    return Term(f"{name}({argument.text})", lambda e, f=numeric, a=argument.fn: f(a(e)))


def total(terms) -> Term:
    """The sum of the terms (ZERO for none)."""
    out = ZERO
    for t in terms:
        out = out + t
    return out


# ---------------------------------------------------------------- the generated case


@dataclass
class GeneratedCase:
    """A generated plant: its case file and its own numeric map.

    Attributes
    ----------
    name : str
    states : list of str
    kind : {"discrete", "continuous"}
    method : {"euler", "taylor2"} or None
    rows : dict
        State -> Term: next value (discrete) or derivative (continuous);
        empty for a mechanical case.
    output : Term
    parameters : dict
        Name -> {"value", "unknown"[, "bounds"]}.
    design : dict
        Name -> default value.
    equilibrium : dict
        State -> value (0 when absent).
    poles : list of float
    mechanics : dict or None
        ``positions, velocities, mass (Term rows), forces, input_map``.
    expected : dict
        What the construction guarantees: ``g`` (None when not by
        construction), ``refusal`` (None or a word), ``linear_unknowns``.
    free : tuple of str
        Design symbols to leave free (``--free``).
    tags : tuple of str
        The branches of issue 11 item 1 this case covers.
    """

    name: str
    states: list
    kind: str
    method: str | None
    rows: dict
    output: Term
    parameters: dict = field(default_factory=dict)
    design: dict = field(default_factory=dict)
    equilibrium: dict = field(default_factory=dict)
    poles: list = field(default_factory=list)
    mechanics: dict | None = None
    expected: dict = field(default_factory=dict)
    free: tuple = ()
    tags: tuple = ()
    u_rest: float = 0.0

    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.states)

    def values(self) -> dict:
        """Parameter and design values by name."""
        out = {name: p["value"] for name, p in self.parameters.items()}
        out.update(self.design)
        return out

    def equilibrium_vector(self) -> np.ndarray:
        """x_e, shape (n,)."""
        return np.array([float(self.equilibrium.get(s, 0.0)) for s in self.states])

    def _env(self, x, u, values) -> dict:
        env = dict(self.values() if values is None else values)
        env.update(zip(self.states, x))
        env["u"] = u
        return env

    def derivative(self, x, u, values=None) -> np.ndarray:
        """dx/dt of a continuous case (numpy; complex-safe)."""
        env = self._env(x, u, values)
        if self.mechanics is None:
            return np.array([self.rows[s].fn(env) for s in self.states], dtype=complex)
        mech = self.mechanics
        mass = np.array([[t.fn(env) for t in row] for row in mech["mass"]], dtype=complex)
        forces = np.array([t.fn(env) for t in mech["forces"]], dtype=complex)
        gain = np.array([t.fn(env) for t in mech["input_map"]], dtype=complex)
        acc = np.linalg.solve(mass, gain * u - forces)
        rate = {}
        for q, v, a in zip(mech["positions"], mech["velocities"], acc):
            rate[q] = env[v]
            rate[v] = a
        return np.array([rate[s] for s in self.states], dtype=complex)

    def _rate_is_state(self) -> dict:
        """State -> the state its derivative is exactly (taylor2's rule), where it is one."""
        if self.mechanics is not None:
            return dict(zip(self.mechanics["positions"], self.mechanics["velocities"]))
        return {s: t.symbol for s, t in self.rows.items() if t.symbol in self.states}

    def step(self, x, u, values=None) -> np.ndarray:
        """x(k+1) of the discrete model dtctl analyzes (numpy; complex-safe).

        Parameters
        ----------
        x : ndarray, shape (n,)
        u : complex or float
        values : dict, optional

        Returns
        -------
        ndarray of complex, shape (n,)
        """
        x = np.asarray(x, dtype=complex)
        if self.kind == "discrete":
            env = self._env(x, u, values)
            return np.array([self.rows[s].fn(env) for s in self.states], dtype=complex)
        env = self._env(x, u, values)
        T = env["T"]
        rate = self.derivative(x, u, values)
        nxt = x + T * rate
        if self.method == "taylor2":
            index = {s: i for i, s in enumerate(self.states)}
            for s, target in self._rate_is_state().items():
                i = index[s]
                nxt[i] = x[i] + T * rate[i] + T**2 / 2 * rate[index[target]]
        return nxt

    def output_of(self, x, values=None):
        """y = h(x)."""
        return self.output.fn(self._env(np.asarray(x, dtype=complex), 0.0, values))

    def spec(self) -> dict:
        """The case file as a dict (YAML-ready)."""
        out = {"name": self.name, "title": "generated (dtctl.testing.families): " + ", ".join(self.tags), "kind": self.kind,
               "states": list(self.states), "input": "u"}
        if self.parameters:
            out["parameters"] = {k: dict(v) for k, v in self.parameters.items()}
        if self.design:
            out["design"] = dict(self.design)
        if self.mechanics is None:
            out["dynamics"] = {s: self.rows[s].text for s in self.states}
        else:
            m = self.mechanics
            out["mechanics"] = {
                "positions": list(m["positions"]),
                "velocities": list(m["velocities"]),
                "mass": [[t.text for t in row] for row in m["mass"]],
                "forces": [t.text for t in m["forces"]],
                "input_map": [t.text for t in m["input_map"]],
            }
        if self.kind == "continuous":
            out["discretization"] = {"method": self.method, "period": "T"}
        out["output"] = self.output.text
        if any(v != 0.0 for v in self.equilibrium.values()):
            out["equilibrium"] = {k: float(v) for k, v in self.equilibrium.items()}
        out["tracking"] = {"poles": [float(p) for p in self.poles]}
        out["lyapunov"] = {"Q": 1}
        out["reference"] = {"type": "sines", "terms": [{"amplitude": 0.02, "period": 40}, {"amplitude": 0.01, "period": 17}]}
        unknown = [k for k, v in self.parameters.items() if v.get("unknown")]
        if unknown:
            out["estimator"] = {"type": "rls", "P0": 100, "R": 1}
        out["scenarios"] = {"nominal": {"controller": "nominal", "plant": "discrete", "steps": 300}}
        return out

    def yaml_text(self) -> str:
        """The case file's text."""
        return yaml.safe_dump(self.spec(), sort_keys=False)

    def write(self, folder) -> str:
        """Write ``folder/<name>.yaml``; return its path."""
        from pathlib import Path

        path = Path(folder) / f"{self.name}.yaml"
        path.write_text(self.yaml_text())
        return str(path)


# ---------------------------------------------------------------- builders

TERM_KINDS = ("none", "linear", "poly", "rational", "trig")
"""Families of the phi_i and a(z) terms."""

GAIN_KINDS = ("const", "state", "vanishing", "none")
"""b(z): constant, state-dependent (nonzero at rest), vanishing at rest (g undefined), absent (no g)."""

INPUT_KINDS = ("affine", "cubic", "tanh")
"""How u enters row g: b u, b u + 0.1 u^3, or b tanh(u)."""

UNKNOWN_KINDS = ("none", "linear", "gain", "inverse")
"""Unknown parameters: none, a coefficient of a(z), the input gain b, or u/m (not linear in m)."""


def _shifted(states, shift):
    return [var(s) - const(c) if c != 0.0 else var(s) for s, c in zip(states, shift)]


def _term(kind: str, z: list, k: float, i: int) -> Term:
    """One phi-type term of family ``kind`` in z_1..z_i (0-based i), coefficient k."""
    zi, z1 = z[i], z[0]
    if kind == "linear":
        return const(k) * zi
    if kind == "poly":
        return const(k) * zi**2
    if kind == "rational":
        return const(k) * z1 / (const(1.0) + z1**2)
    if kind == "trig":
        return const(k) * function("sin", zi)
    return ZERO


def chain_case(
    n: int,
    g: int,
    *,
    kind: str = "discrete",
    method: str | None = None,
    phi: tuple = (),
    a_kind: str = "linear",
    gain: str = "const",
    input_kind: str = "affine",
    unknown: str = "none",
    shift: bool = False,
    free: bool = False,
    coefficients: tuple = (),
    name: str | None = None,
) -> GeneratedCase:
    """A strict-feedback chain of relative degree g by construction (module docstring).

    Parameters
    ----------
    n, g : int
        1 <= g <= n <= 8.
    kind : {"discrete", "continuous"}
    method : {"euler", "taylor2"}, optional
        For a continuous case (period: design symbol T = 0.1).
    phi : sequence of str
        Term families (:data:`TERM_KINDS`) of phi_1..phi_{g-1} and of the
        internal rows' nonlinear terms, cycled.
    a_kind : str
        Family of a(z) (``none``: A(x) is zero or constant).
    gain : str
        :data:`GAIN_KINDS`.
    input_kind : str
        :data:`INPUT_KINDS`.
    unknown : str
        :data:`UNKNOWN_KINDS`.
    shift : bool
        Equilibrium away from the origin.
    free : bool
        The first internal row's lambda is a design symbol ``d`` to leave free.
    coefficients : sequence of float
        Numbers in [-1, 1] that pick the coefficients (cycled); any values give
        a well-defined case.
    name : str, optional

    Returns
    -------
    GeneratedCase
    """
    if not 1 <= g <= n <= 8:
        raise ValueError(f"need 1 <= g <= n <= 8, found g = {g}, n = {n}")
    coeffs = list(coefficients) or [0.3, -0.5, 0.7, 0.2, -0.4, 0.6, -0.1, 0.5]
    draw = lambda j: float(coeffs[j % len(coeffs)])  # noqa: E731
    phi = tuple(phi) or ("linear",)
    states = [f"x{i + 1}" for i in range(n)]
    shifts = [round(0.8 * draw(3 * i + 1), 3) if shift else 0.0 for i in range(n)]
    z = _shifted(states, shifts)
    u = var("u")
    continuous = kind == "continuous"
    parameters, design = {}, {}
    tags = [kind if not continuous else f"continuous-{method}", f"n={n}", f"g={g}"]
    rows = {}
    for i in range(g - 1):  # z_i(k+1) = c_i z_{i+1} + phi_i
        c = 0.6 + 0.4 * abs(draw(i))
        row = const(c) * z[i + 1] + _term(phi[i % len(phi)], z, 0.3 * draw(i + 5), i)
        rows[states[i]] = row
    # row g: a(z) + b(z) u
    a = _term(a_kind, z, 0.4 * draw(2), g - 1)
    if a_kind != "none" and n > g:
        a = a + const(0.2 * draw(6)) * z[n - 1]
    if unknown == "linear":
        parameters["theta"] = {"value": 0.3, "unknown": True}
        a = a + var("theta") * z[0] ** 2 if a_kind != "none" else var("theta") * z[0]
    b0 = 0.8 + 0.4 * abs(draw(7))
    b = {"const": const(b0), "state": const(b0) * (const(1.0) + const(0.3) * z[0] ** 2),
         "vanishing": z[0], "none": ZERO}[gain]
    if unknown == "gain":
        parameters["b"] = {"value": round(b0, 6), "unknown": True, "bounds": [round(0.5 * b0, 6), round(2.0 * b0, 6)]}
        b = var("b") if gain == "const" else var("b") * (b * (const(1.0) / const(b0)))
    drive = {"affine": u, "cubic": u + const(0.1) * u**3, "tanh": function("tanh", u)}[input_kind]
    forced = b * drive
    if unknown == "inverse":
        parameters["m"] = {"value": 1.25, "unknown": True}
        forced = forced / var("m")
    rows[states[g - 1]] = a + forced
    for j in range(g, n):  # internal rows
        lam = 0.75 * draw(j + 2)
        if free and j == g:
            design["d"] = round(lam, 6)
            lam_term = var("d")
        else:
            lam_term = const(lam)
        row = lam_term * z[j] + const(0.5 * draw(j + 3)) * z[0]
        if j > g:
            row = row + const(0.3 * draw(j + 4)) * z[j - 1]
        nonlinear = phi[(j + 1) % len(phi)]
        if nonlinear != "linear":
            row = row + _term(nonlinear, z, 0.1 * draw(j), j)
        if draw(j + 6) > 0.3:
            row = row + const(0.2 * draw(j + 7)) * u
        rows[states[j]] = row
    if continuous:
        design["T"] = 0.1
        # derivatives: internal rows d z_j/dt = (lambda - 1)/T z_j + ... keep Euler's map as above
        for j in range(g, n):
            rows[states[j]] = rows[states[j]] - z[j]
    else:
        # next values: x_i(k+1) = x_e,i + (row in z)
        for i, s in enumerate(states):
            if shifts[i] != 0.0:
                rows[s] = const(shifts[i]) + rows[s]
    output = var(states[0])
    nonlinear_output = a_kind == "poly" and g == n
    if nonlinear_output:
        output = output + const(0.2) * z[0] ** 2
        tags.append("nonlinear-output")
    poles = tracking_poles(g)
    linear = all(k in ("none", "linear") for k in (*phi[: max(g - 1, 1)], a_kind)) and input_kind == "affine" and gain in ("const", "none", "vanishing")
    tags += [f"phi={'+'.join(sorted(set(phi)))}", f"A={a_kind}", f"B={gain}", f"input={input_kind}", f"unknown={unknown}"]
    if shift:
        tags.append("equilibrium-shifted")
    if free:
        tags.append("free-design")
    if n > g:
        tags.append("zero-dynamics")
    if linear:
        tags.append("linear")
    refusal = {"none": "no-relative-degree", "vanishing": "degree-undefined"}.get(gain)
    expected = {
        "g": g if (not continuous or method == "euler") and refusal is None else None,
        "refusal": refusal,
        "linear_unknowns": unknown in ("linear", "gain"),
        # without b(z), u enters only the internal rows, linearly; a quadratic output makes y(k+g) = h(x1(k+g))
        # quadratic in u, x1(k+g) being affine in it (found by a 40-case draw outside the ci set)
        "affine": (input_kind == "affine" and not nonlinear_output) or gain == "none",
    }
    return with_oracle_poles(GeneratedCase(
        name=name or f"gen-{kind[0]}{'-' + method if method else ''}-n{n}-g{g}",
        states=states,
        kind=kind,
        method=method if continuous else None,
        rows=rows,
        output=output,
        parameters=parameters,
        design=design,
        equilibrium={s: c for s, c in zip(states, shifts) if c != 0.0},
        poles=poles,
        expected=expected,
        free=("d",) if free and n > g else (("T",) if continuous and free else ()),
        tags=tuple(tags),
    ))


def mechanics_case(dof: int = 1, *, method: str = "euler", unknown: bool = True, trig: bool = True, name: str | None = None) -> GeneratedCase:
    """A mechanical plant M(q) qdd + F(q, v) = G u with 1 or 2 degrees of freedom.

    Parameters
    ----------
    dof : {1, 2}
    method : {"euler", "taylor2"}
    unknown : bool
        The (first) mass is an unknown parameter: it enters M linearly, so
        the regressor comes from the mechanics (thesis section 4.5).
    trig : bool
        A pendulum-like ``sin(q)`` force.
    name : str, optional

    Returns
    -------
    GeneratedCase
    """
    q1, v1 = var("q1"), var("v1")
    m1 = var("m1")
    parameters = {"m1": {"value": 1.5, "unknown": unknown}}
    design = {"T": 0.05}
    gravity = function("sin", q1) * const(2.0) if trig else const(2.0) * q1
    if dof == 1:
        states = ["q1", "v1"]
        mechanics = {"positions": ["q1"], "velocities": ["v1"], "mass": [[m1]], "forces": [const(0.4) * v1 + gravity], "input_map": [const(1.0)]}
        output = q1
    else:
        q2, v2 = var("q2"), var("v2")
        states = ["q1", "v1", "q2", "v2"]
        coupling = const(0.3) * function("cos", q2) if trig else const(0.3)
        mechanics = {
            "positions": ["q1", "q2"],
            "velocities": ["v1", "v2"],
            "mass": [[m1 + const(0.5), coupling], [coupling, const(0.5)]],
            "forces": [const(0.4) * v1 + gravity, const(0.2) * v2 + const(3.0) * q2],
            "input_map": [const(1.0), const(0.0)],
        }
        output = q1 + const(0.5) * q2
    return with_oracle_poles(GeneratedCase(
        name=name or f"gen-mech{dof}-{method}",
        states=states,
        kind="continuous",
        method=method,
        rows={},
        output=output,
        parameters=parameters,
        design=design,
        poles=[0.3, -0.2],
        mechanics=mechanics,
        expected={"g": None, "refusal": None, "linear_unknowns": unknown, "affine": True},
        tags=("continuous-mechanics", f"mechanics-{method}", f"dof={dof}", "trig" if trig else "poly", f"unknown={'mass' if unknown else 'none'}"),
    ))


def tracking_poles(g: int) -> list:
    """g distinct real tracking poles of modulus 0.15..0.5, alternating in sign.

    Parameters
    ----------
    g : int

    Returns
    -------
    list of float
    """
    return [round(float(p), 6) for p in np.linspace(0.15, 0.5, g) * (-1.0) ** np.arange(g)]


def with_oracle_poles(case: GeneratedCase) -> GeneratedCase:
    """Set the case's tracking poles to the number the oracle's relative degree needs.

    The relative degree by construction holds for discrete and Euler cases;
    taylor2 may lower it (its T^2/2 terms bring the input forward).  The
    numeric oracle (:func:`dtctl.testing.oracles.relative_degree`, which never
    uses dtctl's symbolic path) decides, and ``expected["g_oracle"]`` records it.

    Parameters
    ----------
    case : GeneratedCase

    Returns
    -------
    GeneratedCase
        The same object, updated.
    """
    from dtctl.testing.oracles import relative_degree

    g = relative_degree(case)
    case.expected["g_oracle"] = g
    case.poles = tracking_poles(g if g is not None else 1)
    return case


def sample_cases() -> list:
    """A fixed list covering every branch once (for benchmarks and smoke tests).

    Returns
    -------
    list of GeneratedCase
    """
    cases = [
        chain_case(1, 1, a_kind="none", name="gen-a"),
        chain_case(2, 1, phi=("poly",), a_kind="none", name="gen-b"),
        chain_case(3, 2, phi=("rational", "trig"), a_kind="trig", gain="state", name="gen-c"),
        chain_case(4, 4, phi=("linear",), a_kind="linear", unknown="gain", name="gen-d"),
        chain_case(5, 2, phi=("linear",), a_kind="linear", shift=True, free=True, name="gen-e"),
        chain_case(3, 1, phi=("poly",), input_kind="cubic", unknown="linear", name="gen-f"),
        chain_case(2, 2, a_kind="poly", input_kind="tanh", unknown="inverse", name="gen-g"),
        chain_case(3, 2, kind="continuous", method="euler", phi=("trig",), a_kind="rational", name="gen-h"),
        chain_case(3, 1, kind="continuous", method="taylor2", phi=("linear",), name="gen-i"),
        chain_case(8, 3, phi=("linear",), a_kind="linear", name="gen-j"),
        chain_case(2, 1, gain="none", name="gen-k"),
        chain_case(2, 1, gain="vanishing", name="gen-l"),
        mechanics_case(1, method="euler", name="gen-m"),
        mechanics_case(2, method="taylor2", name="gen-n"),
    ]
    return cases


# ---------------------------------------------------------------- hypothesis strategies


def case_strategy(max_n: int = 8, refusals: bool = True):
    """A hypothesis strategy of GeneratedCase covering every branch of issue 11 item 1.

    Parameters
    ----------
    max_n : int
        Largest number of states.
    refusals : bool
        Include the ill-posed gains (``vanishing``, ``none``).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
    """
    from hypothesis import strategies as st

    gains = GAIN_KINDS if refusals else GAIN_KINDS[:2]

    @st.composite
    def chains(draw):
        n = draw(st.integers(1, max_n))
        g = draw(st.integers(1, n))
        family = draw(st.sampled_from(("discrete", "discrete", "euler", "taylor2")))
        kind, method = ("discrete", None) if family == "discrete" else ("continuous", family)
        return chain_case(
            n,
            g,
            kind=kind,
            method=method,
            phi=tuple(draw(st.lists(st.sampled_from(TERM_KINDS), min_size=1, max_size=3))),
            a_kind=draw(st.sampled_from(TERM_KINDS)),
            gain=draw(st.sampled_from(gains)),
            input_kind=draw(st.sampled_from(INPUT_KINDS)),
            unknown=draw(st.sampled_from(UNKNOWN_KINDS)),
            shift=draw(st.booleans()),
            free=draw(st.booleans()),
            coefficients=tuple(draw(st.lists(st.floats(-1.0, 1.0, allow_nan=False).map(lambda v: round(v, 3)), min_size=8, max_size=8))),
            name="gen-case",
        )

    mechanical = st.builds(
        mechanics_case,
        st.sampled_from((1, 2)),
        method=st.sampled_from(("euler", "taylor2")),
        unknown=st.booleans(),
        trig=st.booleans(),
        name=st.just("gen-case"),
    )
    return st.one_of(chains(), chains(), chains(), mechanical)
