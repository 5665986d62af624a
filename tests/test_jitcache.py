"""The disk cache of the compiled kernels (dtctl.sim.jitcache, ``dtctl cache info|clear``).

What is checked, and why it could fail:

* a kernel loaded from the disk cache computes *bit for bit* what the in-memory JIT computes
  (the same source text compiled by the same numba: any difference is a transcription error of
  the generated modules - a constant printed with fewer digits, a helper bound to the wrong
  namespace, a float32 literal turned float64);
* a second process finds the kernel: no new file in the cache (numba's index and data files,
  ``*.nbi`` / ``*.nbc``, are written only when it compiles), and the same numbers;
* another model gets another directory (the hash covers every module's text);
* two processes starting on an empty cache both succeed with equal results;
* a damaged file, a kernel that fails to load, an unwritable cache dir, DTCTL_NO_DISK_CACHE=1
  or an object the cache cannot write: the in-memory JIT (or a rebuilt directory), never a failure.

Nothing is timed (the speed is in benchmarks/bench_jitcache.py).  The real kernel is compiled
twice (disk and in-memory, ~7 s CPU each on a one-state case); the other tests use a small loop
over the same bound step functions, which numba compiles in about a second.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from dtctl.sim import jitcache  # noqa: E402
from dtctl.testing.small_cases import TANH_ONE_STATE_TEMPLATE  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

ONE_STATE = TANH_ONE_STATE_TEMPLATE.replace("{steps}", "200")
"""The one-state case of the kernel-cache tests (``{gain}`` left to format)."""

RUN_CASE = """\
import json, sys
import numpy as np
from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.numeric.compile import compile_model
from dtctl.sim.kernel import compile_kernel, run_batch_compiled
from dtctl.sim.scenario import build_run, reference_function
case = load_case(sys.argv[1])
analysis = analyze(case)
compiled = compile_model(analysis)
kernel = compile_kernel(analysis, compiled)
spec = build_run(case, analysis, compiled, "adaptive")
result = run_batch_compiled(spec, kernel, reference_function(case, spec))
print(json.dumps({"u": result.trajectories.u.ravel().tolist(), "theta": result.trajectories.theta.ravel().tolist(),
                  "path": getattr(kernel.loop(), "dtctl_cache_path", None), "jit": kernel.jit_seconds["serial"]}))
"""

SMALL_LOOP = """\
import numba
from dtctl.sim.jitcache import disk_cached
from dtctl.sim.step import numba_backend

def small_loop(scale, cached=True):
    '''A loop over two bound step functions (compiled in about a second), closing over a number.'''
    step = numba_backend({}, {"error_model": "numpy", "nogil": True})
    running_max, within_bound = step.running_max, step.within_bound

    def loop(values, out):
        for i in range(values.shape[0]):
            out[0] = running_max(out[0], abs(values[i]) * scale)
        return within_bound(out, 1, 0.0, 10.0)

    loop = numba.njit(error_model="numpy", nogil=True)(loop)
    return disk_cached(loop) if cached else loop
