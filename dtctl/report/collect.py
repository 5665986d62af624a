"""Collect everything a case report shows, by calling the library (analysis, simulation).

The renderer (:mod:`dtctl.report.html`) reads only what this returns.  The
scenario runs of all the cases of one ``dtctl report`` are spread over the
sweep's process runner (``jobs``); each task prepares its case once (a
:class:`~dtctl.sim.prepared.PreparedCase` owned by the task: no cache is
kept between tasks) and runs its share of the scenarios, exactly as
``dtctl simulate`` would.
"""

from __future__ import annotations

import datetime
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dtctl import __version__
from dtctl.analysis import analyze, jury_map
from dtctl.case.loader import Case, load_case
from dtctl.case.published import published_checks
from dtctl.case.checks import check_simulable
from dtctl.errors import CaseError, CaseIssue, ModelError
from dtctl.numeric.compile import compile_model
from dtctl.report.checks import CheckOutcome, evaluate_all
from dtctl.report.timing import PhaseClock
from dtctl.sim.backend import OBSERVER_COST  # numpy's cost of an observer run, for the weights (one definition)
from dtctl.sim.output import csv_columns, signal_table
from dtctl.sim.prepared import PreparedCase

REGION_GRID = 121
"""Grid points per axis of the stability-region plot."""

ZOH_COST = 8.0
"""Relative cost of a step of a continuous (zoh, testbed) plant against a discrete one, for scheduling."""


@dataclass(frozen=True)
class ReportData:
    """What a case report shows (plain data, no sympy).

    Attributes
    ----------
    case : Case
    analysis : dict
        ``AnalysisResult.to_dict()`` (with the free design symbols and the
        attraction entry when computed).
    runs : dict
        Scenario name -> ``run_dict()``.
    signals : dict
        Scenario name -> {CSV column: ndarray}.
    region : dict or None
        The stability region to draw (:func:`collect`).
    provenance : dict
        dtctl version, Python, case file, its SHA-256, command line, seed, date.
    notes : list of str
    checks : list of CheckOutcome
        The case's published-figure checks, evaluated.
    attraction : AttractionResult or None
        The certified region (with the simulated basin) when computed.
    run_figures : dict
        Scenario name -> the SVG of its panels, when a worker process drew
        them already (:func:`collect_many`); the renderer draws the others.
    refusal : str or None
        Why the scenarios asked for were not simulated (no relative degree at
        the equilibrium, B(x_eq) = 0: :func:`dtctl.case.checks.check_simulable`'s
        message); the report shows it and ``dtctl report`` exits with status 1.
    equations : list of dict or None
        The model's rows, typeset already (:func:`dtctl.report.html.typeset_model`,
        made by :func:`collect_many` while the runs go on); None: the renderer typesets them.
    """

    case: Case
    analysis: dict
    runs: dict
    signals: dict
    region: dict | None
    provenance: dict
    notes: list = field(default_factory=list)
    checks: list = field(default_factory=list)
    attraction: object | None = None
    run_figures: dict = field(default_factory=dict)
    refusal: str | None = None
    equations: list | None = None

    @property
    def failed_checks(self) -> list[tuple[int, CheckOutcome]]:
        """(index in ``published.checks``, outcome) of the checks expected to hold that do not."""
        return [(i, outcome) for i, outcome in enumerate(self.checks) if outcome.failed]


def _region(case: Case, free_result) -> dict | None:
    design = [s.name for s in case.model.design]
    if free_result is None or not design or free_result.jury is None:
        return None
    if len(design) == 1:
        name = design[0]
        return {"kind": "interval", "name": name, "interval": free_result.to_dict()["stability_region"][name], "default": case.model.values[case.model.symbol(name)]}
    x_name, y_name = _region_axes(design)
    intervals = free_result.to_dict()["stability_region"]
    x_default = case.model.values[case.model.symbol(x_name)]
    y_default = case.model.values[case.model.symbol(y_name)]
    x_grid = _axis_grid(intervals[x_name], x_default)
    y_grid = _axis_grid(intervals[y_name], y_default)
    stable = jury_map(free_result, x_name, x_grid, y_name, y_grid)
    return {"kind": "plane", "x_name": x_name, "y_name": y_name, "x_grid": x_grid, "y_grid": y_grid, "stable": stable,
            "design": (x_default, y_default), "intervals": intervals}


