"""A cold report compiles each loop once (issue 13 item 7): the lock between workers, the order of the tasks, the phases.

No numba compilation here: the worker's run function is replaced by a recorder, so
these tests check the order of the runs and the lock, in well under a second each.
"""

from __future__ import annotations

import threading
import time

import pytest
from conftest import CASES

from dtctl.case.loader import load_case


@pytest.fixture()
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    return tmp_path / "cache"


def test_the_loop_lock_is_exclusive_and_free_without_a_disk_cache(private_cache, monkeypatch):
    from dtctl.report.collect import loop_lock

    loop = (True, True, None)
    with loop_lock("abc", loop) as held:
        assert held
        with loop_lock("abc", loop, wait=False) as again:  # another open file: flock refuses it, as to another process
            assert again is False
        with loop_lock("abc", (False, None, None), wait=False) as other, loop_lock("abd", loop, wait=False) as case:
            assert other and case  # another loop, or the same loop of another case file: free
    with loop_lock("abc", loop, wait=False) as after:
        assert after  # released on leaving the block
    assert list((private_cache / "locks").glob("loop-*.lock"))
    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")
    with loop_lock("abc", loop) as held, loop_lock("abc", loop, wait=False) as again:
        assert held and again  # nothing shared between processes: never wait


def test_a_task_runs_its_other_scenarios_while_another_worker_compiles_a_loop(private_cache, monkeypatch):
    """The runs of a loop held by another worker are deferred, then run once the lock is free (loaded, not compiled)."""
    from dtctl.report import collect

    path = CASES / "ch3-partial.yaml"
    case = load_case(path)
    names = tuple(case.spec.scenarios)[:3]
    assert len(names) == 3
    busy, free = (False, None, None), (False, None, "other.yaml")
    loops = {names[0]: busy, names[1]: None, names[2]: free}
    order = []
    holding, release = threading.Event(), threading.Event()

    def record(prepared, name, engine, clock, phase, pool):
        order.append((name, phase))
        if len(order) == 2:  # the other worker finishes its compilation once this one has run the rest
            release.set()
        return {}, {}, ""

    monkeypatch.setattr(collect, "_plan", lambda prepared, task: ({n: "numba" if loops[n] else "auto" for n in task}, dict(loops)))
    monkeypatch.setattr(collect, "_run_entry", record)

    def other_worker():
        with collect.loop_lock(case.sha256, busy):
            holding.set()
            release.wait(10)

    thread = threading.Thread(target=other_worker)
    thread.start()
    assert holding.wait(10)
    _, outcome = collect._worker_runs(None, str(path), case.sha256, names)
    thread.join()
    assert set(outcome["runs"]) == set(names)
    assert [name for name, _ in order] == [names[1], names[2], names[0]]  # the busy loop's run last
    assert dict(order)[names[2]] == dict(order)[names[0]] == "first run on a compiled loop (JIT or cache load)"
    assert dict(order)[names[1]] == "runs chosen by auto (numpy, the C loop)"
    assert "waiting for another worker's compilation" in outcome["phases"]


def test_tasks_that_start_together_are_of_different_cases():
    from dtctl.report.collect import _spread, _tasks

    cases = [load_case(CASES / name) for name in ("ch3-partial.yaml", "ch2-full.yaml", "flexlink.yaml")]
    longest_first = _tasks(cases, None, 2)
    tasks = _spread(longest_first, 2)  # the order collect_many gives them to the workers
    assert sorted(map(id, tasks)) == sorted(map(id, longest_first))
    assert sorted((c.name, n) for _, c, names in tasks for n in names) == sorted((c.name, n) for c in cases for n in c.spec.scenarios)
    for first, second in zip(tasks, tasks[1:]):
        if any(t[1] is not first[1] for t in tasks[tasks.index(second):]):  # another case was left to put between
            assert first[1] is not second[1], (first[1].name, second[1].name)
    # the order is still longest first where the cases allow it
    fake = [(9.0, "a", ()), (8.0, "a", ()), (7.0, "b", ()), (1.0, "b", ())]
    assert [(c, k) for k, c, _ in _spread(fake, 2)] == [("a", 9.0), ("b", 7.0), ("a", 8.0), ("b", 1.0)]
    assert _spread(fake, 1) == fake


