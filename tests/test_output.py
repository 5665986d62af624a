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


def test_parquet_streamed_into_the_file_reads_back_as_the_table(tmp_path):
    """write_parquet into the atomic file (no in-memory copy) holds what parquet_bytes holds: the same values."""
    pq = pytest.importorskip("pyarrow.parquet")
    from dtctl.io import atomic_write_with
    from dtctl.sim.output import parquet_bytes, write_parquet

    table = _awkward_table()
    header = ["k", "a", "b", "c", "d", "e"]
    target = tmp_path / "signals.parquet"
    atomic_write_with(target, lambda stream: write_parquet(stream, header, np.asfortranarray(table)))
    streamed = pq.read_table(target)
    in_memory = pq.read_table(io.BytesIO(parquet_bytes(header, table)))
    assert streamed.equals(in_memory)
    import pyarrow as pa

    pa_buffer = pa.BufferOutputStream()
    write_parquet(pa_buffer, header, [table[:, j] for j in range(table.shape[1])])  # the columns, no table (write_scenario)
    as_columns = pq.read_table(io.BytesIO(pa_buffer.getvalue().to_pybytes()))
    assert as_columns.equals(in_memory)
    assert streamed.column("k").to_pylist() == list(range(500))  # int64, not float
    for j, name in enumerate(header[1:], start=1):
        values = streamed.column(name).to_numpy(zero_copy_only=False)  # nulls come back as NaN
        finite = np.isfinite(table[:, j])
        assert np.array_equal(np.isnan(values), ~finite)  # null exactly where the CSV cell is empty
        assert np.array_equal(values[finite].view(np.int64), table[finite, j].view(np.int64))  # bit for bit (-0.0 too)


def test_a_failing_stream_writer_leaves_the_old_file_and_no_temporary(tmp_path):
    from dtctl.io import atomic_write_with

    target = tmp_path / "signals.parquet"
    target.write_bytes(b"old")

    def failing(stream):
        stream.write(b"PAR1 half")
        raise RuntimeError("encoder failed")

    with pytest.raises(RuntimeError, match="encoder failed"):
        atomic_write_with(target, failing)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["signals.parquet"]


def test_signal_table_columns_are_views_in_the_csv_column_order():
    """signal_table is column-major (the writers take columns without copying) and keeps csv_columns' order."""
    from types import SimpleNamespace

    from dtctl.sim.output import csv_columns, signal_table

    K, rng = 9, np.random.default_rng(5)
    tr = SimpleNamespace(y=rng.standard_normal((K, 1)), y_m=rng.standard_normal((K, 1)), u=rng.standard_normal((K, 1)),
                         x=rng.standard_normal((K, 1, 2)), theta=rng.standard_normal((K, 1, 1)), outputs=rng.standard_normal((K, 1, 1)))
    result = SimpleNamespace(batch=SimpleNamespace(trajectories=tr), spec=SimpleNamespace(period=np.array([0.25])),
                             state_names=("x1", "x2"), theta_names=("b",), output_names=("z",), eta_trajectory=None)
    table = signal_table(result)
    header = csv_columns(result)
    assert header == ["k", "t", "y", "y_m", "e", "u", "x1", "x2", "theta_hat_b", "z", "e_z"]
    assert table.shape == (K, len(header)) and table.flags.f_contiguous
    column = dict(zip(header, table.T))
    assert np.array_equal(column["k"], np.arange(K)) and np.array_equal(column["t"], 0.25 * np.arange(K))
    assert np.array_equal(column["e"], tr.y[:, 0] - tr.y_m[:, 0]) and np.array_equal(column["x2"], tr.x[:, 0, 1])
    assert np.array_equal(column["e_z"], tr.outputs[:, 0, 0] - tr.y_m[:, 0])
