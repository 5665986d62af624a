"""Registries of the closed loop's parts: names -> implementation codes and what each supports.

The one place where plant, controller, estimator and engine names are
listed (as cvxpy lists its solvers).  The engines (:mod:`dtctl.sim.engine`,
:mod:`dtctl.sim.kernel`), the engine choice (:mod:`dtctl.sim.backend`) and
the scenario builder read these tables instead of comparing strings; the
case schema's ``Literal`` choices must equal their keys
(``tests/test_step_equivalence.py`` checks it).  This module imports nothing
of dtctl: any layer may read it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CONTROLLERS", "ENGINES", "ESTIMATION_OPTIONS", "ESTIMATORS", "OBSERVERS", "PLANTS", "Part", "engines_for"]


@dataclass(frozen=True)
class Part:
    """One registered part of the loop.

    Attributes
    ----------
    name : str
    code : int
        The integer the compiled kernel reads (-1: not on the kernel).
    engines : frozenset of str
        The engines that run it.
    estimates : bool
        Controllers: whether it uses the estimator.
    description : str
    """

    name: str
    code: int
    engines: frozenset
    estimates: bool = False
    description: str = ""


_BOTH = frozenset({"numpy", "numba"})
_NUMPY = frozenset({"numpy"})

CONTROLLERS = {
    part.name: part
    for part in (
        Part("adaptive", 0, _BOTH, True, "certainty-equivalence linearizing law with the estimates (eqs 2.14, 3.6)"),
        Part("nominal", 1, _BOTH, False, "the linearizing law with fixed (nominal) parameters"),
        Part("pd", 2, _BOTH, False, "u = kp e + kd (e - e_prev)/T"),
        Part("direct-adaptive", 3, _BOTH, True, "the linearizing law with projection estimates (chapter 5)"),
    )
}
"""Controller name -> Part."""

PLANTS = {
    part.name: part
    for part in (
        Part("discrete", 0, _BOTH, description="the case's discrete map"),
        Part("zoh", 1, _BOTH, description="the continuous model behind a zero-order hold, RK4"),
        Part("zoh-reference", -1, _NUMPY, description="the ZOH integrated by scipy solve_ivp (a reference; numpy only)"),
        Part("testbed", -1, _BOTH, description="the emulated DSP test-bed (sensors, float32, delay; numba: dtctl.sim.testbed_kernel)"),
    )
}
"""Plant name -> Part.  A ``plant_case`` (a plant from another case file) runs as ``discrete`` or ``zoh`` on both engines, with or without an observer."""

ESTIMATORS = {
    part.name: part
    for part in (
        Part("rls", 1, _BOTH, description="multi-output RLS, eqs 2.8-2.9"),
        Part("projection", 2, _BOTH, description="normalized projection, eq 5.14"),
    )
}
"""Estimator name -> Part (kernel code 0 is no estimation)."""

OBSERVERS = {
    part.name: part
    for part in (
        Part("filter", 0, _BOTH, description="the measurement as is (the test-bed's derivative filters): today's runs"),
        Part("ekf", 1, _BOTH, description="extended Kalman filter on the discrete model (map or RK4 ZOH), theta-hat in its model"),
        Part("joint-ekf", 2, _BOTH, True, "the EKF on (x, theta): estimates the unknown parameters itself (replaces RLS)"),
        Part("luenberger", 3, _BOTH, description="fixed filter-form gain: pole placement or the steady-state Kalman gain (control.place / dlqe)"),
    )
}
"""Observer name -> Part (``observer:`` block, issue 15; ``estimates``: it supplies theta-hat).
numba: the test-bed kernel (``dtctl.sim.testbed_kernel``) and the plain kernel sequence them
(the step functions of dtctl/sim/step/observers.py), on the case's own plant or a ``plant_case``;
so does the generated C controller (engine ``c``, docs/codegen.md "Observers in C")."""

ESTIMATION_OPTIONS = {
    part.name: part
    for part in (
        Part("rls", 1, _BOTH, description="the case's estimator (eqs 2.8-2.9), with forgetting and covariance resetting"),
        Part("filtered-rls", 2, _BOTH, description="Y and Psi' through the same second-order low-pass, then RLS"),
        Part("none", 0, _BOTH, description="no estimation beside the observer (the joint EKF's own)"),
    )
}
"""``observer.estimation.type`` -> Part."""

ENGINES = ("auto", "numpy", "numba", "c")
"""The accepted values of ``engine`` (``auto`` chooses; ``c`` is the generated C controller in the loop, dtctl.codegen: ``auto`` chooses it
for a test-bed run, the whole loop in C, :func:`dtctl.sim.backend.c_loop_runs`)."""


def engines_for(controller: str, plant: str, estimator: str | None, plant_case: bool) -> frozenset:
    """The engines that run this combination.

    Parameters
    ----------
    controller, plant : str
    estimator : str or None
    plant_case : bool
        Whether the plant comes from another case file.

    Returns
    -------
    frozenset of str

    Raises
    ------
    ValueError
        For a name no registry holds.
    """
    for table, name, what in ((CONTROLLERS, controller, "controller"), (PLANTS, plant, "plant")):
        if name not in table:
            raise ValueError(f"unknown {what} {name!r}; expected one of {', '.join(table)}")
    engines = CONTROLLERS[controller].engines & PLANTS[plant].engines
    if estimator is not None:
        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {estimator!r}; expected one of {', '.join(ESTIMATORS)}")
        engines = engines & ESTIMATORS[estimator].engines
    return engines & _NUMPY if plant_case and plant not in ("discrete", "zoh") else engines
