"""The attack table of issue 18: every bad input is refused with exit 1 or 2, its key path or file, no traceback.

Each row builds files from two small valid cases (``TINY``, discrete; ``MECH``,
continuous mechanics), runs one ``dtctl`` command in process (click's
CliRunner) and checks: the exit status, fragments of the message (the key
path, the file or the option), no "internal error", no "Traceback", and a wall
time budget (generous: the machine is shared; a row that hangs in sympy would
take minutes).  A few rows also run through a real subprocess.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from attack_cases import MECH, TINY
from dtctl.cli.main import cli

BUDGET_SECONDS = 120.0
"""Wall time allowed per row: the slowest rows (simulate) take 2-5 s alone; the machine is shared by 8 agents."""

SECRET = "dtctl-secret-line-4f2a"


def _edit(base: str, *changes) -> str:
    document = yaml.safe_load(base)
    for path, value in changes:
        node = document
        for key in path[:-1]:
            node = node[key]
        if value is _DELETE:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return yaml.safe_dump(document, sort_keys=False)


_DELETE = object()


def _raw(base: str, old: str, new: str) -> str:
    assert old in base
    return base.replace(old, new)


NAN, INF = float("nan"), float("inf")
BIG = int("9" * 400)

# (id, case text, command (CASE is replaced by the file), expected status, fragments of the message)
ROWS = [
    # 1. non-finite or oversized numbers
    ("nan-constant", _edit(TINY, (["constants", "c1"], NAN)), "validate", 2, ["constants.c1", "finite"]),
    ("inf-design-period", _edit(MECH, (["design", "T"], INF)), "validate", 2, ["design.T", "finite"]),
    ("400-digit-value", _raw(TINY, "value: 0.5", "value: " + "9" * 400), "validate", 2, ["parameters.theta1.value", "400 digits"]),
    ("nan-amplitude", _edit(TINY, (["reference", "terms", 0, "amplitude"], NAN)), "validate", 2, ["reference.terms[0].amplitude", "finite"]),
    ("nan-initial-estimate", _edit(TINY, (["estimator", "initial", "theta1"], NAN)), "validate", 2, ["estimator.initial.theta1", "finite"]),
    ("nan-P0", _edit(TINY, (["estimator", "P0"], NAN)), "validate", 2, ["estimator.P0", "finite"]),
    ("nan-R", _edit(TINY, (["estimator", "R"], [[NAN]])), "validate", 2, ["estimator.R[0][0]", "finite"]),
    ("nan-x0", _edit(TINY, (["scenarios", "adaptive", "x0"], {"x1": NAN})), "simulate", 2, ["scenarios.adaptive.x0.x1", "finite"]),
    ("nan-truth", _edit(TINY, (["scenarios", "adaptive", "truth"], {"theta1": NAN})), "simulate", 2, ["scenarios.adaptive.truth.theta1", "finite"]),
    ("nan-pole", _edit(TINY, (["tracking", "poles"], [NAN, 0.2])), "validate", 2, ["tracking.poles[0]", "finite"]),
    ("nan-parameter", _edit(TINY, (["parameters", "theta1", "value"], NAN)), "validate", 2, ["parameters.theta1.value", "finite"]),
    ("inf-equilibrium", _edit(TINY, (["equilibrium"], {"x1": -INF})), "validate", 2, ["equilibrium.x1", "finite"]),
    ("huge-P0", _raw(TINY, "P0: 10", "P0: " + "9" * 400), "validate", 2, ["estimator.P0", "400 digits"]),
    ("huge-float", _edit(TINY, (["constants", "c1"], 1.7e308)), "validate", 2, ["constants.c1", "magnitude"]),
    # 2. checks made late, in the library
    ("P0-negative", _edit(TINY, (["estimator", "P0"], -1)), "validate", 2, ["estimator.P0", "positive"]),
    ("P0-zero", _edit(TINY, (["estimator", "P0"], 0)), "validate", 2, ["estimator.P0", "positive"]),
    ("P0-not-pd", _edit(TINY, (["estimator", "P0"], [[1, 2], [2, 1]])), "validate", 2, ["estimator.P0", "not positive definite"]),
    ("P0-not-symmetric", _edit(TINY, (["estimator", "P0"], [[1, 0.5], [0, 1]])), "validate", 2, ["estimator.P0", "not symmetric"]),
    ("P0-wrong-size", _edit(TINY, (["estimator", "P0"], [[1, 0, 0], [0, 1, 0], [0, 0, 1]])), "validate", 2, ["estimator.P0", "2x2"]),
    ("P0-ragged", _edit(TINY, (["estimator", "P0"], [[1, 0], [0]])), "validate", 2, ["estimator.P0", "square"]),
    ("R-zero", _edit(TINY, (["estimator", "R"], 0)), "validate", 2, ["estimator.R", "positive"]),
    ("R-negative", _edit(TINY, (["estimator", "R"], -2.5)), "validate", 2, ["estimator.R", "positive"]),
    ("R-singular", _edit(TINY, (["estimator", "R"], [[1, 1], [1, 1]])), "validate", 2, ["estimator.R", "positive definite"]),
    ("R-tiny", _edit(TINY, (["estimator", "R"], 1e-300)), "validate", 2, ["estimator.R", "1e-100"]),
    ("Q-not-pd", _edit(TINY, (["lyapunov"], {"Q": [[1, 0], [0, -1]]})), "validate", 2, ["lyapunov.Q", "positive definite"]),
    ("T-zero", _edit(MECH, (["design", "T"], 0)), "validate", 2, ["design.T", "sampling period", "positive"]),
    ("T-negative", _edit(MECH, (["design", "T"], -0.01)), "validate", 2, ["design.T", "positive"]),
    ("T-negative-in-scenario", _edit(MECH, (["scenarios", "nominal", "design"], {"T": -1})), "validate", 2, ["scenarios.nominal.design.T", "positive"]),
    ("mass-identically-singular", _edit(MECH, (["mechanics", "mass"], [[0]])), "validate", 2, ["mechanics.mass", "singular"]),
    ("mass-singular-at-values", _edit(MECH, (["parameters", "m1", "value"], 0.0)), "simulate", 1, ["mechanics.mass", "singular"]),
    ("mass-singular-at-truth", _edit(MECH, (["scenarios", "nominal", "truth"], {"m1": 0.0})), "simulate", 1, ["scenarios.nominal.truth", "singular"]),
    ("mass-singular-at-truth-scale", _edit(MECH, (["scenarios", "nominal", "truth"], {"scale": 0})), "simulate", 1, ["scenarios.nominal.truth", "singular"]),
    ("B-zero-at-values", _edit(TINY, (["parameters", "theta2", "value"], 0.0)), "simulate", 1, ["relative degree", "not defined at the equilibrium"]),  # B = theta2 = 0: no relative degree
    ("B-zero-initial-estimate", _edit(TINY, (["estimator", "initial", "theta2"], 0.0)), "simulate", 1, ["B(x_eq) = 0", "scenarios.adaptive"]),
    ("no-relative-degree-at-equilibrium", _edit(TINY, (["dynamics", "x2"], "c1*x1 + theta1*x1*x2 + theta2*x1*u")), "simulate", 1, ["relative degree"]),
    ("sweep-no-relative-degree", _edit(TINY, (["dynamics", "x2"], "c1*x1 + theta1*x1*x2 + theta2*x1*u")), "sweep --scenario nominal --grid theta1=0.4:0.6:2 --steps 5", 1, ["relative degree"]),
    # 3. unbounded symbolic work
    ("exp-tower", _edit(TINY, (["dynamics", "x2"], "c1*x1 + exp(exp(exp(exp(10))))*x2 + theta2*u")), "validate", 2, ["dynamics.x2", "overflows"]),
    ("exp-tower-output", _edit(TINY, (["output"], "x1 + 0*exp(exp(exp(exp(10))))")), "analyze", 2, ["output", "overflows"]),
    # 5. a leak (the secret file is written by the row's setup)
    ("plant-case-absolute", _edit(TINY, (["scenarios", "nominal", "plant_case"], "SECRET_ABS")), "validate", 2, ["scenarios.nominal.plant_case", "outside"]),
    ("plant-case-climbing", _edit(TINY, (["scenarios", "nominal", "plant_case"], "../secret.yaml")), "validate", 2, ["scenarios.nominal.plant_case", "outside"]),
    ("plant-case-invalid-inside", _edit(TINY, (["scenarios", "nominal", "plant_case"], "inner/secret.yaml")), "simulate", 2, ["scenarios.nominal.plant_case", "not a valid case file", "dtctl validate"]),
    # 7. smaller
    ("report-unknown-scenario", TINY, "report --no-attraction --scenario nope", 2, ["--scenario nope", "no scenario named", "adaptive"]),
    ("simulate-unknown-scenario", TINY, "simulate --scenario nope", 2, ["--scenario nope", "no scenario named"]),
    ("flexlink-period-nan", None, "case flexlink --period nan", 2, ["--period", "finite"]),
    ("flexlink-beta1-inf", None, "case flexlink --beta1 inf", 2, ["--beta1", "finite"]),
    ("flexlink-period-huge", None, "case flexlink --period 1e300", 2, ["--period"]),
    ("analyze-mu-nan", TINY, "analyze --mu nan", 2, ["--mu"]),
    ("name-pattern-keeps-case", _raw(TINY, "states: [x1, x2]", "states: [x1, 2x]"), "validate", 2, ["states[1]", "[A-Za-z]"]),
]


def _setup(tmp_path: Path, text: str | None) -> Path:
    """The case folder tmp/case/ with the row's case, a secret outside it and an invalid file inside."""
    folder = tmp_path / "case"
    (folder / "inner").mkdir(parents=True)
    (tmp_path / "secret.yaml").write_text(f"{SECRET}: 1\nanother-{SECRET}: 2\n")
    (folder / "inner" / "secret.yaml").write_text(f"{SECRET}: 1\nanother-{SECRET}: 2\n")
    path = folder / "case.yaml"
    if text is not None:
        path.write_text(text.replace("SECRET_ABS", str(tmp_path / "secret.yaml")))
    return path


