"""Tests of dtctl.sim.output: CSV formatting and streaming, Parquet (issue 13 item 6)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dtctl.cli.main import cli
from dtctl.sim.output import csv_chunks, format_csv_rows

CASES = Path(__file__).resolve().parent.parent / "cases"


def _reference_csv(table: np.ndarray) -> str:
    """The former per-value formatter (csv.writer of repr / int / empty), the oracle of the text."""
    stream = io.StringIO()
    writer = csv.writer(stream, lineterminator="\n")
    for row in table:
        writer.writerow(["" if not np.isfinite(v) else repr(float(v)) if not float(v).is_integer() else int(v) for v in row])
    return stream.getvalue()


def _awkward_table() -> np.ndarray:
    rng = np.random.default_rng(13)
    table = rng.standard_normal((500, 6)) * 10.0 ** rng.integers(-300, 300, (500, 6))
    table[:, 0] = np.arange(500)
    table[::7, 1] = np.nan
    table[::11, 2] = np.inf
    table[::13, 3] = -np.inf
    table[::5, 4] = np.round(table[::5, 4])
    table[1:7, 5] = [1e300, -0.0, 5e-324, 2.0**60, -1e20, 0.1]
    return table


def test_vectorized_text_equals_the_former_formatter():
    table = _awkward_table()
    assert format_csv_rows(table) == _reference_csv(table)


def test_cells_round_trip_and_non_finite_cells_are_empty():
    table = _awkward_table()
    rows = list(csv.reader(io.StringIO(format_csv_rows(table))))
    back = np.array([[float(c) if c else np.nan for c in row] for row in rows])
    finite = np.isfinite(table)
    assert np.array_equal(back[finite], table[finite])  # repr is the shortest round-trip text
    assert np.isnan(back[~finite]).all()


def test_chunks_do_not_change_the_text():
    table = _awkward_table()
    header = ["k", "a", "b", "c", "d", "e"]
    whole = b"".join(csv_chunks(header, table, rows=len(table)))
    for rows in (1, 7, 64, 499):
        assert b"".join(csv_chunks(header, table, rows=rows)) == whole
    assert whole.decode().startswith("k,a,b,c,d,e\n")


def test_simulate_parquet_has_the_csv_columns_and_values(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    runner = CliRunner()
    args = ["simulate", str(CASES / "ch3-partial.yaml"), "--scenario", "adaptive", "--engine", "numpy", "--json"]
    done = runner.invoke(cli, [*args, "--out", str(tmp_path / "csv")])
    assert done.exit_code == 0, done.output
    done = runner.invoke(cli, [*args, "--out", str(tmp_path / "pq"), "--format", "parquet"])
    assert done.exit_code == 0, done.output
    with open(tmp_path / "csv" / "ch3-partial-adaptive.csv") as stream:
        rows = list(csv.reader(stream))
    table = pq.read_table(tmp_path / "pq" / "ch3-partial-adaptive.parquet")
    assert table.column_names == rows[0]
    assert table.column("k").type == "int64"
    for j, name in enumerate(rows[0]):
        from_csv = np.array([float(r[j]) if r[j] else np.nan for r in rows[1:]])
        from_parquet = np.array(table.column(name).to_pylist(), dtype=float)  # null -> nan
        np.testing.assert_array_equal(from_parquet, from_csv)
    assert json.loads((tmp_path / "pq" / "ch3-partial-adaptive.json").read_text())["scenario"] == "adaptive"
    assert not list((tmp_path / "pq").glob(".*.tmp"))
