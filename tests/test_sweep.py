"""dtctl sweep: grids, axis substitution, the result store, frontiers, figures and the CLI (issue 7).

Runs are short (tens to a few hundred samples) and grids tiny: the point is that a
sweep cell is exactly the run ``dtctl simulate`` makes with the same values, and
that the analytic verdict column follows the closed-form Jury bounds of section 4.6.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES, analysis

import dtctl.io as io_module
from dtctl.case.loader import load_case
from dtctl.cli.main import cli
from dtctl.errors import CaseError
from dtctl.sim.controllers import PDLaw
from dtctl.sim.scenario import simulate
from dtctl.sweep import store as store_module
from dtctl.sweep.api import run_definition
from dtctl.sweep.axes import resolve_axes
from dtctl.sweep.boundary import find_brackets, point_blocks, refine
from dtctl.sweep.execute import run_sweep
from dtctl.sweep.figures import sweep_figure
from dtctl.sweep.grid import (
    SweepInputError,
    axis_from_values,
    cell_values,
    check_axes,
    parse_grid,
)
from dtctl.sweep.plan import SweepDefinition, make_plan
from dtctl.sweep.runners import SerialRunner
from dtctl.sweep.spec import load_sweep_file
from dtctl.sweep.store import SweepStore, atomic_write_bytes, read_table
from dtctl.sweep.worker import prepared

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = CASES / "flexlink.yaml"

# thesis section 4.6 constants (cases/flexlink.yaml): D2 = 0.4, k2 = 17.45, p1, p2, q1, q2
D2, K2, P1, P2, Q1, Q2 = 0.4, 17.45, 0.9983, 2.0, 1.5035, 4.0
T_JURY = D2 / K2  # eq 4.48, Sigma1: T < D2/k2 = 0.0229226...

# Extra scenarios for the substitution tests: every swept quantity set the ordinary way.  The
# sweeps run on the shipped case; the variant is only loaded (same model, more scenarios), so
# that its runs reuse the shipped case's analysis and compiled functions.
EXTRA_FLEXLINK = """
  cell-a: {controller: adaptive, plant: discrete, steps: 120, design: {T: 0.008, beta1: 1.25}, truth: {ML: 0.75}, initial: {ML: 0.25}, x0: {x1: 0.125}}
  cell-zoh: {controller: adaptive, plant: zoh, steps: 40, design: {T: 0.01, beta1: 1.5}, truth: {ML: 0.5}, initial: {ML: 0.25}}
  pd-a: {controller: pd, plant: discrete, steps: 120, kp: 120, kd: 40, truth: {ML: 0.55}}
  pd-b: {controller: pd, plant: discrete, steps: 120, kp: 90, kd: 30, truth: {ML: 0.55}}
"""


@pytest.fixture(scope="module")
def flexlink_file(tmp_path_factory) -> Path:
    """The shipped flexible link with the scenarios above appended (scenarios is its last block)."""
    path = tmp_path_factory.mktemp("cases") / "flexlink.yaml"
    path.write_text((CASES / "flexlink.yaml").read_text() + EXTRA_FLEXLINK)
    return path


def _definition(case, scenario, *grids, **options) -> SweepDefinition:
    return SweepDefinition(case=str(case), scenario=scenario, axes=tuple(parse_grid(g) for g in grids), **options)


def _sweep(tmp_path, definition, **options):
    plan = make_plan(definition)
    with SerialRunner() as runner:
        return plan, run_sweep(plan, tmp_path, runner=runner, **options)


def _single_run(case_file, scenario: str) -> dict:
    """``dtctl simulate``'s run of ``scenario`` in a variant of the shipped flexible link."""
    _, shipped_analysis, compiled = prepared(SHIPPED.read_text(), str(SHIPPED))
    return simulate(load_case(case_file), shipped_analysis, scenario, compiled=compiled).run_dict()


def _row(table, **values):
    """Index of the table row whose axis columns equal ``values``."""
    mask = np.ones(len(table["cell"]), dtype=bool)
    for name, value in values.items():
        mask &= table[name.replace("__", ".")] == value
    (index,) = np.flatnonzero(mask)
    return index


METRICS = ("max_error", "steady_state_error", "max_input", "estimation_error", "zero_dynamics_radius")


