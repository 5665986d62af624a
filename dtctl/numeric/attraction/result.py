"""Results and tolerances of the attraction certificates (plain data, JSON-ready)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class AttractionTolerances:
    """Tolerances and effort of :func:`dtctl.numeric.attraction.certify_map`.

    Attributes
    ----------
    stability : float
        The linearization's spectral radius must be below ``1 - stability``.
    decrease : float
        eps of the required decrease ``W(q0) - W <= -eps |eta|^2`` (P normalized
        to lambda_max(P) = 1, in the solver's scaled coordinates).
    gram_floor : float
        The solver is asked for Gram matrices ``G >= gram_floor I`` (strict
        feasibility, so that the re-check has room).
    psd_margin : float
        Relative margin every re-checked matrix inequality must have.
    lmi_floor : float
        The robust LMI is asked to be ``<= -lmi_floor I`` (with P >= I).
    level_rtol : float
        Relative tolerance of the bisection on the level c.
    alternations : int
        Maximum number of (level, shape) alternations of the ``sos`` method.
    radius_rtol : float
        The alternation stops when the ball radius improves by less than this.
    boundary_points : int
        Points of the dense boundary check.
    interior_shells, shell_points : int
        Interior shells W = f c (f in (0, 1)) and points on each.
    sector_slack : float
        Relative slack of ``gamma(c) <= gamma`` in the ``sector`` method.
    rounding_ulps : int
        Outward rounding of elementary functions in the interval arithmetic.
    level_range : tuple of float
        Smallest and largest level tried (normalized P, scaled coordinates).
    """

    stability: float = 1e-9
    decrease: float = 1e-6
    gram_floor: float = 1e-7
    psd_margin: float = 1e-9
    lmi_floor: float = 1e-6
    level_rtol: float = 1e-3
    alternations: int = 6
    radius_rtol: float = 1e-2
    boundary_points: int = 2000
    interior_shells: int = 10
    shell_points: int = 200
    sector_slack: float = 1e-9
    rounding_ulps: int = 4
    level_range: tuple = (1e-12, 1e12)


DEFAULT_TOLERANCES = AttractionTolerances()
"""The tolerances used when none are given, for maps of one or two coordinates."""

LARGE_MAP_TOLERANCES = AttractionTolerances(level_rtol=3e-2, alternations=2)
"""The tolerances used when none are given, for maps of three or more coordinates.

A 4-coordinate cubic map (the ch3 tracking loop) has Gram matrices of 34
monomials and each interior-point solve takes about a second: a coarser
bisection (3 % on c) and two (level, shape) alternations keep the whole
certificate near 20 s (the default effort takes minutes for a region larger
by about 5 % along eta1).
"""


@dataclass(frozen=True)
class BasinSample:
    """The simulated starts of a validation, kept for plots (not part of ``to_dict``).

    Attributes
    ----------
    points : ndarray, shape (N, m)
        Starts on the grid over ``box`` (or random points in it for m > 3).
    converged : ndarray of bool, shape (N,)
        Whether each start reached the origin.
    certified : ndarray of bool, shape (N,)
        Whether each start lies in the certified set.
    box : ndarray, shape (m, 2)
        Lower and upper bounds of the sampled box.
    """

    points: np.ndarray
    converged: np.ndarray
    certified: np.ndarray
    box: np.ndarray


@dataclass(frozen=True)
class AttractionResult:
    """A certified (or refused) region of attraction {eta' P eta <= c}.

    Attributes
    ----------
    certified : bool
        Whether the decrease certificate was found and passed every re-check.
    unbounded : bool
        The region is the whole space (a stable linear map).
    P : tuple of tuple of float, shape (n, n)
        W(eta) = eta' P eta, normalized to lambda_max(P) = 1; empty when not
        certified.
    level : float or None
        c; None when unbounded or not certified.
    semi_axes : tuple of float, length n
        sqrt(c / eig(P)), ascending (inf when unbounded; empty when not certified).
    extent : tuple of float, length n
        Half-width of the set along each coordinate, sqrt(c (P^-1)_ii).
    ball_radius : float
        Radius of the largest ball centred at 0 inside the set,
        sqrt(c / lambda_max(P)) (inf when unbounded, nan when not certified).
    method : str
        ``"sos"``, ``"sector"``, ``"linear"`` (or ``"none"``).
    solver_status : str
        The status of the solve behind the certificate, or why there is none.
    margin : float
        Smallest dimensionless re-check margin (positive when certified; nan
        when no re-check ran).
    validation : dict or None
        ``{"recheck": {...margins...}}`` plus, when simulated, the keys of
        :func:`dtctl.numeric.attraction.validate_region`; None when not certified.
    map_kind : str
        Which autonomous map was certified: ``"map"`` (a given one),
        ``"zero-dynamics"`` or ``"tracking"``.
    coordinates : tuple of str
        The names of the map's coordinates, in the order of ``P`` and ``extent``.
    frozen : dict or None
        The frozen estimates of a ``"tracking"`` map (parameter -> value).
    basin : BasinSample or None
        The validation's simulated starts (for plots); not in ``to_dict``.
    """

    certified: bool
    unbounded: bool
    P: tuple
    level: float | None
    semi_axes: tuple
    extent: tuple
    ball_radius: float
    method: str
    solver_status: str
    margin: float
    validation: dict | None
    map_kind: str = "map"
    coordinates: tuple = ()
    frozen: dict | None = None
    basin: BasinSample | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict:
        """Plain JSON types (non-finite floats become None).

        Returns
        -------
        dict
            Keys ``certified, unbounded, P, level, semi_axes, extent,
            ball_radius, method, solver_status, margin, validation, map,
            coordinates, frozen``.
        """
        return {
            "certified": bool(self.certified),
            "unbounded": bool(self.unbounded),
            "P": plain([list(row) for row in self.P]),
            "level": plain(self.level),
            "semi_axes": plain(list(self.semi_axes)),
            "extent": plain(list(self.extent)),
            "ball_radius": plain(self.ball_radius),
            "method": str(self.method),
            "solver_status": str(self.solver_status),
            "margin": plain(self.margin),
            "validation": plain(self.validation),
            "map": str(self.map_kind),
            "coordinates": [str(c) for c in self.coordinates],
            "frozen": plain(self.frozen),
        }


def plain(value):
    """Recursively convert numpy scalars/arrays to JSON types; non-finite floats to None.

    Parameters
    ----------
    value : object
        Nested dicts, lists, tuples, arrays and scalars.

    Returns
    -------
    object
        The same structure in plain Python types.
    """
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def refusal(method: str, status: str, margin: float = math.nan) -> AttractionResult:
    """A result with no region.

    Parameters
    ----------
    method : str
        The method that was tried (or ``"none"``).
    status : str
        Why there is no region.
    margin : float, optional
        The re-check margin, when one was computed.

    Returns
    -------
    AttractionResult
        ``certified: False``.
    """
    return AttractionResult(
        certified=False, unbounded=False, P=(), level=None, semi_axes=(), extent=(),
        ball_radius=math.nan, method=method, solver_status=status, margin=margin,
        validation=None,
    )


def bounded_region(P: np.ndarray, level: float, method: str, status: str, recheck: dict) -> AttractionResult:
    """A certified bounded region {eta' P eta <= level}.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Normalized to lambda_max(P) = 1.
    level : float
    method, status : str
    recheck : dict
        Name -> dimensionless margin (plus informative entries).

    Returns
    -------
    AttractionResult
    """
    eig = np.linalg.eigvalsh(P)
    inv = np.linalg.inv(P)
    return AttractionResult(
        certified=True, unbounded=False, P=matrix_rows(P), level=float(level),
        semi_axes=tuple(sorted(float(np.sqrt(level / e)) for e in eig)),
        extent=tuple(float(np.sqrt(level * inv[i, i])) for i in range(P.shape[0])),
        ball_radius=float(np.sqrt(level / eig.max())), method=method,
        solver_status=status, margin=smallest_margin(recheck), validation={"recheck": recheck},
    )


def matrix_rows(matrix: np.ndarray) -> tuple:
    """A matrix as a tuple of tuples of floats."""
    return tuple(tuple(float(v) for v in row) for row in np.asarray(matrix))


def smallest_margin(recheck: dict) -> float:
    """The smallest entry whose key ends in ``margin`` (nan when none)."""
    margins = [v for k, v in recheck.items() if k.endswith("margin")]
    return float(min(margins)) if margins else math.nan
