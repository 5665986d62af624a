name: ch3-partial
title: Partially linearizable fourth-order example (thesis section 3.5)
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
published:
  table: "3.1"
  adaptive: {max_error: 0.175, steady_state_error: 0, max_input: 19.8, estimation_error: 0}
  nominal: {max_error: 0.166, steady_state_error: 0, max_input: 18.8}
  adaptive-30: {max_error: 0.2, steady_state_error: 0, max_input: 15.5, estimation_error: 0}
  nominal-30: {max_error: 0.24, steady_state_error: 0.17, max_input: 19.1}
  adaptive-120: {max_error: 0.45, steady_state_error: 0, max_input: 6.5, estimation_error: 0}
  nominal-120: {stable: false}
  # Published-figure checks (dtctl report fails when one marked hold does not hold; README, "Published-figure
  # checks").  Table 3.1 prints steady-state errors as 0: abs 0.01 is the table's resolution (its smallest
  # nonzero entry is 0.17).  Reproduction details: docs/reproduction.md.
  checks:
    - {quantity: relative_degree, published: 2, note: "section 3.5: gamma = 2"}
    - {quantity: zero_dynamics_eigenvalues, published: [0.5, 0.2], abs: 1.0e-12, note: "eq 3.39: E = diag(0.5, 0.2), exact"}
    - {quantity: minimum_phase, published: true, note: "eq 3.39"}
    - {scenario: adaptive, metric: stable, published: true}
    - {scenario: adaptive, metric: steady_state_error, published: 0, abs: 0.01}
    - {scenario: adaptive, metric: max_input, published: 19.8, rel: 0.1, note: "dtctl 21.5 (+9 %)"}
    - {scenario: adaptive, metric: max_error, published: 0.175, rel: 0.1, expect: differ,
       note: "dtctl 0.38: the initial estimates and P0 are not printed (ours: 20 % low, P0 = 100)"}
    - {scenario: nominal, metric: stable, published: true}
    - {scenario: nominal, metric: max_error, published: 0.166, rel: 0.1, expect: differ,
       note: "dtctl 0.40 at the printed reference; x0 is not printed"}
    - {scenario: nominal, metric: max_input, published: 18.8, rel: 0.1, expect: differ,
       note: "dtctl 21.5; with the reference scaled by 0.9 it is 19.0 (docs/reproduction.md)"}
    - {scenario: adaptive-30, metric: stable, published: true}
    - {scenario: adaptive-30, metric: steady_state_error, published: 0, abs: 0.01}
    - {scenario: adaptive-30, metric: max_error, published: 0.2, rel: 0.1, expect: differ, note: "dtctl 0.32"}
    - {scenario: nominal-30, metric: stable, published: true, expect: differ,
       note: "dtctl diverges at k = 152: the internal state crosses the saddle eta1 = -0.5/theta3; stable only up to +28.5 % or a reference 0.955 x the printed one"}
    - {scenario: adaptive-120, metric: stable, published: true}
    - {scenario: adaptive-120, metric: steady_state_error, published: 0, abs: 0.01}
    - {scenario: adaptive-120, metric: max_input, published: 6.5, rel: 0.1, expect: differ, note: "dtctl 13.3"}
    - {scenario: nominal-120, metric: stable, published: false, note: "reproduced: diverges at k = 23 (Fig 3.5)"}
estimator:
  type: rls                         # multi-output RLS, eqs 2.8-2.9
  P0: 100                           # not printed in the thesis: our choice
  R: 1
  # The thesis does not print the initial estimates.  Starting exactly at the true values
  # would make the adaptive run identical to the nominal one (the RLS innovation is then
  # zero), while Table 3.1 reports different figures; we start 20 % below the nominal values.
  initial: {theta1: 0.008, theta2: 0.04, theta3: 0.08, theta4: 0.12}
scenarios:                          # Table 3.1; horizon 600 samples as in Figures 3.1-3.5
  adaptive:     {controller: adaptive, plant: discrete, steps: 600}
  nominal:      {controller: nominal,  plant: discrete, steps: 600}
  adaptive-30:  {controller: adaptive, plant: discrete, steps: 600, truth: {scale: 1.3}}
  nominal-30:   {controller: nominal,  plant: discrete, steps: 600, truth: {scale: 1.3}}
  adaptive-120: {controller: adaptive, plant: discrete, steps: 600, truth: {scale: 2.2}}
  nominal-120:  {controller: nominal,  plant: discrete, steps: 600, truth: {scale: 2.2}}
  # Reproduction of Table 3.1 (docs/reproduction.md).  With the printed reference the nominal law is
  # stable up to +28.5 % and diverges from +29 % (nominal-30 diverges at k = 152, from every x0 tried);
  # the thesis's "stable, steady-state error 0.17" at +30 % needs a reference at most 0.955 x the printed
  # one (tests/test_reproduction.py).  Divergence = the internal state x4 = eta1 crossing the saddle
  # eta1 = -0.5/theta3 of eta1(k+1) = 0.5 eta1 - theta3 eta1^2 + y(k+1) - 0.5 y(k).
  nominal-28:   {controller: nominal,  plant: discrete, steps: 600, truth: {scale: 1.28}}
  nominal-29:   {controller: nominal,  plant: discrete, steps: 600, truth: {scale: 1.29}}
  # "30 % variation" read as -30 %: stable, steady-state error 0.29.
  nominal-m30:  {controller: nominal,  plant: discrete, steps: 600, truth: {scale: 0.7}}