def _assert_cell_equals_run(table, row, run: dict, exact: bool = True):
    assert bool(table["stable"][row]) == run["stable"]
    assert int(table["unstable_at"][row]) == (-1 if run["unstable_at"] is None else run["unstable_at"])
    assert int(table["held_steps"][row]) == run["held_steps"]
    assert bool(table["zero_dynamics_stable"][row]) == run["zero_dynamics_stable"]
    for name in METRICS:
        mine, theirs = table[name][row], run[name]
        if theirs is None:
            assert np.isnan(mine), name
        elif exact:
            assert mine == theirs, (name, mine, theirs)
        else:
            np.testing.assert_allclose(mine, theirs, rtol=1e-8, err_msg=name)
    for output, figures in run["outputs"].items():
        for name, value in figures.items():
            mine = table[f"output.{output}.{name}"][row]
            assert (np.isnan(mine) if value is None else (mine == value if exact else np.isclose(mine, value, rtol=1e-8))), (output, name)


# ---------------------------------------------------------------- grids


@pytest.mark.parametrize(
    ("text", "name", "values"),
    [
        ("beta1=0.5:1.5:3", "beta1", (0.5, 1.0, 1.5)),
        ("T=0.01,0.02,0.005", "T", (0.01, 0.02, 0.005)),
        ("x0.x1=-1e-2", "x0.x1", (-0.01,)),
        ("initial_error.w1=-3:1:5", "initial_error.w1", (-3.0, -2.0, -1.0, 0.0, 1.0)),
        (" reference.scale = 2, 1 ", "reference.scale", (2.0, 1.0)),
    ],
)
def test_grid_parsing_accepts_ranges_and_lists(text, name, values):
    axis = parse_grid(text)
    assert axis.name == name
    np.testing.assert_array_equal(axis.array, np.linspace(values[0], values[-1], len(values)) if ":" in text else values)
    assert axis.values == values


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("beta1", "NAME=START:STOP:COUNT"),
        ("beta1=", "no values"),
        ("beta1=1:2", "START:STOP:COUNT"),
        ("beta1=1:2:3:4", "START:STOP:COUNT"),
        ("beta1=1:2:1", "COUNT 1 must be >= 2"),
        ("beta1=1:2:2.5", "whole number"),
        ("beta1=1:1:4", "repeat"),
        ("beta1=a:2:3", "'a' is not a number"),
        ("beta1=1,nan", "not a finite number"),
        ("beta1=1,inf", "not a finite number"),
        ("beta1=1,2,1", "repeated values"),
        ("1beta=1,2", "not an axis name"),
        ("a.b.c=1,2", "not an axis name"),
        ("beta1=1:2:2000001", "limited to"),
    ],
)
def test_grid_parsing_rejects_bad_text_as_case_errors(text, fragment):
    with pytest.raises(SweepInputError) as info:
        parse_grid(text)
    assert isinstance(info.value, CaseError)  # exit status 2 at the CLI
    assert fragment in info.value.render() and text.split("=")[0] in info.value.render()


def test_cells_are_the_c_ordered_product_of_the_axes():
    axes = check_axes([parse_grid("a=1,2"), parse_grid("b=10,20,30")])
    np.testing.assert_array_equal(cell_values(axes), [[1, 10], [1, 20], [1, 30], [2, 10], [2, 20], [2, 30]])
    np.testing.assert_array_equal(cell_values(axes, [4]), [[2, 20]])
    with pytest.raises(SweepInputError, match="more than once"):
        check_axes([parse_grid("a=1,2"), parse_grid("a=3")])
    with pytest.raises(SweepInputError, match="at least one"):
        check_axes([])
    with pytest.raises(SweepInputError, match="expected a number"):
        axis_from_values("a", [1.0, True])


# ---------------------------------------------------------------- axes and substitution


def test_unknown_axis_lists_what_can_be_swept():
    with pytest.raises(CaseError) as info:
        make_plan(_definition(SHIPPED, "fig4.4", "Q=1,2"))
    text = info.value.render()
    for name in ("T", "beta1", "ML", "truth.ML", "truth.scale", "initial.ML", "initial_error.ML", "x0.x1", "reference.scale"):
        assert f" {name}," in text or text.endswith(f" {name}")
    assert "kp" not in text.split("can sweep:")[1]  # not a pd scenario
    hints = {"x1=0,1": "sweep its initial value as x0.x1", "k2=1,2": "truth.k2", "kp=1,2": "not a pd scenario"}
    for grid, hint in hints.items():
        with pytest.raises(CaseError, match=hint):
            make_plan(_definition(SHIPPED, "fig4.4", grid))
    with pytest.raises(CaseError, match="set the same quantity"):
        make_plan(_definition(SHIPPED, "fig4.4", "ML=0.1,0.2", "truth.ML=0.3"))
    with pytest.raises(CaseError, match="does not estimate"):
        make_plan(_definition(SHIPPED, "fig4.14", "initial.ML=0.1,0.2"))
    with pytest.raises(CaseError, match="no scenario named 'nope'"):
        make_plan(_definition(SHIPPED, "nope", "T=0.01,0.02"))
    with pytest.raises(CaseError, match="must be positive"):
        make_plan(_definition(SHIPPED, "fig4.4", "T=0,0.01"))