"""

RUN_SMALL = """\
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from small import small_loop
loop = small_loop(float(sys.argv[2]))
out = np.zeros(1)
inside = loop(np.array([0.5, -3.25, 1.0]), out)
print(json.dumps({"out": out.tolist(), "inside": bool(inside), "path": getattr(loop, "dtctl_cache_path", None)}))
"""


def _env(cache, **extra):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DTCTL_CACHE_DIR": str(cache), "NUMBA_NUM_THREADS": "1", **extra}
    env.pop("DTCTL_NO_DISK_CACHE", None)
    return env


def _run(script, args, cache, **extra):
    done = subprocess.run([sys.executable, "-c", script, *map(str, args)], env=_env(cache, **extra), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


class _FailingLoader:
    """A disk-cached loop whose loading fails (as a damaged numba file would), with the in-memory loop to fall back on."""

    def __init__(self, loop):
        self.dtctl_in_memory = loop

    def __call__(self, *args):
        raise RuntimeError("cannot load the cached kernel")


def _failing_loader(loop):
    return _FailingLoader(loop)


def _files(cache):
    return {str(p.relative_to(cache)): p.stat().st_mtime_ns for p in Path(cache).rglob("*") if p.is_file()}


@pytest.fixture
def small(tmp_path, monkeypatch):
    """``small(scale)`` -> the small loop built in this process, over a fresh cache dir."""
    folder = tmp_path / "lib"
    folder.mkdir()
    (folder / "small.py").write_text(SMALL_LOOP)
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("DTCTL_NO_DISK_CACHE", raising=False)
    sys.modules.pop("small", None)
    from small import small_loop

    return small_loop


@pytest.fixture(scope="module")
def one_state(tmp_path_factory):
    path = tmp_path_factory.mktemp("case") / "onestate.yaml"
    path.write_text(ONE_STATE.format(gain=1.0))
    return path


def test_the_cached_kernel_is_bit_for_bit_the_in_memory_one_and_a_second_process_compiles_nothing(one_state, tmp_path, monkeypatch, capsys):
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function

    cache = tmp_path / "cache"
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(cache))
    case = load_case(one_state)
    analysis = analyze(case)
    runs = {}
    for mode in ("disk", "memory"):
        if mode == "memory":  # the disk cache fails to load in the warm-up: Kernel.loop compiles in memory
            monkeypatch.setattr("dtctl.sim.kernel.disk_cached", _failing_loader)
        capsys.readouterr()
        compiled = compile_model(analysis)
        kernel = compile_kernel(analysis, compiled)
        said = capsys.readouterr().err
        if mode == "memory":  # and says so, once, with the error: a loop that cannot be loaded is compiled on every call
            assert said.count("cannot load the compiled loop") == 1 and "RuntimeError: cannot load the cached kernel" in said
        else:
            assert "cannot load" not in said
        spec = build_run(case, analysis, compiled, "adaptive")
        runs[mode] = (run_batch_compiled(spec, kernel, reference_function(case, spec)), getattr(kernel.loop(), "dtctl_cache_path", None))
    (disk, path), (memory, no_path) = runs["disk"], runs["memory"]
    assert no_path is None and path is not None and Path(path).parent == cache / "kernels"
    for field in ("u", "x", "y", "theta"):
        np.testing.assert_array_equal(getattr(disk.trajectories, field), getattr(memory.trajectories, field), err_msg=field)
    np.testing.assert_array_equal(disk.estimation_error, memory.estimation_error)
    assert np.isfinite(disk.trajectories.u).all() and np.ptp(disk.trajectories.u) > 0.1  # a run that did something

    before = _files(cache)
    assert any(name.endswith(".nbi") for name in before) and any(name.endswith(".nbc") for name in before)
    second = _run(RUN_CASE, [one_state], cache)
    assert _files(cache) == before, "the second process compiled (wrote numba cache files)"
    assert second["path"] == path
    np.testing.assert_array_equal(np.array(second["u"]), disk.trajectories.u.ravel())
    np.testing.assert_array_equal(np.array(second["theta"]), disk.trajectories.theta.ravel())


def test_another_model_gets_another_directory(tmp_path):
    import numba as nb

    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.codegen import generate_functions
    from dtctl.sim.kernel import _JIT_OPTIONS, _make_loop

    digests = []
    for gain in (1.0, 2.0):
        path = tmp_path / f"gain{gain}.yaml"
        path.write_text(ONE_STATE.format(gain=gain))
        analysis = analyze(load_case(path))
        compiled = compile_model(analysis)
        fns = {name: nb.njit(**_JIT_OPTIONS)(f.function) for name, f in generate_functions(analysis, compiled).items()}
        os.environ["DTCTL_NO_DISK_CACHE"] = "1"  # _make_loop then returns the in-memory dispatcher (nothing compiled here)
        try:
            loop = _make_loop(fns, compiled.n, compiled.g, 1, compiled.regressor_rows, 0, True, False)
        finally:
            del os.environ["DTCTL_NO_DISK_CACHE"]
        modules = jitcache.kernel_sources(loop)
        assert "def model_map(" in modules["b0"] and "@numba.njit(cache=True" in modules["loop"]
        compile(modules["b0"], "b0", "exec")  # valid Python
        digests.append(jitcache._digest(modules))
    assert digests[0] != digests[1]
    assert len(digests[0]) == 64


def test_small_loop_round_trip_and_a_different_closure_value_is_another_kernel(small, tmp_path):
    loop = small(2.0)
    out = np.zeros(1)
    assert loop(np.array([0.5, -3.25, 1.0]), out) and out[0] == 6.5
    first = Path(loop.dtctl_cache_path)
    other = small(3.0)
    assert Path(other.dtctl_cache_path) != first
    assert "scale = 3.0" in (Path(other.dtctl_cache_path) / "loop.py").read_text()
    assert small(2.0).dtctl_cache_path == str(first)  # the same text, the same directory


def test_two_processes_on_an_empty_cache_both_succeed_with_equal_results(small, tmp_path):
    lib, cache = tmp_path / "lib", tmp_path / "shared"
    procs = [subprocess.Popen([sys.executable, "-c", RUN_SMALL, str(lib), "1.5"], env=_env(cache), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outputs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in outputs]
    results = [json.loads(out.strip().splitlines()[-1]) for out, _ in outputs]
    assert results[0] == results[1] and results[0]["out"] == [4.875] and results[0]["path"] is not None
    assert len([p for p in (cache / "kernels").iterdir() if not p.name.startswith(".")]) == 1
    assert not [p for p in (cache / "kernels").iterdir() if p.name.startswith(".tmp")]  # no temporary left


def test_losing_the_race_uses_the_winners_directory(small, tmp_path):
    loop = small(2.0)
    folder = Path(loop.dtctl_cache_path)
    modules = jitcache.kernel_sources(small(2.0, cached=False))
    jitcache._write(folder, modules)  # the directory exists and is complete: no error, theirs kept
    assert (folder / "loop.py").read_text() == modules["loop"]


def test_a_damaged_cache_is_rebuilt_and_an_unusable_one_falls_back(small, tmp_path, monkeypatch):
    values = np.array([0.5, -3.25, 1.0])
    folder = Path(small(2.0).dtctl_cache_path)
    (folder / "loop.py").write_text("def loop(:\n")  # a truncated module
    sys.modules.pop(f"_dtctl_kernel_{folder.name}", None)
    sys.modules.pop(f"_dtctl_kernel_{folder.name}.loop", None)
    rebuilt = small(2.0)
    out = np.zeros(1)
    rebuilt(values, out)
    assert out[0] == 6.5 and "scale = 2.0" in (folder / "loop.py").read_text()
    index = next((folder / "__pycache__").glob("*.nbi"))
    index.write_bytes(b"not a pickle")  # a damaged numba index: the directory is rebuilt
    assert not jitcache._intact(folder, jitcache.kernel_sources(small(2.0, cached=False)))
    out = np.zeros(1)
    small(2.0)(values, out)  # rebuilt, compiled again
    assert out[0] == 6.5 and jitcache._intact(folder, jitcache.kernel_sources(small(2.0, cached=False)))
    lib, cache = tmp_path / "lib", tmp_path / "cache"
    assert _run(RUN_SMALL, [lib, 2.0], cache)["out"] == [6.5]  # another process compiles into the rebuilt directory
    data = next((folder / "__pycache__").glob("*.nbc"))
    data.write_bytes(data.read_bytes()[:10])  # a truncated numba data file (numba itself would raise on loading it)
    assert not jitcache._intact(folder, jitcache.kernel_sources(small(2.0, cached=False)))
    assert _run(RUN_SMALL, [lib, 2.0], cache) == {"out": [6.5], "inside": True, "path": str(folder)}  # rebuilt, compiled

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(blocker / "cache"))  # cannot be created: under a file
    fallback = small(2.0)
    assert not hasattr(fallback, "dtctl_cache_path")
    out = np.zeros(1)
    fallback(values, out)
    assert out[0] == 6.5
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")
    assert not hasattr(small(2.0), "dtctl_cache_path")


def test_a_closure_the_cache_cannot_write_is_compiled_in_memory(tmp_path, monkeypatch):
    monkeypatch.setenv("DTCTL_CACHE_DIR", str(tmp_path / "cache"))
    table = [1.0, 2.0]  # a list: not a constant the cache writes

    def loop(out):
        out[0] = table[0]

    dispatcher = numba.njit(loop)
    with pytest.raises(jitcache.Uncacheable):
        jitcache.kernel_sources(dispatcher)
    assert jitcache.disk_cached(dispatcher) is dispatcher
    assert not (tmp_path / "cache").exists()


def test_literals_round_trip_exactly():
    for value in (0.1, 1e-300, np.float32(0.1), np.float32(np.pi), float("inf"), float("nan"), np.float64(2) / 3, 7, True, np.float32):
        text = jitcache._literal(value)
        back = eval(text, {"np": np})  # noqa: S307 - our own text
        if isinstance(value, type):
            assert back is value
        else:
            assert type(back) is type(value) and (np.isnan(back) if back != back else back == value), text


def test_cache_info_and_clear_commands(small, tmp_path):
    from click.testing import CliRunner

    from dtctl.cli.main import cli

    small(2.0)(np.array([1.0]), np.zeros(1))
    cache = tmp_path / "cache"
    size = sum(p.stat().st_size for p in cache.rglob("*") if p.is_file())
    runner = CliRunner()
    shown = runner.invoke(cli, ["cache", "info", "--json"])
    assert shown.exit_code == 0, shown.output
    found = json.loads(shown.output)
    assert found["path"] == str(cache) and found["kernels"] == 1 and found["size_bytes"] == size > 0
    assert found["numba_version"] == numba.__version__
    text = runner.invoke(cli, ["cache", "info"]).output
    assert f"kernels: 1\n" in text and f"size: {size} bytes" in text
    cleared = runner.invoke(cli, ["cache", "clear"])
    assert cleared.exit_code == 0 and "removed 1 kernel, " in cleared.output
    assert not (cache / "kernels").exists()
    again = runner.invoke(cli, ["cache", "clear"])  # nothing there: still fine
    assert again.exit_code == 0 and "removed 0 kernels" in again.output
    assert json.loads(runner.invoke(cli, ["cache", "info", "--json"]).output)["kernels"] == 0


def test_the_generated_modules_name_no_object_of_this_process(small):
    text = "\n".join(jitcache.kernel_sources(small(2.0, cached=False)).values())
    assert " at 0x" not in text and "<function" not in text and "<locals>" not in text


def test_the_float32_board_and_the_float64_link_are_written_as_two_modules():
    # the test-bed's board (float32 namespace) and its hardware/link (float64) bind the same step
    # functions twice: two modules, each with its own F and dtype-dependent constants; nothing is compiled here
    from dtctl.sim.step import numba_backend

    options = {"error_model": "numpy", "nogil": True}
    board = numba_backend({}, options, np.float32)
    link = numba_backend({}, options)
    rls_update, running_max = board.rls_update, link.running_max

    def loop(theta, P, psi, Y, R, P_psi, S, M, out):
        rls_update(theta, P, psi, Y, R, 1, 1, P_psi, S, M, True)
        out[0] = running_max(out[0], 1.0)

    modules = jitcache.kernel_sources(numba.njit(**options)(loop))
    assert set(modules) == {"b0", "b1", "loop"}
    board_text = next(text for text in modules.values() if "F = np.float32" in text)
    from dtctl.sim.step.constants import newton_tolerance

    tolerance = newton_tolerance(np.float32)
    assert f"NEWTON_TOLERANCE = {jitcache._literal(tolerance)}" in board_text and eval(jitcache._literal(tolerance), {"np": np}) == tolerance  # noqa: S307
    assert "def spd_solve" in board_text and "objmode" not in board_text  # the one definition's L D L', compiled
    link_text = next(text for name, text in modules.items() if name != "loop" and text is not board_text)
    assert "F = np.float64" in link_text and "F = np.float32" not in link_text
