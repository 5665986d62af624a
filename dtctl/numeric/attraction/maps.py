"""Preparing an autonomous map eta(k+1) = q0(eta(k)): values, fixed point, linearization, kind."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType

import numpy as np
import scipy.linalg
import sympy

from dtctl.numeric.compile import lambdify_rows
from dtctl.symbolic.zero_dynamics import bounded_simplify

NO_VALUES = MappingProxyType({})
"""An empty, read-only mapping (the default ``values``)."""


def exact(value):
    """A value as an exact sympy number (floats through their decimal repr).

    Parameters
    ----------
    value : float or sympy.Basic

    Returns
    -------
    sympy.Basic
    """
    if isinstance(value, sympy.Basic):
        return value
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"value {value!r} is not finite")
    return sympy.Rational(repr(number))


def prepare(q0, eta, values) -> tuple[tuple, tuple]:
    """Substitute ``values`` into q0 and check q0(0) = 0.

    Parameters
    ----------
    q0 : sequence of sympy.Expr, length m
    eta : sequence of sympy.Symbol, length m
    values : mapping of sympy.Symbol (or its name) to float

    Returns
    -------
    exprs : tuple of sympy.Expr, length m
        q0 in the symbols ``eta`` only.
    eta : tuple of sympy.Symbol

    Raises
    ------
    ValueError
        Bad coordinates, a symbol without value, or q0(0) != 0.
    TypeError
        When q0 is not made of sympy expressions.
    """
    eta = tuple(eta)
    if not eta or not all(isinstance(e, sympy.Symbol) for e in eta) or len(set(eta)) != len(eta):
        raise ValueError("eta must be a non-empty sequence of distinct sympy symbols")
    if not all(isinstance(q, sympy.Basic) for q in q0):
        raise TypeError("q0 must be a sequence of sympy expressions")
    exprs = tuple(q0)
    if len(exprs) != len(eta):
        raise ValueError(f"q0 has {len(exprs)} components for {len(eta)} coordinates")
    by_name = {(k.name if isinstance(k, sympy.Symbol) else str(k)): v for k, v in dict(values).items()}
    others = set().union(*(q.free_symbols for q in exprs)) - set(eta)
    missing = sorted(s.name for s in others if s.name not in by_name)
    if missing:
        raise ValueError(f"q0 has symbols without a value: {', '.join(missing)}")
    exprs = tuple(q.xreplace({s: exact(by_name[s.name]) for s in others}) for q in exprs)
    at_zero = [q.xreplace({e: sympy.Integer(0) for e in eta}) for q in exprs]
    at_zero = [v if v.is_Number else bounded_simplify(v) for v in at_zero]
    if not all(_is_zero(v) for v in at_zero):
        raise ValueError(f"q0(0) = {tuple(at_zero)} is not 0: the origin is not a fixed point")
    return exprs, eta


ZERO_DIGITS = 50
"""Digits of the numeric check of q0(0) = 0 where exact cancellation did not reduce it to a number."""


def _is_zero(value) -> bool:
    """Whether an exact constant is 0: exactly, or to ZERO_DIGITS - 10 digits where it did not cancel.

    The constants are rationals and radicals of the case's (exact decimal)
    values; a large one that ``cancel`` leaves unreduced (radicals of an
    equilibrium written as an expression) is evaluated at 50 digits, where
    an exact zero comes out below 1e-40 and the fixed-point errors that
    matter (a mistyped equilibrium) are many orders larger.
    """
    if value.is_Number:
        return value == 0
    number = value.evalf(ZERO_DIGITS)
    return bool(number.is_number) and abs(complex(number)) < 10.0 ** (10 - ZERO_DIGITS)


def linearization(exprs, eta) -> np.ndarray:
    """E = dq0/deta at 0.

    Parameters
    ----------
    exprs : sequence of sympy.Expr, length m
    eta : sequence of sympy.Symbol, length m

    Returns
    -------
    ndarray, shape (m, m)
    """
    jac = sympy.Matrix(exprs).jacobian(eta).xreplace({e: sympy.Integer(0) for e in eta})
    E = np.array(jac.evalf(), dtype=float)
    if not np.all(np.isfinite(E)):
        raise ValueError("the Jacobian of q0 at 0 is not finite")
    return E


def map_kind(exprs, eta) -> tuple[str, int]:
    """("linear" | "polynomial" | "smooth", polynomial degree or 0).

    Parameters
    ----------
    exprs : sequence of sympy.Expr
    eta : sequence of sympy.Symbol

    Returns
    -------
    kind : str
    degree : int
    """
    if not all(q.is_polynomial(*eta) for q in exprs):
        return "smooth", 0
    degree = max(sympy.Poly(q, *eta).total_degree() for q in exprs)
    return ("linear" if degree <= 1 else "polynomial"), degree


def compile_map(exprs, eta) -> Callable[[np.ndarray], np.ndarray]:
    """Vectorized numpy version of a prepared map.

    Parameters
    ----------
    exprs : sequence of sympy.Expr, length m
        In the symbols ``eta`` only.
    eta : sequence of sympy.Symbol, length m

    Returns
    -------
    callable
        ``f(X)`` with X of shape (N, m) returns the map at each row, shape (N, m).
    """
    rows = lambdify_rows(tuple(eta), tuple(exprs))

    def evaluate(X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        with np.errstate(all="ignore"):
            return rows(*X.T)

    return evaluate


def numeric_map(q0: Sequence, eta: Sequence, values: Mapping = NO_VALUES) -> Callable[[np.ndarray], np.ndarray]:
    """Vectorized numpy version of q0 (values substituted).

    Parameters
    ----------
    q0 : sequence of sympy.Expr, length m
    eta : sequence of sympy.Symbol, length m
    values : mapping of sympy.Symbol (or name) to float, optional
        Values of the other symbols of q0.

    Returns
    -------
    callable
        ``f(X)`` with X of shape (N, m) returns q0 at each row, shape (N, m).
    """
    exprs, eta = prepare(q0, eta, values)
    return compile_map(exprs, eta)


def spectral_radius(E: np.ndarray) -> float:
    """Largest eigenvalue modulus of a square matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(E))))


def lyapunov_matrix(E: np.ndarray) -> np.ndarray:
    """P with E'PE - P = -I, normalized to lambda_max(P) = 1, shape (n, n)."""
    P = scipy.linalg.solve_discrete_lyapunov(E.T, np.eye(E.shape[0]))
    P = 0.5 * (P + P.T)
    return P / np.linalg.eigvalsh(P).max()
