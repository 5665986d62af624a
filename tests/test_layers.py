"""The layers run one way and keep no hidden state: the report's run tasks, module-level caches, imports."""

from __future__ import annotations

import ast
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
    return found


# Module-level caches that remain, and why (PreparedCase, owned by the caller, is the cache otherwise):
ALLOWED_CACHES = {
    # the one jinja environment: built once, holds no data of any case
    "templates/__init__.py": ["environment"],
    # a sweep worker process prepares the plan's case once for all its batches (the plan's text is the key);
    # owned by the sweep ("speed" helper): the report's tasks prepare their case per task instead
    "sweep/worker.py": ["prepared"],
}


def test_no_module_level_cache_beyond_the_listed_ones():
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        names = _cache_decorated(ast.parse(path.read_text(encoding="utf-8")))
        if names:
            found[path.relative_to(PACKAGE).as_posix()] = names
    assert found == ALLOWED_CACHES
