"""The result store of a sweep: a manifest, one file per finished batch, one table.

Layout of the output folder ``DIR``::

    DIR/manifest.json          the sweep definition, progress, the column kinds
    DIR/chunks/chunk-000012.npz  the cells of batch 12 (written when it finishes)
    DIR/sweep.parquet          the merged table (sweep.csv when pyarrow is absent)

Every file is written to a temporary name in the same folder and renamed
(``os.replace``), so an interrupt never leaves a half-written file: at worst
the batches in flight are lost, and ``--resume`` runs only those.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import math
from pathlib import Path

import numpy as np

from dtctl.errors import CaseIssue
from dtctl.io import atomic_write_bytes
from dtctl.sweep.grid import SweepInputError, cell_values

IGNORED_ON_RESUME = ("case_file",)
"""Definition keys that may differ on resume (the same file reached by another path; its hash must match)."""

MANIFEST = "manifest.json"
CHUNKS = "chunks"
FORMAT_VERSION = 1


def parquet_available() -> bool:
    """Whether pyarrow can be imported (else the table is CSV)."""
    return importlib.util.find_spec("pyarrow") is not None


def _json_number(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class SweepStore:
    """The files of one sweep folder.

    Parameters
    ----------
    directory : str or Path
    table_format : str, optional
        ``parquet`` or ``csv`` (default: parquet when pyarrow is installed).
    """

    def __init__(self, directory, table_format: str | None = None):
        self.directory = Path(directory)
        if table_format is None:
            table_format = "parquet" if parquet_available() else "csv"
        if table_format not in ("parquet", "csv"):
            raise ValueError(f"table format must be parquet or csv, found {table_format!r}")
        self.table_format = table_format

    @property
    def manifest_path(self) -> Path:
        """``DIR/manifest.json``."""
        return self.directory / MANIFEST

    @property
    def table_path(self) -> Path:
        """``DIR/sweep.parquet`` or ``DIR/sweep.csv``."""
        return self.directory / f"sweep.{self.table_format}"

    def chunk_path(self, chunk: int) -> Path:
        """``DIR/chunks/chunk-NNNNNN.npz``."""
        return self.directory / CHUNKS / f"chunk-{chunk:06d}.npz"

    def read_manifest(self) -> dict | None:
        """The manifest, or None when the folder holds no sweep."""
        if not self.manifest_path.is_file():
            return None
        return json.loads(self.manifest_path.read_text(encoding="utf-8"))

    def write_manifest(self, manifest: dict) -> None:
        """Write the manifest atomically."""
        atomic_write_bytes(self.manifest_path, (json.dumps(manifest, indent=2) + "\n").encode("utf-8"))

    def start(self, definition: dict, columns, resume: bool) -> set:
        """Prepare the folder for a sweep; the batches already stored when resuming.

        Parameters
        ----------
        definition : dict
            ``SweepPlan.definition()``.
        columns : list of (name, kind)
            The metric columns.
        resume : bool
            Keep the stored batches of the same sweep (an error for a different one);
            otherwise start afresh (stored batches of this folder are removed).

        Returns
        -------
        set of int
            Batches already done.

        Raises
        ------
        SweepInputError
            When resuming a folder that holds a different sweep.
        """
        definition = json.loads(json.dumps(definition))  # the form it has once read back
        old = self.read_manifest()
        if resume and old is not None:
            before = old.get("definition") or {}
            differ = sorted(k for k in set(before) | set(definition) if k not in IGNORED_ON_RESUME and before.get(k) != definition.get(k))
            if old.get("format") != FORMAT_VERSION or differ:
                raise SweepInputError(
                    str(self.directory),
                    [CaseIssue("--resume", f"the folder holds a different sweep (differs in: {', '.join(differ) or 'format'}); use another --out or drop --resume")],
                )
            done = self.stored_chunks()
        else:
            for stale in (self.directory / CHUNKS).glob("chunk-*.npz"):
                stale.unlink()
            done = set()
        self.write_manifest({"format": FORMAT_VERSION, "definition": definition, "columns": [list(c) for c in columns], "complete": False})
        return done

    def stored_chunks(self) -> set:
        """Numbers of the batches whose files exist."""
        found = set()
        for path in (self.directory / CHUNKS).glob("chunk-*.npz"):
            stem = path.stem.split("-", 1)[1]
            if stem.isdigit():
                found.add(int(stem))
        return found

    def write_chunk(self, chunk: int, cells: np.ndarray, columns: dict) -> None:
        """Store the results of one batch.

        Parameters
        ----------
        chunk : int
        cells : ndarray of int, shape (C,)
        columns : dict
            Column name -> ndarray, shape (C,).
        """
        buffer = io.BytesIO()
        np.savez(buffer, cell=np.asarray(cells, dtype=np.int64), **{name: np.asarray(v) for name, v in columns.items()})
        atomic_write_bytes(self.chunk_path(chunk), buffer.getvalue())

    def read_chunk(self, chunk: int) -> dict:
        """The columns of a stored batch (with ``cell``)."""
        with np.load(self.chunk_path(chunk)) as data:
            return {name: data[name] for name in data.files}

    def merge(self, plan, columns) -> dict:
        """Every stored cell as one table, in cell order.

        Parameters
        ----------
        plan : SweepPlan
        columns : list of (name, kind)

        Returns
        -------
        dict
            ``cell``, one column per axis, then the metric columns; arrays of shape (N,).
        """
        parts = [self.read_chunk(chunk) for chunk in sorted(self.stored_chunks()) if chunk < plan.chunks]
        dtypes = {"int": np.int64, "bool": bool, "float": float}
        if parts:
            cells = np.concatenate([p["cell"] for p in parts])
            order = np.argsort(cells, kind="stable")
            cells = cells[order]
        else:
            cells, order = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        table = {"cell": cells}
        grid = cell_values(plan.axes, cells)
        for a, axis in enumerate(plan.axes):
            table[axis.name] = grid[:, a]
        for name, kind in columns:
            if parts:
                table[name] = np.concatenate([np.asarray(p[name], dtype=dtypes[kind]) for p in parts])[order]
            else:
                table[name] = np.zeros(0, dtype=dtypes[kind])
        return table

    def write_table(self, table: dict, metadata: dict) -> Path:
        """Write the merged table atomically (Parquet, or CSV without pyarrow).

        Parameters
        ----------
        table : dict
            Column name -> ndarray, all of one length.
        metadata : dict
            Stored in the Parquet schema metadata under ``dtctl.sweep`` (JSON).

        Returns
        -------
        Path
        """
        if self.table_format == "parquet":
            data = _parquet_bytes(table, metadata)
        else:
            data = _csv_bytes(table)
        atomic_write_bytes(self.table_path, data)
        return self.table_path


def _parquet_bytes(table: dict, metadata: dict) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrow = pa.table({name: pa.array(values) for name, values in table.items()})
    arrow = arrow.replace_schema_metadata({"dtctl.sweep": json.dumps(metadata, default=_json_number)})
    sink = io.BytesIO()
    pq.write_table(arrow, sink)
    return sink.getvalue()


def _csv_text(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    value = float(value)
    return repr(value) if math.isfinite(value) else ("" if math.isnan(value) else repr(value))


def _csv_bytes(table: dict) -> bytes:
    stream = io.StringIO()
    writer = csv.writer(stream, lineterminator="\n")
    names = list(table)
    writer.writerow(names)
    for row in zip(*(np.asarray(table[name]).tolist() for name in names)):
        writer.writerow([_csv_text(v) for v in row])
    return stream.getvalue().encode("utf-8")


def _csv_column(texts):
    if texts and all(t in ("true", "false") for t in texts):
        return np.array([t == "true" for t in texts], dtype=bool)
    if texts and all(t.lstrip("-").isdigit() for t in texts):
        return np.array([int(t) for t in texts], dtype=np.int64)
    return np.array([float(t) if t else math.nan for t in texts], dtype=float)


def read_table(path) -> dict:
    """Read a sweep table (``.parquet`` or ``.csv``) back into numpy columns.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        Column name -> ndarray.  CSV: floats round-trip exactly (written with
        ``repr``), an empty field is NaN, ``true``/``false`` are booleans.
    """
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        arrow = pq.read_table(path)
        return {name: arrow.column(name).to_numpy(zero_copy_only=False) for name in arrow.column_names}
    with path.open(newline="", encoding="utf-8") as stream:
        rows = list(csv.reader(stream))
    names, body = rows[0], rows[1:]
    return {name: _csv_column([row[i] for row in body]) for i, name in enumerate(names)}


LOCK_NAME = ".dtctl-sweep.lock"
"""The advisory lock file of a sweep folder (one writer at a time)."""


class FolderLock:
    """An exclusive advisory lock (``fcntl.flock``) on ``<folder>/.dtctl-sweep.lock``.

    The kernel releases it when the holder dies (``kill -9`` included), so a
    ``--resume`` after a crash takes it over; a second sweep while the first
    runs is refused with :class:`~dtctl.errors.FolderLockedError`.  Without
    ``fcntl`` (Windows) the lock is a no-op.

    Parameters
    ----------
    folder : str or Path
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd = None

    def __enter__(self):
        import os

        from dtctl.errors import FolderLockedError, OutputError

        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return self
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError("--out", f"cannot create the lock file {self.path}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            except OSError:
                holder = "unknown"
            os.close(fd)
            raise FolderLockedError(
                f"{self.folder} is being written by another dtctl sweep (pid {holder}; lock {self.path}); "
                "wait for it to finish, or give another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        import os

        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)  # releases the flock; the file stays (removing it would race a waiting writer)

