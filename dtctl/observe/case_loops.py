"""The observer loops of a case, for ``dtctl analyze`` (issue 15): per state-observer scenario, and over design symbols.

:func:`case_observer_loops` gives the ``observer_loops`` entry of ``dtctl analyze
--json`` (and its table, :mod:`dtctl.cli.observer_render`): the loop at rest of
:func:`dtctl.observe.analysis.observer_loop` at theta-hat(0) and at the true
values, with numeric/loop.py's plain verdict beside it, and with ``--free``
symbols the separation intervals.  docs/observers.md, "In dtctl analyze".
"""

from __future__ import annotations

import numpy as np

from dtctl.observe.analysis import ObserverLoop, observer_gain_at_rest, observer_loop, start_values

__all__ = ["STATE_OBSERVERS", "case_observer_loops", "with_observer_loops"]

STATE_OBSERVERS = ("ekf", "joint-ekf", "luenberger")
"""The observer kinds with a state estimate (``filter`` passes the measurement through)."""


def _pairs(values) -> list:
    return [[float(z.real), float(z.imag)] if np.isfinite(z) else None for z in values]


def _loop_entry(loop: ObserverLoop) -> dict:
    plain = {key: (None if isinstance(value, float) and not np.isfinite(value) else value) for key, value in loop.to_dict().items()}  # JSON: no inf
    return {**plain, "eigenvalues": {
        "loop": _pairs(loop.eigenvalues), "exact_state": _pairs(loop.plain_eigenvalues), "observer_error": _pairs(loop.observer_eigenvalues),
    }}


def case_observer_loops(case, analysis, compiled=None, *, free=()) -> list[dict]:
    """The observer loop at rest of every scenario with a state observer: ``dtctl analyze``'s ``observer_loops``.

    Per scenario (``ekf``, ``joint-ekf``, ``luenberger``; ``filter`` has no
    observer state): the gain at rest (as :func:`dtctl.observe.analysis.scenario_observer_loop`), the
    linearized law + observer + plant loop at the case's equilibrium with the
    law's values as the run starts (theta-hat(0)) and at the true values
    (``loop``, ``loop_true``), each with its spectral radius, its eigenvalues
    split into the exact-state loop's and the observer error's eig(A - K C A),
    and the separation mismatch; the plain loop's verdict of
    :func:`dtctl.numeric.loop.loop_verdict` (``plain_verdict``; not computed on
    the test-bed); and the verdict ``stable`` (the loop at theta-hat(0), and at
    the truth when the law estimates, as the plain verdict).  The joint EKF is
    analysed with its parameters frozen (their p eigenvalues at 1 at rest are
    neutral: ``parameter_eigenvalues_at_one``); ``parameter_jacobian_at_rest``,
    max |d f/d theta| there, says whether that is exact (0: the augmented
    linearization is block triangular, theta unobservable and unmoved at rest).

    With ``free`` design symbols, the separation check over each: the
    intervals of the symbol around its value where the exact-state loop is
    stable (``plain``), where the observer error eig(A - K C A) is
    (``observer_error``; the gain kept at the run's, designed at the case's
    value) and where the whole observer loop is (``observer``), the symbol set
    in the plant's and the law's values (and as the period when it is the
    case's period), by :func:`dtctl.numeric.region.stability_interval`'s scan
    and refinement (tolerance 1e-6), at theta-hat(0) (``start``) and at the
    true values (``true``).  ``intact``: the observer poles leave the
    exact-state loop's interval intact (the error's interval contains it; by
    separation the observer loop's interval is then the plain one at the true
    values).  The ``observer`` interval shows the coupling at theta-hat(0);
    near a frontier where the law's gain 1/S_u grows its central differences
    lose digits (the test-bed link at beta1 = 1.749: 3.7e-3 mismatch at the
    true values), hence the verdict on the error's interval.

    Parameters
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel, optional
        Compiled here when not given.
    free : sequence of str
        Design symbols (``dtctl analyze --free``).

    Returns
    -------
    list of dict
        Empty for a case without a state observer.
    """
    from dtctl.numeric.loop import loop_verdict
    from dtctl.observe.setup import check_scenario_observer
    from dtctl.sim.scenario import build_run, scenario_testbed

    names = []
    for name in case.spec.scenarios:
        testbed, _design = scenario_testbed(case, name)
        options = check_scenario_observer(case, name, testbed=testbed)
        if options is not None and options[0].type in STATE_OBSERVERS:
            names.append(name)
    if not names:
        return []
    if compiled is None:
        from dtctl.numeric.compile import compile_model

        compiled = compile_model(analysis)
    model = analysis.model
    x_rest = np.asarray(model.equilibrium, dtype=float) if len(model.equilibrium) else np.zeros(model.n)
    symbols = [s.name for s in model.values]
    out, memo = [], {}  # scenarios sharing a loop (same gain, values, period) share its intervals
    loop_memo = {}  # ... and the loop itself (the test-bed case: 12 loops, 6 of them different)
    for name in names:
        spec = build_run(case, analysis, compiled, name)
        setup, period = spec.observer, float(spec.period[0])
        start = start_values(spec, compiled)
        truth = spec.controller_values[0].copy()
        truth[compiled.unknown_index] = spec.plant_values[0][compiled.unknown_index]
        K, kind = observer_gain_at_rest(setup, compiled.n, x_rest, start, period)
        loops = {key: _shared_loop(loop_memo, compiled, setup.model, spec.alpha, K, spec.plant_values[0], values, x_rest, period)
                 for key, values in (("loop", start), ("loop_true", truth))}
        estimating = spec.controller in ("adaptive", "direct-adaptive")
        stable = loops["loop"].radius < 1.0 and (not estimating or loops["loop_true"].radius < 1.0)
        entry = {
            "scenario": name,
            "observer": setup.observer.type,
            "measured": list(setup.observer.measured) if setup.observer.measured else None,
            "gain": kind,
            "rest": x_rest.tolist(),
            "loop": _loop_entry(loops["loop"]),
            "loop_true": _loop_entry(loops["loop_true"]),
            "plain_verdict": loop_verdict(spec, compiled, x_rest, model=model).run_dict(0),
            "stable": bool(stable),
            "parameter_eigenvalues_at_one": len(compiled.unknown_index) if setup.observer.type == "joint-ekf" else 0,
        }
        if setup.observer.type == "joint-ekf":  # freezing theta is exact when d f/d theta vanishes at rest (no excitation)
            _, _, Jt = setup.model.predict(x_rest[None, :], np.zeros(1), start[None, :], np.array([period]))
            entry["parameter_jacobian_at_rest"] = float(np.max(np.abs(Jt))) if Jt.size else 0.0
        if free:
            entry["intervals"] = {}
            for symbol in free:
                at_start = _separation_interval(compiled, spec, setup, K, start, x_rest, period, symbols, symbol, model, memo)
                at_truth = at_start if np.array_equal(start, truth) else _separation_interval(compiled, spec, setup, K, truth, x_rest, period, symbols, symbol, model, memo)
                entry["intervals"][symbol] = {"start": at_start, "true": at_truth}
        out.append(entry)
    return out


