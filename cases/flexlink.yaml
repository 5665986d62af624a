name: flexlink
title: Single-link flexible manipulator, one assumed mode, Euler model Sigma1 (thesis section 4.6)
kind: continuous
# x1 = q (hub angle), x2 = dq/dt, x3 = delta1 (first mode), x4 = d delta1/dt
states: [x1, x2, x3, x4]
input: u
parameters:
  ML: {value: 0.5, unknown: true, bounds: [0.0, 2.0]}   # payload mass [kg]
constants:                          # the thesis's printed values (section 4.6)
  r1: 0.9497
  r2: 1.44
  r3: 4.00
  p1: 0.9983
  p2: 2.00
  q1: 1.5035
  q2: 4.00
  phi1L: 2.00                       # phi_1(L)
  rhoA: 1.1833333333333333          # link mass / length = 1.42/1.2 [kg/m]
  k2: 17.45
  D1: 0.59
  D2: 0.4
  Llink: 1.2                        # link length [m]
  Fc: 4.77                          # Coulomb friction level [N m]
design:
  T: 0.01                           # sampling period [s]
  beta1: 1.0                        # output re-definition y = x1 + beta1 x3
definitions:
  # Appendix C eq C.11 with the printed numbers: r1 = I0 + J0, r2 = L^2, r3 = phi_1(L)^2.
  # (Section 4.6 prints m11 = r1 + r2 + r3 ML x3^2; r2 must multiply ML, and C.11 has rhoA x3^2 too.)
  m11: r1 + r2*ML + (rhoA + r3*ML)*x3**2
  m12: p1 + p2*ML
  m22: q1 + q2*ML
  h1: 2*(phi1L**2*ML + rhoA)*x2*x3*x4
  h2: -(phi1L**2*ML + rhoA)*x2**2*x3
  # Fri = 4.77 [2/(1 + exp(-100 x2)) - 1], written as the identical 4.77 tanh(50 x2)
  # (no overflow of exp for large negative velocities).
  fri: Fc*tanh(50*x2)
  c1: -m12/m22
mechanics:
  positions: [x1, x3]
  velocities: [x2, x4]
  mass: [[m11, m12], [m12, m22]]
  forces: [h1 + D1*x2 + fri, h2 + D2*x4 + k2*x3]
  input_map: [1, 0]
discretization:
  method: euler                     # thesis eq 4.5 (Sigma1)
  period: T
output: x1 + beta1*x3
outputs:
  yt: x1 + phi1L/Llink*x3           # normalized tip position (eq 4.4, alpha = 1)
internal: [x3, -c1*x2 + x4]         # thesis section 4.6 (eq 4.13 with m = 1)
tracking:
  poles: [0.45, 0.5]
lyapunov:
  Q: 1
