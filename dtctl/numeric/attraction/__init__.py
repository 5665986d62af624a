"""Certified region of attraction of an autonomous discrete map eta(k+1) = q0(eta(k)).

The thesis (section 3.5, eqs 3.38-3.39) proves the zero dynamics locally
exponentially stable from its linearization E and speaks of "the largest level
set contained in dV <= 0" without computing it.  This package computes such a
set

    Omega = {eta : W(eta) = eta' P eta <= c}

with a certificate that W(q0(eta)) - W(eta) < 0 on {0 < W <= c}.  Omega is then
invariant (W decreases along trajectories) and, being compact with a strict
decrease except at 0, every trajectory starting in it converges to 0.

Methods
-------
``linear``
    q0(eta) = E eta with spectral radius < 1: P solves E'PE - P = -I and the
    region is the whole space (``unbounded``).
``sos`` (polynomial maps, :mod:`.sos`)
    Sum-of-squares / S-procedure certificate with a bisection on c and a
    reshaping of P that makes the smallest semi-axis large.
``sector`` (any smooth map, :mod:`.sector`)
    A rigorous bound on q0(eta) - E eta over the set from interval arithmetic
    on the symbolic second derivatives (:mod:`.interval`), combined with a
    robust LMI in P.

Re-checks (numpy, every certificate): eigenvalues of P; the Gram matrices of
the SOS certificate with the coefficient residual (Weyl), or the robust-LMI
matrix; a dense evaluation of W(q0) - W on the boundary W = c and on interior
shells (:mod:`.validate`).  ``margin`` is the smallest of the dimensionless
re-check margins (each must be positive); the individual ones are in
``validation["recheck"]``.  Validation by simulation: starts inside the set
(all must converge) and a grid over a box around it (``basin_ratio``).

Which maps (:mod:`.closed_loop`): any given map (:func:`certify_map`), a case's
zero dynamics (:func:`attraction_of_zero_dynamics`, or
:func:`zero_dynamics_loop` when the symbolic analysis gave no q0), and the
tracking-error loop with frozen estimates (:func:`tracking_loop`), in the
normal-form coordinates (e(k), ..., e(k+g-1), eta) with y_m = 0.

What is not exact
-----------------
The coefficients of q0 are exact rationals (the values are converted from
their decimal representation) but are rounded to float for the solver and the
re-check (relative error ~1e-16, far below the margins).  The residual and
eigenvalue computations are floating point; the required margins (1e-9
relative) dominate their rounding errors.  The interval arithmetic rounds
outward by one ulp after each arithmetic operation and by ``rounding_ulps``
ulps after each elementary function, assuming numpy's elementary functions
are accurate to that many ulps.
"""

from dtctl.numeric.attraction.certify import (
    METHODS,
    attraction_of_zero_dynamics,
    certify_map,
)
from dtctl.numeric.attraction.closed_loop import (
    MAP_KINDS,
    LoopMap,
    certify_loop,
    tracking_loop,
    zero_dynamics_loop,
)
from dtctl.numeric.attraction.maps import numeric_map
from dtctl.numeric.attraction.result import (
    DEFAULT_TOLERANCES,
    LARGE_MAP_TOLERANCES,
    AttractionResult,
    AttractionTolerances,
    BasinSample,
)
from dtctl.numeric.attraction.validate import validate_region

__all__ = [
    "DEFAULT_TOLERANCES",
    "LARGE_MAP_TOLERANCES",
    "MAP_KINDS",
    "METHODS",
    "AttractionResult",
    "AttractionTolerances",
    "BasinSample",
    "LoopMap",
    "attraction_of_zero_dynamics",
    "certify_loop",
    "certify_map",
    "numeric_map",
    "tracking_loop",
    "validate_region",
    "zero_dynamics_loop",
]
