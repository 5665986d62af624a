"""Writing simulation results: a CSV of every signal and a metrics JSON per scenario, atomically."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from dtctl.io import atomic_write_bytes, atomic_write_chunks, atomic_write_text, atomic_write_with  # noqa: F401 - the writers live in dtctl.io


def csv_columns(result) -> list[str]:
    """The CSV header of a scenario result (documented in the README)."""
    columns = ["k", "t", "y", "y_m", "e", "u", *result.state_names]
    columns += [f"theta_hat_{name}" for name in result.theta_names]
    for name in result.output_names:
        columns += [name, f"e_{name}"]
    if result.eta_trajectory is not None:
        columns += [f"eta{i + 1}" for i in range(result.eta_trajectory.shape[2])]
    if getattr(result.batch.trajectories, "x_hat", None) is not None:  # issue 15: the observer's estimate
        columns += [f"{name}_hat" for name in result.state_names]
    return columns


def signal_columns(result, run: int = 0) -> list[np.ndarray]:
    """Every signal of one run as a list of 1-D arrays (length K+1), in the order of :func:`csv_columns`.

    Views of the trajectories where they are one already (``y``, ``u``, ...), new arrays for
    ``k``, ``t`` and the errors: what the Parquet writer takes without building a table.
    """
    tr = result.batch.trajectories
    K = tr.y.shape[0]
    every = max(int(getattr(result.spec, "record", 1)), 1)  # decimated recording: the rows are k = 0, N, 2N, ...
    k = np.arange(K, dtype=float) * every
    parts = [k, k * result.spec.period[run], tr.y[:, run], tr.y_m[:, run], tr.y[:, run] - tr.y_m[:, run], tr.u[:, run]]
    parts += [tr.x[:, run, i] for i in range(tr.x.shape[2])]
    parts += [tr.theta[:, run, i] for i in range(tr.theta.shape[2])]
    for i in range(tr.outputs.shape[2]):
        parts += [tr.outputs[:, run, i], tr.outputs[:, run, i] - tr.y_m[:, run]]
    if result.eta_trajectory is not None:
        parts += [result.eta_trajectory[:, run, i] for i in range(result.eta_trajectory.shape[2])]
    if getattr(tr, "x_hat", None) is not None:
        parts += [tr.x_hat[:, run, i] for i in range(tr.x_hat.shape[2])]
    return parts


def signal_table(result, run: int = 0) -> np.ndarray:
    """Every signal of one run as a (K+1, columns) array, in the order of :func:`csv_columns`.

    The array is column-major (Fortran order): the writers read it column by column, and a
    column is then a view, not a copy (a 200,000-step run has 16 columns of 1.6 MB each).
    """
    return _column_major(signal_columns(result, run))


def _column_major(columns: list[np.ndarray]) -> np.ndarray:
    """The (K, len(columns)) Fortran-ordered float array of equal-length 1-D columns."""
    table = np.empty((len(columns[0]) if columns else 0, len(columns)), order="F")
    for j, column in enumerate(columns):
        table[:, j] = column
    return table


CHUNK_ROWS = 4096
"""Rows formatted and written at a time (bounded memory for the text, whatever the horizon).