def _region_axes(design):
    """Prefer (beta1, T) as the thesis draws it; else the first two design symbols."""
    if "T" in design:
        other = [d for d in design if d != "T"]
        return other[0], "T"
    return design[0], design[1]


def _free_names(case: Case, checks) -> list[str]:
    """The design symbols left free: the plotted pair, and every one a check's S_upper/S_lower names."""
    design = [s.name for s in case.model.design]
    if not design:
        return []
    names = list(_region_axes(design)) if len(design) >= 2 else design[:1]
    for check in checks:
        if check.quantity is not None:
            symbol = check.quantity.rpartition("_")[0]
            if symbol in design and symbol not in names:
                names.append(symbol)
    return names


def _axis_grid(interval, default):
    upper = interval["upper"] if interval["upper"] is not None else 2 * abs(default) + 1
    lower = interval["lower"] if interval["lower"] is not None else -upper
    span = upper - lower
    return np.linspace(lower - 0.25 * span, upper + 0.25 * span, REGION_GRID)


def _provenance(case: Case, command: str) -> dict:
    return {
        "dtctl": __version__,
        "python": sys.version.split()[0],
        "case_file": case.file,
        "sha256": case.sha256,
        "command": command,
        "seed": "none (deterministic runs; the attraction checks use seed 0)",
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }


def time_unit(case: Case) -> str:
    """The time axis of the run panels: ``"s"`` for a continuous case (t = k T), ``""`` (samples) otherwise."""
    return "s" if case.spec.kind == "continuous" else ""


def _table(run) -> dict:
    table = signal_table(run)
    return {column: table[:, i] for i, column in enumerate(csv_columns(run))}


def _analyses(case: Case, checks, attraction: bool):
    """(analysis for the runs, analysis for the report): the second with the free symbols and the attraction.

    One analysis serves both where it can: the free symbols and the attraction
    only add the Jury conditions and the certificate to what the runs need
    (the normal form, the zero dynamics, the tracking poles are computed the
    same way).  The free symbols are asked for only when there are zero
    dynamics, and nothing extra when there is no relative degree: a case for
    which the first guess was wrong is analyzed again without them (as before).
    """
    if _is_mimo(case):  # several inputs (issue 17: dtctl/mimo_analysis.py): the two analyses as they were
        result = analyze(case)
        free = _free_names(case, checks) if result.zero is not None else []
        return result, analyze(case, free=free, attraction=attraction) if (free or attraction) and result.form is not None else result
    free = _free_names(case, checks)
    if not free and not attraction:
        result = analyze(case)
        return result, result
    full = analyze(case, free=free, attraction=attraction)
    if full.form is None:  # no relative degree: the plain analysis, without the notes of what could not be computed
        result = analyze(case)
        return result, result
    if free and full.zero is None:  # g = n: no zero dynamics, no free symbols to ask for
        full = analyze(case, attraction=attraction)
    return full, full


def _refusal(case: Case, result, names) -> str | None:
    """Why ``names`` cannot be simulated (:func:`dtctl.case.checks.check_simulable`), or None (also when none is asked for)."""
    if not names or _is_mimo(case):  # a MIMO case's loop is checked by dtctl/report/mimo.py
        return None
    try:
        check_simulable(case, result, list(names))
    except ModelError as exc:
        return str(exc)
    return None


_UNSET = object()