published:
  table: "4.1"
  bounds: {T_upper: 0.0229, beta1_upper: 1.51}
  m1: {max_error: 4.98e-4, max_tip_error: 0.5645, max_input: 18.2609}
  # Published-figure checks (README, "Published-figure checks"; docs/reproduction.md).  The bounds are
  # robust over M_L in [0, 2] (the worst payload is M_L = 0).  T < 0.0229 = D2/k2 (0.022923): abs 5e-5 is the
  # printed rounding.  beta1 < 1.51 is (1.5035 - 0.2 T + 4.363 T^2)/0.9983 at M_L = 0 (eq 4.48 as printed in
  # section 4.6) rounded up from its T -> 0 value 1.5061; at the design T = 0.01 it is 1.5045, so the
  # tolerance is the rounding 0.005 plus the T term 0.002: abs 0.007.
  checks:
    - {quantity: relative_degree, published: 2}
    - {quantity: minimum_phase, published: true, note: "T = 0.01, beta1 = 1 satisfy T < 0.0229 and beta1 < 1.51"}
    - {quantity: T_upper, published: 0.0229, abs: 5.0e-5, note: "eq 4.48: T < D2/k2"}
    - {quantity: beta1_upper, published: 1.51, abs: 0.007, note: "eq 4.48, Fig 4.2: the bound for all payloads"}
    - {scenario: fig4.4, metric: stable, published: true}
    - {scenario: fig4.5, metric: stable, published: true}
    - {scenario: fig4.6, metric: stable, published: true}
    - {scenario: fig4.7, metric: stable, published: true}
    - {scenario: fig4.8, metric: stable, published: false, expect: differ,
       note: "stable with the case reference (the beta1 bound at M_L = 0.5 is 1.75); see fig4.8-A1.8"}
    - {scenario: fig4.8-A1.8, metric: stable, published: false,
       note: "reproduced with the reference scaled by 1.8 (a large-signal instability, not a beta1 threshold)"}
    - {scenario: fig4.9, metric: stable, published: false, expect: differ,
       note: "stable: the ZOH loop's T bound at beta1 = 1.1 is 0.0233, above 0.0229"}
    - {scenario: fig4.10, metric: stable, published: true}
    - {scenario: fig4.11, metric: stable, published: false, note: "reproduced with our quintic + step reference (steps of 0.03)"}
    - {scenario: fig4.12, metric: stable, published: false, expect: differ,
       note: "stable: the longer period tolerates larger steps (the ordering of Figs 4.12/4.13 is reversed)"}
    - {scenario: fig4.13, metric: stable, published: true}
    - {scenario: fig4.14, metric: stable, published: true, note: "PD, kp = 150, kd = 50: stable with a steady-state error"}
    - {scenario: fig4.15, metric: stable, published: true, note: "PD, kp = 200, kd = 100"}
    # Table 4.1, m = 1 (beta1 = 1, T = 0.005); the closest run is fig4.5 (beta1 = 1, T = 0.01, ZOH).  The
    # reference amplitudes are not printed and no quintic of the family matches every entry.
    - {scenario: fig4.5, metric: max_input, published: 18.2609, rel: 0.1, expect: differ, note: "Table 4.1: dtctl 7.2 with the case reference"}
    - {scenario: fig4.5, metric: outputs.yt.max_error, published: 0.5645, rel: 0.1, expect: differ, note: "Table 4.1: max tip error e_t; dtctl 0.19"}
reference:
  # "three quintic functions whose fundamental frequency is around 2 pi/6 rad/s" (section 4.6);
  # the amplitudes are not printed: rest-to-rest moves of 3 s (a 6 s up-and-down period).
  type: quintic
  segments:
    - {to: 1.0, duration: 3.0}
    - {to: 0.0, duration: 3.0}
    - {to: 1.0, duration: 3.0}
    - {hold: 1.0}
estimator:
  type: rls
  P0: 10                            # not printed in the thesis: our choice
  R: 1
  initial: {ML: 0.1}                # M_L-hat(0) = 0.1 (Figures 4.4-4.15)
