name: flexlink-testbed
title: Single-link flexible manipulator on the emulated DSP test-bed (thesis Chapter 6)
kind: continuous
# x1 = q (hub angle), x2 = dq/dt, x3 = delta1 (first mode), x4 = d delta1/dt
states: [x1, x2, x3, x4]
input: u
parameters:
  ML: {value: 0.55, unknown: true, bounds: [0.0, 2.0]}   # the payload of every Chapter 6 experiment [kg]
constants:                          # the printed values of section 4.6, as in cases/flexlink.yaml
  r1: 0.9497
  r2: 1.44
  r3: 4.00
  p1: 0.9983
  p2: 2.00
  q1: 1.5035
  q2: 4.00
  phi1L: 2.00                       # phi_1(L): the camera's w(L) = phi1L x3
  rhoA: 1.1833333333333333          # 1.42/1.2 [kg/m]
  k2: 17.45
  D1: 0.59
  D2: 0.4
  Llink: 1.2                        # [m]
  Fcp: 4.8                          # Coulomb friction for x2 > 0 [N m] (section 6.2, "the nominal values")
  Fcn: 4.55                         # Coulomb friction for x2 < 0 [N m]
design:
  T: 0.005                          # T = 1/200 (section 6.3); the test-bed block sets it too
  beta1: 0.4167                     # alpha phi1(L)/L = 0.25 x 2/1.2 (section 6.3)
definitions:
  m11: r1 + r2*ML + (rhoA + r3*ML)*x3**2
  m12: p1 + p2*ML
  m22: q1 + q2*ML
  h1: 2*(phi1L**2*ML + rhoA)*x2*x3*x4
  h2: -(phi1L**2*ML + rhoA)*x2**2*x3
  # asymmetric Coulomb friction of section 6.2 (the form of `dtctl case flexlink --friction asymmetric`):
  # with s = tanh(50 x2), s (Fcp (1 + s) + Fcn (1 - s))/2 -> +Fcp for x2 > 0, -Fcn for x2 < 0
  fri: tanh(50*x2)*(Fcp*(1 + tanh(50*x2)) + Fcn*(1 - tanh(50*x2)))/2
  c1: -m12/m22
mechanics:
  positions: [x1, x3]
  velocities: [x2, x4]
  mass: [[m11, m12], [m12, m22]]
  forces: [h1 + D1*x2 + fri, h2 + D2*x4 + k2*x3]
  input_map: [1, 0]
discretization:
  method: euler
  period: T
output: x1 + beta1*x3
outputs:
  yt: x1 + phi1L/Llink*x3           # normalized tip position (eq 4.4, alpha = 1)
internal: [x3, -c1*x2 + x4]
tracking:
  poles: [0.45, 0.5]
lyapunov:
  Q: 1
published:
  chapter: "6"
  # Figure 6.9E: "the real-time identifier converges to 0.4 kg instead of ... 0.55 kg"
  fig6.9: {estimation_error: 0.15}
reference:
  # "a combination of a quintic and a step functions" (Figures 6.4-6.11, 6.13-6.15); neither is
  # printed.  Ours: a quintic 0 -> 0.3 rad in 2.5 s, then 1 s held, plus a step of 0.005 on
  # [2.6, 3.0) s.  0.3 rad keeps the tip within the camera's +/-25 cm (about 19 cm at most) and the
  # step within a few samples of the torque limit.
  type: quintic
  segments: [{to: 0.3, duration: 2.5}, {hold: 1.0}]
  plus:
    - type: steps
      segments: [{hold: 2.6}, {to: 0.005, duration: 0.4}, {to: 0.0, duration: 0.5}]
estimator:
  type: rls
  P0: 10                            # not printed: as in cases/flexlink.yaml
  R: 1
  initial: {ML: 0.1}                # M_L-hat(0) = 0.1 (Figures 6.4, 6.9, 6.12)
testbed:
  # The thesis's board (every other key at its default: dtctl/case/testbed_spec.py), except the
  # velocity filter.  The recursion printed in section 6.1 (9.09091, 0.9802: ramp gain 2.3, corner
  # 4 rad/s) and the Tustin filter of 10 s/(s + 10) both make the loop unstable while the hub slides
  # (sliding_loop_radius 1.020 and 1.071); Tustin filters need a bandwidth above about 143 rad/s.
  # 200 rad/s here; `fig6.9-printed-filter` runs the printed recursion.
  filter: {type: tustin, bandwidth: 200}
  seed: 1
observer:
  # Issue 15 (docs/observers.md): the settings the `-ekf`, `-joint`, `-luenberger` and
  # `-filtered-rls` scenarios share.  `type: filter` with plain RLS is the loop without an observer
  # (the filters' velocities, the case's RLS): every other scenario runs as before.
  # R: the sensors' own error variances, the encoder's quantization q^2/12 (q = 2 pi/100000 rad at
  # the hub) and the camera's uniform +/-0.25 cm at the tip (over phi1L = 2: variance 1.25e-3^2/3);
  # Q: a small unmodelled change of the velocities per sample (the model is the plant's own RK4).
  type: filter
  measured: [x1, x3]
  model: zoh
  Q: [1.0e-12, 1.0e-7, 1.0e-12, 1.0e-7]
  R: [3.29e-10, 5.21e-7]
  P0: 1.0e-8
  parameter_P0: 1.0
  estimation: {source: measured, bandwidth: 5.0}