def test_a_cell_is_the_simulate_run_with_the_same_values(flexlink_file, tmp_path):
    # every kind of axis at once: design (T, beta1), truth, initial estimate, initial state;
    # the cell (T, beta1, ML, ML-hat(0), x1(0)) = (0.008, 1.25, 0.75, 0.25, 0.125) is scenario cell-a
    definition = _definition(SHIPPED, "fig4.4", "T=0.008,0.01", "beta1=1.25", "ML=0.5,0.75", "initial.ML=0.25", "x0.x1=0.125", steps=120, batch=3)
    _, outcome = _sweep(tmp_path, definition)
    run = _single_run(flexlink_file, "cell-a")
    row = _row(outcome.table, T=0.008, beta1=1.25, ML=0.75)
    _assert_cell_equals_run(outcome.table, row, run)  # bitwise: same engine, same inputs, batch of 3 vs 1


def test_zoh_cell_and_initial_error_axis_match_single_runs(flexlink_file, tmp_path):
    # initial_error.ML = ML-hat(0) - ML of the cell: 0.5 - 0.25 = 0.25 exactly, as in cell-zoh
    definition = _definition(SHIPPED, "fig4.5", "T=0.01", "beta1=1.0,1.5", "initial_error.ML=-0.25,0", steps=40, plant="zoh")
    _, outcome = _sweep(tmp_path, definition)
    run = _single_run(flexlink_file, "cell-zoh")
    table = outcome.table
    row = _row(table, beta1=1.5, initial_error__ML=-0.25)
    _assert_cell_equals_run(table, row, run)
    # M_L-hat(0) = M_L is another run (the estimate still moves: the Euler regressor does not
    # describe the ZOH plant exactly), so the axis reached theta_hat(0)
    other = _row(table, beta1=1.5, initial_error__ML=0.0)
    assert table["estimation_error"][other] != table["estimation_error"][row]


def test_pd_gains_per_cell_equal_single_pd_runs(flexlink_file, tmp_path):
    definition = _definition(SHIPPED, "fig4.14", "kp=90,120", "kd=30,40", steps=120, plant="discrete")  # truth M_L = 0.55
    _, outcome = _sweep(tmp_path, definition)
    for scenario, (kp, kd) in (("pd-a", (120.0, 40.0)), ("pd-b", (90.0, 30.0))):
        run = _single_run(flexlink_file, scenario)
        _assert_cell_equals_run(outcome.table, _row(outcome.table, kp=kp, kd=kd), run)
    assert np.unique(outcome.table["max_input"]).size == 4  # the gains did reach the law


def test_pd_law_with_array_gains_is_the_float_law_run_by_run():
    rng = np.random.default_rng(7)
    error, previous, period = rng.normal(size=5), rng.normal(size=5), np.full(5, 0.01)
    kp, kd = rng.uniform(50, 200, size=5), rng.uniform(10, 100, size=5)
    vector = PDLaw(kp, kd, period).input(error, previous)
    for b in range(5):
        single = PDLaw(float(kp[b]), float(kd[b]), period[b:b + 1]).input(error[b:b + 1], previous[b:b + 1])
        assert vector[b] == single[0]


def test_reference_scale_multiplies_y_m(flexlink_file, tmp_path):
    # a case whose quintic targets are scaled by 1.5 is the same run to rounding: the quintic
    # blend y0 + (to - y0) p(s) and 1.5 (y0' + (to' - y0') p(s)) differ by ~1 ulp, which a stable
    # loop keeps at that level (rtol 1e-8 leaves five orders of magnitude of margin)
    scaled = Path(flexlink_file).read_text().replace("- {to: 1.0, duration: 3.0}", "- {to: 1.5, duration: 3.0}")
    assert scaled.count("to: 1.5") == 2
    scaled_file = tmp_path / "flexlink-scaled.yaml"
    scaled_file.write_text(scaled)
    definition = _definition(SHIPPED, "fig4.4", "reference.scale=1,1.5", "T=0.008", "beta1=1.25", "ML=0.75", "initial.ML=0.25", "x0.x1=0.125", steps=120)
    _, outcome = _sweep(tmp_path / "sweep", definition)
    run = _single_run(scaled_file, "cell-a")  # the model is the same: only y_m differs
    _assert_cell_equals_run(outcome.table, _row(outcome.table, reference__scale=1.5), run, exact=False)
    assert outcome.table["max_input"][1] != outcome.table["max_input"][0]  # max_error is |e(0)| = x1(0) in both


