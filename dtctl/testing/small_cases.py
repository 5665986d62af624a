"""Small case files as text, for the tests and the benchmarks that need a case of their own."""

__all__ = ["OBSERVER_DISCRETE_CASE", "ONE_STATE_CASE", "TANH_ONE_STATE_TEMPLATE"]

ONE_STATE_CASE = """name: one-state
kind: discrete
states: [x]
input: u
parameters:
  a: {value: 0.5}
  b: {value: 2.0, unknown: true}
dynamics:
  x: a*x + b*u
output: x
tracking:
  poles: [0.2]
lyapunov:
  Q: 1
"""
"""A one-state linear discrete case (x+ = a x + b u, b unknown, g = 1): the start-up measurements' case."""

OBSERVER_DISCRETE_CASE = """name: lin2nl
title: a nonlinear discrete second-order case, x1 measured (observer tests on every engine)
kind: discrete
states: [x1, x2]
input: u
parameters:
  b: {value: 0.5, unknown: true}
dynamics:
  x1: x2
  x2: -0.3*x1 + 0.9*x2 - 0.05*x1**2*x2 + b*u
output: x1
tracking:
  poles: [0.2, 0.3]
estimator: {type: rls, P0: 10, R: 1}
reference:
  type: sines
  terms:
    - {amplitude: 0.5, period: 12}
observer:
  type: ekf
  measured: [x1]
  model: map
  Q: [[1.0e-3, 0.0], [0.0, 4.0e-3]]
  R: 0.05
  P0: [0.5, 0.2]
  estimation: {type: filtered-rls, bandwidth: 0.5}
scenarios:
  ekf: {controller: adaptive, steps: 120, initial: {b: 0.3}, x0: {x1: 0.2, x2: -0.1}}
  joint: {controller: adaptive, steps: 120, initial: {b: 0.3}, x0: {x1: 0.2, x2: -0.1}, observer: {type: joint-ekf, estimation: {type: none}, parameter_Q: 1.0e-6}}
  luenberger-source: {controller: adaptive, steps: 120, initial: {b: 0.3}, x0: {x1: 0.2, x2: -0.1}, observer: {type: luenberger, poles: [0.3, 0.4], estimation: {type: rls, source: observer}}}
  ekf-forgetting: {controller: adaptive, steps: 120, initial: {b: 0.3}, x0: {x1: 0.2, x2: -0.1}, observer: {type: ekf, estimation: {type: rls, forgetting: 0.98, reset: 0.5}}}
  filtered: {controller: adaptive, steps: 120, initial: {b: 0.3}, x0: {x1: 0.2, x2: -0.1}, observer: {type: filter, estimation: {type: filtered-rls}}}
  nominal-ekf: {controller: nominal, steps: 120, initial: {b: 0.4}, x0: {x1: 0.2, x2: -0.1}, observer: {type: ekf, estimation: {type: none}}}
"""
"""A nonlinear discrete second-order case with x1 measured and one scenario per observer and
estimation option: the observer tests of the numba kernel and of the generated C."""

TANH_ONE_STATE_TEMPLATE = """\
name: onestate
title: x(k+1) = theta1 tanh(x) + u, a one-state case of the kernel tests
kind: discrete
states: [x1]
input: u
parameters:
  theta1: {{value: 0.5, unknown: true}}
dynamics:
  x1: theta1*tanh(x1) + {gain}*u
output: x1
tracking:
  poles: [0.2]
lyapunov:
  Q: 1
reference:
  type: sines
  terms:
    - {{amplitude: 0.5, period: 40}}
estimator:
  type: rls
  P0: 10
  R: 1
  initial: {{theta1: 0.3}}
scenarios:
  adaptive: {{controller: adaptive, plant: discrete, steps: {steps}}}
"""
"""x(k+1) = theta1 tanh(x) + gain u with RLS on theta1: a template (``str.format(gain=..., steps=...)``; braces of the YAML doubled).

The kernel-cache tests vary ``gain`` to get distinct kernels; the compile test uses one loop of it.
"""
