title: "Section 5.6: region of attraction in w1-tilde(0) for y(0) = 0, 5, 10"
notes: |
  Thesis section 5.6 (v1-hat(0) = 1.2 fixed, w1-tilde(0) = w1-hat(0) - w1): the closed loop
  becomes unstable for w1-tilde(0) > 5.55 (y(0) = 0), > 2.3 (y(0) = 5), > 1.95 (y(0) = 10); the
  method of its reference [9] for > 3.8, > 1.1, > 0.8.  y(0) is z12(0); y(-1) = z11(0) and
  u(-1) = z21(0) are left at 0 (not printed).  w1 = 0.5, v1 = 1, a = 1, c = 0.1 are the case's
  choices (not printed in the thesis).
case: ../cases/ch5-io.yaml
scenario: fig5.2              # direct adaptive, projection, v1-hat(0) = 1.2, 200 samples
grids:
  initial_error.w1: "-3:8:111"
  x0.z12: [0, 5, 10]
refine: {initial_error.w1: 0.005}
marks:
  - {axis: initial_error.w1, value: 5.55, label: "thesis, y(0) = 0: 5.55"}
  - {axis: initial_error.w1, value: 2.3, label: "thesis, y(0) = 5: 2.3"}
  - {axis: initial_error.w1, value: 1.95, label: "thesis, y(0) = 10: 1.95"}
out: reports/sweeps/ch5-attraction
