"""The report's closed-loop verdict per run and the test-bed controller's cost on the target (issue 11 item 3, issue 16 item 3)."""

from __future__ import annotations

import html as html_text
import re

import pytest
import yaml
from conftest import CASES

from dtctl.case.loader import load_case
from dtctl.report.collect import collect
from dtctl.report.html import render_case
from dtctl.report.runs import loop_verdict
from dtctl.sweep.figures import CATEGORY_LABELS

# x(k+1) = 2 x + b u with the law u = (0.5 x - 2 x)/b_hat (pole 0.5, y_m = 0 at rest): x+ = (2 - 1.5 b/b_hat) x,
# so the loop at rest has the one eigenvalue 2 - 1.5 b/b_hat (no zero dynamics: g = n = 1).
SCENARIOS = {
    "nominal": {"controller": "nominal", "plant": "discrete", "steps": 100},
    "nominal-3": {"controller": "nominal", "plant": "discrete", "steps": 100, "truth": {"b": 3.0}},
    "adaptive": {"controller": "adaptive", "plant": "discrete", "steps": 100, "truth": {"b": 2.4}},
}
"""The issue's scalar example (tests/test_loop_verdict.py: b_hat(0) = 0.8) with these scenarios."""
RADIUS_TOLERANCE = 1e-6
"""The loop's Jacobian is by central differences of a linear map: exact up to rounding (eps/h ~ 1e-10)."""


def _rows(html: str, heading: str = "<h2>Closed-loop runs") -> dict:
    """Scenario -> the cells of its row in the table after ``heading`` (text, tags removed)."""
    table = html[html.index(heading):]
    table = table[: table.index("</table>")]
    rows = {}
    for row in re.findall(r"<tr>(.*?)</tr>", table, flags=re.S)[1:]:
        cells = [html_text.unescape(re.sub(r"<[^>]+>", "", cell)).strip() for cell in re.findall(r"<td[^>]*>(.*?)</td>", row, flags=re.S)]
        rows[cells[0]] = cells
    return rows


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", text)]


@pytest.mark.parametrize(
    "stable, loop_stable, label",
    [(True, True, 0), (True, False, 1), (False, True, 2), (False, False, 3)],
)
def test_verdict_words_are_the_sweep_pages_and_large_signal_needs_a_stable_loop(stable, loop_stable, label):
    run = {"controller": "adaptive", "stable": stable, "loop_radius": 0.5 if loop_stable else 1.5, "loop_radius_true": 0.5,
           "loop_stable": loop_stable, "zero_dynamics_radius": 0.2}
    verdict = loop_verdict(run)
    assert verdict["label"] == CATEGORY_LABELS[label]
    assert verdict["large_signal"] == (not stable and loop_stable)
    assert verdict["loop"] == f"{run['loop_radius']} at the initial estimates, 0.5 at the true values"
    not_computed = loop_verdict({**run, "loop_stable": None, "loop_reason": "not computed for plant: testbed"})
    assert "large signal" not in not_computed["label"] and not_computed["loop"] == "not computed for plant: testbed"


def test_report_rows_show_the_loop_radius_of_the_closed_form(tmp_path):
    from test_loop_verdict import SCALAR

    document = yaml.safe_load(SCALAR)
    document["scenarios"] = SCENARIOS
    assert document["dynamics"] == {"x": "2*x + b*u"} and document["tracking"]["poles"] == [0.5]  # the closed form below
    assert document["estimator"]["initial"] == {"b": 0.8} and document["parameters"]["b"]["value"] == 1.0
    path = tmp_path / "scalar.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    data = collect(load_case(path), attraction=False)
    rows = _rows(render_case(data))
    # columns: scenario, controller, plant, stable, loop radius, zero-dynamics radius, verdict, metrics...
    (nominal,) = _numbers(rows["nominal"][4])
    assert nominal == pytest.approx(abs(2 - 1.5 * 1.0 / 1.0), abs=RADIUS_TOLERANCE)
    assert rows["nominal"][5] == "none (g = n)" and rows["nominal"][6] == CATEGORY_LABELS[0]
    (diverging,) = _numbers(rows["nominal-3"][4])
    assert diverging == pytest.approx(abs(2 - 1.5 * 3.0), abs=RADIUS_TOLERANCE)  # 2.5: a linear instability
    assert rows["nominal-3"][6] == CATEGORY_LABELS[3] and "large signal" not in rows["nominal-3"][6]
    initial, true = _numbers(rows["adaptive"][4])  # law at b_hat = 0.8, then at the true b = 2.4
    assert initial == pytest.approx(abs(2 - 1.5 * 2.4 / 0.8), abs=RADIUS_TOLERANCE)
    assert true == pytest.approx(0.5, abs=RADIUS_TOLERANCE)
    assert "loop at rest UNSTABLE" in rows["adaptive"][6] or rows["adaptive"][6] == CATEGORY_LABELS[3]
    assert data.runs["nominal-3"]["loop_radius"] == pytest.approx(diverging, rel=1e-3)  # the report's number is simulate --json's


