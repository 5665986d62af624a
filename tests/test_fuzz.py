"""Fuzzing harness (issue 18): mutated valid case files through validate / analyze / simulate, in process.

Hypothesis draws mutations of the two small valid cases of ``attack_cases``
(numbers, keys, types, expressions, structure); each mutated file runs through
``dtctl validate`` and, when it is accepted, ``dtctl analyze`` and ``dtctl
simulate`` (horizons capped at a few steps).  A failure is any exit that is
not 0, 1 or 2, an "internal error", a traceback, or a run over its wall-time
budget.

The CI profile is small and derandomized (about 30 CPU-seconds); the long run
is on demand: ``DTCTL_HYPOTHESIS=deep python -m pytest tests/test_fuzz.py``
(docs/errors.md).
"""

from __future__ import annotations

import copy
import math
import os
import time

import yaml
from attack_cases import MECH, TINY
from click.testing import CliRunner
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from dtctl.cli.main import cli

DEEP = os.environ.get("DTCTL_HYPOTHESIS", "") == "deep"

_COUNT = os.environ.get("DTCTL_FUZZ_EXAMPLES", "")
"""Override of the number of examples of each fuzz test (e.g. a mid-size deep run)."""
EXAMPLES = int(_COUNT) if _COUNT.isdigit() else None

for _name, _kwargs in (("ci", {"derandomize": True, "deadline": None, "print_blob": True}), ("deep", {"deadline": None, "print_blob": True})):
    try:  # tests/conftest.py may register these first (the anysys helper); same names, same meaning
        settings.register_profile(_name, **_kwargs)
    except Exception:  # noqa: BLE001 - already registered
        pass

COMMON = {
    "deadline": None,
    "derandomize": not DEEP,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.data_too_large],
    "database": None,
}

RUN_BUDGET_SECONDS = 150.0
"""Wall time allowed for one mutated file through the three commands (shared machine; a hang takes forever)."""

MAX_STEPS = 8
"""Scenario horizons are capped at this many samples before simulating."""

NAMES = ["x1", "x2", "q", "v", "theta1", "theta2", "m1", "c1", "k1", "u", "k", "t", "T", "pi", "nope", "__import__"]
FUNCTIONS = ["sin", "cos", "exp", "log", "sqrt", "tanh", "abs", "sign", "min", "max", "eval", "open"]

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.sampled_from([0, 1, -1, 0.5, 1e-300, 1e300, 10**400, -(10**30), float("nan"), float("inf")]),
)


def _expressions():
    leaf = st.one_of(st.sampled_from(NAMES), st.integers(-5, 100).map(str), st.sampled_from(["0.1", "1e308", "1e-320", "9**9**9", "2**1000"]))

    def extend(children):
        binary = st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**"]), children).map(lambda t: f"({t[0]} {t[1]} {t[2]})")
        call = st.tuples(st.sampled_from(FUNCTIONS), st.lists(children, min_size=1, max_size=2)).map(lambda t: f"{t[0]}({', '.join(t[1])})")
        return st.one_of(binary, call, children.map(lambda c: f"-{c}"))

    return st.recursive(leaf, extend, max_leaves=12)


expressions = _expressions()
junk_text = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=30)
values = st.one_of(
    numbers, expressions, junk_text, st.booleans(), st.none(),
    st.lists(numbers, max_size=3), st.lists(st.lists(numbers, min_size=1, max_size=3), min_size=1, max_size=3),
    st.dictionaries(st.sampled_from(NAMES + ["value", "unknown", "bounds", "type", "steps"]), numbers, max_size=3),
)


