"""Outward-rounded interval arithmetic on sympy expressions, vectorized over boxes.

Used by the ``sector`` method to bound second derivatives rigorously over a
box.  Each arithmetic operation rounds outward by one ulp; each elementary
function by ``ulps`` ulps (numpy's elementary functions are assumed accurate
to that many ulps).  An undefined operation (0 * inf, a division by an
interval containing 0, log of a non-positive number) gives (-inf, inf) on
that box: never a false bound.
"""

from __future__ import annotations

import numpy as np
import sympy


def widen(lo, hi, ulps: int = 1) -> tuple:
    """Outward rounding by ``ulps`` units in the last place; NaN becomes (-inf, inf).

    Parameters
    ----------
    lo, hi : array_like
    ulps : int

    Returns
    -------
    (ndarray, ndarray)
    """
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    bad = np.isnan(lo) | np.isnan(hi)
    lo = lo - ulps * np.abs(np.spacing(lo))
    hi = hi + ulps * np.abs(np.spacing(hi))
    return np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)


def _mul(a, b) -> tuple:
    with np.errstate(invalid="ignore"):
        products = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    undefined = np.isnan(products).any(axis=0)  # 0 * inf: give up on that box
    lo = np.where(undefined, -np.inf, products.min(axis=0))
    hi = np.where(undefined, np.inf, products.max(axis=0))
    return widen(lo, hi)


