"""Operations per sample of each observer / estimator option, against the board's budget.

The step functions' counts come from their one definition
(:func:`dtctl.observe.backends.count_operations`: every arithmetic
operation, comparison, select and square root); the model functions' from
sympy ``count_ops`` after common-subexpression elimination (as
:func:`dtctl.sim.testbed.operation_count` counts the law; a call such as
tanh counts one).  The RK4 tangent recursion of a ``zoh`` model is counted
by formula (see :func:`model_operations`).
"""

from __future__ import annotations

import sympy

from dtctl.observe.backends import count_operations

__all__ = ["model_operations", "option_operations"]


def _cse_operations(expressions) -> int:
    expressions = [sympy.sympify(e) for e in expressions]  # safe: sympy objects built by dtctl
    if not expressions:
        return 0
    replacements, reduced = sympy.cse(expressions)
    return int(sum(sympy.count_ops(e) for _, e in replacements) + sum(sympy.count_ops(e) for e in reduced))


def model_operations(model) -> dict:
    """Operations of one prediction with its Jacobians.

    ``map``: f, df/dx, df/dtheta once.  ``zoh``: per RK4 substep, 4 stages
    of (f, df/dx, df/dtheta) evaluated together, the tangent products
    A Phi (n^2 (2n - 1)) and A Gamma + B (n p 2n), the stage arguments
    (2 (n + n^2 + n p) each for stages 2-4) and the combination
    (7 (n + n^2 + n p)).

    Parameters
    ----------
    model : dtctl.observe.model.ObserverModel

    Returns
    -------
    dict
        ``evaluation`` (f and Jacobians once), ``total``.
    """
    f = model.functions
    evaluation = _cse_operations(list(f["f"].expressions) + list(f["fx"].expressions) + (list(f["ftheta"].expressions) if model.p else []))
    if model.kind == "map":
        return {"evaluation": evaluation, "total": evaluation}
    n, p = model.n, model.p
    width = n + n * n + n * p
    stage = evaluation + n * n * (2 * n - 1) + n * p * 2 * n
    per_substep = 4 * stage + 3 * 2 * width + 7 * width
    return {"evaluation": evaluation, "total": model.substeps * per_substep}


def kalman_operations(na: int, r: int) -> int:
    """One measurement update plus one covariance prediction, counted on the step functions.

    Parameters
    ----------
    na, r : int

    Returns
    -------
    int
    """
    update = count_operations("kalman_update", (na,), (na, na), (r, na), (r,), (r, r), (na,), (na, na), (r, na), (r, r), (r, na), (na, na), (na, na), (na, r), (r, r), structural=(na, r))
    predict = count_operations("covariance_predict", (na, na), (na, na), (na, na), (na, na), (na, na), structural=(na,))
    return update + predict


def rls_operations(p: int, r: int, filtered: bool) -> int:
    """One RLS step (with forgetting and reset test), plus the regressor's low-pass when filtered.

    Parameters
    ----------
    p, r : int
    filtered : bool

    Returns
    -------
    int
    """
    ops = count_operations("rls_step", (p,), (p, p), (r, p), (r,), (r, r), 1.0, (p, p), 0.0, True, (p,), (p, p), (p, r), (r, r), (r, p + 1), (r, p + 1), (r, r), structural=(p, r))
    if filtered:
        ops += count_operations("lowpass_step", (r + r * p,), (r + r * p,), (r + r * p,), 0.9, structural=(r + r * p,))
    return ops


def option_operations(base: dict, compiled, model, observer, estimator) -> dict:
    """Operations per sample of one option on the board.

    Parameters
    ----------
    base : dict
        :func:`dtctl.sim.testbed.operation_count` of the scenario (law, estimator, sensors).
    compiled : dtctl.numeric.compile.CompiledModel
    model : dtctl.observe.model.ObserverModel or None
    observer : dtctl.observe.spec.ObserverOptions
    estimator : dtctl.observe.spec.EstimatorOptions

    Returns
    -------
    dict
        ``law``, ``sensors``, ``observer``, ``estimator``, ``total``, ``capacity_per_sample``, ``utilization``.
    """
    breakdown = base["breakdown"]
    law, sensors = breakdown["law"], breakdown["sensors"]
    p = len(compiled.unknown_index)
    r_reg = max(compiled.regressor_rows, 1)
    regressor = _cse_operations(list(compiled.functions["observation"].expressions) + list(compiled.functions["regressor"].expressions)) if p else 0
    observer_ops = 0
    if observer.type != "filter":
        na = model.n + (p if observer.type == "joint-ekf" else 0)
        prediction = model_operations(model)["total"]
        if observer.type == "luenberger":
            # a fixed gain needs the model's prediction only, no Jacobian: RK4 of f (or f once)
            f_ops = _cse_operations(list(model.functions["f"].expressions))
            prediction = f_ops if model.kind == "map" else model.substeps * (4 * f_ops + 10 * model.n)
            observer_ops = prediction + 2 * model.n * model.r + model.r
        else:
            observer_ops = prediction + kalman_operations(na, model.r) + model.r
    if observer.type != "filter" and (observer.type == "joint-ekf" or estimator.source == "observer"):
        sensors = sensors - 4 * ((sensors - 3) // 4)  # no derivative filters: positions and the D/A only
    estimator_ops = 0
    if observer.type != "joint-ekf" and estimator.type != "none" and p:
        estimator_ops = regressor + rls_operations(p, r_reg, estimator.type == "filtered-rls")
    total = law + sensors + observer_ops + estimator_ops
    capacity = base["capacity_per_sample"]
    return {
        "law": int(law), "sensors": int(sensors), "observer": int(observer_ops), "estimator": int(estimator_ops),
        "total": int(total), "capacity_per_sample": capacity, "utilization": total / capacity,
    }
