"""`dtctl report`: self-contained HTML, made from the shared results, and looked at by a real browser when one is installed."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CASES

from dtctl.cli.main import cli


@pytest.fixture(scope="module")
def report_run(tmp_path_factory):
    """(folder, stderr) of a two-case report, run on the CPUs available (two worker tasks here)."""
    out = tmp_path_factory.mktemp("reports")
    result = CliRunner().invoke(
        cli, ["report", str(CASES / "flexlink.yaml"), str(CASES / "ch3-partial.yaml"), "--scenario", "fig4.5", "--scenario", "adaptive", "--out", str(out),
              "--jobs", "2"]
    )
    assert result.exit_code == 0, result.output
    return out, result.stderr


@pytest.fixture(scope="module")
def reports(report_run):
    return report_run[0]


def test_progress_lines_on_stderr(report_run):
    """One line per case analysed and per worker task, counted up to the total; the HTML paths stay on stdout."""
    lines = report_run[1].splitlines()
    found = [re.fullmatch(r"dtctl report \[ *(\d+)/(\d+), +([\d.]+) s\] (\S+): (.*)", line) for line in lines]
    assert all(found), lines
    assert [int(m.group(1)) for m in found] == list(range(1, len(found) + 1))
    assert {int(m.group(2)) for m in found} == {len(found)} == {4}  # 2 cases + 1 task each (one scenario per case)
    seconds = [float(m.group(3)) for m in found]
    assert seconds == sorted(seconds)
    said = {(m.group(4), m.group(5).split(" (")[0]) for m in found}
    assert said == {("flexlink", "analyses"), ("ch3-partial", "analyses"), ("flexlink", "runs fig4.5"), ("ch3-partial", "runs adaptive")}


def test_index_and_case_files(reports):
    index = (reports / "index.html").read_text()
    assert 'href="flexlink.html"' in index and 'href="ch3-partial.html"' in index
    assert "relative degree 2; minimum phase; 1/1 runs stable" in index
    # only the checks of the scenarios run (and the analysis quantities) are evaluated
    assert "flexlink</a></td><td>relative degree 2; minimum phase; 1/1 runs stable; published checks: 5/5 hold, 2 expected to differ" in index
    assert "ch3-partial</a></td><td>relative degree 2; minimum phase; 1/1 runs stable; published checks: 6/6 hold, 1 expected to differ" in index


def test_published_checks_table_and_figures_beside_dtctls(reports):
    text = (reports / "flexlink.html").read_text()
    assert "Published figures: checks" in text
    for label in ("T_upper", "beta1_upper", "fig4.5: stable", "fig4.5: max_input"):
        assert f"<td>{label}</td>" in text, label
    assert "not evaluated" in text  # the checks of scenarios not run (fig4.4 ...) are listed as such
    assert "7.158 [18.2609]" in text  # Table 4.1's max |u| beside dtctl's, marked as differing
    assert "differs (expected)" in text and "FAILS" not in text


def test_attraction_drawn_over_the_simulated_basin(reports):
    for name, extent in (("ch3-partial", "eta1: 4.9996"), ("flexlink", "eta1: 0.2588")):
        text = (reports / f"{name}.html").read_text()
        assert "Certified region of attraction of the zero dynamics" in text
        assert extent in text and "0 did not converge" in text
        assert "Certified region of attraction over the simulated basin" in text  # the figure's title


def test_model_typeset_and_lyapunov_quantities(reports):
    text = (reports / "flexlink.html").read_text()
    model = text[text.index("<h2>Model</h2>"):text.index("<h2>Analysis</h2>")]
    assert model.count("<svg") >= 15  # definitions, M, F, G, y and yt, each typeset by mathtext
    assert "lambda_min(Q), ||Lambda||" in text and "a1 = 2.26875" in text
    for key in ("dtctl", "sha256", "command", "seed", "date"):
        assert f"<th>{key}</th>" in text


def test_interval_figure_of_a_one_dimensional_certificate():
    import sympy as sp

    from dtctl.numeric.attraction import certify_map
    from dtctl.report.figures import attraction_figure

    x = sp.Symbol("x")
    result = certify_map([sp.Rational(1, 2) * x + x**2], [x])  # |x| < 0.5 (basin (-1, 0.5))
    svg = attraction_figure(result.to_dict(), result.basin)
    assert svg.startswith("<svg") and "certified |x| &lt;= 0.5" in svg  # 0.49997 to 4 digits


def test_runs_in_worker_processes_equal_the_runs_in_this_one():
    from dtctl.case.loader import load_case
    from dtctl.report.collect import collect, collect_many

    case = load_case(CASES / "ch3-partial.yaml")
    here = collect(case, ["adaptive", "nominal"], attraction=False)
    steps = []
    (pooled,) = collect_many([case], ["adaptive", "nominal"], attraction=False, jobs=2, progress=lambda *step: steps.append(step))
    assert pooled.runs == here.runs
    assert [done for done, _, _ in steps] == [1, 2, 3] and {total for _, total, _ in steps} == {3}  # two tasks, one analysis
    assert sorted(what.split(" (")[0] for _, _, what in steps) == ["ch3-partial: analyses", "ch3-partial: runs adaptive",
                                                                   "ch3-partial: runs nominal"]
    assert set(pooled.run_figures) == {"adaptive", "nominal"}
    for name in here.signals:
        for column, values in here.signals[name].items():
            np.testing.assert_array_equal(pooled.signals[name][column], values, err_msg=column)  # NaN == NaN here


def test_report_is_self_contained(reports):
    for page in reports.glob("*.html"):
        text = page.read_text()
        # no external resource: no src/href to a network address, no @import, no script from elsewhere
        assert not re.search(r'(src|href)\s*=\s*"(https?:)?//', text), page
        assert "@import" not in text
        assert "<script" not in text


def test_flexlink_report_has_the_panels_the_region_and_the_published_figures(reports):
    text = (reports / "flexlink.html").read_text()
    assert text.count("<svg") >= 3  # eigenvalues, (beta1, T) region, Fig 4.4-style panels
    assert "thesis T &lt; 0.0229" in text or "thesis T < 0.0229" in text
    assert "Jury conditions" in text
    assert "fig4.5" in text
    assert "How this report was made" in text and "sha256" in text


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.mark.skipif(_chromium() is None, reason="no Chromium on this machine (.ci/run installs Debian's chromium)")
def test_headless_chromium_renders_the_report(reports, tmp_path):
    """A real browser: no console error, figures with a non-zero size, no network request.

    Chromium runs with every network feature off and a proxy that points nowhere, so any
    request the page made would fail and show in the log as a net:: error.
    """
    shot = tmp_path / "flexlink.png"
    page = reports / "flexlink.html"
    args = [
        _chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}", "--proxy-server=127.0.0.1:9", "--enable-logging=stderr", "--v=0",
        "--window-size=1200,3000", f"--screenshot={shot}", page.as_uri(),
    ]
    done = subprocess.run(args, check=False, capture_output=True, text=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 10_000, done.stderr[-2000:]
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    inked = (pixels.min(axis=2) < 0.9).mean()
    assert inked > 0.02, f"the screenshot is nearly blank ({inked:.3%} inked)"
    log = done.stderr
    assert "net::ERR" not in log, log[-2000:]
    assert "Uncaught" not in log and "CONSOLE(" not in log.replace("CONSOLE(0)", ""), log[-2000:]
    # figure sizes: the width/height of every inline SVG in the DOM Chromium built
    # (attributes, not a layout measurement: a check of what the browser was given)
    dump = subprocess.run(
        args[:-2] + ["--dump-dom", page.as_uri()], check=False, capture_output=True, text=True, timeout=120
    ).stdout
    svgs = re.findall(r'<svg[^>]*width="([0-9.]+)pt"[^>]*height="([0-9.]+)pt"', dump)
    assert len(svgs) >= 3 and all(float(w) > 0 and float(h) > 0 for w, h in svgs)


def test_progress_in_this_process_is_one_step_per_case():
    from dtctl.case.loader import load_case
    from dtctl.report.collect import collect_many

    steps = []
    collect_many([load_case(CASES / "ch3-partial.yaml")], ["adaptive"], attraction=False, jobs=1, progress=lambda *step: steps.append(step))
    assert steps == [(1, 1, "ch3-partial: analyses and 1 run")]
