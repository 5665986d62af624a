"""Solving the convex programs with cvxpy: CLARABEL, SCS as a fallback, statuses checked."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

SCS_DEFAULTS = (("eps_abs", 1e-9), ("eps_rel", 1e-9), ("max_iters", 20_000))
"""Options of SCS when it is used (tight: its answers are re-checked)."""


@dataclass(frozen=True)
class SolveOptions:
    """Which solver(s) and options.

    Attributes
    ----------
    solver : str or None
        A cvxpy solver name; None for CLARABEL with SCS as the fallback.
    options : dict
        Keyword arguments of every ``Problem.solve``.
    first_order_first : bool
        With ``solver`` None: try SCS first and CLARABEL as the fallback.  For
        the larger SOS programs (dense KKT blocks of the PSD cones make each
        interior-point iteration slow) SCS is several times faster; its
        answers are re-checked like any other.
    """

    solver: str | None
    options: dict
    first_order_first: bool = False


@dataclass(frozen=True)
class Outcome:
    """The outcome of a solve.

    Attributes
    ----------
    kind : str
        ``"optimal"``, ``"infeasible"`` or ``"failed"``.
    status : str
        Readable: the status and the solver that gave it.
    """

    kind: str
    status: str


def solve(problem, how: SolveOptions) -> Outcome:
    """Solve with CLARABEL, falling back to SCS unless CLARABEL proved infeasibility (or the reverse).

    Only cvxpy's ``optimal`` counts as a solution; ``optimal_inaccurate`` and
    every other status is a failure (reported, never used).  Solver warnings
    are recorded in the status of a failure rather than raised: the status is
    what is checked.

    Parameters
    ----------
    problem : cvxpy.Problem
    how : SolveOptions

    Returns
    -------
    Outcome
    """
    import cvxpy as cp

    if how.solver:
        names = (how.solver,)
    else:
        names = ("SCS", "CLARABEL") if how.first_order_first else ("CLARABEL", "SCS")
    notes = []
    for name in names:
        options = dict(SCS_DEFAULTS) if name == "SCS" else {}
        options.update(how.options)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                problem.solve(solver=name, **options)
            except cp.error.SolverError as exc:
                notes.append(f"{name}: solver error ({exc})")
                continue
            except BaseException as exc:  # noqa: BLE001 - Clarabel's Rust panics (pyo3 PanicException) derive from BaseException
                if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                    raise
                notes.append(f"{name}: solver crashed ({type(exc).__name__}: {exc})")
                continue
        if problem.status == cp.OPTIMAL:
            return Outcome("optimal", f"optimal ({name})")
        if problem.status == cp.INFEASIBLE:
            return Outcome("infeasible", f"infeasible ({name})")
        extra = f"; warning: {caught[0].message}" if caught else ""
        notes.append(f"{problem.status} ({name}){extra}")
    return Outcome("failed", "; ".join(notes))
