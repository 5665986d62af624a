"""The layers run one way and keep no hidden state: the report's run tasks, module-level caches, imports."""

from __future__ import annotations

import ast
import fnmatch
import re
from collections import Counter
from pathlib import Path

from conftest import CASES

PACKAGE = Path(__file__).resolve().parents[1] / "dtctl"


def test_report_tasks_split_each_case_into_at_most_jobs_balanced_parts():
    """Each task prepares its case once, so a case is prepared at most ``jobs`` times; the parts are LPT-balanced."""
    from dtctl.case.loader import load_case
    from dtctl.report.collect import _cost, _tasks

    cases = [load_case(CASES / "flexlink.yaml"), load_case(CASES / "ch3-partial.yaml")]
    for jobs in (1, 2, 3):
        tasks = _tasks(cases, None, jobs)
        assert [cost for cost, _, _ in tasks] == sorted((cost for cost, _, _ in tasks), reverse=True)
        for case in cases:
            mine = [(cost, names) for cost, c, names in tasks if c is case]
            assert len(mine) == min(jobs, len(case.spec.scenarios))
            assert Counter(n for _, names in mine for n in names) == Counter(list(case.spec.scenarios))  # each run once
            costs = [_cost(case, n) for n in case.spec.scenarios]
            for cost, names in mine:
                assert cost == sum(_cost(case, n) for n in names)
                # greedy longest-first onto the lightest part: no part exceeds the mean by more than one run
                assert cost <= sum(costs) / len(mine) + max(costs)


def _cache_decorated(tree: ast.AST) -> list[str]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for decorator in node.decorator_list:
                target = decorator.func if isinstance(decorator, ast.Call) else decorator
                name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
                if name in ("lru_cache", "cache"):  # cached_property lives with its instance: not module state
                    found.append(node.name)
    for node in getattr(tree, "body", []):  # a module-level empty dict or list, filled later: a cache by another name
        target, value = (node.targets[0], node.value) if isinstance(node, ast.Assign) else (node.target, node.value) if isinstance(node, ast.AnnAssign) else (None, None)
        empty = isinstance(value, (ast.Dict, ast.List)) and not (value.keys if isinstance(value, ast.Dict) else value.elts)
        empty = empty or (isinstance(value, ast.Call) and getattr(value.func, "id", "") in ("dict", "list", "OrderedDict") and not value.args)
        if empty and isinstance(target, ast.Name):
            found.append(target.id)
    return found


# Module-level caches that remain, and why (PreparedCase, owned by the caller, is the cache otherwise):
ALLOWED_CACHES = {
    # the one jinja environment: built once, holds no data of any case
    "templates/__init__.py": ["environment"],
    # a sweep worker process prepares the plan's case once for all its batches (key: the case text's
    # sha256; at most PREPARED_CASES kept, oldest dropped): the report's tasks prepare their case per task
    "sweep/worker.py": ["_PREPARED"],
    # the compiler's --version by (path, size, mtime), and ctypes callbacks that must outlive the C library
    # that calls them (no case data)
    "codegen/build.py": ["_version", "_KEEP"],
    # the source text of dtctl's own step functions, read once (no case data)
    "codegen/transpile.py": ["_source_of"],
    # the disk-cached loops' binding modules this process imported, by (cache folder, text sha256), so that the
    # loops binding the same step functions share one (compiled once); no case data beyond what sys.modules holds anyway
    "sim/jitcache.py": ["_BINDING_MODULES"],
}


def test_no_module_level_cache_beyond_the_listed_ones():
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        names = _cache_decorated(ast.parse(path.read_text(encoding="utf-8")))
        if names:
            found[path.relative_to(PACKAGE).as_posix()] = names
    assert found == ALLOWED_CACHES


FORBIDDEN_FROM_SIM = ("dtctl.case", "dtctl.cli", "dtctl.report")
"""Layers above the simulation: sim/ reads CompiledModel and plain data, never these."""

SIM_BRIDGE = "sim/scenario.py"
"""The one bridge from a case to a RunSpec (docs/architecture.md): it may read dtctl.case, not the CLI or reports."""


def _imported_modules(tree: ast.AST) -> list[str]:
    """Every module an ``import``/``from`` statement (at any depth) or an ``__import__("...")``/``import_module("...")`` names."""
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
            names.extend(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name in ("__import__", "import_module"):
                names.append(node.args[0].value)
    return names


def _forbidden(modules, prefixes) -> list[str]:
    return [m for m in modules if any(m == p or m.startswith(p + ".") for p in prefixes)]


def test_sim_does_not_import_the_case_cli_or_report_layers():
    bad = {}
    for path in sorted((PACKAGE / "sim").rglob("*.py")):
        relative = path.relative_to(PACKAGE).as_posix()
        prefixes = ("dtctl.cli", "dtctl.report") if relative == SIM_BRIDGE else FORBIDDEN_FROM_SIM
        found = _forbidden(_imported_modules(ast.parse(path.read_text(encoding="utf-8"))), prefixes)
        if found:
            bad[relative] = found
    assert bad == {}


def test_the_import_walk_sees_nested_and_dynamic_imports():
    """The walk above is not vacuous: it finds an import inside a function and one by name."""
    source = "def f():\n    from dtctl.case.schema import ReferenceSpec\n    __import__('dtctl.report.html')\nimport numpy\n"
    found = _forbidden(_imported_modules(ast.parse(source)), FORBIDDEN_FROM_SIM)
    assert set(found) == {"dtctl.case.schema", "dtctl.case.schema.ReferenceSpec", "dtctl.report.html"}
    bridge = (PACKAGE / SIM_BRIDGE).read_text(encoding="utf-8")
    assert _forbidden(_imported_modules(ast.parse(bridge)), ("dtctl.case",))  # the bridge does read the case layer


README = PACKAGE.parent / "README.md"


def _module_map() -> list[str]:
    """The module names (backticked, glob patterns allowed) of the README's module map table."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Module map"):]
    section = section[: section.index("\n## ", 1)]
    names = []
    for line in section.splitlines():
        if line.startswith("| `"):
            first_cell = line.split("|")[1]
            names.extend(re.findall(r"`(dtctl[\w.*]*)`", first_cell))
    return names


def _modules() -> set[str]:
    """Every module and package of dtctl, dotted."""
    out = set()
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def test_every_module_the_readme_names_exists_and_every_top_level_one_is_named():
    modules = _modules()
    names = _module_map()
    assert len(names) >= 10, names  # the table was found
    missing = [name for name in names if not fnmatch.filter(modules, name)]
    assert missing == []
    top_level = {".".join(m.split(".")[:2]) for m in modules if m != "dtctl"}
    unnamed = sorted(m for m in top_level if not any(fnmatch.fnmatch(m, name) for name in names))
    assert unnamed == []