def _finish(case: Case, full, runs, signals, command, checks, run_figures=None, refusal=None, region=_UNSET,
            equations=None) -> ReportData:
    analysis = full.to_dict()
    outcomes = evaluate_all(checks, analysis, runs)
    if region is _UNSET:
        region = _region(case, full if full.jury is not None else None)
    return ReportData(case, analysis, runs, signals, region, _provenance(case, command), [], outcomes, full.attraction,
                      dict(run_figures or {}), refusal, equations)


def _is_mimo(case: Case) -> bool:
    return case.spec.inputs is not None


def _wanted(case: Case, scenarios) -> list[str]:
    return list(case.spec.scenarios) if scenarios is None else [s for s in scenarios if s in case.spec.scenarios]


def collect(case: Case, scenarios=None, command: str = "", attraction: bool = True) -> ReportData:
    """Analyze and simulate ``case`` for its report (in this process).

    Parameters
    ----------
    case : Case
    scenarios : sequence of str, optional
        Scenario names to run; None (the default) runs all of the case's.
    command : str
        The command line, recorded in the report.
    attraction : bool
        Also certify the zero dynamics' region of attraction (drawn over the
        simulated basin).

    Returns
    -------
    ReportData

    Raises
    ------
    CaseError
        When the case's ``published.checks`` are invalid (before any run).
    """
    checks = published_checks(case)
    result, full = _analyses(case, checks, attraction)
    runs, signals, drawn = {}, {}, {}
    names = _wanted(case, scenarios)
    refusal = _refusal(case, result, names)
    if _is_mimo(case):  # several inputs (issue 17): dtctl/report/mimo.py
        from dtctl.report.mimo import mimo_runs

        runs, signals, drawn = mimo_runs(case, result, names)
    elif names and refusal is None:
        prepared = PreparedCase(case, result, compile_model(result))  # owned here, for this case's runs
        from dtctl.report.figures import FigurePool

        engines = _engines(prepared, names)
        with FigurePool() as pool:
            for name in names:
                runs[name], signals[name], drawn[name] = _run_entry(prepared, name, engines[name], pool=pool)
    return _finish(case, full, runs, signals, command, checks, drawn, refusal)


# ----------------------------------------------------------------------------------
# several cases, the runs spread over worker processes
# ----------------------------------------------------------------------------------

def _engines(prepared: PreparedCase, names) -> dict:
    """Scenario name -> engine for one task: :func:`dtctl.sim.backend.plan_engines`' choice."""
    return _plan(prepared, names)[0]


def _plan(prepared: PreparedCase, names) -> tuple[dict, dict]:
    """(:func:`_engines`' choice, scenario name -> loop key or None) for one task (:func:`dtctl.sim.backend.plan_engines`).

    The loop key is given for the runs that go to a compiled loop (engine
    ``"numba"``), so that the task can tell the first run of each loop (the one
    that compiles it, or loads it from the disk cache) from the others.
    """
    from dtctl.sim.backend import plan_engines

    return plan_engines(prepared.case, prepared.analysis, prepared.compiled, names)


def _run_entry(prepared: PreparedCase, name: str, engine: str = "auto", clock: PhaseClock | None = None,
               run_phase: str = "runs", pool=None) -> tuple[dict, dict, str]:
    """(metrics, signal table, SVG of the run's panels) of one scenario of a prepared case.

    ``engine`` is :func:`_engines`' choice for the task.  The metrics are
    ``simulate --json``'s entry; a test-bed run's ``testbed``
    entry gets ``c_code`` (the generated controller's cost on the target) as
    ``simulate --engine c`` gives it.  ``clock`` (optional) counts the CPU of
    the run in ``run_phase``, of the controller's cost and of the figure;
    ``pool`` (a :class:`dtctl.report.figures.FigurePool`) lends the figure.
    """
    from dtctl.report.figures import run_figure
    from dtctl.results import true_values

    from dtctl.report.runs import target_cost

    clock = clock or PhaseClock()
    with clock.phase(run_phase):
        run = prepared.simulate(name, engine=engine)
        table = _table(run)
        metrics = run.run_dict()
    if "testbed" in metrics and "c_code" not in metrics["testbed"]:  # the C controller's cost on the board (issue 16 item 3)
        with clock.phase("C controller cost"):
            metrics["testbed"]["c_code"] = target_cost(prepared, run.spec)
    with clock.phase("run figures"):
        figure = run_figure(prepared.case, name, table, metrics, true_values(run, prepared.case), pool=pool)  # interop
    return metrics, table, figure


