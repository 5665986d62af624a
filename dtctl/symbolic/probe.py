"""Deciding whether a sympy expression vanishes: structurally, by probing, then by a bounded check.

Symbolic simplification of the composed maps of a plant can be slow and is
not a decision procedure for every expression (e.g. with sigmoid friction).
Random numerical probes are fast and, for analytic functions, decide
"not identically zero" with certainty.  "Zero at every probe" is then
confirmed, in order, by

1. exact evaluation modulo a 61-bit prime at random points, for a rational
   function (Schwartz-Zippel: a nonzero rational function of total degree d
   vanishes at a random point with probability at most d / p, p ~ 2.3e18;
   the cost is linear in the size of the expression tree, whatever its
   expanded size);
2. evaluation with 60 significant digits, for other expressions;
3. ``sympy.simplify``, only for an expression of at most
   :attr:`SymbolicBudget.max_ops` operations, and only within the time
   budget.

Work over budget raises :class:`~dtctl.errors.BudgetError` naming the
expression and the budget (``DTCTL_SYMBOLIC_SECONDS``, ``DTCTL_SYMBOLIC_OPS``).
"""

from __future__ import annotations

import os
import random
import time
from dataclasses import dataclass

import numpy as np
import sympy

from dtctl.errors import BudgetError
from dtctl.symbolic import dag, seeded
from dtctl.tolerances import Tolerances

MODULUS = 2**61 - 1
"""The Mersenne prime of the modular zero test."""

MODULAR_POINTS = 4
"""Random points of the modular zero test."""

HIGH_PRECISION_DIGITS = 60
"""Significant digits of the second, high-precision probe."""


@dataclass(frozen=True)
class SymbolicBudget:
    """Limits on the symbolic work of one zero test.

    Attributes
    ----------
    seconds : float
        Wall time allowed for the probes of one expression (checked between
        bounded steps); env ``DTCTL_SYMBOLIC_SECONDS`` (default 30).
    max_ops : int
        Largest ``sympy.count_ops`` of an expression given to
        ``sympy.simplify``; env ``DTCTL_SYMBOLIC_OPS`` (default 1500).
    max_nodes : int
        Largest number of distinct subexpressions of an expression probed
        exactly; env ``DTCTL_SYMBOLIC_NODES`` (default 200,000).
    """

    seconds: float = 30.0
    max_ops: int = 1500
    max_nodes: int = 200_000

    @classmethod
    def from_env(cls) -> "SymbolicBudget":
        """The budget set by ``DTCTL_SYMBOLIC_SECONDS`` and ``DTCTL_SYMBOLIC_OPS`` (defaults otherwise)."""
        budget = cls()
        seconds, ops = budget.seconds, budget.max_ops
        try:
            seconds = float(os.environ.get("DTCTL_SYMBOLIC_SECONDS", seconds))
        except ValueError:
            pass
        try:
            ops = int(os.environ.get("DTCTL_SYMBOLIC_OPS", ops))
        except ValueError:
            pass
        nodes = budget.max_nodes
        try:
            nodes = int(os.environ.get("DTCTL_SYMBOLIC_NODES", nodes))
        except ValueError:
            pass
        if not (np.isfinite(seconds) and seconds > 0):
            seconds = budget.seconds
        return cls(seconds=seconds, max_ops=max(ops, 1), max_nodes=max(nodes, 1))


def _shown(expr, limit: int = 80) -> str:
    text = str(expr)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _NotRational(Exception):
    pass