def test_direct_adaptive_initial_error_and_initial_state(tmp_path):
    # section 5.6: w1-tilde(0) = w1-hat(0) - w1 with w1 = 0.5, y(0) = z12(0); fig5.2 has w1-hat(0) = 6.05
    definition = _definition(CASES / "ch5-io.yaml", "fig5.1", "initial_error.w1=5.55,1", "initial.v1=1.2", "x0.z12=0,5")
    _, outcome = _sweep(tmp_path, definition)
    case = load_case(CASES / "ch5-io.yaml")
    case_p, ch5_analysis, compiled = prepared((CASES / "ch5-io.yaml").read_text(), case.file)
    run = simulate(case_p, ch5_analysis, "fig5.2", compiled=compiled).run_dict()
    _assert_cell_equals_run(outcome.table, _row(outcome.table, initial_error__w1=5.55, x0__z12=0.0), run)


# ---------------------------------------------------------------- analytic verdict and frontiers


def test_analytic_column_follows_the_jury_bound_in_T_and_bisection_finds_it(tmp_path):
    # eq 4.48 (Sigma1): the zero dynamics are stable iff T < D2/k2 = 0.0229226 (any beta1 below its bound)
    definition = _definition(SHIPPED, "fig4.4", "T=0.002:0.04:39", steps=5, plant="discrete")
    plan, outcome = _sweep(tmp_path, definition)
    table = outcome.table
    np.testing.assert_array_equal(table["zero_dynamics_stable"], table["T"] < T_JURY)
    assert T_JURY == pytest.approx(0.0229226, abs=1e-7)
    tolerance = 1e-7
    with SerialRunner() as runner:
        boundary = refine(plan, table, {"T": tolerance}, runner, kinds=("zero-dynamics",))
    (point,) = boundary["axes"]["T"]["zero-dynamics"]["points"]
    assert point["lower"] <= T_JURY <= point["upper"] and point["upper"] - point["lower"] <= tolerance
    assert abs(point["estimate"] - T_JURY) <= tolerance / 2
    assert point["stable_below"] and (point["grid_lower"], point["grid_upper"]) == pytest.approx((0.022, 0.023), abs=1e-15)
    # the same bound from the analysis (box-robust interval over M_L in [0, 2], Brent to 1e-12)
    interval = analysis("flexlink", ("T",)).to_dict()["stability_region"]["T"]
    assert interval["upper"] == pytest.approx(T_JURY, abs=1e-10)


def test_beta1_frontier_per_payload_matches_eq_4_48(tmp_path):
    # Figure 4.2: beta1 < m22/m12 - T D2/(2 m12) + T^2 k2/(4 m12), m12 = p1 + p2 ML, m22 = q1 + q2 ML
    T = 0.01
    definition = _definition(SHIPPED, "fig4.4", "truth.ML=0,0.5,2", "beta1=1.2:2.2:6", steps=5)
    plan, outcome = _sweep(tmp_path, definition)
    with SerialRunner() as runner:
        # the Jury bound of the zero dynamics alone (the "analytic" kind is the whole loop at rest, issue 11)
        boundary = refine(plan, outcome.table, {"beta1": 1e-6}, runner, kinds=("zero-dynamics",))
    points = boundary["axes"]["beta1"]["zero-dynamics"]["points"]
    assert [p["at"]["truth.ML"] for p in points] == [0.0, 0.5, 2.0]
    for point in points:
        ML = point["at"]["truth.ML"]
        m12, m22 = P1 + P2 * ML, Q1 + Q2 * ML
        bound = m22 / m12 - T * D2 / (2 * m12) + T**2 * K2 / (4 * m12)
        assert abs(point["estimate"] - bound) <= 1e-6, (ML, point["estimate"], bound)
    assert points[0]["estimate"] == pytest.approx(1.5045, abs=1e-4)  # the printed 1.51: the bound at M_L = 0


