# A discrete-time plant x(k+1) = f(x(k), u(k)), written for `dtctl case new --template discrete`.
# Every key is explained in docs/case-format.md.  Try:
#   dtctl validate my-case.yaml && dtctl analyze my-case.yaml && dtctl simulate my-case.yaml
name: my-discrete                 # lowercase letters, digits and '-'
title: Three-state discrete plant with one internal state (template)
kind: discrete
states: [x1, x2, x3]              # the order is the order of x
input: u
parameters:
  a: {value: 0.4, unknown: true}                      # estimated by the adaptive law
  b: {value: 1.0, unknown: true, bounds: [0.5, 2.0]}  # bounds: the box of robust results
dynamics:                         # the next value of each state
  x1: x2
  x2: a*sin(x1) + 0.2*x2 + b*(1 + x3**2)*u
  x3: 0.5*x3 + 0.2*x1             # does not see u: an internal (zero-dynamics) state
output: x1                        # y = x1: u reaches y after g = 2 steps
tracking:
  poles: [0.5, 0.4]               # one pole per step of the relative degree, |p| < 1
units: {time: samples, states: {x1: m, x2: m, x3: m}, input: N, outputs: {y: m}}
reference:                        # y_m(k) = 0.5 sin(2 pi k / 40)
  type: sines
  terms:
    - {amplitude: 0.5, period: 40}
estimator:
  type: rls
  P0: 10
  initial: {a: 0.2, b: 1.5}       # the estimates at k = 0
scenarios:
  adaptive: {controller: adaptive, steps: 200}
  nominal-20: {controller: nominal, steps: 200, truth: {scale: 1.2}}   # plant 20 % off, no estimator
