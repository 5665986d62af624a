"""Exact values and first derivatives of sympy expressions at a point, in a fraction field.

Why
---
The plant maps of a mechanical case hold M(x)^-1 as nested quotients (an
adjugate over a determinant, or ``LUsolve``).  Differentiating them with
sympy and substituting the equilibrium is quick, but bringing the result to
a canonical rational function with ``cancel`` expands every nesting level:
for the three-mode flexible link (n = 8) a single entry did not finish in
ten minutes.  Here the expression graph is walked once per distinct node,
each node's value and derivatives being elements of the fraction field
QQ(free symbols) - exact rational arithmetic with a gcd at every step, so
nothing grows beyond the size of the reduced answers.

Derivatives are forward-mode: those of a node come from the values and
derivatives of its arguments by the sum, product and power rules, and by
sympy's own derivative of a one-argument function at the argument's value.
Values are computed only where a derivative needs them: d/du of
x2 + T M^-1 (e1 u - Fri(x2)) never evaluates the friction, whose value at a
rational velocity (a tanh) is not rational.  The results are the same
rational functions the symbolic route gives (``sympy.cancel`` brings either
to one canonical form).

What is not a rational function at the point - a function of a free symbol
(sin(theta)), a function value that is irrational, a non-integer power, a
float, a division by zero - raises :class:`NotRational`; the callers then use
the plain symbolic route.
"""

from __future__ import annotations

import sympy
from sympy.polys.polyerrors import CoercionFailed

__all__ = ["ExactPoint", "NotRational", "fraction_field"]


class NotRational(ValueError):
    """The expression is not a rational function of the free symbols at the point."""


def fraction_field(symbols):
    """QQ(symbols), the symbols in name order (QQ itself when there are none).

    Parameters
    ----------
    symbols : iterable of sympy.Symbol

    Returns
    -------
    sympy.polys.domains.Domain
    """
    ordered = sorted(set(symbols), key=lambda s: s.name)
    return sympy.QQ.frac_field(*ordered) if ordered else sympy.QQ