def test_a_divergence_of_a_stable_loop_is_called_large_signal():
    # ch3 nominal-30 diverges at k = 152 (the internal state crosses the saddle eta1 = -0.5/theta3, docs/reproduction.md)
    # while the loop at rest is stable: radius 0.87 < 1 at the +30 % plant with the nominal law.
    data = collect(load_case(CASES / "ch3-partial.yaml"), ["nominal", "nominal-30"], attraction=False)
    rows = _rows(render_case(data))
    assert rows["nominal-30"][6] == CATEGORY_LABELS[2] and "large signal" in rows["nominal-30"][6]
    # the exact nominal loop: the tracking poles (0.9, 0.9) and the zero dynamics (eq 3.39: 0.5, 0.2) -> radius 0.9
    (radius,) = _numbers(rows["nominal"][4])
    assert radius == pytest.approx(0.9, abs=1e-6)
    assert _numbers(rows["nominal"][5]) == [0.5]
    assert rows["nominal"][6] == CATEGORY_LABELS[0]


@pytest.fixture(scope="module")
def testbed_case(tmp_path_factory):
    """cases/flexlink-testbed.yaml with two test-bed scenarios cut to 60 steps (the cost does not depend on the horizon)."""
    document = yaml.safe_load((CASES / "flexlink-testbed.yaml").read_text())
    document["scenarios"] = {name: {**document["scenarios"][name], "steps": 60} for name in ("fig6.5", "fig6.9", "fig6.4")}
    path = tmp_path_factory.mktemp("testbed") / "flexlink-testbed.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return load_case(path)


def test_testbed_runs_show_the_controller_cost_on_the_target(testbed_case):
    from dtctl.sim.prepared import PreparedCase

    data = collect(testbed_case, attraction=False)
    html = render_case(data)
    rows = _rows(html, "<h3>The controller on the target")
    assert set(rows) == {"fig6.5", "fig6.9"}  # fig6.4 runs on plant: zoh, no board
    period = 1 / 200  # thesis Chapter 6: the C30 samples at 200 Hz
    for name, cells in rows.items():
        code = data.runs[name]["testbed"]["c_code"]
        by_type = dict(item.split(" ") for item in cells[2].split(": ", 1)[1].split(", "))
        assert {k: int(v) for k, v in by_type.items()} == code["operations"]
        total = int(cells[3])
        assert total == sum(v for k, v in code["operations"].items() if k != "compare")
        # the share of the C30's budget: total / (33.3 MFLOPS x T), T = 1/200 s
        assert float(cells[4].rstrip(" %")) == pytest.approx(100 * total / (33.3e6 * period), rel=5e-3)  # printed to 3 digits
        assert cells[5] == "33.3 MFLOPS at T = 0.005 s"
    assert int(rows["fig6.9"][3]) > int(rows["fig6.5"][3])  # the adaptive law adds the RLS of ML
    # the same entry as `simulate --engine c` puts in its test-bed summary
    prepared = PreparedCase.from_case(testbed_case)
    by_c = prepared.simulate("fig6.9", engine="c").testbed["c_code"]
    assert by_c == data.runs["fig6.9"]["testbed"]["c_code"]