About 2 KiB of Python strings a row while a chunk is formatted (16 columns of ``repr``): 4096 rows
keep that near 9 MiB, where 16,384 took 30 MiB, at the same speed (docs/speed.md, "Long runs in
bounded memory", session 7)."""

SIGNAL_FORMATS = ("csv", "parquet")
"""The formats :func:`write_scenario` writes the signals in."""


def _column_text(column: np.ndarray) -> list[str]:
    """The CSV cells of one column: ``repr`` of a float, an integer without ``.0``, empty if not finite.

    Identical to the former per-value formatting (``repr(float(v))``,
    ``int(v)`` for integer values, ``""`` for NaN and infinities), at the cost
    of one ``repr`` per value instead of several numpy scalar operations.
    """
    values = column.tolist()
    cells = list(map(repr, values))
    finite = np.isfinite(column)
    for index in np.flatnonzero(~finite):
        cells[index] = ""
    with np.errstate(invalid="ignore"):
        integral = finite & (column == np.floor(column))
    for index in np.flatnonzero(integral):
        cells[index] = str(int(values[index]))
    return cells


def format_csv_rows(table: np.ndarray) -> str:
    """The CSV lines (each ending in a newline) of the rows of ``table``.

    Parameters
    ----------
    table : ndarray, shape (rows, columns)

    Returns
    -------
    str
    """
    if table.shape[0] == 0:
        return ""
    columns = [_column_text(np.ascontiguousarray(table[:, j], dtype=float)) for j in range(table.shape[1])]
    return "\n".join(map(",".join, zip(*columns))) + "\n"


def csv_chunks(header: list[str], table: np.ndarray, rows: int = CHUNK_ROWS):
    """The CSV text of ``header`` and ``table`` as UTF-8 chunks of at most ``rows`` rows.

    Parameters
    ----------
    header : list of str
        Column names (quoted by the csv module where needed).
    table : ndarray, shape (K, len(header))
    rows : int
        Rows per chunk.

    Yields
    ------
    bytes
    """
    import io

    line = io.StringIO()
    csv.writer(line, lineterminator="\n").writerow(header)
    yield line.getvalue().encode("utf-8")
    for start in range(0, table.shape[0], rows):
        yield format_csv_rows(table[start:start + rows]).encode("utf-8")


def parquet_bytes(header: list[str], table: np.ndarray) -> bytes:
    """The signals as a Parquet file (pyarrow): ``k`` int64, the others float64, null where not finite.

    The bytes of what :func:`write_parquet` writes into a file.

    Parameters
    ----------
    header : list of str
    table : ndarray, shape (K, len(header))

    Returns
    -------
    bytes

    Raises
    ------
    ImportError
        When pyarrow is not installed.
    """
    import pyarrow as pa

    sink = pa.BufferOutputStream()
    write_parquet(sink, header, table)
    return sink.getvalue().to_pybytes()


def write_parquet(stream, header: list[str], table) -> None:
    """Write the signals into ``stream`` as Parquet: ``k`` int64, the others float64, null where not finite.

    Parameters
    ----------
    stream : binary file object or pyarrow output stream
        Written directly (no copy of the file in memory).
    header : list of str
    table : ndarray, shape (K, len(header)), or list of len(header) arrays of shape (K,)
        The signals, as a table or as its columns (:func:`signal_columns`: no table built).

    Raises
    ------
    ImportError
        When pyarrow is not installed.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = table if isinstance(table, list) else [table[:, j] for j in range(table.shape[1])]
    arrays = []
    for name, values in zip(header, columns, strict=True):
        column = np.ascontiguousarray(values, dtype=float)  # a view when it is one already
        if name == "k":
            arrays.append(pa.array(column.astype(np.int64)))
            continue
        finite = np.isfinite(column)
        arrays.append(pa.array(column) if finite.all() else pa.array(column, mask=~finite))  # no bitmap without a null
    # no dictionary pages: float signals rarely repeat, and trying costs more than the write; no compression
    # and no statistics: the signals of a 200,000-step run are 16 % smaller with snappy, but the write
    # takes 2-3x the CPU, more than the kernel's run itself (docs/speed.md, "Output")
    pq.write_table(pa.Table.from_arrays(arrays, names=list(header)), stream, use_dictionary=False, compression="none",
                   write_statistics=False)


def write_scenario(result, directory: Path, case_name: str, signal_format: str = "csv") -> tuple[Path, Path]:
    """Write ``<case>-<scenario>.csv`` (or ``.parquet``) and ``<case>-<scenario>.json`` into ``directory``.

    The CSV is formatted column by column and streamed in chunks of
    :data:`CHUNK_ROWS` rows to a temporary file renamed at the end.

    Parameters
    ----------
    result : ScenarioResult
        A recorded run (B = 1).
    directory : Path
        Created if absent.
    case_name : str
    signal_format : {"csv", "parquet"}
        ``parquet`` needs pyarrow; same columns, non-finite values as nulls.

    Returns
    -------
    signals_path, json_path : Path
    """
    columns = signal_columns(result)
    signals = columns if signal_format == "parquet" else _column_major(columns)  # Parquet takes the columns as they are
    return write_signals_and_metrics(directory, case_name, result.name, csv_columns(result), signals, result.run_dict(), signal_format)


def write_signals_and_metrics(directory: Path, case_name: str, scenario: str, header: list, table: np.ndarray, metrics: dict,
                              signal_format: str = "csv") -> tuple[Path, Path]:
    """Write ``<case>-<scenario>.<format>`` (the signals) and ``<case>-<scenario>.json`` (the metrics), atomically.

    Shared by one input (:func:`write_scenario`) and several
    (:func:`dtctl.sim.mimo_scenario.write_mimo_scenario`).

    Parameters
    ----------
    directory : Path
    case_name, scenario : str
    header : list of str
    table : ndarray, shape (K, len(header)), or list of len(header) columns (Parquet only)
    metrics : dict
        The run's ``simulate --json`` entry.
    signal_format : {"csv", "parquet"}

    Returns
    -------
    signals_path, json_path : Path
    """
    if signal_format not in SIGNAL_FORMATS:
        raise ValueError(f"signal_format must be one of {SIGNAL_FORMATS}, got {signal_format!r}")
    directory = Path(directory)
    stem = f"{case_name}-{scenario}"
    signals_path = directory / f"{stem}.{signal_format}"
    json_path = directory / f"{stem}.json"
    if signal_format == "parquet":
        atomic_write_with(signals_path, lambda stream: write_parquet(stream, header, table))
    else:
        atomic_write_chunks(signals_path, csv_chunks(header, table))
    atomic_write_text(json_path, json.dumps({"case": case_name, "scenario": scenario, **metrics}, indent=2) + "\n")
    return signals_path, json_path

