"""Results as data: DataFrame and python-control TimeResponseData of a run.

The oracle for the signal values is the run's own trajectory arrays and the
metrics computed by the engine; the columns must be those the CSV documents.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from tests.conftest import analysis, loaded


@lru_cache(maxsize=None)
def _run():
    from dtctl import simulate

    return simulate(loaded("ch3-partial"), "adaptive", analysis=analysis("ch3-partial"), engine="numpy")


def test_dataframe_columns_integer_k_and_values():
    pandas = pytest.importorskip("pandas")
    from dtctl.sim.output import csv_columns

    run = _run()
    frame = run.to_dataframe()
    assert isinstance(frame, pandas.DataFrame)
    assert list(frame.columns) == csv_columns(run)
    assert frame["k"].dtype == np.int64
    assert frame["k"].tolist() == list(range(run.spec.steps + 1))
    tr = run.batch.trajectories
    np.testing.assert_array_equal(frame["y"].to_numpy(), tr.y[:, 0])
    np.testing.assert_array_equal(frame["e"].to_numpy(), tr.y[:, 0] - tr.y_m[:, 0])
    # the engine's metric and the table agree: max |e| over the run
    assert np.nanmax(np.abs(frame["e"].to_numpy())) == pytest.approx(run.run_dict()["max_error"], rel=1e-12)
    assert frame.attrs["metrics"]["stable"] is True


def test_time_response_plots_with_python_control():
    import control
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    run = _run()
    response = run.to_response(case=loaded("ch3-partial"))
    assert isinstance(response, control.TimeResponseData)
    assert response.output_labels[:3] == ["y", "y_m", "e"]
    assert response.state_labels == ["x1", "x2", "x3", "x4"]
    assert response.k.dtype == np.int64 and response.k[-1] == run.spec.steps
    np.testing.assert_allclose(response.time, response.k * 1.0)
    assert response.params == {"theta1": 0.01, "theta2": 0.05, "theta3": 0.1, "theta4": 0.15}
    plot = control.time_response_plot(response)
    assert len(plot.lines.ravel()) >= 3
    pyplot.close("all")


def test_top_level_api_is_lazy_and_complete():
    import subprocess
    import sys

    code = (
        "import sys, dtctl; heavy = [m for m in ('sympy', 'control', 'numba', 'matplotlib', 'cvxpy') if m in sys.modules];"
        "print(heavy); from dtctl import load_case, analyze, simulate, sweep; print(callable(sweep))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]"
    assert out[1] == "True"