def _worker_runs(shared, path: str, sha256: str, names: tuple) -> tuple[str, dict]:
    """Run some scenarios of one case file in a worker process (a task of a :mod:`dtctl.sweep.runners` runner).

    The worker prepares the case once for the task (:class:`PreparedCase`,
    owned by this call: nothing is kept once it returns) and runs ``names``
    on it; the runs of a case are split into at most ``jobs`` tasks
    (:func:`_tasks`), so a case is prepared at most once per worker.

    Returns
    -------
    (path, outcome)
        ``outcome`` is ``{"runs": {name: (metrics, table, figure)}}`` (empty
        when the case cannot be simulated: :func:`_refusal`) or ``{"case_error": (file,
        [(path, message)])}``: a CaseError does not survive pickling, its
        content does.
    """
    clock = PhaseClock()
    try:
        with clock.phase("load and prepare the case"):
            case = load_case(path)
            if case.sha256 != sha256:
                raise RuntimeError(f"{path} changed while the reports were being made")
            if _is_mimo(case):  # several inputs (issue 17): dtctl/report/mimo.py
                from dtctl.analysis import analyze
                from dtctl.report.mimo import has_loop, mimo_run

                analysis = analyze(case)
        if _is_mimo(case):
            with clock.phase("runs (several inputs)"):
                runs = {name: mimo_run(case, analysis, name) for name in names} if has_loop(analysis) else {}
            return path, {"runs": runs, "phases": clock.as_dict()}
        with clock.phase("load and prepare the case"):
            prepared = PreparedCase.from_case(case)
        if _refusal(case, prepared.analysis, names) is not None:  # the parent reports why, from its own analysis
            return path, {"runs": {}, "phases": clock.as_dict()}
        with clock.phase("choose engines"):
            engines, loops = _plan(prepared, names)
        from dtctl.report.figures import FigurePool

        runs, ready, deferred = {}, set(), []
        with FigurePool() as pool:  # the task's figures, reused from run to run
            def run(name, phase="runs on compiled loops"):
                if engines[name] != "numba":
                    phase = "runs chosen by auto (numpy, the C loop)"
                runs[name] = _run_entry(prepared, name, engines[name], clock, phase, pool)

            for name in names:
                loop = loops[name]
                if loop is None or loop in ready:
                    run(name)
                    continue
                with loop_lock(case.sha256, loop, wait=False) as held:
                    if held:  # this task compiles the loop (or loads it); another worker wanting it waits
                        run(name, "first run on a compiled loop (JIT or cache load)")
                        ready.add(loop)
                        continue
                deferred.append(name)  # another worker is compiling this loop: the other runs first
            for name in deferred:
                loop = loops[name]
                if loop in ready:
                    run(name)
                    continue
                with clock.phase("waiting for another worker's compilation"), loop_lock(case.sha256, loop, wait=True):
                    pass
                run(name, "first run on a compiled loop (JIT or cache load)")
                ready.add(loop)
        return path, {"runs": runs, "phases": clock.as_dict()}
    except CaseError as exc:
        return path, {"case_error": (exc.file, [(i.path, i.message) for i in exc.issues])}