def _leaves(node, prefix=()):
    """Every (path, value) of a document, mappings and lists included."""
    out = [(prefix, node)]
    if isinstance(node, dict):
        for key, value in node.items():
            out += _leaves(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += _leaves(value, (*prefix, i))
    return out


def _apply(document, mutation, data):
    kind = mutation
    leaves = [(p, v) for p, v in _leaves(document) if p]
    if kind in ("number", "scale"):  # a number where a number was: these files get past the schema
        numeric = [p for p, v in leaves if isinstance(v, (int, float)) and not isinstance(v, bool)]
        leaves = [(p, None) for p in numeric] or leaves
    path = data.draw(st.sampled_from([p for p, _ in leaves]), label="path")
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if kind == "delete" and isinstance(parent, dict):
        del parent[last]
    elif kind == "add-key" and isinstance(parent, dict):
        parent[data.draw(st.sampled_from(NAMES + ["extra", "x0", "truth", "P0", "plant_case"]), label="new key")] = data.draw(values, label="new value")
    elif kind == "expression":
        parent[last] = data.draw(expressions, label="expression")
    elif kind == "number":
        parent[last] = data.draw(numbers, label="number")
    elif kind == "scale" and isinstance(parent[last], (int, float)) and not isinstance(parent[last], bool):
        factor = data.draw(st.sampled_from([0, -1, 2, 0.5, 1e3, 1e-3, 1.0000001]), label="factor")
        parent[last] = parent[last] * factor
    elif kind == "duplicate-structure" and isinstance(parent, (dict, list)):
        parent[last] = copy.deepcopy(document)  # a whole case where a value was
    else:
        parent[last] = data.draw(values, label="value")


def _cap_steps(document) -> None:
    scenarios = document.get("scenarios") if isinstance(document, dict) else None
    if isinstance(scenarios, dict):
        for scenario in scenarios.values():
            if isinstance(scenario, dict) and isinstance(scenario.get("steps"), int) and not isinstance(scenario.get("steps"), bool):
                scenario["steps"] = max(min(scenario["steps"], MAX_STEPS), -MAX_STEPS)


def _dump(document) -> str:
    try:
        return yaml.safe_dump(document, sort_keys=False, allow_unicode=True)
    except (yaml.YAMLError, RecursionError, OverflowError):
        return "name: [unterminated\n"


def _run(args):
    result = CliRunner().invoke(cli, args)
    output = result.output + (result.stderr if result.stderr_bytes is not None else "")
    crashed = result.exception is not None and not isinstance(result.exception, SystemExit)
    assert not crashed, (args, repr(result.exception), output)
    assert result.exit_code in (0, 1, 2), (args, result.exit_code, output)
    assert "internal error" not in output, (args, output)
    assert "Traceback" not in output, (args, output)
    return result.exit_code


mutations = st.lists(
    st.sampled_from(["value", "number", "scale", "scale", "scale", "expression", "delete", "add-key", "duplicate-structure"]), min_size=1, max_size=2
)


def _fuzz_one(data, tmp_path_factory, run_models: bool) -> None:
    base = data.draw(st.sampled_from([TINY, MECH]), label="base")
    document = yaml.safe_load(base)
    for mutation in data.draw(mutations, label="mutations"):
        _apply(document, mutation, data)
    _cap_steps(document)
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "case.yaml"
    path.write_text(_dump(document), encoding="utf-8")
    started = time.monotonic()
    status = _run(["validate", str(path)])
    event(f"validate exit {status}")
    if status == 0 and run_models:
        analyzed = _run(["analyze", str(path)])
        event(f"analyze exit {analyzed}")
        if analyzed == 0:
            event(f"simulate exit {_run(['simulate', str(path), '--out', str(folder / 'out'), '--json', '--engine', 'numpy'])}")
    elapsed = time.monotonic() - started
    assert elapsed < RUN_BUDGET_SECONDS and math.isfinite(elapsed), (elapsed, path.read_text())


@settings(max_examples=EXAMPLES or (2000 if DEEP else 60), **COMMON)
@given(data=st.data())
def test_fuzz_validate_refuses_or_accepts_cleanly(data, tmp_path_factory):
    _fuzz_one(data, tmp_path_factory, run_models=False)


@settings(max_examples=EXAMPLES or (300 if DEEP else 10), **COMMON)
@given(data=st.data())
def test_fuzz_analyze_and_simulate_refuse_or_run_cleanly(data, tmp_path_factory):
    _fuzz_one(data, tmp_path_factory, run_models=True)