# Horizons: 700 samples (3.5 s) per run, 1600 (8 s) for the two four-quintic runs: 13,300 samples in all
# (and the observer scenarios of issue 15 at the end).
scenarios:
  # Figure 6.4: the simulation (exact states, no noise): the estimate reaches 0.55 kg within 0.2 s.
  fig6.4:  {controller: adaptive, plant: zoh, steps: 700}
  # Figures 6.5-6.8: the nominal law with (M_L)controller = 0.1, 0.55, 1.5, 2 (the true M_L is 0.55)
  fig6.5:  {controller: nominal, plant: testbed, steps: 700, initial: {ML: 0.1}}
  fig6.6:  {controller: nominal, plant: testbed, steps: 700, initial: {ML: 0.55}}
  fig6.7:  {controller: nominal, plant: testbed, steps: 700, initial: {ML: 1.5}}
  fig6.8:  {controller: nominal, plant: testbed, steps: 700, initial: {ML: 2.0}}
  # Figures 6.9-6.11: adaptive, M_L-hat(0) = 0.1, 1, 1.5
  fig6.9:  {controller: adaptive, plant: testbed, steps: 700}
  fig6.10: {controller: adaptive, plant: testbed, steps: 700, initial: {ML: 1.0}}
  fig6.11: {controller: adaptive, plant: testbed, steps: 700, initial: {ML: 1.5}}
  # Figure 6.12: four quintic moves (0.2 rad, 2 s each; slower than the quintic + step)
  fig6.12:
    controller: adaptive
    plant: testbed
    steps: 1600
    reference:
      type: quintic
      segments: [{to: 0.2, duration: 2.0}, {to: 0.0, duration: 2.0}, {to: 0.2, duration: 2.0}, {to: 0.0, duration: 2.0}]
  # Figures 6.13-6.16: PD with the captions' gains
  fig6.13: {controller: pd, plant: testbed, steps: 700, kp: 100, kd: 60}
  fig6.14: {controller: pd, plant: testbed, steps: 700, kp: 150, kd: 100}
  fig6.15: {controller: pd, plant: testbed, steps: 700, kp: 200, kd: 50}
  fig6.16:
    controller: pd
    plant: testbed
    steps: 1600
    kp: 150
    kd: 100
    reference:
      type: quintic
      segments: [{to: 0.2, duration: 2.0}, {to: 0.0, duration: 2.0}, {to: 0.2, duration: 2.0}, {to: 0.0, duration: 2.0}]
  # "The closed-loop system becomes unstable for Kp greater than 200": not on this emulation (stable, with
  # a smaller steady-state error, up to kp = 1000 with and without the computation delay).
  pd-kp1000: {controller: pd, plant: testbed, steps: 700, kp: 1000, kd: 50}
  # Figure 6.9 with the velocity filter as printed in section 6.1
  fig6.9-printed-filter: {controller: adaptive, plant: testbed, steps: 700, testbed: {filter: {type: printed}}}
  # Issue 15: Figures 6.9-6.11 (same seed and M_L-hat(0)) with an observer or a noise-robust
  # estimator (docs/observers.md, docs/testbed.md): `-ekf` the EKF for the law and RLS on the
  # filtered regressor; `-joint` the joint EKF (x and M_L, no RLS); `-luenberger` a fixed-gain
  # observer (the steady-state Kalman gain at rest) with the filtered RLS; `-filtered-rls` no
  # observer, the filtered regressor only.  Figures 6.10, 6.11 and 6.12 with the joint EKF and the
  # filtered RLS only: each observer run costs 3-4 CPU s on the numpy engine, and `dtctl report
  # cases/*.yaml` runs every scenario in CI (docs/observers.md).
  fig6.9-ekf: {controller: adaptive, plant: testbed, steps: 700, observer: {type: ekf, estimation: {type: filtered-rls}}}
  fig6.9-joint: {controller: adaptive, plant: testbed, steps: 700, observer: {type: joint-ekf}}
  fig6.9-luenberger: {controller: adaptive, plant: testbed, steps: 700, observer: {type: luenberger, estimation: {type: filtered-rls}}}
  fig6.9-filtered-rls: {controller: adaptive, plant: testbed, steps: 700, observer: {estimation: {type: filtered-rls}}}
  fig6.10-joint: {controller: adaptive, plant: testbed, steps: 700, initial: {ML: 1.0}, observer: {type: joint-ekf}}
  fig6.10-filtered-rls: {controller: adaptive, plant: testbed, steps: 700, initial: {ML: 1.0}, observer: {estimation: {type: filtered-rls}}}
  fig6.11-joint: {controller: adaptive, plant: testbed, steps: 700, initial: {ML: 1.5}, observer: {type: joint-ekf}}
  fig6.11-filtered-rls: {controller: adaptive, plant: testbed, steps: 700, initial: {ML: 1.5}, observer: {estimation: {type: filtered-rls}}}
  fig6.12-joint:
    controller: adaptive
    plant: testbed
    steps: 1600
    observer: {type: joint-ekf}
    reference:
      type: quintic
      segments: [{to: 0.2, duration: 2.0}, {to: 0.0, duration: 2.0}, {to: 0.2, duration: 2.0}, {to: 0.0, duration: 2.0}]