def _modular_value(expr, values: dict, memo: dict) -> int | None:
    """``expr`` mod :data:`MODULUS` at ``values`` (None when a denominator vanishes there).

    Raises ``_NotRational`` for a node that is not part of a rational function.
    """
    stack = [(expr, False)]
    while stack:
        node, ready = stack.pop()
        if node in memo:
            continue
        if node.is_Symbol:
            if node not in values:
                raise _NotRational
            memo[node] = values[node]
            continue
        if node.is_Rational:
            q = int(node.q) % MODULUS
            if q == 0:
                raise _NotRational
            memo[node] = int(node.p) * pow(q, -1, MODULUS) % MODULUS
            continue
        if not (node.is_Add or node.is_Mul or node.is_Pow):
            raise _NotRational
        if node.is_Pow and not (node.exp.is_Integer):
            raise _NotRational
        children = (node.base,) if node.is_Pow else node.args
        if not ready:
            stack.append((node, True))
            stack.extend((c, False) for c in children if c not in memo)
            continue
        if any(memo[c] is None for c in children):
            memo[node] = None
        elif node.is_Add:
            memo[node] = sum(memo[c] for c in children) % MODULUS
        elif node.is_Mul:
            value = 1
            for c in children:
                value = value * memo[c] % MODULUS
            memo[node] = value
        else:
            base, exponent = memo[node.base], int(node.exp)
            if exponent < 0 and base == 0:
                memo[node] = None
            else:
                memo[node] = pow(base, exponent, MODULUS)
    return memo[expr]


def modular_zero_test(expr: sympy.Expr, seed: int = 20_260_402, max_nodes: int | None = None) -> bool | None:
    """Whether a rational function is identically zero, by exact evaluation modulo a prime.

    Parameters
    ----------
    expr : sympy.Expr
    seed : int
        Seed of the random points.
    max_nodes : int, optional
        Largest number of distinct subexpressions; more raises BudgetError.

    Returns
    -------
    bool or None
        True when zero at every random point, False when nonzero at one
        (then certainly not identically zero), None when ``expr`` is not a
        rational function with rational coefficients (or every point hit a
        pole).
    """
    rng = random.Random(seed)
    symbols = sorted(dag.free_symbols(expr), key=lambda s: s.name)
    seen = 0
    try:
        for _ in range(2 * MODULAR_POINTS):
            values = {sym: rng.randrange(1, MODULUS) for sym in symbols}
            memo = {}
            value = _modular_value(expr, values, memo)
            if max_nodes is not None and len(memo) > max_nodes:
                raise BudgetError(
                    f"{_shown(expr)} has {len(memo)} distinct subexpressions, over the size budget of {max_nodes} "
                    "(raise DTCTL_SYMBOLIC_NODES, or simplify the model)"
                )
            if value is None:
                continue
            if value != 0:
                return False
            seen += 1
            if seen >= MODULAR_POINTS:
                return True
    except _NotRational:
        return None
    return None

PROBE_SEED = 20_260_401
"""Seed of the probe points, so that every analysis is repeatable."""


def probe_points(symbols, center: dict, count: int, seed: int = PROBE_SEED) -> list[dict]:
    """Random points around ``center`` for the given symbols.

    Parameters
    ----------
    symbols : iterable of sympy.Symbol
        The free symbols of the expressions to probe.
    center : dict
        Symbol -> float; a symbol absent here is centred at 0.
    count : int
        Number of points.
    seed : int
        Seed of the generator.

    Returns
    -------
    list of dict
        Symbol -> float, one dict per point.  Each value is the centre
        moved by a relative amount in [0.1, 0.4] (an absolute amount for a
        zero centre), in a random direction, so no point sits on the centre.
    """
    rng = np.random.default_rng(seed)
    symbols = sorted(symbols, key=lambda s: s.name)
    points = []
    for _ in range(count):
        point = {}
        for sym in symbols:
            base = float(center.get(sym, 0.0))
            step = rng.uniform(0.1, 0.4) * rng.choice([-1.0, 1.0])
            point[sym] = base + step * (abs(base) if base != 0.0 else 1.0)
        points.append(point)
    return points


