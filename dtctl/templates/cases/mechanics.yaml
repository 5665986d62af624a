# A mechanical plant M(x) qdd + F(x) = G u, written for `dtctl case new --template mechanics`.
# dtctl derives dx/dt from it and, when M and F are linear in the unknown parameters, the
# regressor of thesis section 4.5.  docs/case-format.md explains every key.
name: my-mechanics
title: Two inertias joined by a spring, driven at the first (template)
kind: continuous
states: [q1, w1, q2, w2]          # positions and their velocities
input: u
parameters:
  d1: {value: 0.3, unknown: true, bounds: [0.0, 1.0]}  # viscous friction at the motor [N m s]
constants:
  J1: 1.0                         # inertias [kg m^2]
  J2: 1.0
  ks: 4.0                         # spring [N m/rad]
  d2: 2.0                         # damping of the load [N m s]
design:
  T: 0.01                         # sampling period [s]
mechanics:
  positions: [q1, q2]
  velocities: [w1, w2]
  mass: [[J1, 0], [0, J2]]
  forces: [ks*(q1 - q2) + d1*w1, ks*(q2 - q1) + d2*w2]   # everything except the input
  input_map: [1, 0]
discretization: {method: euler, period: T}
output: q1                        # the motor angle: the load is the internal dynamics
outputs:
  load: q2                        # recorded and plotted with its error to y_m
tracking:
  poles: [0.7, 0.7]
units: {time: s, states: {q1: rad, w1: rad/s, q2: rad, w2: rad/s}, input: N m, outputs: {y: rad, load: rad}}
reference:
  type: quintic
  segments:
    - {to: 1.0, duration: 1.0}
    - {hold: 1.0}
estimator:
  type: rls
  P0: 10
  initial: {d1: 0.0}
scenarios:
  adaptive: {controller: adaptive, steps: 200}
  pd: {controller: pd, kp: 40, kd: 8, steps: 200}   # u = kp e + kd (e(k) - e(k-1))/T
