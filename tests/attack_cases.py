"""Two small valid cases, the bases the attack and fuzz tests mutate (discrete TINY; continuous mechanics MECH)."""

TINY = """\
name: tiny
kind: discrete
states: [x1, x2]
input: u
parameters:
  theta1: {value: 0.5, unknown: true}
  theta2: {value: 1.0, unknown: true}
constants:
  c1: 0.3
dynamics:
  x1: x2
  x2: c1*x1 + theta1*x1*x2 + theta2*u
output: x1
tracking:
  poles: [0.1, 0.2]
reference:
  type: sines
  terms:
    - {amplitude: 0.1, period: 20}
estimator:
  type: rls
  P0: 10
  R: 1
  initial: {theta1: 0.4, theta2: 0.8}
scenarios:
  adaptive: {controller: adaptive, steps: 20}
  nominal: {controller: nominal, steps: 20}
"""

MECH = """\
name: mech
kind: continuous
states: [q, v]
input: u
parameters:
  m1: {value: 1.0, unknown: true}
constants:
  k1: 2.0
design:
  T: 0.01
mechanics:
  positions: [q]
  velocities: [v]
  mass: [[m1]]
  forces: [k1*q]
  input_map: [1]
discretization: {method: euler, period: T}
output: q
tracking:
  poles: [0.1, 0.2]
reference:
  type: sines
  terms:
    - {amplitude: 0.1, period: 20}
scenarios:
  nominal: {controller: nominal, steps: 20}
"""
