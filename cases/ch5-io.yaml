name: ch5-io
title: Input-output model y(k+1) = w1 [y(k) y(k-1) + u(k-1)] + v1 u(k) in the state form 5.32 (thesis section 5.6)
kind: discrete
# z11 = y(k-1), z12 = y(k), z21 = u(k-1)
states: [z11, z12, z21]
input: u
parameters:
  # The thesis does not print w1 and v1.  The zero dynamics z21(k+1) = -(w1/v1) z21(k)
  # must be stable (|w1/v1| < 1, section 5.6); the initial estimates the text uses for v1,
  # 0.8 (Fig 5.1) and 1.2 (Fig 5.2), sit symmetrically around v1 = 1; w1 = 0.5 gives
  # zero-dynamics eigenvalue -0.5, well inside the unit circle.
  w1: {value: 0.5, unknown: true}
  v1: {value: 1.0, unknown: true}
dynamics:
  z11: z12
  z12: w1*(z12*z11 + z21) + v1*u
  z21: u
output: z12
internal: [z11, z21]                # y(k-1) and u(k-1): n - d = 3 - 1 = 2 internal states
tracking:
  poles: [-0.5]                     # v = y_m(k+1) + alpha (y_m(k) - y(k)), alpha = 0.5 (|alpha| < 1)
lyapunov:
  Q: 1
reference:                          # y_m = sin(k/5): period 10 pi samples
  type: sines
  terms:
    - {amplitude: 1.0, period: 31.41592653589793}
estimator:
  type: projection                  # eq 5.14
  gain: 1.0                         # a, 0 < a < 2 (not printed: our choice)
  # c > 0 is not printed.  With c = 1 the first steps adapt too slowly for w1-hat(0) = 4 and
  # the loop diverges within 10 samples (for a = 0.5, 1); c = 0.1 converges for a = 1 and 1.9.
  offset: 0.1
  initial: {w1: 4.0, v1: 0.8}       # Figure 5.1: w1-hat(0) = 4, v1-hat(0) = 0.8
published:
  section: "5.6"
  # Published-figure checks (README, "Published-figure checks").  Figures 5.1 and 5.2 show converging runs
  # ("the tracking error e(k) goes to zero", Theorem 5.1); the error's end value is read as 0 within 0.01.
  checks:
    - {quantity: relative_degree, published: 1, note: "d = 1: n - d = 2 internal states (section 5.6)"}
    - {scenario: fig5.1, metric: stable, published: true}
    - {scenario: fig5.1, metric: steady_state_error, published: 0, abs: 0.01}
    - {scenario: fig5.2, metric: stable, published: true, expect: differ,
       note: "dtctl diverges at k = 11 with w1-tilde(0) = 5.55, the thesis's limit: the projection gain a and offset c are not printed (ours: a = 1, c = 0.1)"}
scenarios:
  fig5.1: {controller: direct-adaptive, plant: discrete, steps: 200}
  fig5.2: {controller: direct-adaptive, plant: discrete, steps: 200, initial: {w1: 6.05, v1: 1.2}}   # w1-tilde(0) = 5.55
