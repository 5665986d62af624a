"""The stack measurement of the generated C, cached by content and compiler (dtctl.codegen.stack_cache).

The report asks for the stack bytes of every test-bed run's controller; a
second report must not compile them again, and must not reuse a measurement
of other C or of another compiler.  Each test uses a private cache folder
(``DTCTL_CACHE_DIR``) and a private build folder for the fresh measurements,
so nothing depends on what an earlier run left in the shared caches.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace

import pytest

from conftest import analysis, loaded

pytestmark = pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")


@pytest.fixture(scope="module")
def generated():
    """The generated controller of the test-bed's fig6.13 (the PD law on the float32 board: the smallest)."""
    from dtctl.codegen.generate import generate_controller
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.scenario import build_run

    case, result = loaded("flexlink-testbed"), analysis("flexlink-testbed")
    compiled = compile_model(result)
    spec = build_run(case, result, compiled, "fig6.13", record=False)
    return generate_controller(case, result, compiled, spec)


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    return tmp_path / "cache"


def _counting(generated, directory):
    """A measure() that compiles into ``directory`` (fresh), counting its calls."""
    from dtctl.codegen.engine import measure_stack_bytes

    calls = []

    def measure():
        calls.append(1)
        return measure_stack_bytes(generated, directory=directory)

    return measure, calls


def test_cached_measurement_equals_a_fresh_one(generated, private_cache, tmp_path):
    from dtctl.codegen.engine import measure_stack_bytes, stack_bytes
    from dtctl.codegen.stack_cache import cached_stack_bytes, stack_entry_path, stack_key

    fresh = measure_stack_bytes(generated, directory=tmp_path / "fresh")  # gcc in an empty folder
    assert fresh > 0  # the PD step has locals: a frame GCC reports
    measure, calls = _counting(generated, tmp_path / "first")
    first = cached_stack_bytes(generated.source, generated.header, measure)
    again = cached_stack_bytes(generated.source, generated.header, measure)
    assert first == again == fresh
    assert len(calls) == 1  # the second call read the entry, it did not compile
    entry = json.loads(stack_entry_path(stack_key(generated.source, generated.header)).read_text())
    assert entry["stack_bytes"] == fresh
    assert stack_bytes(generated) == fresh  # the report's entry point reads the same entry


def test_changed_c_is_measured_again(generated, private_cache, tmp_path):
    from dtctl.codegen.stack_cache import cached_stack_bytes

    measure, calls = _counting(generated, tmp_path / "a")
    before = cached_stack_bytes(generated.source, generated.header, measure)
    # one more function with a 256-byte local array: the sum of the frames must grow by at least that, less the
    # 128-byte red zone a leaf function may use below the stack pointer on x86-64 (System V ABI), which GCC does not count
    extra = ("\nint dt_stack_probe(int i);\nint dt_stack_probe(int i) { volatile char pad[256]; pad[i & 255] = (char)i; "
             "return pad[(i + 1) & 255]; }\n")
    changed = replace(generated, source=generated.source + extra)
    measure2, calls2 = _counting(changed, tmp_path / "b")
    after = cached_stack_bytes(changed.source, changed.header, measure2)
    assert len(calls) == 1 and len(calls2) == 1  # a new key: compiled, not read from the first entry
    assert after - before >= 256 - 128
    assert cached_stack_bytes(generated.source, generated.header, measure) == before  # the first entry still holds


def test_another_compiler_is_another_key(generated, private_cache, tmp_path, monkeypatch):
    from dtctl.codegen.stack_cache import stack_key

    key = stack_key(generated.source, generated.header)
    wrapper = tmp_path / "bin" / "cc-wrapper"  # the same gcc behind another path: another identity
    wrapper.parent.mkdir()
    wrapper.write_text(f"#!/bin/sh\nexec {shutil.which('cc')} \"$@\"\n")
    wrapper.chmod(0o755)
    monkeypatch.setenv("CC", str(wrapper))
    assert stack_key(generated.source, generated.header) != key


