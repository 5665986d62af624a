"""``dtctl.api.sweep``: the library call of ``dtctl sweep``, with the engine and the batch size."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CASES

from dtctl import api
from dtctl.sweep.api import run_definition
from dtctl.sweep.grid import parse_grid
from dtctl.sweep.plan import SweepDefinition

GRID = ("beta1=1.25,1.5,2.0",)


def test_api_sweep_passes_engine_and_batch_and_makes_the_cli_table(tmp_path):
    """The report records the requested engine and batch, and the table is the one run_definition makes."""
    report = api.sweep(CASES / "flexlink.yaml", "fig4.8-discrete", GRID, tmp_path / "api", steps=60, engine="numpy", batch=2)
    summary = report.to_dict()
    assert summary["engine"] == "numpy" and summary["batch"] == 2
    definition = SweepDefinition(str(CASES / "flexlink.yaml"), "fig4.8-discrete", tuple(parse_grid(g) for g in GRID),
                                 steps=60, engine="numpy", batch=3)
    direct = run_definition(definition, tmp_path / "direct")
    assert direct.to_dict()["batch"] == 3
    mine, theirs = report.outcome.table, direct.outcome.table
    assert list(mine) == list(theirs)
    for name in mine:  # another batch size, the same per-cell arithmetic: equal bit for bit
        a, b = np.asarray(mine[name]), np.asarray(theirs[name])
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name


def test_api_sweep_refuses_an_unknown_engine(tmp_path):
    with pytest.raises(ValueError, match="unknown engine 'gpu'"):
        api.sweep(CASES / "flexlink.yaml", "fig4.8-discrete", GRID, tmp_path / "x", steps=10, engine="gpu")
