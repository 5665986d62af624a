# A continuous-time plant dx/dt = F(x, u), sampled every T seconds,
# written for `dtctl case new --template continuous`.  docs/case-format.md explains every key.
#   dtctl validate my-case.yaml && dtctl analyze my-case.yaml && dtctl simulate my-case.yaml
name: my-continuous
title: Damped pendulum with an uncertain damping and input gain (template)
kind: continuous
states: [q, w]                    # angle and angular velocity
input: u
parameters:
  c: {value: 2.0, unknown: true, bounds: [1.0, 4.0]}  # input gain 1/(m l^2) [1/(kg m^2)]
  b: {value: 0.5, unknown: true}                       # damping [1/s]
constants:
  a: 9.81                         # g / l [1/s^2]
design:
  T: 0.01                         # sampling period [s]: a design symbol, try --free T
dynamics:                         # time derivatives
  q: w
  w: -a*sin(q) - b*w + c*u
discretization:
  method: euler                   # euler (thesis eq 4.5) or taylor2 (eq 4.8)
  period: T
output: q
tracking:
  poles: [0.8, 0.8]               # g = 2 for the Euler model
units: {time: s, states: {q: rad, w: rad/s}, input: N m, outputs: {y: rad}}
reference:                        # rest-to-rest moves, times in seconds
  type: quintic
  segments:
    - {to: 0.5, duration: 1.0}
    - {hold: 0.5}
    - {to: 0.0, duration: 1.0}
estimator:
  type: rls
  P0: 10
  initial: {c: 1.5, b: 0.2}
scenarios:
  adaptive: {controller: adaptive, steps: 250}
  sampled: {controller: adaptive, plant: zoh, steps: 250}   # the continuous plant behind a zero-order hold