def loop_lock(sha256: str, loop: tuple, wait: bool = True):
    """An exclusive lock on one compiled loop of one case, across the report's worker processes.

    In a cold report two tasks of a case (or a run and its sibling's) would
    compile the same numba loop at the same time, each for 15-30 CPU s; with
    this lock the first compiles it into the disk cache
    (:mod:`dtctl.sim.jitcache`) while the other runs its other scenarios, then
    waits and loads the loop from disk (under a second).  It is
    :class:`dtctl.sim.jitcache.CacheLock` on ``<cache>/locks/loop-<hash>.lock``
    (a ``flock``, released when the holder exits, however it exits; always
    granted with the disk cache off or without ``fcntl``).

    Parameters
    ----------
    sha256 : str
        The case file's hash.
    loop : tuple
        :func:`dtctl.sim.backend.loop_key` of the runs.
    wait : bool
        Block until the lock is free (True), or yield False at once when another
        process holds it.

    Returns
    -------
    dtctl.sim.jitcache.CacheLock
        A context manager yielding whether the lock is held.
    """
    import hashlib

    from dtctl.sim.jitcache import cache_lock

    return cache_lock("loop-" + hashlib.sha256(f"{sha256} {loop!r}".encode()).hexdigest()[:32], wait)


def _worker_task(shared, path: str, sha256: str, names: tuple) -> tuple[str, tuple, dict, tuple]:
    """:func:`_worker_runs`, with the task's scenario names and (process id, its CPU seconds before the task,
    the task's wall-clock start and end, :func:`time.time`) for the timings."""
    pid, before, began = os.getpid(), time.process_time(), time.time()
    file, outcome = _worker_runs(shared, path, sha256, names)
    return file, names, outcome, (pid, before, began, time.time())


def _unpack(outcome: dict) -> dict:
    if "case_error" in outcome:
        file, issues = outcome["case_error"]
        raise CaseError(file, [CaseIssue(path, message) for path, message in issues])
    return outcome["runs"]


def _cost(case: Case, name: str) -> float:
    """The relative cost of scenario ``name`` for balancing the tasks: samples x (:data:`ZOH_COST` for a
    continuous plant) x (:data:`OBSERVER_COST` for an observer with a prediction model)."""
    scenario = case.spec.scenarios[name]
    observer = getattr(scenario, "observer", None)
    factor = OBSERVER_COST.get(getattr(observer, "type", None), 1.0) if observer is not None else 1.0
    return scenario.steps * (ZOH_COST if scenario.plant != "discrete" else 1.0) * factor


def _loop_group(case: Case, name: str):
    """The compiled loop a scenario runs on, as far as the case tells it: its ``plant_case`` (one more loop per plant,
    None for the case's own model) and whether its observer predicts (one more loop per observer model:
    :func:`dtctl.sim.backend.planned_loop`; an observer of ``type: filter`` runs on the plain loop)."""
    scenario = case.spec.scenarios[name]
    observer = getattr(scenario, "observer", None)
    return scenario.plant_case, getattr(observer, "type", None) in OBSERVER_COST


GROUPED_IMBALANCE = 1.5
"""Runs are kept together by ``plant_case`` only while the heaviest part stays within this factor of the heaviest part
of the run-by-run split."""


def _balanced(case: Case, units, count: int) -> list:
    """[cost, names] parts: ``units`` (lists of names) longest first onto the lightest part."""
    parts = [[0.0, []] for _ in range(count)]
    for unit in sorted(units, key=lambda unit: -sum(_cost(case, name) for name in unit)):
        part = min(parts, key=lambda p: p[0])
        part[0] += sum(_cost(case, name) for name in unit)
        part[1].extend(unit)
    return parts


