"""Shared fixtures: paths of the shipped cases and a cache of their analyses."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"


def case_path(name: str) -> Path:
    """Path of a shipped case file."""
    return CASES / f"{name}.yaml"


@lru_cache(maxsize=None)
def loaded(name: str):
    """The loaded shipped case (cached: symbolic work happens once per test session)."""
    from dtctl.case.loader import load_case

    return load_case(case_path(name))


@lru_cache(maxsize=None)
def analysis(name: str, free: tuple = ()):
    """The analysis of a shipped case (cached)."""
    from dtctl.analysis import analyze

    return analyze(loaded(name), free=free)


@pytest.fixture
def ch3_text() -> str:
    """The ch3-partial case file's text, a valid base for mutations."""
    return case_path("ch3-partial").read_text()
