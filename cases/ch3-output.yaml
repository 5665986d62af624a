name: ch3-output
title: Section 3.5's fourth-order example with only y measured (issue 15, output feedback)
# The system, reference and estimator of cases/ch3-partial.yaml (thesis eq 3.30, Table 3.1's
# adaptive run); here the controller measures y = x3 + x4 only and an observer gives the law (and
# the estimator) the other states: docs/observers.md, "Output feedback on the section 3.5 example".
kind: discrete
states: [x1, x2, x3, x4]
input: u
parameters:
  theta1: {value: 0.01, unknown: true, bounds: [0.0, 0.1]}
  theta2: {value: 0.05, unknown: true}
  theta3: {value: 0.1,  unknown: true}
  theta4: {value: 0.15, unknown: true}
dynamics:                           # thesis eq 3.30
  x1: x1 + theta1*(1 + x2)*u
  x2: 0.2*x2 + theta2*x1*x3
  x3: 0.5*x3 + theta3*x4**2
  x4: x4 + theta4*x1
output: x3 + x4
internal: [x4, x2]                  # thesis eq 3.35
tracking:
  poles: [0.9, 0.9]
lyapunov:
  Q: 1
reference:                          # y_m = 0.3 [sin(0.3 k) + sin(0.05 k)]: periods 2 pi/0.3 and 2 pi/0.05 samples
  type: sines
  terms:
    - {amplitude: 0.3, period: 20.943951023931955}
    - {amplitude: 0.3, period: 125.66370614359172}
estimator:
  type: rls                         # multi-output RLS, eqs 2.8-2.9
  P0: 100                           # not printed in the thesis: our choice
  R: 1
  # The thesis does not print the initial estimates.  Starting exactly at the true values
  # would make the adaptive run identical to the nominal one (the RLS innovation is then
  # zero), while Table 3.1 reports different figures; we start 20 % below the nominal values.
  initial: {theta1: 0.008, theta2: 0.04, theta3: 0.08, theta4: 0.12}
scenarios:
  # adaptive: every state measured, as cases/ch3-partial.yaml's (the comparison).
  adaptive:       {controller: adaptive, plant: discrete, steps: 600}
  # The joint EKF on (x, theta) from y alone.  With y only the parameters are identifiable up to
  # the scaling x1 -> c x1 (theta1 -> c theta1, theta2 -> theta2/c, theta4 -> theta4/c leave the
  # map u -> y unchanged): the loop tracks, theta3, theta1 theta4 and theta1 theta2 converge.
  adaptive-joint:
    controller: adaptive
    plant: discrete
    steps: 600
    observer: {type: joint-ekf, measured: [y], model: map, Q: 1.0e-8, R: 1.0e-6, P0: 1.0e-4, parameter_P0: 1.0e-3}
  # The nominal law on exact states, and on an observer's estimate started 0.1 off in every state.
  nominal:        {controller: nominal, plant: discrete, steps: 600}
  nominal-ekf:
    controller: nominal
    plant: discrete
    steps: 600
    observer: {type: ekf, measured: [y], model: map, Q: 1.0e-8, R: 1.0e-6, P0: 1.0e-2, x0: {x1: 0.1, x2: 0.1, x3: -0.1, x4: 0.1}, estimation: {type: none}}
  nominal-luenberger:
    controller: nominal
    plant: discrete
    steps: 600
    observer: {type: luenberger, measured: [y], model: map, Q: 1.0e-8, R: 1.0e-6, x0: {x1: 0.1, x2: 0.1, x3: -0.1, x4: 0.1}, estimation: {type: none}}
