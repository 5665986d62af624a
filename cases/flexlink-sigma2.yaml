name: flexlink-sigma2
title: Single-link flexible manipulator, one assumed mode, model Sigma2 of eq 4.8 (thesis sections 4.3, 4.4.2)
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
  a1: 1.0                           # y_n = a1 x1 + a3 x3 - T/2 (a1 x2 + a3 x4), eq 4.21
  a3: 1.0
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
  method: taylor2                   # thesis eq 4.8 (Sigma2)
  period: T
output: a1*x1 + a3*x3 - T/2*(a1*x2 + a3*x4)
outputs:
  yt: x1 + phi1L/Llink*x3           # normalized tip position (eq 4.4, alpha = 1)
internal: [x3, -c1*x2 + x4]         # thesis section 4.6 (eq 4.13 with m = 1)
tracking:
  poles: [0.45, 0.5]
lyapunov:
  Q: 1
published:
  equation: "4.50"
  bounds: {T_upper: 0.0458}
  # Published-figure checks (README, "Published-figure checks").  T < 0.0458 = 2 D2/k2 (0.045845): abs 5e-5
  # is the printed rounding.  a3/a1 < 1.51 (section 4.6, Fig 4.2): at M_L = 0, a1 = 1 and T = 0.01 the bound
  # is (1.5035 - 0.2 T)/0.9983 = 1.5041; tolerance 0.005 (rounding) + 0.002 (the T term).
  checks:
    - {quantity: relative_degree, published: 2}
    - {quantity: minimum_phase, published: true}
    - {quantity: T_upper, published: 0.0458, abs: 5.0e-5, note: "eq 4.50: T < 2 D2/k2 for Sigma2"}
    - {quantity: a3_upper, published: 1.51, abs: 0.007, note: "a3/a1 < 1.51 with a1 = 1"}
