"""dtctl.symbolic.seeded: sympy's random choices repeatable, each attempt bounded in time.

The phenomenon it guards against, on the expression it was found on: flexlink-m1's A(x)
(y(k+2) with u = 0), which ``sympy.factor`` factors by Wang's algorithm from random
evaluation points.  Measured with sympy 1.14 (1000 seeds, 0.04 s median): seeds 236, 507,
693 and 735 took over 3 s, seed 236 over 200 s.  The tests below stop such attempts after
a second or two, so none of them waits long.
"""

from __future__ import annotations

import gc
import signal
import threading
import time

import pytest
import sympy
from conftest import CASES
from sympy.core.cache import clear_cache
from sympy.core.random import rng

from dtctl.case.loader import load_case
from dtctl.errors import BudgetError
from dtctl.symbolic import probe, seeded
from dtctl.symbolic.coerce import ZERO, substitute
from dtctl.symbolic.relative_degree import relative_degree
from dtctl.tolerances import DEFAULT

SLOW_SEED = 236  # with sympy 1.14: over 200 s on flexlink-m1's A(x)


@pytest.fixture(scope="module")
def unforced():
    """flexlink-m1's y(k+2) at u = 0: what dtctl.symbolic.normal_form.tidy factors."""
    model = load_case(CASES / "flexlink-m1.yaml").model
    return substitute(relative_degree(model, DEFAULT).y_ahead, {model.input: ZERO})


def _out_of_time(_):
    return "out of time"


def test_the_seed_decides_the_cost_of_factoring(unforced, monkeypatch):
    if not sympy.__version__.startswith("1.14"):
        pytest.skip(f"seed {SLOW_SEED} was found slow with sympy 1.14 (this is {sympy.__version__})")
    monkeypatch.setattr(seeded, "SEED", SLOW_SEED)
    clear_cache()  # as in a fresh process: what sympy has cached changes how many draws precede the lifting
    assert seeded.bounded(sympy.factor, unforced, _out_of_time, attempts=1, seconds=2.0) == "out of time"
    monkeypatch.setattr(seeded, "SEED", 0)
    clear_cache()
    factored = seeded.bounded(sympy.factor, unforced, _out_of_time, attempts=1, seconds=10.0)
    assert factored != "out of time" and sympy.cancel(factored - unforced) == 0  # equal as rational functions


def test_an_attempt_out_of_time_is_tried_again_from_the_next_seed(monkeypatch):
    """A function that hangs for one seed only (the first draw tells the seed): the next seed's attempt answers."""
    import random

    hanging_draw = random.Random(SLOW_SEED).random()
    attempts = []

    def hangs_for_one_seed(expr):
        draw = rng.random()
        attempts.append(draw)
        while draw == hanging_draw:
            time.sleep(0.01)
        return expr * 2

    x = sympy.Symbol("x")
    monkeypatch.setattr(seeded, "SEED", SLOW_SEED)
    started = time.monotonic()
    assert seeded.bounded(hangs_for_one_seed, x, _out_of_time, attempts=3, seconds=0.5) == 2 * x
    assert attempts == [hanging_draw, random.Random(SLOW_SEED + 1).random()]  # stopped, then the next seed
    assert time.monotonic() - started < 5.0
    attempts.clear()
    assert seeded.bounded(hangs_for_one_seed, x, _out_of_time, attempts=1, seconds=0.5) == "out of time"
    assert attempts == [hanging_draw]


def test_the_generators_are_left_as_they_were(unforced):
    from sympy.core.random import _assumptions_rng

    for generator in (rng, _assumptions_rng):
        generator.seed(12345)
    expected = [generator.random() for generator in (rng, _assumptions_rng)]
    for generator in (rng, _assumptions_rng):
        generator.seed(12345)
    seeded.factor(unforced)
    assert [generator.random() for generator in (rng, _assumptions_rng)] == expected


def test_each_call_starts_from_the_same_seed():
    x, y = sympy.symbols("x y")
    drawn = []

    def draw(expr):
        drawn.append(rng.random())
        return expr

    rng.seed(1)
    seeded.bounded(draw, x, _out_of_time)
    rng.seed(2)
    seeded.bounded(draw, y, _out_of_time)
    assert drawn[0] == drawn[1]


def _watchers():
    return [t for t in threading.enumerate() if t.name == "dtctl-deadline"]


