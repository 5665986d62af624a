"""Deciding whether a sympy expression vanishes: structurally, by probing, then by simplification.

Symbolic simplification of the composed maps of a plant can be slow and is
not a decision procedure for every expression (e.g. with sigmoid friction).
Random numerical probes are fast and, for analytic functions, decide
"not identically zero" with certainty; "zero at every probe" is then
confirmed by ``sympy.simplify`` when the probe values are not all exactly
tiny.
"""

from __future__ import annotations

import numpy as np
import sympy

from dtctl.tolerances import Tolerances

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
        return complex(expr.xreplace({s: sympy.Float(v, 30) for s, v in point.items()}).evalf(30))
    except (TypeError, ValueError, ZeroDivisionError):
        return complex("nan")


def is_identically_zero(expr: sympy.Expr, center: dict, tolerances: Tolerances) -> bool:
    """Whether ``expr`` is identically zero in all its free symbols.

    Parameters
    ----------
    expr : sympy.Expr
    center : dict
        Symbol -> typical value (states at the equilibrium, parameters at
        their values); probes are taken around it.
    tolerances : Tolerances
        ``zero`` (relative threshold) and ``probe_points``.

    Returns
    -------
    bool
    """
    expr = sympy.sympify(expr)  # safe: a sympy object built by dtctl, not user text
    if expr == 0:
        return True
    free = expr.free_symbols
    if not free:
        return abs(complex(expr.evalf(30))) <= tolerances.zero
    values = [evaluate(expr, point) for point in probe_points(free, center, tolerances.probe_points)]
    finite = [v for v in values if np.isfinite(v.real) and np.isfinite(v.imag)]
    if any(abs(v) > tolerances.zero for v in finite):
        return False
    if finite and all(abs(v) <= 1e-25 for v in finite):
        return True
    return sympy.simplify(expr) == 0
