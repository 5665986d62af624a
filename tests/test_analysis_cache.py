"""The analysis-result cache of ``dtctl analyze`` (dtctl/cli/analysis_cache.py; docs/speed.md).

The console command runs in fresh processes (``python -m dtctl``-style, through
:func:`dtctl.cli.main.main`) on a private ``DTCTL_CACHE_DIR``.  Whether an output was
served from the cache is seen two ways: the process did not import sympy, scipy or
pydantic (a probe written at exit), and an entry whose text was replaced (with a valid
checksum) is printed as stored.  Nothing is timed here (benchmarks/bench_startup.py).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from dtctl.cli import analysis_cache
from dtctl.testing.small_cases import ONE_STATE_CASE

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("sympy", "scipy", "pydantic")

# main() of the tree on PYTHONPATH; at exit, which of HEAVY the process imported (into argv[1], not on the streams)
PROBE = (
    "import atexit, json, sys\n"
    "probe = sys.argv.pop(1)\n"
    "atexit.register(lambda: open(probe, 'w').write(json.dumps([m for m in %r if m in sys.modules])))\n"
    "sys.argv[0] = 'dtctl'\n"
    "from dtctl.cli.main import main\n"
    "main()\n" % (HEAVY,)
)


def _run(tmp_path, *args, tree=ROOT, env=None):
    """(status, stdout bytes, stderr bytes, heavy modules imported) of ``dtctl <args>`` in a fresh process."""
    probe = tmp_path / "probe.json"
    probe.unlink(missing_ok=True)
    environ = {k: v for k, v in os.environ.items() if k not in ("DTCTL_NO_DISK_CACHE", "COLUMNS", "NO_COLOR", "FORCE_COLOR")}
    environ.update({"PYTHONPATH": str(tree), "DTCTL_CACHE_DIR": str(tmp_path / "cache"), **(env or {})})
    done = subprocess.run([sys.executable, "-c", PROBE, str(probe), *args], cwd=tmp_path, env=environ, capture_output=True, timeout=300)
    heavy = json.loads(probe.read_text()) if probe.exists() else None
    return done.returncode, done.stdout, done.stderr, heavy


def _entries(tmp_path) -> list[Path]:
    folder = tmp_path / "cache" / analysis_cache.FOLDER
    return sorted(folder.glob("*.json")) if folder.is_dir() else []


@pytest.mark.parametrize("name", ["ch2-full", "ch3-partial"])
def test_cached_output_is_byte_identical_to_a_fresh_run(tmp_path, name):
    case = str(ROOT / "cases" / f"{name}.yaml")
    for mode in ([], ["--json"]):
        fresh = _run(tmp_path, "analyze", case, *mode)
        assert fresh[0] == 0, fresh[2]
        assert set(fresh[3]) == set(HEAVY)  # computed: the probe sees the imports
        cached = _run(tmp_path, "analyze", case, *mode)
        assert cached[0] == 0 and cached[3] == []  # served without sympy, scipy, pydantic
        assert cached[1] == fresh[1] and cached[2] == fresh[2]
        if mode:
            assert json.loads(cached[1])["case"] == json.loads(fresh[1])["case"]  # a whole JSON document
        else:
            assert b"relative degree" in cached[1]
    assert len(_entries(tmp_path)) == 2  # the tables and --json have their own entries


def test_an_edit_of_the_case_an_option_or_the_source_invalidates(tmp_path):
    tree = tmp_path / "tree"
    shutil.copytree(ROOT / "dtctl", tree / "dtctl")  # with its bytecode (copy2 keeps the times it is checked against)
    case = tmp_path / "one.yaml"
    case.write_text(ONE_STATE_CASE)
    first = _run(tmp_path, "analyze", "one.yaml", "--json", tree=tree)
    assert first[0] == 0 and first[3] and _run(tmp_path, "analyze", "one.yaml", "--json", tree=tree)[3] == []

    case.write_text(ONE_STATE_CASE.replace("poles: [0.2]", "poles: [0.5]"))  # the case: recomputed, new design
    edited = _run(tmp_path, "analyze", "one.yaml", "--json", tree=tree)
    assert edited[0] == 0 and edited[3] and edited[1] != first[1]
    # Lambda = 2 / (1 - p^2) for the one-state case (thesis eq 2.25): 2.0833 at p = 0.2, 2.6667 at p = 0.5
    assert b"2.66666" in edited[1] and b"2.66666" not in first[1]

    option = _run(tmp_path, "analyze", "one.yaml", "--json", "--mu", "0.5", tree=tree)  # an option: recomputed
    assert option[0] == 0 and option[3] and option[1] != edited[1]

    source = tree / "dtctl" / "analysis.py"  # dtctl's source (a comment): every entry is stale
    source.write_text(source.read_text() + "\n# edited\n")
    again = _run(tmp_path, "analyze", "one.yaml", "--json", tree=tree)
    assert again[0] == 0 and again[3] and again[1] == edited[1]
    assert len(_entries(tmp_path)) == 4


def test_a_corrupt_entry_is_ignored_and_replaced(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))  # load() below reads the child's cache
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    fresh = _run(tmp_path, "analyze", "one.yaml")
    (entry,) = _entries(tmp_path)
    good = entry.read_text()
    for damage in ("", "{not json", good.replace('"format": 1', '"format": 99'), "[1, 2]", '{"chunks": 3}'):
        entry.write_text(damage)
        assert analysis_cache.load(entry.stem) is None, damage[:40]
    entry.write_text(good[: len(good) // 2])  # a half-written file (what an atomic write never leaves)
    again = _run(tmp_path, "analyze", "one.yaml")
    assert again[0] == 0 and again[3] and again[1:3] == fresh[1:3]  # recomputed, the same output, no crash
    assert entry.read_text() == good and _entries(tmp_path) == [entry]  # replaced by the valid entry


def test_no_cache_bypasses_and_the_entry_is_what_is_served(tmp_path, monkeypatch):
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    fresh = _run(tmp_path, "analyze", "one.yaml")
    (entry,) = _entries(tmp_path)
    # a stored text that no analysis prints, with a valid checksum, in the child's cache: served as stored ...
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    assert analysis_cache.store(entry.stem, [("err", "note: stored\n"), ("out", "STORED OUTPUT\n")])
    served = _run(tmp_path, "analyze", "one.yaml")
    assert served[:3] == (0, b"STORED OUTPUT\n", b"note: stored\n") and served[3] == []
    # ... and --no-cache (or DTCTL_NO_DISK_CACHE=1) computes, leaving the entry alone
    for args, env in ((["--no-cache"], None), ([], {"DTCTL_NO_DISK_CACHE": "1"})):
        bypass = _run(tmp_path, "analyze", "one.yaml", *args, env=env)
        assert bypass[:3] == fresh[:3] and set(bypass[3]) == set(HEAVY)
        assert analysis_cache.load(entry.stem) == [("err", "note: stored\n"), ("out", "STORED OUTPUT\n")]


def test_failures_and_plant_case_references_are_not_stored(tmp_path, monkeypatch):
    (tmp_path / "bad.yaml").write_text(ONE_STATE_CASE.replace("output: x", "output: z"))  # z is not a state
    failed = _run(tmp_path, "analyze", "bad.yaml")
    assert failed[0] == 2 and b"output" in failed[2]
    assert _entries(tmp_path) == []
    options = {"free": [], "attraction": False, "attraction_map": "zero-dynamics", "frozen": [], "mu": None}
    referencing = ROOT / "cases" / "flexlink-m1.yaml"  # names another case file (plant_case): not covered by the key
    assert b"plant_case" in referencing.read_bytes()
    assert analysis_cache.analysis_key([str(referencing)], options, True) is None
    assert analysis_cache.analysis_key([str(ROOT / "cases" / "ch2-full.yaml")], options, True) is not None
    assert analysis_cache.analysis_key([str(tmp_path / "absent.yaml")], options, True) is None  # the fresh run reports it


def test_the_cache_is_the_console_commands_only(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from dtctl.cli.main import cli

    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    done = CliRunner().invoke(cli, ["analyze", str(tmp_path / "one.yaml"), "--json"])
    assert done.exit_code == 0, done.output
    assert json.loads(done.output)["case"] == "one-state"
    assert _entries(tmp_path) == []  # a call of cli from Python computes and stores nothing


def test_entry_checks_and_key_contents(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    chunks = [("out", "a\n"), ("err", "b\n"), ("out", "c\n")]
    assert analysis_cache.store("k" * 64, chunks)
    assert analysis_cache.load("k" * 64) == chunks
    path = tmp_path / "cache" / analysis_cache.FOLDER / ("k" * 64 + ".json")
    entry = json.loads(path.read_text())
    entry["chunks"][0][1] = "changed\n"  # checksum no longer matches
    path.write_text(json.dumps(entry))
    assert analysis_cache.load("k" * 64) is None
    assert analysis_cache.store("k" * 64, chunks)
    path.rename(path.with_name("j" * 64 + ".json"))  # an entry under another key's name
    assert analysis_cache.load("j" * 64) is None

    case = tmp_path / "one.yaml"
    case.write_text(ONE_STATE_CASE)
    options = {"free": [], "attraction": False, "attraction_map": "zero-dynamics", "frozen": [], "mu": None}
    base = analysis_cache.analysis_key([str(case)], options, True)
    assert base == analysis_cache.analysis_key([str(case)], dict(options), True)  # deterministic
    assert analysis_cache.analysis_key([str(case)], options, False) != base  # tables vs --json
    assert analysis_cache.analysis_key([str(case)], {**options, "free": ["a"]}, True) != base
    monkeypatch.setenv("DTCTL_SYMBOLIC_SECONDS", "3")
    assert analysis_cache.analysis_key([str(case)], options, True) != base  # a DTCTL_* budget
    monkeypatch.delenv("DTCTL_SYMBOLIC_SECONDS")
    monkeypatch.setattr(analysis_cache, "_SOURCE_HASH", "0" * 64)
    assert analysis_cache.analysis_key([str(case)], options, True) != base  # dtctl's source
    monkeypatch.setattr(analysis_cache, "installed_distributions", lambda: ["site-packages:sympy-0.0.dist-info"])
    changed = analysis_cache.analysis_key([str(case)], options, True)
    assert changed != base  # an upgraded library
    libraries = analysis_cache.library_files()
    assert [row[0] for row in libraries if row[1]][:4] == ["sympy", "mpmath", "numpy", "scipy"]  # all four are installed here
    assert libraries[0][1].endswith("__init__.py")
    monkeypatch.setattr(analysis_cache, "library_files", lambda: [["sympy", "/elsewhere/sympy/__init__.py", 1, 2]])
    assert analysis_cache.analysis_key([str(case)], options, True) != changed  # another sympy on the path


def test_concurrent_writers_never_leave_a_partial_entry(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    chunks = [("out", "x" * 200_000)]
    seen, stop = [], threading.Event()

    def write():
        for _ in range(15):
            analysis_cache.store("c" * 64, chunks)

    def read():
        while not stop.is_set():
            seen.append(analysis_cache.load("c" * 64))

    writers = [threading.Thread(target=write) for _ in range(2)]
    reader = threading.Thread(target=read)
    reader.start()
    for thread in writers:
        thread.start()
    for thread in writers:
        thread.join()
    stop.set()
    reader.join()
    assert analysis_cache.load("c" * 64) == chunks
    assert all(found is None or found == chunks for found in seen)  # absent before the first rename, else whole
    assert [p.name for p in (tmp_path / "cache" / analysis_cache.FOLDER).iterdir()] == ["c" * 64 + ".json"]  # no temporary left


def test_run_cached_replays_and_does_not_store_a_case_edited_during_the_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    case = tmp_path / "one.yaml"
    case.write_text(ONE_STATE_CASE)
    options = {"free": [], "attraction": False, "attraction_map": "zero-dynamics", "frozen": [], "mu": None}
    calls = []

    def run():
        calls.append(1)
        print("computed", len(calls))
        print("a note", file=sys.stderr)

    analysis_cache.run_cached([str(case)], options, True, run)
    analysis_cache.run_cached([str(case)], options, True, run)  # served: run is not called again
    assert calls == [1]
    captured = capsys.readouterr()
    assert captured.out == "computed 1\n" * 2 and captured.err == "a note\n" * 2

    def edit_during_run():
        case.write_text(ONE_STATE_CASE + "# edited while analyzed\n")
        print("from the old text")

    case.write_text(ONE_STATE_CASE.replace("a: {value: 0.5}", "a: {value: 0.25}"))
    analysis_cache.run_cached([str(case)], options, True, edit_during_run)
    assert len(_entries(tmp_path)) == 1  # only the first entry: the edited run was not stored under either key


def test_bytes_written_below_the_text_layer_are_not_stored(tmp_path, monkeypatch, capsysbinary):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    case = tmp_path / "one.yaml"
    case.write_text(ONE_STATE_CASE)
    options = {"free": [], "attraction": False, "attraction_map": "zero-dynamics", "frozen": [], "mu": None}

    def run():
        print("text")
        sys.stdout.flush()
        sys.stdout.buffer.write(b"bytes\n")  # not seen by the record: the output must not be stored

    analysis_cache.run_cached([str(case)], options, True, run)
    assert capsysbinary.readouterr().out == b"text\nbytes\n"
    assert _entries(tmp_path) == []
