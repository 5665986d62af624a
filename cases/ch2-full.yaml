name: ch2-full
title: Fully linearizable third-order example (thesis section 2.5)
kind: discrete
states: [x1, x2, x3]
input: u
parameters:
  theta1: {value: 1.0, unknown: true}
  theta2: {value: 2.0, unknown: true}
  theta3: {value: 3.0, unknown: true}
dynamics:
  x1: theta1*x2
  x2: theta1*x3 + theta2*x1*x2
  x3: theta2*x2 + theta3*(1 + x2)*u
output: theta1*x1
tracking:
  poles: [-0.1, -0.15, -0.33]       # thesis section 2.5
lyapunov:
  Q: 1
reference:                          # y_m = 0.1 [sin(2 pi k/50) + sin(2 pi k/30)]
  type: sines
  terms:
    - {amplitude: 0.1, period: 50}
    - {amplitude: 0.1, period: 30}
estimator:
  type: rls
  P0: 100                           # not printed in the thesis: our choice
  R: 1
  # Initial estimates are not printed; 20 % below the nominal values (starting at the
  # true values would make the adaptive run identical to the nominal one).
  initial: {theta1: 0.8, theta2: 1.6, theta3: 2.4}
scenarios:                          # Table 2.1
  adaptive:    {controller: adaptive, plant: discrete, steps: 300}
  nominal:     {controller: nominal,  plant: discrete, steps: 300}
  adaptive-20: {controller: adaptive, plant: discrete, steps: 300, truth: {scale: 1.2}}
  nominal-20:  {controller: nominal,  plant: discrete, steps: 300, truth: {scale: 1.2}}
  # Reproduction of Table 2.1 (docs/reproduction.md).  With x0 = 0 and the printed reference the
  # nominal law at +20 % is stable (closed-loop poles at the equilibrium 1.2 x (-0.1, -0.15, -0.33),
  # radius 0.396): the instability is not local.  x0 is not printed; with x0 = 0 the nominal row would
  # be max error 0.066 / max input 0.076, not 1.44 / 4.6.  From x0 = (0.8, -0.9, 0) the exact-parameter
  # nominal run gives 1.51 / 4.27, close to the printed 1.44 / 4.6, and the +20 % nominal run diverges
  # (k = 11), while the adaptive runs stay stable, as in the thesis.
  nominal-x0:     {controller: nominal,  plant: discrete, steps: 300, x0: {x1: 0.8, x2: -0.9, x3: 0.0}}
  adaptive-x0:    {controller: adaptive, plant: discrete, steps: 300, x0: {x1: 0.8, x2: -0.9, x3: 0.0}}
  nominal-20-x0:  {controller: nominal,  plant: discrete, steps: 300, x0: {x1: 0.8, x2: -0.9, x3: 0.0}, truth: {scale: 1.2}}
  adaptive-20-x0: {controller: adaptive, plant: discrete, steps: 300, x0: {x1: 0.8, x2: -0.9, x3: 0.0}, truth: {scale: 1.2}}
  # From x0 = 0 with the printed reference the nominal law is stable up to +58 % and diverges from +59 %.
  nominal-58:     {controller: nominal,  plant: discrete, steps: 300, truth: {scale: 1.58}}
  nominal-59:     {controller: nominal,  plant: discrete, steps: 300, truth: {scale: 1.59}}
published:
  table: "2.1"
  adaptive: {max_error: 3.9, steady_state_error: 0, max_input: 6.25, estimation_error: 0}
  nominal: {max_error: 1.44, steady_state_error: 0, max_input: 4.6}
  adaptive-20: {max_error: 12.3, steady_state_error: 0, max_input: 10, estimation_error: 0}
  nominal-20: {stable: false}
  # Published-figure checks (README, "Published-figure checks"; docs/reproduction.md).  Table 2.1 prints
  # steady-state errors as 0: abs 0.01 is the table's resolution.  x0 is not printed: the -x0 scenarios
  # start from x0 = (0.8, -0.9, 0), chosen so that the nominal row matches (1.51 / 4.27 for 1.44 / 4.6).
  checks:
    - {quantity: relative_degree, published: 3, note: "section 2.5: gamma = 3 = n"}
    - {scenario: adaptive, metric: stable, published: true}
    - {scenario: adaptive, metric: steady_state_error, published: 0, abs: 0.01}
    - {scenario: adaptive-20, metric: stable, published: true}
    - {scenario: adaptive-20, metric: steady_state_error, published: 0, abs: 0.01}
    - {scenario: nominal, metric: stable, published: true}
    - {scenario: nominal, metric: max_error, published: 1.44, rel: 0.1, expect: differ,
       note: "dtctl 0.066 from x0 = 0: the printed row cannot come from x0 = 0"}
    - {scenario: adaptive, metric: max_error, published: 3.9, rel: 0.1, expect: differ,
       note: "dtctl 0.24 from x0 = 0 (x0, initial estimates and P0 are not printed)"}
    - {scenario: nominal-20, metric: stable, published: false, expect: differ,
       note: "stable from x0 = 0 with the printed reference: the instability is large-signal (closed-loop radius 0.396)"}
    - {scenario: nominal-x0, metric: max_error, published: 1.44, rel: 0.1, note: "dtctl 1.51 (x0 chosen to match)"}
    - {scenario: nominal-x0, metric: max_input, published: 4.6, rel: 0.1, note: "dtctl 4.27 (x0 chosen to match)"}
    - {scenario: nominal-20-x0, metric: stable, published: false, note: "reproduced from x0 = (0.8, -0.9, 0): diverges at k = 11"}
    - {scenario: adaptive-20-x0, metric: stable, published: true}
    - {scenario: adaptive-20-x0, metric: steady_state_error, published: 0, abs: 0.01}
