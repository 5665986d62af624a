title: "Table 4.1 instability conditions (m = 1): T x beta1, ZOH plant"
notes: |
  Thesis Table 4.1, last row (m = 1): closed-loop instability for T >= 0.02 and beta1 >= 1.4
  (controller designed with m = 1, ZOH, M_L = 0.5, M_L-hat(0) = 0.1).  Section 4.6: the Euler
  (Sigma1) zero dynamics are minimum phase for T < D2/k2 = 0.0229 and, at M_L = 0.5,
  beta1 < 1.7528 (eq 4.48; the printed 1.51 is the bound at M_L = 0, the worst payload).
  Horizon: the 10 s of the case reference at every T (round(10 / T) samples).
case: ../cases/flexlink.yaml
scenario: fig4.8              # adaptive, ZOH, M_L = 0.5, M_L-hat(0) = 0.1 (T and beta1 swept)
grids:
  T: "0.004:0.032:15"
  beta1: "0.4:1.9:16"
duration: 10.0
refine: {beta1: 0.005, T: 0.0001}
marks:
  - {axis: T, value: 0.0229, label: "thesis: Jury T < 0.0229 (Euler)"}
  - {axis: T, value: 0.02, label: "Table 4.1: unstable for T >= 0.02"}
  - {axis: beta1, value: 1.4, label: "Table 4.1: unstable for beta1 >= 1.4"}
  - {axis: beta1, value: 1.51, label: "thesis: beta1 < 1.51 (all payloads)"}
out: reports/sweeps/table4.1-zoh
