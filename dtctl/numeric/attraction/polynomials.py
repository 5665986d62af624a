"""Polynomials as dicts (exponent tuple -> float) and the linear operators of the SOS programs."""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import combinations_with_replacement

import numpy as np
import scipy.sparse
import sympy


def monomials(n: int, low: int, high: int) -> tuple:
    """Exponent tuples of all monomials in n variables of degree low..high.

    Parameters
    ----------
    n : int
        Number of variables.
    low, high : int
        Smallest and largest total degree.

    Returns
    -------
    tuple of tuple of int
        Ordered by degree, then lexicographically.
    """
    out = []
    for degree in range(low, high + 1):
        for combo in combinations_with_replacement(range(n), degree):
            exponent = [0] * n
            for i in combo:
                exponent[i] += 1
            out.append(tuple(exponent))
    return tuple(out)


def add_exponents(a: tuple, b: tuple) -> tuple:
    """The exponent of the product of two monomials."""
    return tuple(x + y for x, y in zip(a, b))


def unit_exponent(n: int, i: int) -> tuple:
    """The exponent of the i-th coordinate, eta_i."""
    return tuple(1 if k == i else 0 for k in range(n))


def poly_mul(a: dict, b: dict) -> dict:
    """The product of two polynomials."""
    out: dict = {}
    for ea, ca in a.items():
        for eb, cb in b.items():
            e = add_exponents(ea, eb)
            out[e] = out.get(e, 0.0) + ca * cb
    return out


def poly_add(*terms) -> dict:
    """Sum of ``(scale, poly)`` pairs."""
    out: dict = {}
    for scale, poly in terms:
        for e, c in poly.items():
            out[e] = out.get(e, 0.0) + scale * c
    return out


def gram_poly(basis: tuple, G: np.ndarray) -> dict:
    """z' G z for the monomial vector z = basis."""
    out: dict = {}
    for i, bi in enumerate(basis):
        for j, bj in enumerate(basis):
            e = add_exponents(bi, bj)
            out[e] = out.get(e, 0.0) + G[i, j]
    return out


def quadratic_poly(P: np.ndarray) -> dict:
    """eta' P eta."""
    n = P.shape[0]
    return gram_poly(tuple(unit_exponent(n, i) for i in range(n)), P)


@dataclass(frozen=True)
class SosData:
    """The fixed part of the SOS programs of one (scaled) polynomial map.

    Attributes
    ----------
    n : int
    q : tuple of dict
        The map's components as polynomials (float coefficients).
    gram_basis, mult_basis : tuple of exponent tuples
        z (degree 1..d_z) and z_s (degree 1..d_s/2).
    index : dict
        Monomial (degree 2..2 d_z) -> row.
    A_gram : scipy.sparse matrix, shape (M, K^2)
        Coefficients of z' G z from vec(G) (column-major).
    A_mult : scipy.sparse matrix, shape (M, Ks^2)
        Coefficients of s = z_s' S z_s from vec(S).
    dW : ndarray, shape (M, n^2)
        Coefficients of W(q0) - W from vec(P).
    norm2 : ndarray, shape (M,)
        Coefficients of |eta|^2.
    """

    n: int
    q: tuple
    gram_basis: tuple
    mult_basis: tuple
    index: dict
    A_gram: object
    A_mult: object
    dW: np.ndarray
    norm2: np.ndarray

    def vector(self, poly: dict) -> np.ndarray:
        """Coefficient vector over ``index``, shape (M,) (every monomial must be indexed)."""
        out = np.zeros(len(self.index))
        for e, c in poly.items():
            out[self.index[e]] += c
        return out

    def pair_operator(self, basis: tuple, factor: dict) -> scipy.sparse.csr_matrix:
        """Matrix, shape (M, len(basis)^2): vec(X) -> coefficients of factor * z_b' X z_b."""
        K = len(basis)
        rows, cols, vals = [], [], []
        for i, bi in enumerate(basis):
            for j, bj in enumerate(basis):
                base = add_exponents(bi, bj)
                for e, c in factor.items():
                    rows.append(self.index[add_exponents(base, e)])
                    cols.append(i + j * K)
                    vals.append(c)
        return scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(len(self.index), K * K))


def sos_data(exprs, eta, degree: int) -> SosData:
    """Build the operators of the SOS programs for a polynomial map.

    Parameters
    ----------
    exprs : tuple of sympy.Expr
        Polynomial components in ``eta``.
    eta : tuple of sympy.Symbol
    degree : int
        Degree of the multiplier s (rounded up to even).

    Returns
    -------
    SosData
    """
    n = len(eta)
    polys = [sympy.Poly(q, *eta) for q in exprs]
    d = max(p.total_degree() for p in polys)
    half_s = max(1, (degree + 1) // 2)
    d_z = max(d, half_s + 1)
    q = tuple({e: float(c) for e, c in p.terms() if c != 0} for p in polys)
    gram_basis = monomials(n, 1, d_z)
    mult_basis = monomials(n, 1, half_s)
    index = {e: k for k, e in enumerate(monomials(n, 2, 2 * d_z))}
    one = {tuple([0] * n): 1.0}
    data = SosData(n, q, gram_basis, mult_basis, index, None, None, np.zeros(0), np.zeros(0))
    dW = np.zeros((len(index), n * n))
    for i in range(n):
        for j in range(n):
            square = {add_exponents(unit_exponent(n, i), unit_exponent(n, j)): 1.0}
            dW[:, i + j * n] = data.vector(poly_add((1.0, poly_mul(q[i], q[j])), (-1.0, square)))
    norm2 = data.vector(quadratic_poly(np.eye(n)))
    return replace(data, A_gram=data.pair_operator(gram_basis, one),
                   A_mult=data.pair_operator(mult_basis, one), dW=dW, norm2=norm2)
