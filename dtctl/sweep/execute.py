"""The sweep loop: run the batches not yet stored, store each as it finishes, merge.

Ctrl-C (KeyboardInterrupt, also raised by an ``on_chunk`` callback in the
tests) stops the runner, keeps every finished batch, writes the table of the
cells done so far and raises :class:`SweepInterrupted`; ``resume=True`` then
runs only the missing batches and merges them with the stored ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from dtctl import __version__
from dtctl.errors import DtctlError
from dtctl.sweep.runners import SerialRunner
from dtctl.sweep.store import SweepStore
from dtctl.sweep.worker import metric_columns, run_chunk


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep run produced.

    Attributes
    ----------
    plan : SweepPlan
    table : dict
        Column name -> ndarray (the cells stored, in cell order).
    table_path : Path
    complete : bool
        Every cell of the grid is in the table.
    cells_done : int
    cells_total : int
    cells_computed : int
        Cells run by this call (the others were stored by an earlier run).
    seconds : float
        Wall time of this call's runs.
    runner : str
        How it ran (``1 process``, ``2 processes``, ``dask, 2 workers at ...``).
    """

    plan: object
    table: dict
    table_path: Path
    complete: bool
    cells_done: int
    cells_total: int
    cells_computed: int
    seconds: float
    runner: str


class SweepInterrupted(DtctlError):
    """The sweep was interrupted; the finished batches are stored (``outcome``).

    Parameters
    ----------
    outcome : SweepOutcome
    """

    def __init__(self, outcome: SweepOutcome):
        self.outcome = outcome
        super().__init__(f"interrupted: {outcome.cells_done} of {outcome.cells_total} cells stored in {outcome.table_path.parent}; run again with --resume to finish")


def table_metadata(plan, complete: bool) -> dict:
    """What the table file carries about its sweep (Parquet schema metadata).

    Parameters
    ----------
    plan : SweepPlan
    complete : bool
    """
    return {"dtctl": __version__, "complete": complete, **plan.definition()}


def run_sweep(plan, out, *, runner=None, resume: bool = False, progress=None, on_chunk=None, table_format: str | None = None) -> SweepOutcome:
    """Run every cell of ``plan`` not yet stored in ``out``; write the table.

    Parameters
    ----------
    plan : SweepPlan
    out : str or Path
        The sweep folder (created).
    runner : SerialRunner, ProcessRunner or DaskRunner, optional
        An entered runner (``with runner: run_sweep(...)``); default: this process.
        After an interrupt, leaving the runner's context stops its workers.
    resume : bool
        Keep the batches already stored in ``out`` by the same sweep.
    progress : callable, optional
        ``progress(cells_done, cells_total)`` after each batch (and once at the start).
    on_chunk : callable, optional
        ``on_chunk(chunk)`` after batch ``chunk`` is stored.
    table_format : str, optional
        ``parquet`` or ``csv`` (default: parquet when pyarrow is installed).

    Returns
    -------
    SweepOutcome

    Raises
    ------
    SweepInterrupted
        After an interrupt, once the finished batches and the partial table are written.
    """
    runner = runner or SerialRunner()
    store = SweepStore(out, table_format)
    columns = metric_columns(plan.output_names)
    done = {c for c in store.start(plan.definition(), columns, resume) if c < plan.chunks}
    pending = [c for c in range(plan.chunks) if c not in done]
    cells_done = sum(len(plan.chunk_cells(c)) for c in done)
    computed = 0
    if progress is not None:
        progress(cells_done, plan.cells)
    interrupted = False
    start = time.perf_counter()
    try:
        results = runner.map(run_chunk, plan, [(c,) for c in pending])
        try:
            for chunk, values in results:
                cells = plan.chunk_cells(chunk)
                store.write_chunk(chunk, cells, values)
                cells_done += len(cells)
                computed += len(cells)
                if progress is not None:
                    progress(cells_done, plan.cells)
                if on_chunk is not None:
                    on_chunk(chunk)
        finally:
            results.close()
    except KeyboardInterrupt:
        interrupted = True
    seconds = time.perf_counter() - start
    table = store.merge(plan, columns)
    complete = len(table["cell"]) == plan.cells
    path = store.write_table(table, table_metadata(plan, complete))
    manifest = store.read_manifest()
    manifest.update({"complete": complete, "cells": plan.cells, "cells_done": len(table["cell"]), "table": path.name})
    store.write_manifest(manifest)
    outcome = SweepOutcome(
        plan=plan, table=table, table_path=path, complete=complete, cells_done=len(table["cell"]), cells_total=plan.cells,
        cells_computed=computed, seconds=seconds, runner=getattr(runner, "description", type(runner).__name__),
    )
    if interrupted:
        raise SweepInterrupted(outcome)
    return outcome