class ExactPoint:
    """Values and first derivatives of expressions at one point, exactly, memoized per node.

    Parameters
    ----------
    point : dict
        Symbol -> exact number (``sympy.Rational``, or a Python int or float
        taken at its exact binary value) for the symbols that take values
        (states, input, constants).  Every other symbol stays free.
    variables : sequence of sympy.Symbol
        The symbols to differentiate with respect to (all in ``point``).
    free : iterable of sympy.Symbol
        The symbols left free (generators of the fraction field).

    Attributes
    ----------
    field : sympy.polys.domains.Domain
        QQ(free): values and derivatives are its elements.
    """

    def __init__(self, point: dict, variables, free):
        self.field = fraction_field(free)
        self._point = {s: self._constant(v) for s, v in point.items()}
        self._index = {v: i for i, v in enumerate(variables)}
        self._values: dict = {}
        self._derivatives: dict = {}

    def _constant(self, number):
        number = sympy.Rational(number) if isinstance(number, (int, float)) else sympy.sympify(number, strict=True)  # numbers, never text
        if not number.is_Rational:
            raise NotRational(f"not an exact rational: {number}")
        return self.field.from_sympy(number)

    def _as_number(self, element) -> sympy.Rational:
        """A constant field element as a sympy Rational (NotRational when it has free symbols)."""
        number = self.field.to_sympy(element)
        if not number.is_Rational:
            raise NotRational(f"a function of a free symbol at the point: {number}")
        return number

    def to_sympy(self, element) -> sympy.Expr:
        """A field element as a sympy expression in canonical form (``sympy.cancel``).

        Parameters
        ----------
        element : field element

        Returns
        -------
        sympy.Expr
        """
        return sympy.cancel(self.field.to_sympy(element))

    def value(self, expr):
        """``expr`` at the point, an element of :attr:`field`.

        Parameters
        ----------
        expr : sympy.Expr

        Returns
        -------
        field element

        Raises
        ------
        NotRational
        """
        cached = self._values.get(expr)
        if cached is None:
            cached = self._values[expr] = self._value(expr)
        return cached

    def gradient(self, expr) -> list:
        """The derivatives of ``expr`` with respect to each variable, at the point.

        Parameters
        ----------
        expr : sympy.Expr

        Returns
        -------
        list of field elements, one per variable

        Raises
        ------
        NotRational
        """
        derivatives = self._derivative(expr)
        zero = self.field.zero
        return [derivatives.get(i, zero) for i in range(len(self._index))]

    def _value(self, expr):
        field = self.field
        if expr in self._point:
            return self._point[expr]
        if expr.is_Symbol or expr.is_Rational:
            try:
                return field.from_sympy(expr)
            except CoercionFailed:
                raise NotRational(f"{expr} is neither valued at the point nor free") from None
        if expr.is_Add:
            total = field.zero
            for term in expr.args:
                total = total + self.value(term)
            return total
        if expr.is_Mul:
            product = field.one
            for factor in expr.args:
                product = product * self.value(factor)
            return product
        if expr.is_Pow and expr.exp.is_Integer:
            base, n = self.value(expr.base), int(expr.exp)
            try:
                return base**n if n >= 0 else field.one / base ** (-n)
            except ZeroDivisionError:
                raise NotRational(f"division by zero at the point in {expr}") from None
        if isinstance(expr, sympy.Function) and len(expr.args) == 1:
            return self._constant(expr.func(self._as_number(self.value(expr.args[0]))))
        raise NotRational(f"not a rational function at the point: {type(expr).__name__}")

    def _derivative(self, expr) -> dict:
        """{variable index: derivative}, only the nonzero ones (memoized)."""
        cached = self._derivatives.get(expr)
        if cached is not None:
            return cached
        result = self._derivatives[expr] = self._differentiate(expr)
        return result

    def _differentiate(self, expr) -> dict:
        if expr in self._index:
            return {self._index[expr]: self.field.one}
        if expr.is_Atom:
            return {}
        if expr.is_Add:
            grad: dict = {}
            for term in expr.args:
                for i, d in self._derivative(term).items():
                    grad[i] = grad[i] + d if i in grad else d
            return grad
        if expr.is_Mul:
            parts = [(factor, self._derivative(factor)) for factor in expr.args]
            moving = [k for k, (_, g) in enumerate(parts) if g]
            if not moving:
                return {}
            grad = {}
            for k in moving:
                # product rule: d(factor_k) times the values of all the other factors
                others = self.field.one
                for j, (factor, _) in enumerate(parts):
                    if j != k:
                        others = others * self.value(factor)
                for i, d in parts[k][1].items():
                    grad[i] = grad[i] + others * d if i in grad else others * d
            return grad
        if expr.is_Pow and expr.exp.is_Integer:
            inner = self._derivative(expr.base)
            if not inner:
                return {}
            base, n = self.value(expr.base), int(expr.exp)
            try:
                slope = n * (base ** (n - 1) if n >= 1 else self.field.one / base ** (1 - n))
            except ZeroDivisionError:
                raise NotRational(f"division by zero at the point in {expr}") from None
            return {i: slope * d for i, d in inner.items()}
        if isinstance(expr, sympy.Function) and len(expr.args) == 1:
            inner = self._derivative(expr.args[0])
            if not inner:
                return {}
            argument = self._as_number(self.value(expr.args[0]))
            dummy = sympy.Dummy("arg")
            slope = self._constant(sympy.diff(expr.func(dummy), dummy).xreplace({dummy: argument}))
            return {i: slope * d for i, d in inner.items()}
        if expr.free_symbols & set(self._index):
            raise NotRational(f"cannot differentiate {type(expr).__name__} exactly")
        return {}
