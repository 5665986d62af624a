"""What a kernel's loop compiles (issue 13 items 3 and 7; docs/speed.md, "What a loop's compilation costs").

A loop made without an observer model carries its observer's calls under a closure constant
that numba prunes before typing: none of the observer's step functions is compiled, while
everything the loop does run is.  Cost: one in-memory compilation of a one-state loop
(about 5 CPU s); nothing is timed.
"""

from __future__ import annotations

import numpy as np

from dtctl.testing.small_cases import TANH_ONE_STATE_TEMPLATE

ONE_STATE = TANH_ONE_STATE_TEMPLATE.format(gain=1, steps=60)
"""x(k+1) = theta1 tanh(x) + u with RLS: a one-state loop, cheap to compile."""

OBSERVER_CODE = ("observer_sample", "observer_update", "observer_correct", "kalman_update", "luenberger_update", "observer_predict",
                 "rk4_tangent_step", "map_tangent_step", "covariance_predict")
"""The observer's step functions (dtctl/sim/step/observers.py) the loop reaches only through an observer."""

LOOP_CODE = ("linearizing_input", "estimator_step", "rls_update", "spd_solve", "discrete_step", "output_metrics", "within_bound")
"""What every adaptive loop calls: compiled (the control that the check above can fail)."""


def test_a_loop_without_an_observer_compiles_none_of_its_code(tmp_path, monkeypatch):
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.engine import run_batch
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function

    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")  # the in-memory dispatchers are the ones the loop calls
    path = tmp_path / "onestate.yaml"
    path.write_text(ONE_STATE)
    case = load_case(path)
    analysis = analyze(case)
    compiled = compile_model(analysis)
    kernel = compile_kernel(analysis, compiled)
    spec = build_run(case, analysis, compiled, "adaptive")
    result = run_batch_compiled(spec, kernel, reference_function(case, spec))

    assert list(kernel._bindings) == [None]  # one binding: the loop without an observer model
    _, step = kernel._bindings[None]
    compiled_names = {name for name in OBSERVER_CODE + LOOP_CODE if getattr(step, name).signatures}
    assert compiled_names.isdisjoint(OBSERVER_CODE), sorted(compiled_names & set(OBSERVER_CODE))
    assert set(LOOP_CODE) <= compiled_names, sorted(set(LOOP_CODE) - compiled_names)

    # the run is the numpy engine's: same verdict, and the trajectories agree to the tanh ulps the
    # two engines may differ by (module docstring of dtctl.sim.kernel: about 1 ulp per evaluation,
    # amplified over 60 samples of a contracting loop; 1e-9 is far above that and far below any
    # real disagreement, the reference's amplitude being 0.5)
    reference = run_batch(spec, compiled, reference_function(case, spec))
    np.testing.assert_array_equal(result.stable, reference.stable)
    np.testing.assert_allclose(result.trajectories.u, reference.trajectories.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.trajectories.theta, reference.trajectories.theta, rtol=0, atol=1e-9)
