"""Observers and noise-robust estimation for the closed loop (issue 15).

* :mod:`dtctl.observe.steps`: the observer and estimator arithmetic (Kalman
  update, covariance prediction, Cholesky solve, RLS with forgetting and
  covariance resetting, the regressor's low-pass, the derivative filter) in
  the restricted scalar style of ``dtctl/sim/step/`` (one definition for
  numpy, numba and C);
* :mod:`dtctl.observe.model`: the prediction model and its Jacobians from sympy;
* :mod:`dtctl.observe.design`: fixed observer gains (python-control ``dlqe`` / ``place``);
* :mod:`dtctl.observe.loop`: the observer-based adaptive loop on a batch
  (numpy), until the engine takes an ``observer`` component;
* :mod:`dtctl.observe.spec`: the ``observer:`` / ``estimator`` options as plain data.
"""
