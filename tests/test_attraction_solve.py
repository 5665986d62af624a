"""Clarabel's Rust panics during the attraction solves: caught, summarized, kept off the terminal (issue 13).

Observed (CI logs, ``dtctl report cases/*.yaml``; reproduced with ``analyze
cases/flexlink-sigma2.yaml --attraction`` and ``flexlink-testbed``): clarabel
0.11 panics in ``PSDTriangleCone::step_length`` ("Eigval error: Eigen(1)") on
one feasibility problem of a level bisection (c = 0, PSD cones of order 9 and 5,
data finite, |A| in [0.03, 2], |b| in [1e-7, 5e-3]: not NaN data nor bad
scaling); the same data solved again gives ``NumericalError``, so the panic is
the interior-point iterate becoming non-finite, the class of Clarabel.rs issue
#66 (a panic where a status was due).  ``dtctl.numeric.attraction.solve``
already fell back to SCS; what reached the log was Rust's panic hook writing to
fd 2 (a 70-frame backtrace under ``RUST_BACKTRACE=1``).
"""

from __future__ import annotations

import os

import cvxpy as cp
import pytest

from dtctl.numeric.attraction.solve import SolveOptions, solve, without_panics

PANIC = (
    "\nthread '<unnamed>' panicked at src/solver/core/cones/psdtrianglecone.rs:453:35:\n"
    "Eigval error: Eigen(1)\n"
    "stack backtrace:\n"
    "   0: __rustc::rust_begin_unwind\n"
    "             at /rustc/library/std/src/panicking.rs:697:5\n"
    "   1: core::panicking::panic_fmt\n"
    "note: Some details are omitted, run with `RUST_BACKTRACE=full` for a verbose backtrace.\n"
)


def test_without_panics_drops_the_block_and_keeps_everything_else():
    text = "before\n" + PANIC + "after\n" + PANIC.replace("453:35", "12:1")
    kept, location = without_panics(text)
    assert kept == "before\n\nafter\n\n"  # the blank line Rust writes before each block stays
    assert location == "src/solver/core/cones/psdtrianglecone.rs:453:35"  # the first panic's
    short = "thread 'main' panicked at src/x.rs:1:2:\nboom\nnote: run with `RUST_BACKTRACE=1` environment variable to display a backtrace\n"
    assert without_panics(short) == ("", "src/x.rs:1:2")
    assert without_panics("no panic here\n") == ("no panic here\n", "")


class PanicException(BaseException):
    """pyo3's PanicException derives from BaseException."""


def test_a_clarabel_panic_is_a_note_with_its_location_and_off_stderr(monkeypatch, capfd):
    x = cp.Variable()
    problem = cp.Problem(cp.Minimize(x), [x >= 1])
    real = problem.solve
    calls = []

    def solving(*args, solver=None, **kwargs):
        calls.append(solver)
        if solver == "CLARABEL":  # what the Rust side does: write to fd 2, then the exception reaches Python
            os.write(2, b"a line of the solver's own\n" + PANIC.encode())
            raise PanicException("Eigval error: Eigen(1)")
        return real(*args, solver=solver, **kwargs)

    monkeypatch.setattr(problem, "solve", solving)
    outcome = solve(problem, SolveOptions(solver=None, options={}))
    err = capfd.readouterr().err
    assert calls == ["CLARABEL", "SCS"]
    assert outcome.kind == "optimal" and outcome.status == "optimal (SCS)"  # the fallback's answer, as before
    assert x.value == pytest.approx(1.0, abs=1e-6)
    assert "panicked" not in err and "stack backtrace" not in err
    assert "a line of the solver's own" in err  # other output is passed through


def test_a_panic_of_both_solvers_names_it_in_the_failed_status(monkeypatch, capfd):
    x = cp.Variable()
    problem = cp.Problem(cp.Minimize(x), [x >= 1])

    def solving(*args, solver=None, **kwargs):
        os.write(2, PANIC.encode())
        raise PanicException("Eigval error: Eigen(1)")

    monkeypatch.setattr(problem, "solve", solving)
    outcome = solve(problem, SolveOptions(solver="CLARABEL", options={}))
    assert outcome.kind == "failed"
    assert outcome.status == ("CLARABEL: solver crashed (PanicException: Eigval error: Eigen(1) "
                              "at src/solver/core/cones/psdtrianglecone.rs:453:35)")
    assert "panicked" not in capfd.readouterr().err
