title: "Elbow-flexible two-link arm: the zero dynamics' region in (T, beta2) and the adaptive loop in it"
notes: |
  Issue 17 (docs/mimo.md, docs/sweeps.md "Several inputs").  With the outputs held, the elbow
  link's mode is M_r e'' + Dm e' + K e = 0 stepped by forward Euler: stable exactly for
  T < Dm/K2_1 = 0.4/593.39 = 0.674 ms whatever beta2 (while M_r = M_ee - beta2 M_e,q2 stays
  positive with complex roots: beta2 below about 5 at these M_L).  The runs are the adaptive
  loop (RLS, true M_L = 1.0 from 0.15, references 4000 and 5500 samples long), 400 samples.
case: ../cases/mimo/arm2-flexible.yaml
scenario: adaptive-inside
grids:
  T: "0.0002:0.002:19"
  beta2: "-3:3:13"
steps: 400
refine: {T: 1.0e-7}
marks:
  - {axis: T, value: 0.000674089, label: "Dm / K2_1 = 0.674 ms"}
out: reports/sweeps/arm2-flexible-T-beta2
