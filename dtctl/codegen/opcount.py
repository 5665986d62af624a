"""Operations of the generated observer by type, counted on the one definition of the step functions.

:func:`dtctl.observe.ops.typed_operations` (the one counter: its total is
:func:`dtctl.observe.ops.count_operations`) runs a function of
:data:`dtctl.sim.step.STEP_FUNCTIONS` on scalars that tally each operation
under its type (``add`` for additions, subtractions and negations, ``mul``,
``div``, ``compare``, ``select`` for select/both/either/negate and isfinite,
``sqrt``, ``fabs``), a model function costing the operations of its printed C
(:func:`dtctl.codegen.cprint.count_operations` of the expressions).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from dtctl.observe.ops import typed_operations

__all__ = ["observer_operations", "typed_operations"]


def observer_operations(kind: int, zoh: bool, substeps: int, n: int, p: int, r: int, model_costs: dict, outputs: bool = False) -> dict:
    """The observer's operations per sample by part, as the generated ``step`` executes them.

    Parameters
    ----------
    kind : int
        :data:`dtctl.sim.observer.KERNEL_KINDS` (1 EKF, 2 joint EKF, 3 fixed gain).
    zoh : bool
        RK4 behind the hold (else the case's map).
    substeps, n, p, r : int
        RK4 steps per period, states, unknown parameters, measurements.
    model_costs : dict
        ``model_tangent``, ``model_rhs``, ``model_map`` -> Counter of one call
        (the printed double functions' operations).
    outputs : bool
        Outputs y = C x measured (else states).

    Returns
    -------
    dict
        ``update`` (innovation and correction), ``prediction`` (the model and its
        Jacobians), ``covariance`` (``covariance_predict``), each a Counter.
    """
    na = n + p if kind == 2 else n
    P = max(p, 1)
    width = n + n * n + n * p
    kalman = ((r, na), (r, r), (r, na), (na, na), (na, na), (na, r))
    update = typed_operations("observer_update", int(kind), bool(outputs), (n,), (na,), (na, na), (r, na), (r, r), (n, r), np.arange(r), (r,), (r,), (na,), (na, na),
                              *kalman, structural=(n, na, r))
    tangent = ((n, n), (n, P), (n,), (n,), (n,), (n, n), (n, n), (n, n), (n, P), (n, P), (n, P), (width,), (n,), (n,), (n,), (n,))
    prediction = typed_operations("observer_predict", int(kind), bool(zoh), (na,), 0.5, (1,), 0.001, int(substeps), n, p, na, (n,), (n,), *tangent,
                                  (na,), (na, na), model_costs=model_costs)
    covariance = Counter()
    if kind != 3:
        covariance = typed_operations("covariance_predict", (na, na), (na, na), (na, na), (na, na), (na, na), structural=(na,))
    return {"update": update, "prediction": prediction, "covariance": covariance}
