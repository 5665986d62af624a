"""The report section comparing observer options (dtctl/report/observers.py), on runs made up here:
the rows, the bias against the case's truth and the groups (no simulation: cheap)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest


@pytest.fixture(scope="module")
def case():
    from dtctl import load_case

    return load_case("cases/flexlink-testbed.yaml")


def _run(max_error, operations=None):
    board = {"operations_per_sample": 245, "utilization": 245 / 166500.0}
    if operations is not None:
        board["observer"] = {"total": operations, "utilization": operations / 166500.0, "loop_at_rest": {"radius": 0.999621, "separation_mismatch": 0.088}}
    return {"stable": True, "max_error": max_error, "steady_state_error": max_error / 10, "max_input": 150.0,
            "outputs": {"yt": {"max_error": 0.12}}, "testbed": board}


def _signals(final):
    t = np.linspace(0.0, 3.5, 8)
    return {"t": t, "theta_hat_ML": np.linspace(0.1, final, 8)}


def test_rows_set_each_observer_scenario_beside_its_base(case):
    from dtctl.report.observers import observer_rows, observer_section

    data = SimpleNamespace(
        case=case,
        runs={"fig6.9": _run(4.6e-3), "fig6.9-joint": _run(4.0e-3, 9793), "fig6.9-ekf": _run(1.8e-2, 9357),
              "fig6.10-filtered-rls": _run(2.7e-2, 279), "fig6.4": _run(1e-5)},
        signals={"fig6.9": _signals(-0.39), "fig6.9-joint": _signals(0.5522), "fig6.9-ekf": _signals(0.53),
                 "fig6.10-filtered-rls": _signals(0.6), "fig6.4": _signals(0.55)},
    )
    rows = observer_rows(data)
    # fig6.4 has no observer and is nobody's base here; fig6.10 is not among the runs
    assert [r["name"] for r in rows] == ["fig6.9", "fig6.9-joint", "fig6.9-ekf", "fig6.10-filtered-rls"]
    assert [r["group"] for r in rows] == ["fig6.9", "fig6.9", "fig6.9", "fig6.10"]
    base, joint, ekf, filtered = rows
    assert base["option"] == "filter + rls" and joint["option"] == "joint-ekf"
    assert ekf["option"] == "ekf + filtered-rls (5 rad/s, from the measurement)"
    assert filtered["option"] == "filter + filtered-rls (5 rad/s)"
    # the truth is the case's M_L = 0.55 (no scenario truth): bias = final - 0.55
    assert joint["bias"]["ML"] == pytest.approx(0.5522 - 0.55, abs=1e-12)
    assert joint["relative_bias"] == pytest.approx(0.0022 / 0.55, rel=1e-9)
    assert base["relative_bias"] == pytest.approx(0.94 / 0.55, rel=1e-9)
    assert joint["operations"] == 9793 and base["operations"] == 245
    assert joint["loop_radius"] == 0.999621 and base["loop_radius"] is None
    html = observer_section(data)
    assert "<h2>Observers and estimators</h2>" in html and html.count("<tr>") == 5 and "<svg" in html and "<td>0.999621</td>" in html


def test_no_section_without_observer_scenarios(case):
    from dtctl.report.observers import observer_section

    data = SimpleNamespace(case=case, runs={"fig6.9": _run(4.6e-3)}, signals={"fig6.9": _signals(-0.39)})
    assert observer_section(data) == ""


def test_rows_off_the_test_bed_name_the_measured_output():
    # cases/ch3-output.yaml: the base runs measure every state; the observers see y only
    from dtctl import load_case
    from dtctl.report.observers import observer_rows

    case = load_case("cases/ch3-output.yaml")
    runs = {name: {"stable": True, "max_error": 0.37, "steady_state_error": 1e-6, "max_input": 21.5} for name in ("adaptive", "adaptive-joint", "nominal", "nominal-ekf")}
    final = {"adaptive": 0.01, "adaptive-joint": 0.0125, "nominal": 0.01, "nominal-ekf": 0.01}
    signals = {name: {"t": np.arange(3.0), "theta_hat_theta1": np.array([0.008, 0.009, final[name]])} for name in runs}
    rows = {row["name"]: row for row in observer_rows(SimpleNamespace(case=case, runs=runs, signals=signals))}
    assert [rows[n]["option"] for n in ("adaptive", "adaptive-joint", "nominal", "nominal-ekf")] == ["exact states + rls", "joint-ekf on y", "exact states", "ekf on y"]
    assert rows["adaptive-joint"]["group"] == "adaptive" and rows["nominal-ekf"]["group"] == "nominal"
    # the bias against the case's truth (theta1 = 0.01): 0.0125 is the 25 % the y-only symmetry allows (docs/observers.md)
    assert rows["adaptive-joint"]["bias"]["theta1"] == pytest.approx(0.0025)


def test_off_board_loops_are_the_analysis_loops():
    # ch3-output's state-observer scenarios get their loop at rest from dtctl analyze's computation
    # (docs/observers.md: nominal radius 0.905921, adaptive-joint 0.9609 at theta-hat(0))
    from dtctl import load_case
    from dtctl.report.observers import off_board_loops

    loops = off_board_loops(load_case("cases/ch3-output.yaml"))
    assert set(loops) == {"adaptive-joint", "nominal-ekf", "nominal-luenberger"}
    assert loops["nominal-ekf"]["radius"] == pytest.approx(0.905921, abs=1e-6)
    assert loops["adaptive-joint"]["radius"] == pytest.approx(0.9609, abs=1e-4)
    assert off_board_loops(load_case("cases/flexlink-testbed.yaml")) == {}  # the runs carry theirs