def _loop_key(model, alpha, K, plant_values, values, x_rest, period) -> tuple:
    """What an observer loop at rest depends on, the model by identity: the key of the loops' and the intervals' memos."""
    return (id(model), np.asarray(alpha, dtype=float).tobytes(), K.tobytes(), plant_values.tobytes(), values.tobytes(), x_rest.tobytes(),
            float(period))


def _shared_loop(memo, compiled, model, alpha, K, plant_values, values, x_rest, period) -> ObserverLoop:
    """:func:`~dtctl.observe.analysis.observer_loop`, computed once per distinct set of its numbers (``memo``: key -> (model, loop))."""
    key = _loop_key(model, alpha, K, plant_values, values, x_rest, period)
    if key not in memo:  # the model is kept with its loop, so that its id cannot be reused while the memo lives
        memo[key] = (model, observer_loop(compiled, model, alpha, K, plant_values, values, x_rest, period))
    return memo[key][1]


def _separation_interval(compiled, spec, setup, K, values, x_rest, period, symbols, symbol, model, memo) -> dict:
    """The stability intervals of ``symbol``: the exact-state loop's, the observer error's (fixed gain K), the observer loop's."""
    from dtctl.numeric.region import stability_interval

    # the loop's key with the symbol (the models stay alive in the loops' memo, so their ids are not reused)
    key = (symbol, *_loop_key(setup.model, spec.alpha, K, spec.plant_values[0], values, x_rest, period))
    if key in memo:
        return memo[key]

    column = symbols.index(symbol)
    is_period = getattr(model.period, "name", None) == symbol  # the sampling period of a continuous case
    cache = {}

    def loop_at(s):
        if s not in cache:
            plant, ctrl = spec.plant_values[0].copy(), values.copy()
            plant[column] = ctrl[column] = s
            T = s if is_period else period
            if is_period and not s > 0:
                cache[s] = None
            else:
                cache[s] = observer_loop(compiled, setup.model, spec.alpha, K, plant, ctrl, x_rest, T)
        return cache[s]

    def margin(kind):
        def f(points):
            out = []
            for s in np.atleast_1d(points):
                loop = loop_at(float(s))
                radius = None if loop is None else {"plain": loop.plain_radius, "error": loop.observer_radius, "observer": loop.radius}[kind]
                out.append(-np.inf if radius is None else 1.0 - radius)
            return np.array(out)
        return f

    default = float(values[column])
    scan = dict(decades=2, points_per_decade=8, tol=1e-6)  # a few dozen loops per symbol: the verdict's resolution, not the last digit
    plain = stability_interval(margin("plain"), default, **scan).to_dict()
    error = stability_interval(margin("error"), default, **scan).to_dict()
    observer = stability_interval(margin("observer"), default, **scan).to_dict()

    def covers(outer, inner):
        # the observer error's interval contains the exact-state loop's (to the refinement's tolerance)
        if not inner["contains_default"]:
            return True
        if not outer["contains_default"]:
            return False
        slack = 2.0 * scan["tol"] * max(1.0, abs(default))
        lower = outer["lower"] is None or (inner["lower"] is not None and outer["lower"] <= inner["lower"] + slack)
        upper = outer["upper"] is None or (inner["upper"] is not None and outer["upper"] >= inner["upper"] - slack)
        return lower and upper

    intact = covers(error, plain)
    memo[key] = {"plain": plain, "observer_error": error, "observer": observer, "intact": bool(intact)}
    return memo[key]


def with_observer_loops(result, data: dict, free=()) -> dict:
    """``data`` (``result.to_dict()``) with ``observer_loops`` when the case has a state observer.

    A case without an ``observer:`` block gets ``data`` back unchanged (the same
    object: ``dtctl analyze --json`` of such a case does not change).

    Parameters
    ----------
    result : dtctl.analysis.AnalysisResult
    data : dict
    free : sequence of str
        ``dtctl analyze --free`` symbols (the separation intervals).

    Returns
    -------
    dict
    """
    from dtctl.observe import result_has_observers

    if not result_has_observers(result):
        return data
    loops = case_observer_loops(result.case, result, free=free)
    return {**data, "observer_loops": loops} if loops else data
