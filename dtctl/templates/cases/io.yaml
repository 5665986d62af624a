# An input-output model y(k+1) = a tanh(y(k)) + c u(k) + d u(k-1) in state form
# (thesis section 5.6), written for `dtctl case new --template io`.  The past values are
# states: y0 = y(k), y1 = y(k-1), u1 = u(k-1).  docs/case-format.md explains every key.
name: my-io
title: Input-output model with one past input, direct adaptive control (template)
kind: discrete
states: [y1, y0, u1]
input: u
parameters:
  a: {value: 0.5, unknown: true}
  c: {value: 1.0, unknown: true}
  d: {value: 0.4, unknown: true}
dynamics:
  y1: y0
  y0: a*tanh(y0) + c*u + d*u1
  u1: u
output: y0                        # relative degree 1; the zero dynamics u1(k+1) = -(d/c) u1(k)
internal: [y1, u1]
tracking:
  poles: [0.3]
units: {time: samples, outputs: {y: V}, input: V}
reference:
  type: sines
  terms:
    - {amplitude: 1.0, period: 30}
estimator:
  type: projection                # eq 5.14: gain a in (0, 2), offset c > 0
  gain: 1.0
  offset: 0.1
  initial: {a: 0.3, c: 0.8, d: 0.2}
scenarios:
  direct: {controller: direct-adaptive, steps: 200}
