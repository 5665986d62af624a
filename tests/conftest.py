"""Shared fixtures: paths of the shipped cases and a cache of their analyses."""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import pytest

# ---------------------------------------------------------------- hypothesis profiles (issue 11)
# ``ci`` (the default): derandomized, a fixed number of examples, no deadline - every run of the
# suite draws the same cases on every machine.  ``deep``: thousands of examples (test_any_system.py
# multiplies by 5: 10 000 generated cases, about an hour of CPU), selected with DTCTL_HYPOTHESIS=deep
# (docs/any-system.md); random, so each deep run explores new cases - a failure prints its
# reproduction blob (@reproduce_failure) and the case file's text.
try:
    from hypothesis import HealthCheck, settings

    _SLOW_DATA = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
    settings.register_profile("ci", derandomize=True, database=None, max_examples=40, deadline=None, print_blob=True, suppress_health_check=_SLOW_DATA)
    settings.register_profile("deep", derandomize=False, database=None, max_examples=2000, deadline=None, print_blob=True, suppress_health_check=_SLOW_DATA)
    settings.load_profile(os.environ.get("DTCTL_HYPOTHESIS", "ci"))
except ImportError:  # hypothesis is a dev extra; modules that need it skip themselves
    pass

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"

SYMPY_SEED = 0


@pytest.fixture(autouse=True)
def _sympy_random_from_one_seed():
    """sympy's random choices from one seed in every test, its generator's state restored after.

    The tests' own ``sympy.simplify`` and ``sympy.factor`` oracles draw evaluation points from
    ``sympy.core.random.rng``, which sympy seeds from the operating system: unseeded, one call in
    a few hundred can run for minutes (dtctl/symbolic/seeded.py, which does the same for dtctl's
    own calls).  With it a test costs the same in every run, on every machine.
    """
    from dtctl.symbolic.seeded import repeatable_random

    with repeatable_random(SYMPY_SEED):
        yield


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
