"""The zero dynamics' frontier along a free design symbol of a MIMO case (issue 17 item 2; docs/mimo.md).

``stability_frontiers`` scans the symbol and bisects every stable/unstable crossing of the
numeric zero-dynamics Jacobian, whether or not the default is stable.  Checked against closed
forms: the elbow-flexible arm's T* = Dm / K2_1 (its held outputs leave the elbow mode
M_r e'' + Dm e' + K e = 0 stepped by forward Euler, stable exactly for T < Dm/K whatever beta2
and M_L: docs/mimo.md), and a three-state map whose zero dynamics are eta(k+1) = (1 - a T) eta
(stable for 0 < T < 2/a; robust over a in [3, 5]: T < 2/5).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from test_mimo_region import linearization

from dtctl.case.loader import load_case
from dtctl.cli.main import cli
from dtctl.mimo_analysis import analyze_mimo
from dtctl.numeric.mimo_region import euler_frontier, stability_frontiers

MAP_CASE = """\
name: zd-frontier
kind: discrete
states: [x1, x2, x3]
inputs: [u1, u2]
parameters:
  a: {value: 4.0, bounds: [3.0, 5.0]}
design:
  T: 0.1
dynamics:
  x1: u1 + 0.3*x3
  x2: u2 + x3
  x3: x3 + T*(x1 - a*x3)
output: [x1, x2]
tracking:
  poles: [[0.5], [0.5]]
"""


@pytest.fixture(scope="module")
def elbow():
    return linearization("arm2-flexible")


def test_elbow_frontier_in_T_is_dm_over_k_to_1e_9(elbow):
    closed_form = elbow.defaults[elbow.index("Dm")] / elbow.defaults[elbow.index("K2_1")]  # 0.4 / 593.39 = 0.674 ms
    # the default T = 10 ms is outside (radius 1.0063): the interval of analyze --free is empty there
    for beta2 in (-2.0, 1.5):
        lin_values = elbow.values_with(beta2=beta2)
        points = stability_frontiers(_with_defaults(elbow, lin_values), "T", {"ML": (0.0, 2.0)}, 5)
        assert [p["stable_below"] for p in points] == [False, True]
        assert points[0]["undefined"] and points[0]["value"] == 0.0  # T = 0: Gamma = 0, no relative degree
        # bisected to 1e-13 relative; the radius |1 + T lambda| crosses 1 with slope |lambda|^2 T* ~ 600,
        # so rounding (1e-15 in J) moves the crossing by about 1e-18 s: 1e-9 relative is far from both
        assert points[1]["value"] == pytest.approx(closed_form, rel=1e-9)
        assert points[1]["value"] == pytest.approx(euler_frontier(elbow, lin_values), rel=1e-9)  # the second construction


def beta2_frontier(lin, T, ML):
    """The closed form of the beta2 frontier at a period T: with y held, q1 = 0 and q2 = -beta2 e, the elbow
    link's row reads M_r e'' + Dm e' + K e = 0 with M_r = M_ee - beta2 M_e,q2 (mass matrix at rest).  Complex
    roots give T* = Dm/K whatever M_r; as M_r -> 0 the roots turn real and the fast one, lambda =
    -(Dm + s)/(2 M_r) with s = sqrt(Dm^2 - 4 M_r K), has |1 + T lambda| = 1 at 4 M_r = T (Dm + s), i.e.
    s = Dm - K T and M_r = T (2 Dm - K T) / 4; beyond it (M_r smaller, beta2 larger) the Euler step is unstable."""
    values = lin.values_with(ML=ML)
    M = np.asarray(lin.functions["mass"](*values), dtype=float)  # positions (q1, q2, e2_1)
    Dm, K = values[lin.index("Dm")], values[lin.index("K2_1")]
    return (M[2, 2] - T * (2 * Dm - K * T) / 4) / M[2, 1]


@pytest.mark.parametrize("T", [0.0002, 0.0005])
def test_elbow_frontier_along_beta2_is_where_the_reduced_mass_vanishes(elbow, T):
    # docs/mimo.md's "stable whatever beta2" holds below this: beta2 < M_ee / M_e,q2 (5.36 at M_L = 0.3)
    points = stability_frontiers(_with_defaults(elbow, elbow.values_with(T=T, ML=0.3)), "beta2", {}, 1)
    assert len(points) == 1 and points[0]["stable_below"]
    assert points[0]["value"] == pytest.approx(beta2_frontier(elbow, T, 0.3), rel=1e-9)
    # robust over M_L in [0, 2]: M_ee / M_e,q2 grows with M_L (4.97 at 0, 5.59 at 2), so M_L = 0 decides
    robust = stability_frontiers(_with_defaults(elbow, elbow.values_with(T=T)), "beta2", {"ML": (0.0, 2.0)}, 5)
    assert len(robust) == 1 and robust[0]["value"] == pytest.approx(beta2_frontier(elbow, T, 0.0), rel=1e-9)


def _with_defaults(lin, values):
    from dataclasses import replace

    return replace(lin, defaults=np.asarray(values, dtype=float))


def test_analysis_reports_the_frontiers_robust_over_the_box(tmp_path):
    path = tmp_path / "zd.yaml"
    path.write_text(MAP_CASE)
    result = analyze_mimo(load_case(path), free=("T",))
    assert result.zero_verdict.jacobian.shape == (1, 1)
    np.testing.assert_allclose(result.zero_verdict.jacobian, [[1 - 4.0 * 0.1]], atol=1e-12)  # 1 - a T at the values
    points = result.to_dict()["stability_frontiers"]["T"]
    assert [p["stable_below"] for p in points] == [False, True]
    assert points[0]["value"] == pytest.approx(0.0, abs=1e-15)  # |1 - a T| = 1 at T = 0: J = 1 exactly
    assert points[1]["value"] == pytest.approx(2 / 5.0, rel=1e-9)  # the worst a of the box, 2 / a_max
    interval = result.to_dict()["stability_region"]["T"]  # the Jury interval of the symbolic route agrees
    assert interval["upper"] == pytest.approx(2 / 5.0, rel=1e-9)


def test_cli_prints_the_frontiers_in_text_and_json(tmp_path):
    path = tmp_path / "zd.yaml"
    path.write_text(MAP_CASE)
    runner = CliRunner()
    as_json = runner.invoke(cli, ["analyze", str(path), "--free", "T", "--json"])
    assert as_json.exit_code == 0, as_json.output
    frontier = json.loads(as_json.stdout)["stability_frontiers"]["T"]
    assert frontier[-1]["value"] == pytest.approx(0.4, rel=1e-9)
    text = runner.invoke(cli, ["analyze", str(path), "--free", "T"])
    assert text.exit_code == 0 and "Zero-dynamics frontiers" in text.stdout and "0.4" in text.stdout
    plain = runner.invoke(cli, ["analyze", str(path), "--json"])
    assert "stability_frontiers" not in json.loads(plain.stdout)  # only with --free