def evaluate(expr: sympy.Expr, point: dict) -> complex:
    """Value of ``expr`` at a point (nan when it cannot be evaluated there)."""
    try:
        return complex(dag.xreplace(expr, {s: sympy.Float(v, 30) for s, v in point.items()}).evalf(30))
    except (TypeError, ValueError, ZeroDivisionError, OverflowError, ArithmeticError):
        return complex("nan")


def is_identically_zero(expr: sympy.Expr, center: dict, tolerances: Tolerances, budget: SymbolicBudget | None = None) -> bool:
    """Whether ``expr`` is identically zero in all its free symbols.

    Parameters
    ----------
    expr : sympy.Expr
    center : dict
        Symbol -> typical value (states at the equilibrium, parameters at
        their values); probes are taken around it.
    tolerances : Tolerances
        ``zero`` (relative threshold) and ``probe_points``.
    budget : SymbolicBudget, optional
        Time and size limits (default: :meth:`SymbolicBudget.from_env`).

    Returns
    -------
    bool

    Raises
    ------
    BudgetError
        When the decision would need more time or a larger simplification
        than the budget allows.
    """
    budget = SymbolicBudget.from_env() if budget is None else budget
    started = time.monotonic()
    expr = sympy.sympify(expr, strict=True)  # safe: a sympy object built by dtctl, not user text
    if expr == 0:
        return True
    free = dag.free_symbols(expr)
    if not free:
        return abs(complex(expr.evalf(30))) <= tolerances.zero
    exact = modular_zero_test(expr, max_nodes=budget.max_nodes)
    if exact is not None:  # a rational function: decided exactly, in time linear in the tree
        return exact
    values = []
    for point in probe_points(free, center, tolerances.probe_points):
        value = evaluate(expr, point)
        if np.isfinite(value.real) and np.isfinite(value.imag) and abs(value) > tolerances.zero:
            return False  # nonzero at a point: the remaining points cannot change the answer
        values.append(value)
        _check_time(expr, started, budget)
    finite = [v for v in values if np.isfinite(v.real) and np.isfinite(v.imag)]
    if finite and all(abs(v) <= 1e-25 for v in finite):
        return True
    _check_time(expr, started, budget)
    precise = []
    for point in probe_points(free, center, min(tolerances.probe_points, 4), seed=PROBE_SEED + 1):
        try:
            value = complex(expr.xreplace({s: sympy.Float(v, HIGH_PRECISION_DIGITS + 20) for s, v in point.items()}).evalf(HIGH_PRECISION_DIGITS))
        except (TypeError, ValueError, ZeroDivisionError, OverflowError, ArithmeticError):
            value = complex("nan")
        precise.append(value)
        _check_time(expr, started, budget)
    usable = [v for v in precise if np.isfinite(v.real) and np.isfinite(v.imag)]
    if usable and all(abs(v) <= 1e-45 for v in usable):
        return True
    ops = sympy.count_ops(expr)
    if ops > budget.max_ops:
        raise BudgetError(
            f"cannot decide whether {_shown(expr)} is identically zero: it has {ops} operations, over the "
            f"simplification budget of {budget.max_ops} (raise DTCTL_SYMBOLIC_OPS, or simplify the model)"
        )
    return seeded.simplify(expr, fallback=_out_of_time) == 0  # repeatable, bounded


def _out_of_time(expr):
    """The fallback of the last simplification: say which expression could not be decided."""
    raise BudgetError(
        f"cannot decide whether {_shown(expr)} is identically zero: sympy.simplify ran out of time "
        f"({seeded.ATTEMPTS} attempts of {seeded.ATTEMPT_SECONDS:g} s; simplify the model)"
    )


def _check_time(expr, started: float, budget: SymbolicBudget) -> None:
    elapsed = time.monotonic() - started
    if elapsed > budget.seconds:
        raise BudgetError(
            f"probing {_shown(expr)} took {elapsed:.1f} s, over the time budget of {budget.seconds:g} s "
            "(raise DTCTL_SYMBOLIC_SECONDS, or simplify the model)"
        )
