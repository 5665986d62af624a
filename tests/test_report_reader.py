"""Reports as a reader wants them: rounded numbers, results.json, an index of the folder,
units on the axes, true values on the estimate panels, diverged runs clipped and marked."""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")


def test_numbers_are_rounded_to_their_meaning():
    from dtctl.report.numbers import format_number

    assert format_number(0.8 * 0.8) == "0.64"           # 0.6400000000000001 in repr
    assert format_number(0.1 + 0.2) == "0.3"
    assert format_number(1.0) == "1"
    assert format_number(0.0229, 4) == "0.0229"
    assert format_number(123456.789, 4) == "1.235e5"
    assert format_number(None) == "-" and format_number(True) == "yes"
    assert format_number(complex(0.99838144, -0.03401021), 5) == "0.99838 - 0.03401j"
    assert format_number([0.5, 1e-12]) == "[0.5, 1e-12]"


def _table(steps=60, blow_up_at=None):
    k = np.arange(steps + 1, dtype=float)
    y = 0.1 * np.sin(k / 5)
    if blow_up_at is not None:
        y[blow_up_at - 5:blow_up_at + 1] = 10.0 ** np.arange(1, 7)
        y[blow_up_at + 1:] = np.nan
    return {"k": k, "t": k * 0.01, "y": y, "y_m": 0.1 * np.sin(k / 5), "e": y - 0.1 * np.sin(k / 5),
            "u": np.cos(k / 7), "x1": y, "theta_hat_ML": 0.1 + 0.4 * (1 - np.exp(-k / 10))}


def test_run_panels_show_units_true_values_and_the_divergence_step():
    from dtctl.report.figures import scenario_figure

    svg = scenario_figure(_table(blow_up_at=40), "t", "s", units={"y": "rad", "u": "N m"}, truth={"ML": 0.5}, unstable_at=40)
    assert "output y [rad]" in svg and "input u [N m]" in svg
    assert "ML true = 0.5" in svg
    assert "diverged at k = 40" in svg


def test_diverged_axes_are_scaled_to_what_happened_before():
    from matplotlib import pyplot

    from dtctl.report.figures import _sensible_limits

    values = _table(blow_up_at=40)["y"][:41]
    figure, axis = pyplot.subplots()
    axis.plot(values)
    _sensible_limits(axis, [values])
    low, high = axis.get_ylim()
    # the scale is set by the first half (|y| <= 0.1): 20 x its 90th percentile, not the 1e6 blow-up
    assert high < 3.0 and low > -3.0
    pyplot.close(figure)


@pytest.fixture(scope="module")
def two_reports(tmp_path_factory):
    from dtctl import load_case
    from dtctl.report.collect import collect
    from dtctl.report.html import write_reports
    from dtctl.templates import case_template

    out = tmp_path_factory.mktemp("reports")
    paths = []
    for kind, name in (("io", "first-case"), ("discrete", "second-case")):
        text = case_template(kind, name).replace("steps: 200", "steps: 60")
        path = out / f"{name}.yaml"
        path.write_text(text)
        paths.append(path)
    # two separate report runs into the same folder
    write_reports([collect(load_case(paths[0]), attraction=False)], out)
    written = write_reports([collect(load_case(paths[1]), attraction=False)], out)
    return out, written


def test_index_lists_every_report_in_the_folder(two_reports):
    out, _ = two_reports
    index = (out / "index.html").read_text()
    assert 'href="first-case.html"' in index and 'href="second-case.html"' in index


def test_results_json_beside_each_report(two_reports):
    out, written = two_reports
    assert out / "second-case.results.json" in written
    document = json.loads((out / "first-case.results.json").read_text())
    assert document["report"] == "first-case.html"
    assert document["analysis"]["relative_degree"] == 1
    assert set(document["runs"]) == {"direct"}
    assert document["runs"]["direct"]["stable"] is True
    html = (out / "first-case.html").read_text()
    assert "first-case.results.json" in html
    assert "0.6400000000000001" not in html
    assert "Lyapunov equation" in html  # the gloss beside eq 2.25