def _tasks(cases, scenarios, jobs: int) -> list[tuple[float, Case, tuple]]:
    """(cost, case, scenario names) per task, longest first: each case's runs in at most ``jobs`` balanced parts.

    When a case's runs use at least as many compiled loops (``plant_case`` plants,
    observer models: :func:`_loop_group`) as there are parts, the runs of a loop stay
    in one part (each loop is then compiled, or loaded from the disk cache, by one
    worker only), unless that unbalances the parts by more than :data:`GROUPED_IMBALANCE`.
    """
    tasks = []
    for case in cases:
        names = sorted(_wanted(case, scenarios), key=lambda name: -_cost(case, name))
        count = min(jobs, len(names))
        parts = _balanced(case, [[name] for name in names], count)
        groups: dict = {}
        for name in names:
            groups.setdefault(_loop_group(case, name), []).append(name)
        if count > 1 and len(groups) >= count:
            grouped = _balanced(case, list(groups.values()), count)
            if max(p[0] for p in grouped) <= GROUPED_IMBALANCE * max(p[0] for p in parts):
                parts = grouped
        tasks.extend((cost, case, tuple(part_names)) for cost, part_names in parts)
    return sorted(tasks, key=lambda task: -task[0])


def _spread(tasks: list, jobs: int) -> list:
    """``tasks`` (longest first) reordered so that the parts of one case are at least ``jobs`` apart where possible.

    The workers take the tasks in this order; the ``jobs`` tasks that start
    together are then of different cases, so that two of them do not compile
    the same loops at once (the second part of a case starts later and finds
    them in the disk cache, or waits for them: :func:`loop_lock`).  Among the
    tasks allowed at each place the longest is taken.
    """
    left, out = list(tasks), []
    while left:
        recent = {id(task[1]) for task in out[-(jobs - 1):]} if jobs > 1 else set()
        index = next((i for i, task in enumerate(left) if id(task[1]) not in recent), 0)
        out.append(left.pop(index))
    return out


def _some_runs(names) -> str:
    """``"runs a, b"``, or ``"12 runs (a, b, ..., l)"`` for a progress line."""
    if len(names) <= 3:
        return "runs " + ", ".join(names)
    return f"{len(names)} runs ({names[0]}, {names[1]}, ..., {names[-1]})"


class _Progress:
    """:func:`collect_many`'s ``progress`` callback, counted and called under a lock (the runs' thread and this one)."""

    def __init__(self, callback, total: int):
        import threading

        self.callback, self.total, self.done, self._lock = callback, total, 0, threading.Lock()

    def __call__(self, what: str) -> None:
        if self.callback is None:
            return
        with self._lock:
            self.done += 1
            self.callback(self.done, self.total, what)