def _check(result_code: int, output: str, expected: int, fragments, elapsed: float) -> None:
    assert result_code == expected, (result_code, output)
    assert "internal error" not in output, output
    assert "Traceback" not in output, output
    assert SECRET not in output, "the contents of another file were echoed"
    for fragment in fragments:
        assert fragment.lower() in output.lower(), (fragment, output)
    assert elapsed < BUDGET_SECONDS, elapsed


@pytest.mark.parametrize("row", ROWS, ids=[row[0] for row in ROWS])
def test_attack_row_is_refused(row, tmp_path, monkeypatch):
    name, text, command, expected, fragments = row
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DTCTL_ALLOW_OUTSIDE_PATHS", raising=False)
    path = _setup(tmp_path, text)
    words = command.split()
    args = words + ([str(path)] if text is not None else [])
    if words[0] in ("simulate", "report", "sweep"):
        args += ["--out", str(tmp_path / "out")]
    started = time.monotonic()
    result = CliRunner().invoke(cli, args)
    elapsed = time.monotonic() - started
    output = result.output + (result.stderr if result.stderr_bytes is not None else "")
    _check(result.exit_code, output, expected, fragments, elapsed)
    if text is not None and expected == 2 and words[0] != "report":
        assert str(path) in output or "--" in output, output


