"""sympy's randomized algorithms, made repeatable and bounded in time.

``sympy.factor`` factors a polynomial in several symbols by Wang's EEZ algorithm, whose
evaluation points are drawn from ``sympy.core.random.rng``; sympy seeds that generator
from the operating system when it is imported.  The factorization is unique, but its cost
is not: flexlink-m1's A(x) (101 operations, seven symbols) takes 0.04 s for most seeds
and more than 3 s for 4 seeds in 1000 (0, ..., 999); seed 236 ran for over 200 s without
finishing.  About one analysis of it in 250 therefore hung, in whichever process drew
such a seed, which is how a CI run of the shipped cases came to stall for 90 minutes
without a word (docs/speed.md, "Session 10").

Here every call starts from the same seed (:data:`SEED`), so the draws no longer depend on
the process (only on what sympy's cache already holds, which can change how many draws
precede the lifting: the retries below cover that too).  Where a deadline can be set (the main thread, with ``SIGALRM`` not
otherwise in use: a watcher thread sends it to the main thread), an attempt that outlives :data:`ATTEMPT_SECONDS` is stopped and tried
again from the next seed, :data:`ATTEMPTS` times; then the caller's fallback decides
(an equal but unfactored form, or an error naming the expression).  Both limits are far
from what the shipped cases need (0.04 s), so the result never depends on the machine's
speed there; the generator's state is restored after each call.
"""

from __future__ import annotations

import contextlib
import gc
import signal
import threading

SEED = 0
"""The seed of sympy's generator at the start of each first attempt."""

ATTEMPT_SECONDS = 20.0
"""Seconds an attempt may take before it is stopped and tried again from the next seed."""

ATTEMPTS = 3
"""Attempts (seeds ``SEED``, ``SEED + 1``, ...) before the fallback."""

REPEAT_SECONDS = 0.5
"""Seconds between two alarms once an attempt is out of time, until it stops."""

__all__ = ["ATTEMPTS", "ATTEMPT_SECONDS", "REPEAT_SECONDS", "SEED", "OutOfTime", "bounded", "factor", "repeatable_random", "simplify"]


class OutOfTime(BaseException):
    """An attempt outlived its seconds (a BaseException: sympy's ``except Exception`` must not swallow it)."""


@contextlib.contextmanager
def repeatable_random(seed: int = SEED):
    """sympy's random choices drawn from ``seed`` inside the block; the generators' states are restored after it.

    Both of sympy's generators: ``rng`` (the polynomial algorithms' evaluation points) and the
    one that shuffles the order in which assumptions are deduced.

    Parameters
    ----------
    seed : int, optional
    """
    from sympy.core import random as sympy_random

    generators = (sympy_random.rng, sympy_random._assumptions_rng)
    states = [generator.getstate() for generator in generators]
    for generator in generators:
        generator.seed(seed)
    try:
        yield
    finally:
        for generator, state in zip(generators, states):
            generator.setstate(state)


def _timer_available() -> bool:
    """Whether a deadline may be set here: the main thread, SIGALRM at its default, no interval timer running."""
    if not hasattr(signal, "pthread_kill") or threading.current_thread() is not threading.main_thread():
        return False
    return signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None) and signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


@contextlib.contextmanager
def _deadline(seconds: float):
    """Raise :class:`OutOfTime` in this (main) thread after ``seconds``, and again every :data:`REPEAT_SECONDS` until the block ends.

    A watcher thread sends ``SIGALRM`` to this thread itself (``signal.pthread_kill``): a
    thread-directed signal, taken by this thread, where an interval timer's goes to whichever
    thread the kernel picks. It sends it again until the block ends: an ``OutOfTime`` raised
    where Python discards exceptions (a destructor, a callback) does not end the attempt, and
    a single alarm then left a factorization with a bad seed running for over ten minutes in a
    CI run of session 12. The handler is restored however the block ends.

    The collector is off while the deadline is armed (and back as it was after), so that no
    alarm lands in a garbage-collection callback or a finalizer the collector runs: there Python
    reports the ``OutOfTime`` as an ignored exception (session 13: one in hypothesis's
    ``gc_callback`` failed a CI run through pytest's unraisable-exception check). An attempt lasts
    :data:`ATTEMPT_SECONDS` at most; its cyclic garbage is collected after it.
    """

    def expire(signum, frame):
        raise OutOfTime

    collecting = gc.isenabled()
    gc.disable()
    previous = signal.signal(signal.SIGALRM, expire)
    target = threading.get_ident()
    cancelled = threading.Event()

    def watch():
        wait = seconds
        while not cancelled.wait(wait):
            signal.pthread_kill(target, signal.SIGALRM)
            wait = REPEAT_SECONDS

    watcher = threading.Thread(target=watch, name="dtctl-deadline", daemon=True)
    watcher.start()
    try:
        yield
    finally:
        try:
            cancelled.set()
            watcher.join()  # after it, no alarm is on its way
        finally:
            signal.signal(signal.SIGALRM, previous)
            if collecting:
                gc.enable()


def bounded(function, expr, fallback, *, attempts: int | None = None, seconds: float | None = None):
    """``function(expr)`` with sympy's random choices seeded, each attempt bounded in time where a timer can be set.

    Parameters
    ----------
    function : callable
        A sympy function of one expression (``sympy.factor``, ``sympy.simplify``).
    expr : sympy.Expr
    fallback : callable
        ``fallback(expr)`` is returned (or raises) when every attempt ran out of time.
    attempts : int, optional
        Default :data:`ATTEMPTS`.
    seconds : float, optional
        Per attempt; default :data:`ATTEMPT_SECONDS`.

    Returns
    -------
    sympy.Expr
        ``function(expr)``: the same result whichever attempt finished (factorizations are
        unique), else ``fallback(expr)``.
    """
    attempts = ATTEMPTS if attempts is None else int(attempts)
    seconds = ATTEMPT_SECONDS if seconds is None else float(seconds)
    if not _timer_available():  # a worker thread, or a caller's own alarm: repeatable, not bounded
        with repeatable_random(SEED):
            return function(expr)
    for attempt in range(attempts):
        try:
            with repeatable_random(SEED + attempt), _deadline(seconds):
                return function(expr)
        except OutOfTime:
            continue
    return fallback(expr)


def factor(expr):
    """``sympy.factor(expr)``, repeatable and bounded (:func:`bounded`); ``expr`` itself when out of time."""
    import sympy

    return bounded(sympy.factor, expr, lambda same: same)


def simplify(expr, fallback=None):
    """``sympy.simplify(expr)``, repeatable and bounded (:func:`bounded`); ``fallback(expr)`` when out of time
    (default: ``sympy.cancel(expr)``, exact for rational functions)."""
    import sympy

    return bounded(sympy.simplify, expr, fallback or sympy.cancel)
