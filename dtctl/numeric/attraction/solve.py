"""Solving the convex programs with cvxpy: CLARABEL, SCS as a fallback, statuses checked."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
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
        crashed = None
        with warnings.catch_warnings(record=True) as caught, _rust_panic_output() as panic:
            warnings.simplefilter("always")
            try:
                problem.solve(solver=name, **options)
            except cp.error.SolverError as exc:
                notes.append(f"{name}: solver error ({exc})")
                continue
            except BaseException as exc:  # noqa: BLE001 - Clarabel's Rust panics (pyo3 PanicException) derive from BaseException
                if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                    raise
                crashed = exc
        if crashed is not None:  # the panic's location is known once stderr is restored
            where = f" at {panic.location}" if panic.location else ""
            notes.append(f"{name}: solver crashed ({type(crashed).__name__}: {crashed}{where})")
            continue
        if problem.status == cp.OPTIMAL:
            return Outcome("optimal", f"optimal ({name})")
        if problem.status == cp.INFEASIBLE:
            return Outcome("infeasible", f"infeasible ({name})")
        extra = f"; warning: {caught[0].message}" if caught else ""
        notes.append(f"{problem.status} ({name}){extra}")
    return Outcome("failed", "; ".join(notes))


class _Panic:
    """What :func:`_rust_panic_output` kept of a Rust panic message: its location (``file:line:col``) or ''."""

    location = ""


@contextlib.contextmanager
def _rust_panic_output():
    """Keep a Rust panic's message and backtrace out of the terminal; pass every other byte of stderr through.

    Clarabel 0.11 panics in ``PSDTriangleCone::step_length`` ("Eigval error:
    Eigen(1)": LAPACK's symmetric eigensolver failed on a non-finite iterate)
    on some nearly infeasible feasibility problems of a bisection (the data
    finite and well scaled: docs/analysis.md); pyo3 turns the panic into a
    ``PanicException`` that :func:`solve` catches and falls back from, but
    Rust's panic hook has already written the message (and, with
    ``RUST_BACKTRACE=1``, a 70-frame backtrace) to file descriptor 2, which
    Python cannot intercept.  So fd 2 points at a temporary file during the
    solve; afterwards a panic's text is summarized in the status (its
    location) and anything else written there is copied to the real stderr.
    """
    found = _Panic()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 (a daemon): nothing to redirect
        yield found
        return
    with tempfile.TemporaryFile() as sink:
        sys.stderr.flush()
        os.dup2(sink.fileno(), 2)
        try:
            yield found
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            kept, found.location = without_panics(sink.read().decode("utf-8", "replace"))
            if kept:
                sys.stderr.write(kept)
                sys.stderr.flush()


def without_panics(text: str) -> tuple:
    """(``text`` without its Rust panic blocks, the first panic's location or '').

    A block runs from the line ``thread '...' panicked at FILE:LINE:COL:`` to
    the ``note: ...`` line that ends Rust's report (with or without a
    backtrace), inclusive; everything else is kept in order.

    Parameters
    ----------
    text : str

    Returns
    -------
    (str, str)
    """
    kept, location, inside = [], "", False
    for line in text.splitlines(keepends=True):
        if not inside and line.startswith("thread '") and " panicked at " in line:
            inside = True
            if not location:
                location = line.split(" panicked at ", 1)[1].strip().rstrip(":")
            continue
        if inside:
            if line.startswith("note: "):
                inside = False
            continue
        kept.append(line)
    text = "".join(kept)
    return (text if text.strip() else ""), location