def _reciprocal(a) -> tuple:
    straddles = (a[0] <= 0) & (a[1] >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lo, hi = 1.0 / a[1], 1.0 / a[0]
    lo, hi = widen(lo, hi)
    return np.where(straddles, -np.inf, lo), np.where(straddles, np.inf, hi)


def _integer_power(a, k: int, ulps: int) -> tuple:
    if k == 0:
        return np.ones_like(a[0]), np.ones_like(a[1])
    if k < 0:
        return _reciprocal(_integer_power(a, -k, ulps))
    lo_p, hi_p = np.power(a[0], k), np.power(a[1], k)
    if k % 2:
        return widen(lo_p, hi_p, ulps)
    straddles = (a[0] <= 0) & (a[1] >= 0)
    lo = np.where(straddles, 0.0, np.minimum(lo_p, hi_p))
    lo, hi = widen(lo, np.maximum(lo_p, hi_p), ulps)
    return np.maximum(lo, 0.0), hi


def _monotone(fn, a, ulps) -> tuple:
    with np.errstate(all="ignore"):
        return widen(fn(a[0]), fn(a[1]), ulps)


def _periodic(fn, a, peak: float, trough: float, ulps) -> tuple:
    """sin/cos: the end values, or +-1 when a peak/trough point lies in the interval."""
    period = 2 * np.pi
    slack = 1e-9 * (1 + np.abs(a[1]))
    with np.errstate(all="ignore"):
        lo_v, hi_v = fn(a[0]), fn(a[1])
        has_peak = peak + period * np.ceil((a[0] - peak) / period) <= a[1] + slack
        has_trough = trough + period * np.ceil((a[0] - trough) / period) <= a[1] + slack
    lo, hi = widen(np.minimum(lo_v, hi_v), np.maximum(lo_v, hi_v), ulps)
    wide = ~np.isfinite(a[0]) | ~np.isfinite(a[1])
    lo = np.where(has_trough | wide, -1.0, np.maximum(lo, -1.0))
    hi = np.where(has_peak | wide, 1.0, np.minimum(hi, 1.0))
    return lo, hi


def _function(expr, a, ulps) -> tuple:
    """Enclosure of a one-argument elementary function."""
    if isinstance(expr, (sympy.exp, sympy.tanh, sympy.atan, sympy.sinh, sympy.asinh)):
        fn = {sympy.exp: np.exp, sympy.tanh: np.tanh, sympy.atan: np.arctan,
              sympy.sinh: np.sinh, sympy.asinh: np.arcsinh}[type(expr)]
        return _monotone(fn, a, ulps)
    if isinstance(expr, sympy.log):
        lo, hi = _monotone(np.log, (np.maximum(a[0], 0.0), a[1]), ulps)
        return np.where(a[0] > 0, lo, -np.inf), hi
    if isinstance(expr, sympy.sin):
        return _periodic(np.sin, a, np.pi / 2, -np.pi / 2, ulps)
    if isinstance(expr, sympy.cos):
        return _periodic(np.cos, a, 0.0, np.pi, ulps)
    if isinstance(expr, sympy.cosh):
        lo_v, hi_v = _monotone(np.cosh, (np.abs(a[0]), np.abs(a[1])), ulps)
        straddles = (a[0] <= 0) & (a[1] >= 0)
        return np.where(straddles, 1.0, np.minimum(lo_v, hi_v)), np.maximum(lo_v, hi_v)
    if isinstance(expr, sympy.Abs):
        straddles = (a[0] <= 0) & (a[1] >= 0)
        lo = np.where(straddles, 0.0, np.minimum(np.abs(a[0]), np.abs(a[1])))
        return lo, np.maximum(np.abs(a[0]), np.abs(a[1]))
    raise ValueError(f"sector method: no interval enclosure for {type(expr).__name__}")


def _pow(expr, env, ulps, memo) -> tuple:
    base = interval(expr.base, env, ulps, memo)
    exponent = expr.exp
    if exponent.is_Integer:
        return _integer_power(base, int(exponent), ulps)
    if exponent.is_Rational:
        value = float(exponent)
        defined = base[0] > 0 if value < 0 else base[0] >= 0
        with np.errstate(all="ignore"):
            ends = np.power(np.maximum(base[0], 0.0), value), np.power(np.maximum(base[1], 0.0), value)
        lo, hi = widen(np.minimum(*ends), np.maximum(*ends), ulps)
        return np.where(defined, lo, -np.inf), np.where(defined, hi, np.inf)
    return interval(sympy.exp(exponent * sympy.log(expr.base)), env, ulps, memo)


def interval(expr, env: dict, ulps: int, memo: dict | None = None) -> tuple:
    """Enclosure (lo, hi) of a sympy expression over boxes, arrays of shape (B,).

    Parameters
    ----------
    expr : sympy.Expr
    env : dict
        Symbol -> (lo, hi) arrays of shape (B,).
    ulps : int
        Outward rounding of elementary functions.
    memo : dict, optional
        Enclosures of subexpressions already met (shared by the recursion:
        a repeated subexpression is enclosed once).

    Returns
    -------
    (ndarray, ndarray)
        Shapes (B,): lo <= expr <= hi on each box.

    Raises
    ------
    ValueError
        For a function without an enclosure here.
    """
    if memo is None:
        memo = {}
    if expr in memo:
        return memo[expr]
    memo[expr] = _enclose(expr, env, ulps, memo)
    return memo[expr]


def _enclose(expr, env: dict, ulps: int, memo: dict) -> tuple:
    shape = next(iter(env.values()))[0].shape
    if expr.is_Symbol:
        return env[expr]
    if not expr.free_symbols:
        value = float(expr.evalf(30))
        lo, hi = widen(np.full(shape, value), np.full(shape, value), 1)
        return (lo, hi) if not expr.is_Integer else (np.full(shape, value), np.full(shape, value))
    if expr.is_Add:
        lo, hi = np.zeros(shape), np.zeros(shape)
        for term in expr.args:
            t_lo, t_hi = interval(term, env, ulps, memo)
            lo, hi = widen(lo + t_lo, hi + t_hi)
        return lo, hi
    if expr.is_Mul:
        out = (np.ones(shape), np.ones(shape))
        for factor in expr.args:
            out = _mul(out, interval(factor, env, ulps, memo))
        return out
    if expr.is_Pow:
        return _pow(expr, env, ulps, memo)
    if isinstance(expr, sympy.Function) and len(expr.args) == 1:
        return _function(expr, interval(expr.args[0], env, ulps, memo), ulps)
    raise ValueError(f"sector method: no interval enclosure for {expr}")