def test_find_brackets_reports_every_flip_of_a_line():
    class Plan:  # the two attributes find_brackets reads
        axes = (axis_from_values("a", [0.0, 1.0, 2.0, 3.0, 4.0]), axis_from_values("b", [7.0, 8.0]))
        axis_names = ("a", "b")

    # cell = 2 i + j: along a, b = 7 flips T T F F T, b = 8 is all stable; cell 9 missing
    stable = np.array([1, 1, 1, 1, 0, 1, 0, 1, 1], dtype=bool)
    table = {"cell": np.arange(9), "stable": stable}
    found = find_brackets(Plan, table, "a", "stable")
    assert [(b["point"][1], b["lower"], b["upper"], b["lower_flag"]) for b in found] == [(7.0, 1.0, 2.0, True), (7.0, 3.0, 4.0, False)]


def test_bisection_blocks_group_points_by_horizon():
    plan = make_plan(_definition(SHIPPED, "fig4.4", "T=0.01,0.02", "beta1=1,2", duration=1.0, batch=4))
    points = np.array([[0.01, 1.1], [0.02, 1.2], [0.01, 1.3], [0.02, 1.4], [0.01, 1.5]])
    blocks = point_blocks(plan, points)
    assert [list(b) for b in blocks] == [[0, 2], [4], [1, 3]]  # ceil(5 / 4) = 2 rows per block, per period


# ---------------------------------------------------------------- store, figures, page


def test_atomic_write_leaves_the_old_file_when_the_rename_fails(tmp_path, monkeypatch):
    target = tmp_path / "sweep.parquet"
    target.write_bytes(b"old")

    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr(io_module.os, "replace", fail)  # the writer lives in dtctl.io (issue 18)
    with pytest.raises(OSError):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["sweep.parquet"]


def test_csv_table_round_trips_exactly_and_is_used_without_pyarrow(tmp_path, monkeypatch):
    definition = _definition(SHIPPED, "fig4.4", "T=0.015,0.03", "beta1=1,1.9", steps=60)
    _, parquet = _sweep(tmp_path / "p", definition)
    monkeypatch.setattr(store_module, "parquet_available", lambda: False)
    assert SweepStore(tmp_path).table_format == "csv"
    _, csv = _sweep(tmp_path / "c", definition)
    assert csv.table_path.name == "sweep.csv"
    back = read_table(csv.table_path)
    assert not parquet.table["stable"].all()  # a diverged cell: NaN metrics in the CSV
    for name, values in parquet.table.items():
        assert back[name].dtype == values.dtype, name
        np.testing.assert_array_equal(back[name], values, err_msg=name)  # NaN == NaN here


def test_resume_of_a_different_sweep_is_refused(tmp_path):
    _sweep(tmp_path, _definition(SHIPPED, "fig4.4", "T=0.01,0.02", steps=10))
    with pytest.raises(SweepInputError, match="differs in: axes"):
        _sweep(tmp_path, _definition(SHIPPED, "fig4.4", "T=0.01,0.03", steps=10), resume=True)


def test_figure_and_page_are_self_contained(tmp_path):
    definition = _definition(SHIPPED, "fig4.4", "T=0.015:0.03:4", "beta1=1,1.9", steps=60, refine=(("*", 0.01),), marks=({"axis": "T", "value": 0.0229, "label": "thesis"},))
    report = run_definition(definition, tmp_path)
    files = report.files
    assert set(files) == {"table", "boundary", "heatmap", "html"}
    html = files["html"].read_text()
    assert "<svg" in html and "<script" not in html.lower()
    for forbidden in ("src=", "@import"):
        assert forbidden not in html
    assert all(part.startswith("#") for part in html.split("url(")[1:])  # only the SVG's own clip paths
    links = [part.split('"')[0] for part in html.split('href="')[1:]]
    assert all(not link.startswith(("http", "//")) for link in links)
    assert "http://www.w3.org" in html  # only as an XML namespace, never fetched
    boundary = json.loads(files["boundary"].read_text())
    assert set(boundary["axes"]) == {"T", "beta1"} and boundary["sweep"]["case"] == "flexlink"
    assert files["heatmap"].read_text().startswith("<svg")


def test_resume_of_a_complete_sweep_reuses_its_boundary(tmp_path, monkeypatch):
    definition = _definition(SHIPPED, "fig4.4", "T=0.02,0.025", "beta1=1,1.9", steps=40, refine=(("*", 0.01),))
    first = run_definition(definition, tmp_path)
    from dtctl.sweep import api

    def no_refinement(*args, **kwargs):
        raise AssertionError("the stored boundary.json should have been reused")

    monkeypatch.setattr(api, "refine", no_refinement)
    again = run_definition(definition, tmp_path, resume=True)
    assert again.outcome.cells_computed == 0 and again.boundary == first.boundary
    with pytest.raises(AssertionError, match="reused"):  # other tolerances: refined again
        run_definition(replace(definition, refine=(("*", 0.02),)), tmp_path, resume=True)


