"""Run figures that render fast without losing what a reader sees (issue 13 item 7).

The envelope decimation keeps, in every pixel column, exactly the raw signal's
minimum and maximum; SVGs are byte-reproducible; a figure reused from a
:class:`~dtctl.report.figures.FigurePool` gives the bytes of a new one; a
figure too dense for SVG becomes a PNG.  Each test draws a handful of figures
(about a second in all).
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")


def _columns_of(x, x0, x1, columns):
    """The column of each sample as envelope() documents it, one Python float at a time (the last sample in the last column)."""
    return np.array([min(int((float(v) - x0) * columns / (x1 - x0)), columns - 1) for v in x])


@pytest.mark.parametrize("columns", [7, 100, 585])
def test_envelope_keeps_each_pixel_columns_min_and_max(columns):
    from dtctl.report.figures import envelope

    rng = np.random.default_rng(3)
    count = 20_000
    x = np.linspace(0.0, 7.3, count)
    values = np.sin(3 * x) + rng.normal(0.0, 0.05, count)
    values[[17, 4001, 12345]] = [9.0, -8.0, 30.0]  # one-sample spikes: a reader must see them
    kept = envelope(x, values, columns)
    assert np.all(np.diff(kept) > 0) and kept[0] == 0 and kept[-1] == count - 1
    assert len(kept) <= 2 * columns + 2  # fewer points: two per column at most, plus the ends
    raw_column, kept_column = _columns_of(x, x[0], x[-1], columns), _columns_of(x[kept], x[0], x[-1], columns)
    for column in range(columns):
        raw = values[raw_column == column]
        drawn = values[kept][kept_column == column]
        # exact equality: the decimated path passes through the very samples holding each column's extremes
        assert drawn.min() == raw.min() and drawn.max() == raw.max(), column
    assert {17, 4001, 12345} <= set(kept.tolist())


def test_envelope_keeps_gaps_and_leaves_short_signals_alone():
    from dtctl.report.figures import envelope

    x = np.arange(5000, dtype=float)
    values = np.cos(x / 300)
    values[2000:2600] = np.nan  # a gap the line must keep (it breaks there)
    kept = envelope(x, values, 50)
    assert np.any(np.isnan(values[kept]))
    finite = kept[np.isfinite(values[kept])]
    assert values[finite].max() == np.nanmax(values) and values[finite].min() == np.nanmin(values)
    assert np.array_equal(envelope(x[:90], values[:90], 50), np.arange(90))  # 90 <= 2 * 50 + 2: every sample
    assert np.array_equal(envelope(x[::-1], values, 50), np.arange(5000))  # x not increasing: no decimation


def _table(steps, seed=0, noise=0.0):
    rng = np.random.default_rng(seed)
    k = np.arange(steps + 1, dtype=float)
    t = 0.01 * k
    y = np.sin(t) + noise * rng.normal(size=k.size)
    return {"k": k, "t": t, "y": y, "y_m": np.sin(t), "e": y - np.sin(t), "eta1": np.cos(2 * t),
            "theta_hat_ML": 0.5 + 0.1 * np.exp(-t), "u": np.cos(t) + noise * rng.normal(size=k.size)}


def test_two_renders_of_a_figure_are_byte_identical():
    from dtctl.report.figures import eigenvalue_figure, scenario_figure
    from dtctl.report.html import Typesetter

    first = scenario_figure(_table(3000), "run", "s", truth={"ML": 0.4})
    assert first.startswith("<svg") and first == scenario_figure(_table(3000), "run", "s", truth={"ML": 0.4})
    assert eigenvalue_figure([[0.5, 0.1], [0.5, -0.1]]) == eigenvalue_figure([[0.5, 0.1], [0.5, -0.1]])
    assert "<dc:date>" not in first  # no date in the metadata
    fragment = r"x_{1}(k+1) = x_{1} + T x_{2}"
    first_typesetter = Typesetter()
    typeset = first_typesetter(fragment)
    assert typeset.startswith("<svg") and Typesetter()(fragment) == typeset  # typeset again from scratch: same bytes
    assert first_typesetter(fragment) is typeset  # met again: not typeset again


def test_a_reused_figure_gives_the_bytes_of_a_new_one():
    """A pool's figure after another run (other data, colours advanced, y limits set by a divergence) draws as new."""
    from dtctl.report.figures import FigurePool, scenario_figure

    fresh = scenario_figure(_table(2500, seed=1), "A", "s", truth={"ML": 0.4})
    with FigurePool() as pool:
        other = scenario_figure(_table(2500, seed=2, noise=0.01), "B", "s", truth={"ML": 0.7}, unstable_at=1200, pool=pool)
        again = scenario_figure(_table(2500, seed=1), "A", "s", truth={"ML": 0.4}, pool=pool)
    assert "diverged at k = 1200" in other and "diverged" not in again
    assert again == fresh


def test_a_dense_figure_is_a_png_and_a_smooth_long_one_stays_svg():
    from dtctl.report.figures import SVG_MAX_BYTES, scenario_figure

    smooth = scenario_figure(_table(50_000), "smooth", "s")
    assert smooth.startswith("<svg") and len(smooth) <= SVG_MAX_BYTES  # 50,000 samples, two points per column at most
    noisy = _table(50_000, noise=1.0)
    noisy.update({f"eta{i}": noisy["u"] + i for i in range(2, 7)})  # six noisy internal states: about 7000 drawn points
    dense = scenario_figure(noisy, "dense", "s")
    assert dense.startswith('<img alt="dense" src="data:image/png;base64,')
