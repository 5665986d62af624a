"""One coercion for symbolic results: plain Python numbers become sympy numbers.

``expr.xreplace({u: 0})`` returns the Python ``int`` 0 when ``expr`` *is*
``u`` (xreplace hands back the mapped value itself), and a case such as
``x1: u`` then crashes later on ``.is_rational_function`` or
``.free_symbols``.  Every substitution in :mod:`dtctl.symbolic` that may land
on a bare symbol goes through :func:`substitute`, and every place that
receives a value which may be a number goes through :func:`as_expr`.

Only numbers are converted (``sympy.Integer``, ``sympy.Rational``,
``sympy.Float``); strings are refused, so no user text is ever parsed here.
"""

from __future__ import annotations

import numbers

import sympy

ZERO = sympy.Integer(0)
"""The sympy zero to substitute for the input (never the Python ``0``)."""


def as_expr(value) -> sympy.Expr:
    """``value`` as a sympy expression; numbers are converted, sympy objects returned as they are.

    Parameters
    ----------
    value : sympy.Basic or int or float or fractions.Fraction or bool
        A sympy object, or a Python (or numpy) number.

    Returns
    -------
    sympy.Expr or sympy.Basic

    Raises
    ------
    TypeError
        For anything else (strings in particular: user text is never parsed).
    """
    if isinstance(value, sympy.Basic):
        return value
    if isinstance(value, bool):
        return sympy.Integer(int(value))
    if isinstance(value, numbers.Integral):
        return sympy.Integer(int(value))
    if isinstance(value, numbers.Rational):
        return sympy.Rational(int(value.numerator), int(value.denominator))
    if isinstance(value, numbers.Real):
        return sympy.Float(float(value))
    if isinstance(value, numbers.Complex):
        return sympy.Float(value.real) + sympy.I * sympy.Float(value.imag)
    raise TypeError(f"expected a sympy object or a number, found {type(value).__name__}")


def substitute(expr, mapping: dict):
    """``expr.xreplace(mapping)`` with numeric values converted first and a sympy result always.

    Parameters
    ----------
    expr : sympy.Basic or number
    mapping : dict
        Symbol -> sympy object or number.

    Returns
    -------
    sympy.Basic
        A matrix stays a matrix; a scalar is a sympy expression even when it
        is a bare symbol mapped to a number.
    """
    clean = {key: as_expr(value) for key, value in mapping.items()}
    return as_expr(as_expr(expr).xreplace(clean))