OUT_ROWS = [
    # 4. file system: --out problems are usage errors (exit 2) for simulate, report and sweep
    ("under-a-file", lambda tmp: str(tmp / "afile" / "sub"), ["--out", "a path component is a file"]),
    ("dev-null", lambda tmp: "/dev/null", ["--out", "/dev/null", "not a folder"]),
    ("too-long", lambda tmp: str(tmp / ("x" * 300)), ["--out", "longer than 255 bytes"]),
    ("proc", lambda tmp: "/proc/self/dtctl-out", ["--out", "cannot"]),
]


@pytest.mark.parametrize("command", ["simulate", "report --no-attraction", "sweep --scenario nominal --grid theta1=0.4:0.6:2 --steps 5"])
@pytest.mark.parametrize("row", OUT_ROWS, ids=[row[0] for row in OUT_ROWS])
def test_bad_out_folder_is_a_usage_error(row, command, tmp_path, monkeypatch):
    name, make, fragments = row
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("not a folder\n")
    path = _setup(tmp_path, TINY)
    words = command.split()
    args = [words[0], str(path), *words[1:], "--out", make(tmp_path)]
    started = time.monotonic()
    result = CliRunner().invoke(cli, args)
    output = result.output + (result.stderr if result.stderr_bytes is not None else "")
    _check(result.exit_code, output, 2, fragments, time.monotonic() - started)


