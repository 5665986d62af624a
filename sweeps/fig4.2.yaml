title: "Figure 4.2: the beta1 bound against the payload M_L (Euler plant, T = 0.01)"
notes: |
  Thesis eq 4.48 and Figure 4.2: the Sigma1 zero dynamics are minimum phase for
  beta1 < (1.5035 + 4 M_L)/(0.9983 + 2 M_L) - 0.2 T/(0.9983 + 2 M_L) + 4.363 T^2/(0.9983 + 2 M_L),
  so beta1 < 1.51 for every payload (the bound grows with M_L).  The analytic frontier here is the
  Jury verdict of the case's zero-dynamics Jacobian at each true M_L; the simulated one is the
  adaptive loop (M_L-hat(0) = 0.1) on the Euler plant over 10 s.
case: ../cases/flexlink.yaml
scenario: fig4.4              # adaptive, Euler plant, T = 0.01, 1000 samples
grids:
  truth.ML: "0:2:21"
  beta1: "0.5:2.1:65"
refine: {beta1: 0.001}
marks:
  - {axis: beta1, value: 1.51, label: "thesis: beta1 < 1.51 (all payloads)"}
out: reports/sweeps/fig4.2
