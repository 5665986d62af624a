"""Writing simulation results: a CSV of every signal and a metrics JSON per scenario, atomically."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from dtctl.io import atomic_write_bytes, atomic_write_text  # noqa: F401 - the writer lives in dtctl.io


def csv_columns(result) -> list[str]:
    """The CSV header of a scenario result (documented in the README)."""
    columns = ["k", "t", "y", "y_m", "e", "u", *result.state_names]
    columns += [f"theta_hat_{name}" for name in result.theta_names]
    for name in result.output_names:
        columns += [name, f"e_{name}"]
    if result.eta_trajectory is not None:
        columns += [f"eta{i + 1}" for i in range(result.eta_trajectory.shape[2])]
    return columns


def signal_table(result, run: int = 0) -> np.ndarray:
    """Every signal of one run as a (K+1, columns) array, in the order of :func:`csv_columns`."""
    tr = result.batch.trajectories
    K = tr.y.shape[0]
    k = np.arange(K, dtype=float)
    parts = [k, k * result.spec.period[run], tr.y[:, run], tr.y_m[:, run], tr.y[:, run] - tr.y_m[:, run], tr.u[:, run]]
    parts += [tr.x[:, run, i] for i in range(tr.x.shape[2])]
    parts += [tr.theta[:, run, i] for i in range(tr.theta.shape[2])]
    for i in range(tr.outputs.shape[2]):
        parts += [tr.outputs[:, run, i], tr.outputs[:, run, i] - tr.y_m[:, run]]
    if result.eta_trajectory is not None:
        parts += [result.eta_trajectory[:, run, i] for i in range(result.eta_trajectory.shape[2])]
    return np.column_stack(parts)


def write_scenario(result, directory: Path, case_name: str) -> tuple[Path, Path]:
    """Write ``<case>-<scenario>.csv`` and ``<case>-<scenario>.json`` into ``directory``.

    Parameters
    ----------
    result : ScenarioResult
        A recorded run (B = 1).
    directory : Path
        Created if absent.
    case_name : str

    Returns
    -------
    csv_path, json_path : Path
    """
    directory = Path(directory)
    stem = f"{case_name}-{result.name}"
    rows = signal_table(result)
    lines = []

    class _Sink:
        def write(self, text):
            lines.append(text)

    writer = csv.writer(_Sink(), lineterminator="\n")
    writer.writerow(csv_columns(result))
    for row in rows:
        writer.writerow(["" if not np.isfinite(v) else repr(float(v)) if not float(v).is_integer() else int(v) for v in row])
    csv_path = directory / f"{stem}.csv"
    json_path = directory / f"{stem}.json"
    atomic_write_text(csv_path, "".join(lines))
    atomic_write_text(json_path, json.dumps({"case": case_name, "scenario": result.name, **result.run_dict()}, indent=2) + "\n")
    return csv_path, json_path
