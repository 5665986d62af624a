"""Numerical tolerances, in one place, passed explicitly where they are used."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of the structural and numerical analysis.

    Attributes
    ----------
    zero : float
        An expression is taken as identically zero when its value at every
        random probe point is below ``zero`` times its scale.
    probe_points : int
        How many random points probe an expression for being identically zero.
    rank : float
        Relative singular-value threshold for the rank of a Jacobian.
    lyapunov_residual : float
        Largest accepted max-abs residual of a discrete Lyapunov solution.
    interval : float
        Absolute tolerance of the end points of a stability interval.
    """

    zero: float = 1e-9
    probe_points: int = 6
    rank: float = 1e-9
    lyapunov_residual: float = 1e-9
    interval: float = 1e-12


DEFAULT = Tolerances()