def test_one_axis_figure_draws(tmp_path):
    plan, outcome = _sweep(tmp_path, _definition(SHIPPED, "fig4.4", "T=0.01:0.03:5", steps=30))
    svg = sweep_figure(outcome.table, [(a.name, a.values) for a in plan.axes], "max_error", {"axes": {"T": {"analytic": {"points": [{"at": {}, "estimate": 0.0229}]}}}})
    assert svg.startswith("<svg") and "radius" in svg


# ---------------------------------------------------------------- CLI


def test_cli_bad_grid_and_bad_axis_exit_with_status_2():
    runner = CliRunner()
    bad_grid = runner.invoke(cli, ["sweep", str(SHIPPED), "--scenario", "fig4.4", "--grid", "beta1=1:2"])
    assert bad_grid.exit_code == 2 and "START:STOP:COUNT" in bad_grid.output and "Traceback" not in bad_grid.output
    bad_axis = runner.invoke(cli, ["sweep", str(SHIPPED), "--scenario", "fig4.4", "--grid", "zeta=1,2"])
    assert bad_axis.exit_code == 2 and "cannot sweep 'zeta'" in bad_axis.output and "beta1" in bad_axis.output
    no_scenario = runner.invoke(cli, ["sweep", str(SHIPPED), "--grid", "beta1=1,2"])
    assert no_scenario.exit_code == 2
    both = runner.invoke(cli, ["sweep", str(SHIPPED), "--scenario", "fig4.4", "--grid", "beta1=1,2", "--workers", "2", "--scheduler", "tcp://x:1"])
    assert both.exit_code == 2
    bad_refine = runner.invoke(cli, ["sweep", str(SHIPPED), "--scenario", "fig4.4", "--grid", "beta1=1,2", "--refine", "beta1=-1"])
    assert bad_refine.exit_code == 2 and "tolerance > 0" in bad_refine.output


def test_cli_runs_a_spec_file_and_prints_json(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_ALLOW_OUTSIDE_PATHS", "1")  # the sweep file in tmp names the shipped case (issue 18)
    spec = tmp_path / "mini.yaml"
    spec.write_text(
        f"case: {SHIPPED}\nscenario: fig4.4\ngrids: {{T: '0.015:0.03:4', beta1: [1.0, 1.9]}}\nsteps: 60\n"
        f"refine: {{beta1: 0.01}}\nout: {tmp_path / 'out'}\n"
    )
    result = CliRunner().invoke(cli, ["sweep", "--spec", str(spec), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["cells"] == 8 and summary["complete"] and summary["runner"] == "1 process"
    assert set(summary["frontiers"]) == {"beta1"}
    assert (tmp_path / "out" / "sweep.parquet").is_file() and (tmp_path / "out" / "boundary.json").is_file()
    # a --grid flag replaces the file's axis of that name
    again = CliRunner().invoke(cli, ["sweep", "--spec", str(spec), "--grid", "T=0.015", "--out", str(tmp_path / "o2"), "--json"])
    assert again.exit_code == 0, again.output
    assert json.loads(again.output)["cells"] == 2


def test_shipped_sweep_files_are_valid():
    files = sorted((ROOT / "sweeps").glob("*.yaml"))
    assert len(files) >= 6
    cwd = os.getcwd()
    for path in files:
        definition, spec = load_sweep_file(path)
        assert Path(definition.case).resolve().is_file(), path
        assert spec.out and definition.refine, path
        for mark in definition.marks:
            assert mark["axis"] in [a.name for a in definition.axes]
    assert os.getcwd() == cwd


def test_shipped_sweeps_resolve_against_their_cases():
    # the scenario, plant and axes of every shipped sweep are accepted by its case
    for path in sorted((ROOT / "sweeps").glob("*.yaml")):
        definition, _ = load_sweep_file(path)
        case = load_case(definition.case)
        scenario = case.spec.scenarios[definition.scenario]
        assert (definition.plant or scenario.plant) in ("discrete", "zoh")
        targets = resolve_axes(case, definition.scenario, [a.name for a in definition.axes])
        assert len(targets) == len(definition.axes)