def test_no_deadline_outside_the_main_thread_and_none_left_behind():
    seen = {}

    def run():
        seen["value"] = seeded.bounded(lambda e: (len(_watchers()), signal.getsignal(signal.SIGALRM), e), 1, _out_of_time)

    worker = threading.Thread(target=run)
    worker.start()
    worker.join()
    assert seen["value"] == (0, signal.SIG_DFL, 1)  # no deadline from a worker thread (signals are the main thread's)
    during = seeded.bounded(lambda e: (len(_watchers()), signal.getsignal(signal.SIGALRM) is not signal.SIG_DFL), 1, _out_of_time,
                            seconds=5.0)
    assert during == (1, True)  # the main thread: a watcher and the handler during the attempt ...
    assert not _watchers() and signal.getsignal(signal.SIGALRM) == signal.SIG_DFL  # ... neither after
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # and no interval timer, ever


def test_an_out_of_time_discarded_once_is_raised_again():
    """The CI hang of session 12: one alarm, and the attempt ran on. An OutOfTime raised where Python
    discards exceptions (here: caught and dropped, as in a destructor) is raised again, every
    REPEAT_SECONDS, until the attempt ends."""
    discarded = []

    def swallows_the_first(expr):  # pure Python, as sympy's factor is
        started = time.monotonic()
        while time.monotonic() - started < 30:
            try:
                while time.monotonic() - started < 30:
                    sum(range(100))
            except seeded.OutOfTime:
                if discarded:
                    raise
                discarded.append(time.monotonic() - started)
        return "finished"

    started = time.monotonic()
    assert seeded.bounded(swallows_the_first, 1, _out_of_time, attempts=1, seconds=0.5) == "out of time"
    assert len(discarded) == 1 and 0.4 < discarded[0] < 5  # the first alarm, at the deadline, was dropped ...
    assert time.monotonic() - started < 10  # ... and the next one ended the attempt
    assert not _watchers() and signal.getsignal(signal.SIGALRM) == signal.SIG_DFL


@pytest.mark.parametrize("collector_on", [True, False])
def test_no_alarm_lands_in_a_garbage_collection_callback(monkeypatch, collector_on):
    """Session 13's CI failure: the OutOfTime was raised in hypothesis's gc callback, where Python reports
    it as an ignored exception (and pytest fails the test). With a callback that sleeps, an alarm
    while the collector runs would all but surely land in it; the collector is off while the deadline is
    armed, and back as it was after."""
    ignored, callback_calls, inside = [], [], []
    monkeypatch.setattr("sys.unraisablehook", ignored.append)

    def slow_callback(phase, info):
        if inside:  # a collection during the attempt (one may run as the block ends and the collector is back)
            callback_calls.append(phase)
        time.sleep(0.005)

    def makes_cyclic_garbage(expr):  # a collection every few hundred allocations, were the collector on
        inside.append(True)
        try:
            started = time.monotonic()
            while time.monotonic() - started < 3:
                ring = []
                ring.append(ring)
            return "finished"
        finally:
            inside.clear()

    was = gc.isenabled()
    (gc.enable if collector_on else gc.disable)()
    gc.callbacks.append(slow_callback)
    try:
        assert seeded.bounded(makes_cyclic_garbage, 1, _out_of_time, attempts=1, seconds=0.3) == "out of time"
    finally:
        gc.callbacks.remove(slow_callback)
        state = gc.isenabled()
        (gc.enable if was else gc.disable)()
    assert ignored == [] and callback_calls == []  # no collection ran during the attempt, and nothing was ignored
    assert state is collector_on  # the collector as the caller had it


def test_a_caller_s_own_alarm_is_left_alone():
    def mine(signum, frame):
        raise AssertionError("not expected to fire")

    previous = signal.signal(signal.SIGALRM, mine)
    try:
        assert seeded.bounded(lambda e: signal.getitimer(signal.ITIMER_REAL), 1, _out_of_time) == (0.0, 0.0)
        assert signal.getsignal(signal.SIGALRM) is mine
    finally:
        signal.signal(signal.SIGALRM, previous)


def test_the_fallbacks_of_simplify_and_of_the_zero_test(monkeypatch):
    def forever(expr):
        while True:
            time.sleep(0.01)

    x = sympy.Symbol("x")
    monkeypatch.setattr(sympy, "simplify", forever)
    monkeypatch.setattr(seeded, "ATTEMPT_SECONDS", 0.2)
    monkeypatch.setattr(seeded, "ATTEMPTS", 2)
    assert seeded.simplify((x**2 - 1) / (x - 1)) == x + 1  # sympy.cancel, exact for rational functions
    with pytest.raises(BudgetError, match=r"identically zero: sympy.simplify ran out of time \(2 attempts of 0.2 s"):
        probe._out_of_time(x - x**2)


def test_every_test_starts_with_sympy_seeded():
    """tests/conftest.py's autouse fixture: this test's first draw is the first draw of seed 0."""
    import random

    from conftest import SYMPY_SEED

    assert rng.random() == random.Random(SYMPY_SEED).random()