scenarios:
  fig4.4:  {controller: adaptive, plant: discrete, steps: 1000}                 # T = 0.01, beta1 = 1
  fig4.5:  {controller: adaptive, plant: zoh, steps: 1000}
  fig4.6:  {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.35}}
  fig4.8:  {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.4}}
  fig4.9:  {controller: adaptive, plant: zoh, steps: 500, design: {T: 0.02, beta1: 1.1}}
  fig4.7:  {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: -1.667}}  # caption: T = 1/200 (the text says 0.01)
  fig4.14: {controller: pd, plant: zoh, steps: 1000, kp: 150, kd: 50, truth: {ML: 0.55}}
  fig4.15: {controller: pd, plant: zoh, steps: 1000, kp: 200, kd: 100, truth: {ML: 0.55}}
  # Figures 4.10-4.13: "quintic and step functions", M_L = 0.55.  The thesis prints neither the
  # quintic nor the steps: ours is a quintic 0 -> 1 (3 s), hold 2 s, 1 -> 0 (3 s), hold 2 s, plus
  # steps +S on [3.5, 4.5) s and -S on [8.5, 9.5) s, S = 0.03 (docs/reproduction.md: with S = 0.03
  # Fig 4.10 is stable and Fig 4.11 diverges, as printed; Figs 4.12 and 4.13 are both stable).
  fig4.10:
    {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.333}, truth: {ML: 0.55},
     reference: {type: quintic, segments: [{to: 1.0, duration: 3.0}, {hold: 2.0}, {to: 0.0, duration: 3.0}, {hold: 2.0}], plus: [{type: steps, segments: [{hold: 3.5}, {to: 0.03, duration: 1.0}, {to: 0.0, duration: 4.0}, {to: -0.03, duration: 1.0}, {to: 0.0, duration: 1.0}]}]}}   # stable
  fig4.11:
    {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.4}, truth: {ML: 0.55},
     reference: {type: quintic, segments: [{to: 1.0, duration: 3.0}, {hold: 2.0}, {to: 0.0, duration: 3.0}, {hold: 2.0}], plus: [{type: steps, segments: [{hold: 3.5}, {to: 0.03, duration: 1.0}, {to: 0.0, duration: 4.0}, {to: -0.03, duration: 1.0}, {to: 0.0, duration: 1.0}]}]}}   # thesis: unstable
  fig4.12:
    {controller: adaptive, plant: zoh, steps: 500, design: {T: 0.02, beta1: 1.0}, truth: {ML: 0.55},
     reference: {type: quintic, segments: [{to: 1.0, duration: 3.0}, {hold: 2.0}, {to: 0.0, duration: 3.0}, {hold: 2.0}], plus: [{type: steps, segments: [{hold: 3.5}, {to: 0.03, duration: 1.0}, {to: 0.0, duration: 4.0}, {to: -0.03, duration: 1.0}, {to: 0.0, duration: 1.0}]}]}}   # thesis: unstable
  fig4.13:
    {controller: adaptive, plant: zoh, steps: 1000, design: {T: 0.01, beta1: 1.0}, truth: {ML: 0.55},
     reference: {type: quintic, segments: [{to: 1.0, duration: 3.0}, {hold: 2.0}, {to: 0.0, duration: 3.0}, {hold: 2.0}], plus: [{type: steps, segments: [{hold: 3.5}, {to: 0.03, duration: 1.0}, {to: 0.0, duration: 4.0}, {to: -0.03, duration: 1.0}, {to: 0.0, duration: 1.0}]}]}}   # stable
  # Reproduction of Figures 4.8-4.12 (docs/reproduction.md).  With this reference and M_L = 0.5 the
  # beta1 bound is 1.7528 (Euler, Jury at M_L = 0.5; the printed 1.51 is the bound at M_L = 0) and 1.7505
  # (ZOH loop linearized at rest, T = 0.005): fig4.8 and fig4.9 are stable, on the Euler plant too.
  fig4.8-discrete: {controller: adaptive, plant: discrete, steps: 2000, design: {T: 0.005, beta1: 1.4}}
  fig4.9-discrete: {controller: adaptive, plant: discrete, steps: 500, design: {T: 0.02, beta1: 1.1}}
  # Fig 4.8 reproduced with a larger reference (A = 1.8, same 3 s moves): beta1 = 1.35 (Fig 4.6) stable,
  # 1.4 unstable - a large-signal window, not a beta1 threshold (docs/reproduction.md).
  fig4.6-A1.8:
    {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.35},
     reference: {type: quintic, scale: 1.8, segments: [{to: 1.0, duration: 3.0}, {to: 0.0, duration: 3.0}, {to: 1.0, duration: 3.0}, {hold: 1.0}]}}
  fig4.8-A1.8:
    {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.4},
     reference: {type: quintic, scale: 1.8, segments: [{to: 1.0, duration: 3.0}, {to: 0.0, duration: 3.0}, {to: 1.0, duration: 3.0}, {hold: 1.0}]}}
  beta1-1.76:      {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.76}}       # unstable: past the actual bound
  # ZOH loop at rest (friction slope 238.5 N m s) at T = 0.02 is unstable for beta1 > 1.341: a bounded
  # stick-slip oscillation in the final hold (|e| ~ 2.4e-4 after 40 s), not a divergence.
  zoh-T0.02-beta1-1.5: {controller: adaptive, plant: zoh, steps: 3000, design: {T: 0.02, beta1: 1.5}}
  # Settings of Figures 4.11 and 4.12 (M_L = 0.55) with this quintic-only reference: both stable.  The
  # thesis prints no details of its quintic + step reference; one of our own is in tests/test_reproduction.py.
  fig4.11-quintic: {controller: adaptive, plant: zoh, steps: 2000, design: {T: 0.005, beta1: 1.4}, truth: {ML: 0.55}}
  fig4.12-quintic: {controller: adaptive, plant: zoh, steps: 500, design: {T: 0.02, beta1: 1.0}, truth: {ML: 0.55}}