def default_jobs() -> int:
    """Worker processes for the runs: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on every platform
        return max(1, os.cpu_count() or 1)


def collect_many(cases, scenarios=None, command: str = "", attraction: bool = True, jobs: int | None = 1,
                 timings: list | None = None, progress=None) -> list[ReportData]:
    """:func:`collect` for several cases, the scenario runs spread over ``jobs`` processes.

    The runs go through the sweep's runner (:func:`dtctl.sweep.runners.make_runner`),
    longest first; the analyses (symbolic work, the attraction certificate)
    are made in this process meanwhile.  With ``jobs`` 1, or cases that do
    not come from a file, everything runs here.  Workers are started with
    ``spawn``: like any multiprocessing program, a script calling this with
    ``jobs`` > 1 needs the ``if __name__ == "__main__":`` guard (the
    ``dtctl`` command has it).

    Parameters
    ----------
    cases : sequence of Case
    scenarios : sequence of str, optional
        Scenario names to run in each case that has them; None runs all.
    command : str
    attraction : bool
    jobs : int or None, optional
        Worker processes (default 1: everything in this process); None for
        :func:`default_jobs`.
    timings : list, optional
        When given, one ``{"task": label, "phases": PhaseClock.as_dict(),
        "worker": pid, "wall": [start, end]}`` (:func:`time.time` seconds) is
        appended per worker task and one per case's analyses in this
        process (``benchmarks/bench_report.py --cold``); with ``jobs`` 1
        nothing is appended.
    progress : callable, optional
        ``progress(done, total, what)`` after each step: a case collected here
        (``jobs`` 1), or a worker task's runs and a case's analyses (``total``
        is then the tasks plus the cases).  Called from one thread at a time,
        though not always the calling one (``dtctl report`` prints a line per
        call on stderr).

    Returns
    -------
    list of ReportData
        In the order of ``cases``.

    Raises
    ------
    CaseError
        For invalid ``published.checks`` (before any run).
    """
    cases = list(cases)
    checks = [published_checks(case) for case in cases]
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    from_files = all(Path(case.file).is_file() for case in cases)
    tasks = _tasks(cases, scenarios, jobs)
    tell = _Progress(progress, len(cases))
    if jobs == 1 or len(tasks) <= 1 or not from_files:
        out = []
        for case in cases:
            out.append(collect(case, scenarios, command, attraction))
            tell(f"{case.name}: analyses and {len(out[-1].runs)} run{'s' if len(out[-1].runs) != 1 else ''}")
        return out
    # the runs consumed on a thread, so that the analyses proceed here meanwhile
    import threading

    from dtctl.sweep.runners import make_runner

    outcomes: list = []
    failure: list = []
    clock = PhaseClock()
    tell.total += len(tasks)
    with make_runner(min(jobs, len(tasks))) as runner:
        def consume():
            try:
                order = _spread(tasks, jobs)  # the tasks that start together: of different cases where possible
                for outcome in runner.map(_worker_task, None, [(case.file, case.sha256, names) for _, case, names in order]):
                    outcomes.append(outcome)
                    file, names, _, (_, _, began, ended) = outcome
                    tell(f"{Path(file).stem}: {_some_runs(names)} ({ended - began:.1f} s)")
            except BaseException as exc:  # noqa: BLE001 - re-raised in the calling thread
                failure.append(exc)

        thread = threading.Thread(target=consume, name="dtctl-report-runs", daemon=True)
        thread.start()
        analyses, regions = [], []
        for case, case_checks in zip(cases, checks):
            with clock.phase(f"analyses: {case.name}"):
                analyses.append(_analyses(case, case_checks, attraction))
                full = analyses[-1][1]
                regions.append(_region(case, full if full.jury is not None else None))
            tell(f"{case.name}: analyses")
        # while the workers run: the model's equations typeset (cached), so that rendering after them is shorter
        from dtctl.report.html import Typesetter, typeset_model

        typesetter = Typesetter()  # a fragment met in several cases is typeset once
        with clock.phase("typeset the models (while the runs go on)"):
            equations = [typeset_model(case.spec, typesetter) for case in cases]
        thread.join()
        if failure:
            raise failure[0]
    finished: dict = {}
    started: dict = {}  # worker process -> its CPU before its first task (start-up and imports)
    for file, names, outcome, (pid, before, began, ended) in outcomes:
        finished.setdefault(file, {}).update(_unpack(outcome))
        started[pid] = min(before, started.get(pid, before))
        if timings is not None and "phases" in outcome:
            timings.append({"task": f"{Path(file).stem}: {', '.join(names)}", "phases": outcome["phases"],
                            "worker": pid, "wall": [began, ended]})  # when it ran, where: the bench's critical path
    if timings is not None:
        timings.append({"task": "calling process: analyses", "phases": clock.as_dict()})
        timings.extend({"task": f"worker {pid}: start", "phases": {"worker start (imports)": {"cpu": cpu, "wall": 0.0}}}
                       for pid, cpu in started.items())
    out = []
    for case, case_checks, (result, full), region, rows in zip(cases, checks, analyses, regions, equations):
        done = finished.get(case.file, {})
        order = [name for name in _wanted(case, scenarios) if name in done]
        runs = {name: done[name][0] for name in order}
        signals = {name: done[name][1] for name in order}
        drawn = {name: done[name][2] for name in order}
        out.append(_finish(case, full, runs, signals, command, case_checks, drawn, _refusal(case, result, _wanted(case, scenarios)), region,
                           rows))
    return out