def test_corrupt_entry_is_measured_again_and_replaced(generated, private_cache, tmp_path):
    from dtctl.codegen.stack_cache import cached_stack_bytes, stack_entry_path, stack_key

    key = stack_key(generated.source, generated.header)
    path = stack_entry_path(key)
    measure, calls = _counting(generated, tmp_path / "m")
    for bad in ('{"key": "%s", "stack_bytes": "12"' % key, json.dumps({"key": "other", "stack_bytes": 1}),
                json.dumps({"key": key, "stack_bytes": True})):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(bad)
        value = cached_stack_bytes(generated.source, generated.header, measure)
        assert value == measure_fresh(generated, tmp_path) and json.loads(path.read_text()) == {"key": key, "stack_bytes": value}
    assert len(calls) == 3


def measure_fresh(generated, tmp_path):
    from dtctl.codegen.engine import measure_stack_bytes

    return measure_stack_bytes(generated, directory=tmp_path / "fresh-check")


def test_disk_cache_off_measures_every_time(generated, private_cache, tmp_path, monkeypatch):
    from dtctl.codegen.stack_cache import cached_stack_bytes

    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")
    measure, calls = _counting(generated, tmp_path / "n")
    assert cached_stack_bytes(generated.source, generated.header, measure) == cached_stack_bytes(generated.source, generated.header, measure)
    assert len(calls) == 2 and not private_cache.exists()


def test_compile_shared_key_names_the_compiler(tmp_path, monkeypatch):
    from dtctl.codegen.build import compile_shared

    source = "int dt_one(void);\nint dt_one(void) { return 1; }\n"
    first = compile_shared(source, "", "unit", directory=tmp_path)
    wrapper = tmp_path / "cc-wrapper"
    wrapper.write_text(f"#!/bin/sh\nexec {shutil.which('cc')} \"$@\"\n")
    wrapper.chmod(0o755)
    monkeypatch.setenv("CC", str(wrapper))
    second = compile_shared(source, "", "unit", directory=tmp_path)
    assert first != second and first.is_file() and second.is_file()  # the same text, another compiler: built again
    assert os.path.getsize(second) > 0


def test_entries_are_counted_and_cleared(generated, private_cache, tmp_path):
    from dtctl.codegen.stack_cache import cached_stack_bytes, clear, entries_info

    assert entries_info()["entries"] == 0 and clear() == 0  # nothing yet, nothing created
    measure, _ = _counting(generated, tmp_path / "c")
    cached_stack_bytes(generated.source, generated.header, measure)
    info = entries_info()
    assert info["entries"] == 1 and info["size_bytes"] > 0
    assert clear() == 1 and entries_info()["entries"] == 0
    measure2, calls = _counting(generated, tmp_path / "d")
    cached_stack_bytes(generated.source, generated.header, measure2)
    assert len(calls) == 1  # cleared: measured again


def test_cache_commands_count_and_clear_the_stack_measurements(generated, private_cache, tmp_path):
    """``dtctl cache info`` shows the kept measurements and ``dtctl cache clear`` removes them."""
    from click.testing import CliRunner

    from dtctl.cli.main import cli
    from dtctl.codegen.stack_cache import cached_stack_bytes, entries_info

    measure, _ = _counting(generated, tmp_path / "c")
    cached_stack_bytes(generated.source, generated.header, measure)
    runner = CliRunner()
    shown = json.loads(runner.invoke(cli, ["cache", "info", "--json"]).output)
    assert shown["c_stack"]["entries"] == 1 and shown["c_stack"]["path"] == str(private_cache / "cstack")
    assert "C stack measurements: 1 (" in runner.invoke(cli, ["cache", "info"]).output
    cleared = runner.invoke(cli, ["cache", "clear"])
    assert cleared.exit_code == 0 and ", 1 C stack measurement and 0 C loops from" in cleared.output
    assert entries_info()["entries"] == 0
