"""dtctl.io: atomic writes, temporary names within 255 bytes, stale temporaries of killed writers removed."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from dtctl.errors import OutputError
from dtctl.io import (
    MAX_NAME_BYTES,
    STALE_SECONDS,
    atomic_write_text,
    clean_stale_temporaries,
    prepare_output_folder,
    temporary_name,
)


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid  # reaped: no process has this pid now (reuse within the test is astronomically unlikely)


def test_temporary_names_fit_the_limit_and_match_the_cleanup_pattern(tmp_path):
    for final in ("a.csv", "x" * 250 + ".csv", "é" * 120 + ".json"):
        name = temporary_name(final)
        assert len(name.encode("utf-8")) <= MAX_NAME_BYTES, name
        path = tmp_path / name
        path.write_text("partial")
        os.utime(path, (time.time() - 2 * STALE_SECONDS,) * 2)  # old: stale whoever wrote it
    assert len(clean_stale_temporaries(tmp_path)) == 3
    assert list(tmp_path.iterdir()) == []


def test_only_dtctl_temporaries_of_dead_or_old_writers_are_removed(tmp_path):
    dead = tmp_path / temporary_name("run.csv", pid=_dead_pid())
    alive_recent = tmp_path / temporary_name("run.json", pid=os.getppid())
    alive_old = tmp_path / temporary_name("other.json", pid=os.getppid())
    not_ours = [tmp_path / ".run.csv.abc123.tmp", tmp_path / "notes.dtctl-tmp", tmp_path / "run.csv"]
    for path in [dead, alive_recent, alive_old, *not_ours]:
        path.write_text("x")
    os.utime(alive_old, (time.time() - 2 * STALE_SECONDS,) * 2)
    atomic_write_text(tmp_path / "final.csv", "k\n0\n")  # the next write into the folder cleans it
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([alive_recent.name, *(p.name for p in not_ours), "final.csv"])


def test_a_killed_writer_leaves_a_temporary_that_the_next_write_removes(tmp_path):
    script = (
        "import os, sys; from pathlib import Path; from dtctl.io import temporary_name; "
        f"p = Path({str(tmp_path)!r}) / temporary_name('big.csv'); p.write_text('half'); os.kill(os.getpid(), 9)"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    subprocess.run([sys.executable, "-c", script], env=env, check=False)
    assert len([p for p in tmp_path.iterdir() if p.name.endswith(".dtctl-tmp")]) == 1
    atomic_write_text(tmp_path / "big.csv", "whole\n")
    assert [p.name for p in tmp_path.iterdir()] == ["big.csv"]
    assert (tmp_path / "big.csv").read_text() == "whole\n"


def test_output_folder_problems_are_output_errors(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="a path component is a file"):
        prepare_output_folder(tmp_path / "file" / "sub")
    with pytest.raises(OutputError, match="not a folder"):
        prepare_output_folder(tmp_path / "file")
    with pytest.raises(OutputError, match="longer than 255 bytes"):
        prepare_output_folder(tmp_path / ("y" * 256))
    with pytest.raises(OutputError, match="longer than 255 bytes"):
        atomic_write_text(tmp_path / ("z" * 256), "x")
    assert prepare_output_folder(tmp_path / "new" / "deep").is_dir()
    assert isinstance(OutputError("--out", "x"), OSError)  # library callers catching OSError keep working


def test_chunked_write_is_atomic_and_an_interrupted_one_leaves_the_old_file(tmp_path):
    from dtctl.io import atomic_write_chunks

    target = tmp_path / "signals.csv"
    atomic_write_chunks(target, (b"k\n", b"0\n", b"1\n"))
    assert target.read_bytes() == b"k\n0\n1\n"

    def interrupted():
        yield b"k\n"
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write_chunks(target, interrupted())
    assert target.read_bytes() == b"k\n0\n1\n" and [p.name for p in tmp_path.iterdir()] == ["signals.csv"]
