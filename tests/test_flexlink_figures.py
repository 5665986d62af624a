"""The flexible-link figure scenarios of thesis section 4.6 added to cases/flexlink.yaml:
Fig 4.7 (beta1 = -1.667), Figs 4.10-4.13 (quintic + step reference, a per-scenario
``reference``) and Fig 4.15 (PD, kp = 200, kd = 100).

What the thesis says and what is asserted:

* Figs 4.5-4.7: "beta1 trades tip tracking against control effort".  The tip error ordering
  (beta1 = 1.35 < 1 < -1.667) is reproduced; the effort half is NOT in max |u| (7.24 at
  beta1 = 1.35 vs 8.06 at -1.667 with our reference), so it is not asserted.
* Figs 4.10/4.11: quintic + steps, T = 1/200: beta1 = 1.333 stable, 1.4 unstable - reproduced
  with steps of S = 0.03 (docs/reproduction.md: 0.0275 <= S <= 0.0325).
* Figs 4.12/4.13: T = 0.02 unstable, T = 0.01 stable - NOT reproduced: both stable at S = 0.03
  (the longer period tolerates larger steps; docs/reproduction.md).
* Figs 4.14/4.15: PD leaves a steady-state error, smaller with the larger gains.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import analysis, loaded

from dtctl.numeric.compile import compile_model
from dtctl.sim.scenario import simulate


@pytest.fixture(scope="module")
def flexlink():
    case, result = loaded("flexlink"), analysis("flexlink")
    compiled = compile_model(result)
    return lambda name: simulate(case, result, name, compiled=compiled).run_dict()


def test_quintic_and_step_figures(flexlink):
    fig410, fig411, fig412, fig413 = (flexlink(n) for n in ("fig4.10", "fig4.11", "fig4.12", "fig4.13"))
    assert fig410["stable"] and fig413["stable"]
    assert not fig411["stable"]
    # the divergence follows the first step (3.5 s): k * T in (3.5, 5.0) s at T = 0.005
    assert 3.5 < fig411["unstable_at"] * 0.005 < 5.0
    # Fig 4.12 is not reproduced (see the module docstring): stable, with the same re-defined error scale
    assert fig412["stable"]
    for run in (fig410, fig412, fig413):
        # the steps are 0.03: the g = 2 law follows them within a few samples, so max |e| is about half a step
        assert 0.005 < run["max_error"] < 0.03


def test_beta1_trades_tip_tracking(flexlink):
    tips = {n: flexlink(n)["outputs"]["yt"]["max_error"] for n in ("fig4.5", "fig4.6", "fig4.7")}
    assert tips["fig4.6"] < tips["fig4.5"] < tips["fig4.7"]
    # beta1 = -1.667 moves the re-defined output away from the tip: the tip error is of the order of the move
    assert tips["fig4.7"] > 0.5


def test_pd_leaves_a_steady_state_error_that_larger_gains_reduce(flexlink):
    low, high = flexlink("fig4.14"), flexlink("fig4.15")
    assert low["stable"] and high["stable"]
    assert high["steady_state_error"] < low["steady_state_error"]
    # a genuine offset, not a transient: more than 2 % of the final reference level (1.0) for kp = 150
    assert low["steady_state_error"] > 0.02
    assert np.isfinite(high["max_input"])


def test_fig_4_8_is_unstable_with_the_larger_reference_and_fig_4_6_is_not(flexlink):
    # Issue acceptance "unstable at T = 1/200, beta1 = 1.4 (Fig 4.8)": with the case reference
    # (A = 1) both are stable (docs/reproduction.md); with A = 1.8 (reference.scale) the thesis's
    # pair is reproduced: beta1 = 1.35 stable, 1.4 diverges.
    stable, unstable = flexlink("fig4.6-A1.8"), flexlink("fig4.8-A1.8")
    assert stable["stable"] and stable["zero_dynamics_stable"]
    assert not unstable["stable"]
    # ... while the zero dynamics are stable at these design values: a large-signal divergence,
    # which the analytic verdict keeps visible
    assert unstable["zero_dynamics_stable"]