def test_phases_add_up_cpu_per_name():
    from dtctl.report.timing import PhaseClock

    clock = PhaseClock()
    with clock.phase("spin"):
        end = time.process_time() + 0.05
        while time.process_time() < end:
            pass
    clock.add("spin", 1.0)
    with pytest.raises(ValueError), clock.phase("raises"):
        raise ValueError
    phases = clock.as_dict()
    assert 1.05 <= phases["spin"]["cpu"] < 1.5 and phases["spin"]["wall"] >= 0.04 and "raises" in phases


def test_one_analysis_per_case_serves_the_runs_and_the_report(monkeypatch):
    """flexlink with its free design symbols: analyzed once (it was twice), the same results as the two analyses."""
    from dtctl import analysis as analysis_module
    from dtctl.case.published import published_checks
    from dtctl.report import collect

    case = load_case(CASES / "flexlink.yaml")
    checks = published_checks(case)
    calls = []

    def counting(*args, **options):
        calls.append(options)
        return analysis_module.analyze(*args, **options)

    monkeypatch.setattr(collect, "analyze", counting)
    result, full = collect._analyses(case, checks, attraction=False)
    assert calls == [{"free": ["beta1", "T"], "attraction": False}] and result is full
    separate = analysis_module.analyze(case, free=["beta1", "T"])
    assert full.to_dict() == separate.to_dict()  # Jury conditions and intervals as before
    plain = analysis_module.analyze(case)
    assert result.form.xi == plain.form.xi and result.zero.jacobian == plain.zero.jacobian  # what the runs use: unchanged


def test_observer_runs_are_weighted_and_spread_when_there_are_more_parts_than_loops():
    """The test-bed's observer runs (3-7 CPU s each on numpy) weigh what they cost, not their samples only.

    Before the observer factor the parts got {fig6.12-joint, -ekf, -luenberger, fig6.10-joint, fig6.11-joint}
    and {fig6.9-joint}: the two tasks of a warm report took 43.1 and 14.0 CPU s, and 30.8 and 30.9 with it
    (bench_report.py --schedules 1 --case flexlink-testbed, load 8; docs/speed.md).  Since session 9 the six
    share a compiled loop of their own, so on 2 workers they stay in one task (the case's two loops, one per
    part: tests/test_report_multimode.py); on 3 workers (more parts than loops) they are spread run by run.
    """
    from dtctl.report.collect import OBSERVER_COST, ZOH_COST, _cost, _tasks

    case = load_case(CASES / "flexlink-testbed.yaml")
    scenarios = case.spec.scenarios
    assert _cost(case, "fig6.12-joint") == 1600 * ZOH_COST * OBSERVER_COST["joint-ekf"]
    assert _cost(case, "fig6.9-filtered-rls") == _cost(case, "fig6.9") == 700 * ZOH_COST  # type filter: no prediction
    predicting = {n for n, s in scenarios.items() if s.observer is not None and s.observer.type in OBSERVER_COST}
    assert len(predicting) == 6
    tasks = _tasks([case], None, 3)
    assert len(tasks) == 3
    totals = [cost for cost, _, _ in tasks]
    # LPT over the runs: the parts differ by less than the largest run, and each has observer runs
    assert max(totals) - min(totals) < max(_cost(case, n) for n in scenarios)
    assert all(predicting & set(names) for _, _, names in tasks)


def test_timings_say_when_and_where_each_task_ran(monkeypatch):
    """collect_many's timings: each worker task with its process and wall-clock span (bench_report's per-worker table).

    The tasks run on the serial runner here (no worker processes to start: about 2 s instead of 20 at load 9);
    the timing code is the same in a worker.
    """
    import os

    from dtctl.report.collect import collect_many
    from dtctl.sweep import runners

    monkeypatch.setattr(runners, "make_runner", lambda workers=None, scheduler=None: runners.SerialRunner())
    case = load_case(CASES / "ch5-io.yaml")
    timings = []
    before = time.time()
    collect_many([case], None, attraction=False, jobs=2, timings=timings)
    after = time.time()
    tasks = [t for t in timings if "wall" in t]
    assert len(tasks) == 2  # ch5-io's two scenarios, one task each on two jobs
    assert sorted(n for t in tasks for n in t["task"].split(": ", 1)[1].split(", ")) == sorted(case.spec.scenarios)
    spans = sorted(t["wall"] for t in tasks)
    assert before <= spans[0][0] <= spans[0][1] <= spans[1][0] <= spans[1][1] <= after  # in this call, one after the other
    assert all(t["worker"] == os.getpid() for t in tasks)
    assert all(t["phases"] for t in tasks)
