title: "Figure 4.8: beta1 at T = 1/200 against the reference amplitude, discrete (Euler) plant"
notes: |
  Thesis section 4.6, Figure 4.8: T = 1/200, beta1 = 1.4 is unstable with the ZOH, "the delay
  associated with the ZOH does now tightened our bound (e.g. from 1.51 to 1.4)"; Figure 4.6
  (beta1 = 1.35) is stable.  The reference amplitude is not printed: reference.scale multiplies
  the case's quintic reference (0 -> 1 -> 0 -> 1 in 3 s moves, then a 1 s hold).
  Analytic bound at M_L = 0.5 (Euler, eq 4.48): beta1 < 1.7528.
case: ../cases/flexlink.yaml
scenario: fig4.8-discrete     # adaptive, Euler plant, T = 0.005, 2000 samples (10 s)
grids:
  reference.scale: "0.5:2.5:9"
  beta1: "1.0:1.8:33"
refine: {beta1: 0.002}
marks:
  - {axis: beta1, value: 1.4, label: "thesis: unstable at beta1 = 1.4 (Fig 4.8)"}
  - {axis: beta1, value: 1.51, label: "thesis: beta1 < 1.51"}
out: reports/sweeps/fig4.8-amplitude-discrete
