"""Ellipsoids {x' P x <= c}: square roots, sample points, membership, the decrease W(q0) - W."""

from __future__ import annotations

import numpy as np


def inverse_sqrt(P: np.ndarray) -> np.ndarray:
    """P^(-1/2) of a symmetric positive definite P, shape (n, n)."""
    eig, vec = np.linalg.eigh(P)
    return (vec / np.sqrt(eig)) @ vec.T


def uniform_in_ellipsoid(P, level, count, rng) -> np.ndarray:
    """Uniform points in {x' P x <= level}.

    Parameters
    ----------
    P : ndarray, shape (n, n)
    level : float
    count : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (count, n)
    """
    n = P.shape[0]
    directions = rng.standard_normal((count, n))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = rng.uniform(size=(count, 1)) ** (1.0 / n)
    return np.sqrt(level) * (radii * directions) @ inverse_sqrt(P)


def in_set(P, level, points) -> np.ndarray:
    """Whether each point lies in {x' P x <= level}.

    Parameters
    ----------
    P : ndarray, shape (n, n)
    level : float
    points : ndarray, shape (N, n)

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    return np.einsum("ni,ij,nj->n", points, P, points) <= level


def sphere_points(n, count, rng) -> np.ndarray:
    """Unit vectors: +-1 (n = 1), equally spaced angles (n = 2), random (n >= 3).

    Parameters
    ----------
    n : int
    count : int
        Number of points for n >= 2.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (count, n) (shape (2, 1) for n = 1)
    """
    if n == 1:
        return np.array([[1.0], [-1.0]])
    if n == 2:
        angles = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
        return np.stack([np.cos(angles), np.sin(angles)], axis=1)
    points = rng.standard_normal((count, n))
    return points / np.linalg.norm(points, axis=1, keepdims=True)


def decrease(f, P, X) -> np.ndarray:
    """W(q0(X)) - W(X) for W = x' P x.

    Parameters
    ----------
    f : callable
        The map, (N, n) -> (N, n).
    P : ndarray, shape (n, n)
    X : ndarray, shape (N, n)

    Returns
    -------
    ndarray, shape (N,)
    """
    Y = f(X)
    return np.einsum("ni,ij,nj->n", Y, P, Y) - np.einsum("ni,ij,nj->n", X, P, X)


def projected_ellipse(P, level, i: int, j: int) -> np.ndarray:
    """The shadow of {x' P x <= level} on the coordinates (i, j), as a 2x2 matrix.

    The projection of an ellipsoid is the ellipse {y' Q y <= level} with
    Q = ((P^-1)_[ij])^-1, the inverse of the (i, j) block of P^-1.

    Parameters
    ----------
    P : ndarray, shape (n, n)
    level : float
    i, j : int
        The two coordinates kept.

    Returns
    -------
    ndarray, shape (2, 2)
        Q.
    """
    inverse = np.linalg.inv(np.asarray(P, dtype=float))
    block = inverse[np.ix_([i, j], [i, j])]
    return np.linalg.inv(block)
