title: "Figure 4.9: the sampling period at beta1 = 1.1, ZOH plant"
notes: |
  Thesis section 4.6, Figure 4.9: T = 0.02, beta1 = 1.1 is unstable with the ZOH, "instability
  has occurred for T less than 0.0229 due to the presence of the ZOH".  Jury bound of the Euler
  zero dynamics: T < D2/k2 = 0.0229226.  Horizon: the 10 s of the case reference at every T.
case: ../cases/flexlink.yaml
scenario: fig4.9              # adaptive, ZOH, beta1 = 1.1
grids:
  T: "0.004:0.04:37"
  reference.scale: [1.0, 1.8]
duration: 10.0
refine: {T: 0.0001}
marks:
  - {axis: T, value: 0.0229, label: "thesis: Jury T < 0.0229"}
  - {axis: T, value: 0.02, label: "thesis: unstable at T = 0.02 (Fig 4.9)"}
out: reports/sweeps/fig4.9-T-zoh