@pytest.mark.skipif(os.geteuid() == 0 if hasattr(os, "geteuid") else True, reason="root ignores permission bits")
def test_read_only_out_and_unreadable_case_folder(tmp_path):
    path = _setup(tmp_path, TINY)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    result = CliRunner().invoke(cli, ["simulate", str(path), "--out", str(locked)])
    _check(result.exit_code, result.output + result.stderr, 2, ["--out", "permission denied"], 0)
    path.parent.chmod(0o000)
    try:
        result = CliRunner().invoke(cli, ["validate", str(path)])
        _check(result.exit_code, result.output + result.stderr, 2, [str(path)], 0)
    finally:
        path.parent.chmod(0o755)


def test_long_case_and_scenario_names_fit_the_temporary_name_limit(tmp_path):
    # final names of 249 bytes: the temporary name (.<name>.<pid>.<token>.dtctl-tmp) would pass 255 bytes
    # without hashing; writing must work.  A final name over 255 bytes is a usage error.
    case_name = "c" * 120
    fits = _edit(TINY, (["name"], case_name), (["scenarios"], {"s" * 124: {"controller": "nominal", "steps": 5}}))
    path = _setup(tmp_path, fits)
    result = CliRunner().invoke(cli, ["simulate", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == [f"{case_name}-{'s' * 124}.csv", f"{case_name}-{'s' * 124}.json"]
    assert max(len(name.encode()) for name in written) == 250
    too_long = _edit(TINY, (["name"], case_name), (["scenarios"], {"s" * 140: {"controller": "nominal", "steps": 5}}))
    path.write_text(too_long)
    result = CliRunner().invoke(cli, ["simulate", str(path), "--out", str(tmp_path / "out2")])
    _check(result.exit_code, result.output + result.stderr, 2, ["longer than 255 bytes"], 0)


SWEEP_ROWS = [
    # 6. sweeps
    ("duplicate-key", "case: case/case.yaml\nscenario: nominal\nscenario: adaptive\ngrids: {theta1: [0.4]}\nsteps: 5\n", [], 2, ["duplicate key"]),
    ("alias", "case: case/case.yaml\nscenario: &s nominal\nnotes: *s\ngrids: {theta1: [0.4]}\nsteps: 5\n", [], 2, ["aliases"]),
    ("deep-list", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: " + "[" * 20000 + "]" * 20000 + "}\n", [], 2, ["nested too deeply"]),
    ("count-5000-digits", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: '0.4:0.6:" + "9" * 5000 + "'}\nsteps: 5\n", [], 2, ["grids.theta1", "5000 digits"]),
    ("nan-in-spec", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: [.nan]}\nsteps: 5\n", [], 2, ["grids.theta1[0]", "finite"]),
    ("case-outside-tree", "case: ../../etc/passwd\nscenario: nominal\ngrids: {theta1: [0.4]}\nsteps: 5\n", [], 2, ["case", "outside the folder tree"]),
    ("duration-1e300", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: [0.4, 0.5]}\n", ["--duration", "1e300"], 2, ["--duration", "10,000,000"]),
    ("duration-1e8", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: [0.4, 0.5]}\n", ["--duration", "1e8"], 2, ["--duration", "10,000,000"]),
    ("duration-nan", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: [0.4, 0.5]}\n", ["--duration", "nan"], 2, ["--duration", "finite"]),
    ("scheduler-unparsable", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: [0.4, 0.5]}\nsteps: 5\n", ["--scheduler", "tcp://127.0.0.1:notaport"], 2, ["--scheduler", "port"]),
    ("scheduler-bad-scheme", "case: case/case.yaml\nscenario: nominal\ngrids: {theta1: [0.4, 0.5]}\nsteps: 5\n", ["--scheduler", "http://127.0.0.1:8786"], 2, ["--scheduler", "scheme"]),
]


@pytest.mark.parametrize("row", SWEEP_ROWS, ids=[row[0] for row in SWEEP_ROWS])
def test_sweep_attack_row_is_refused(row, tmp_path, monkeypatch):
    name, spec_text, extra, expected, fragments = row
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DTCTL_ALLOW_OUTSIDE_PATHS", raising=False)
    _setup(tmp_path, TINY)
    sweeps = tmp_path / "sweeps"
    sweeps.mkdir()
    spec = sweeps / "spec.yaml"
    spec.write_text(spec_text.replace("case: case/", "case: ../case/"))
    started = time.monotonic()
    result = CliRunner().invoke(cli, ["sweep", "--spec", str(spec), "--out", str(tmp_path / "out"), *extra])
    output = result.output + (result.stderr if result.stderr_bytes is not None else "")
    _check(result.exit_code, output, expected, fragments, time.monotonic() - started)


def _run_process(args, cwd, env_extra=None, timeout=BUDGET_SECONDS):
    env = {**os.environ, **(env_extra or {})}
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "dtctl.cli.main", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    return done, time.monotonic() - started


def test_scheduler_that_does_not_answer_names_address_and_wait(tmp_path):
    # a real process: dask's client must print nothing after dtctl's message (loopback, closed port 9)
    path = _setup(tmp_path, TINY)
    done, elapsed = _run_process(
        ["sweep", str(path), "--scenario", "nominal", "--grid", "theta1=0.4:0.6:2", "--steps", "5", "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9"],
        tmp_path, {"DTCTL_SCHEDULER_TIMEOUT": "2"},
    )
    output = done.stdout + done.stderr
    _check(done.returncode, output, 1, ["tcp://127.0.0.1:9", "within", "timeout 2 s"], elapsed)
    assert output.strip().splitlines()[-1].startswith("error: no dask scheduler answered"), output


@pytest.mark.parametrize("row", [r for r in ROWS if r[0] in ("nan-constant", "plant-case-absolute", "exp-tower")], ids=lambda r: r[0])
def test_no_traceback_in_a_real_process(row, tmp_path):
    name, text, command, expected, fragments = row
    path = _setup(tmp_path, text)
    done, elapsed = _run_process([*command.split(), str(path)], tmp_path)
    _check(done.returncode, done.stdout + done.stderr, expected, fragments, elapsed)


def test_unreadable_case_is_refused_by_path_even_as_root(tmp_path, monkeypatch):
    # root ignores permission bits, so the refusal of the file system is simulated: read_bytes raises EACCES
    import pathlib

    path = _setup(tmp_path, TINY)

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(pathlib.Path, "read_bytes", denied)
    result = CliRunner().invoke(cli, ["validate", str(path)])
    _check(result.exit_code, result.output + result.stderr, 2, [str(path), "cannot read the file", "permission denied"], 0)
