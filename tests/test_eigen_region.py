"""Tests of dtctl.numeric.eigen_region (stability intervals of large models from eigenvalues).

Oracles: the symbolic Jury path of dtctl.analysis where both run (flexlink,
flexlink-sigma2, the m = 1 builder case), the thesis bounds, and for the
multi-mode cases a 30-digit evaluation of the exact symbolic Jacobian with
mpmath's eigenvalue solver (independent of the lambdified numpy path).
"""

from __future__ import annotations

import functools
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy

from dtctl.analysis import BOX_POINTS_PER_AXIS, analyze, jury_map
from dtctl.case.loader import load_case
from dtctl.numeric.eigen_region import (
    SYMBOLIC_MAX_ORDER,
    eigenvalue_margin,
    eigenvalue_regions,
    eigenvalue_stable_map,
    needs_numeric_path,
)

CASES = Path(__file__).resolve().parent.parent / "cases"


def _case_path(name: str) -> Path:
    # the multi-mode cases live in cases/ (or, before the move, in cases/multimode/)
    for path in (CASES / f"{name}.yaml", CASES / "multimode" / f"{name}.yaml"):
        if path.exists():
            return path
    raise FileNotFoundError(name)


@functools.lru_cache(maxsize=None)
def _free_analysis(name: str):
    case = load_case(_case_path(name))
    return analyze(case, free=[s.name for s in case.model.design])


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    # brentq refines both margins to tol 1e-12 (absolute/relative); 1e-9 is the contract of issue 13
    return abs(a - b) <= 1e-9 * max(1.0, abs(a))


@pytest.mark.parametrize("name", ["flexlink", "flexlink-sigma2", "flexlink-m1"])
def test_numeric_intervals_equal_the_symbolic_ones(name):
    result = _free_analysis(name)
    assert result.jury.method == "symbolic"  # order 2 <= SYMBOLIC_MAX_ORDER
    numeric = eigenvalue_regions(result.model, result.zero.jacobian, result.jury.free, BOX_POINTS_PER_AXIS)
    assert set(numeric) == set(result.jury.regions)
    for symbol, interval in result.jury.regions.items():
        other = numeric[symbol]
        assert interval.contains_default == other.contains_default
        assert _close(interval.lower, other.lower), (symbol, interval, other)
        assert _close(interval.upper, other.upper), (symbol, interval, other)


def test_thesis_bounds_on_the_numeric_path():
    flex = _free_analysis("flexlink")
    regions = eigenvalue_regions(flex.model, flex.zero.jacobian, flex.jury.free, BOX_POINTS_PER_AXIS)
    # eq 4.49: T < D2/k2 = 0.0229226 (thesis); beta1 < 1.5045 at T = 0.01, robust over M_L in [0, 2]
    # (tests/test_analysis_thesis.py derives 1.50454 from eq 4.48; the thesis prints 1.51)
    assert regions["T"].upper == pytest.approx(0.0229226, abs=1e-7)
    assert regions["beta1"].upper == pytest.approx(1.5045, abs=2e-4)
    sigma2 = _free_analysis("flexlink-sigma2")
    regions = eigenvalue_regions(sigma2.model, sigma2.zero.jacobian, sigma2.jury.free, BOX_POINTS_PER_AXIS)
    # eq 4.50: T < 2 D2/k2 = 0.0458453
    assert regions["T"].upper == pytest.approx(0.0458453, abs=1e-7)


def test_numeric_plane_equals_the_symbolic_jury_map():
    result = _free_analysis("flexlink")
    x_grid = np.linspace(0.0, 0.03, 31)[1:]
    y_grid = np.linspace(-2.0, 2.0, 41)
    symbolic = jury_map(result, "T", x_grid, "beta1", y_grid)
    model = result.model
    numeric = eigenvalue_stable_map(model, result.zero.jacobian, result.jury.free, model.symbol("T"), x_grid,
                                    model.symbol("beta1"), y_grid, 9)
    assert symbolic.any() and not symbolic.all()
    np.testing.assert_array_equal(numeric, symbolic)


def test_size_criterion():
    small = sympy.Matrix(SYMBOLIC_MAX_ORDER, SYMBOLIC_MAX_ORDER, lambda i, j: sympy.Symbol(f"a{i}{j}"))
    large = sympy.eye(SYMBOLIC_MAX_ORDER + 1)
    assert needs_numeric_path(small)[0] is False
    numeric, note = needs_numeric_path(large)
    assert numeric and f"order {SYMBOLIC_MAX_ORDER + 1}" in note


def _mp_radius(jacobian: sympy.Matrix, values: dict) -> float:
    exact = jacobian.xreplace({s: sympy.Rational(repr(v)) for s, v in values.items()})
    with mpmath.workdps(30):
        matrix = mpmath.matrix([[mpmath.mpf(sympy.N(entry, 30)) for entry in row] for row in exact.tolist()])
        return float(max(abs(e) for e in mpmath.eig(matrix, left=False, right=False)))


def test_two_mode_case_uses_the_numeric_path_and_its_frontier_is_a_unit_circle_crossing():
    case = load_case(_case_path("flexlink-m2"))
    result = analyze(case, free=["T", "beta1"])
    assert result.jury.method == "eigenvalues" and result.jury.conditions == ()
    assert result.to_dict()["jury"]["method"] == "eigenvalues"
    model = result.model
    T, beta1, ML = model.symbol("T"), model.symbol("beta1"), model.symbol("ML")
    # The design point T = 0.01 is not minimum phase on the Euler model with two modes (radius
    # 1.016 from the 30-digit verdict of analyze): no interval contains the default.
    assert result.zero_verdict.spectral_radius > 1.0
    assert not result.jury.regions["T"].contains_default
    # At beta1 = 1 with T free the frontier lies near T = 7e-4; bisect it here on the numeric margin
    # and check with mpmath at 30 digits that some box point is on the unit circle there.
    compiled = eigenvalue_margin(model, result.zero.jacobian, (T,), {}, BOX_POINTS_PER_AXIS)
    from dtctl.numeric.region import stability_interval

    interval = stability_interval(compiled.margin, 1e-4)
    assert interval.contains_default and interval.upper is not None and 5e-4 < interval.upper < 1e-3
    radii = [_mp_radius(result.zero.jacobian, {T: interval.upper, beta1: 1.0, ML: float(p[0])}) for p in compiled.box]
    # rho is Lipschitz in T with a constant of order 1/T ~ 1e3 here: 1e-12 in T is 1e-9 in rho
    assert max(radii) == pytest.approx(1.0, abs=1e-9)
    inside = [_mp_radius(result.zero.jacobian, {T: interval.upper * (1 - 1e-4), beta1: 1.0, ML: float(p[0])}) for p in compiled.box[::8]]
    assert max(inside) < 1.0


def test_attraction_on_large_models_refuses_quickly_and_says_why(tmp_path):
    from dtctl.numeric.attraction.closed_loop import MAX_MAP_STATES

    # At the shipped design the two-mode zero dynamics is unstable: refused from the analysis'
    # linearization, before any symbolic construction of the map.
    result = analyze(load_case(_case_path("flexlink-m2")), attraction=True)
    assert not result.attraction.certified
    assert "not stable" in result.attraction.solver_status and "1.016" in result.attraction.solver_status
    # At T = 0.0005 it is minimum phase (radius < 1): refused by the size limit, named.
    text = _case_path("flexlink-m2").read_text().replace("  T: 0.01 ", "  T: 0.0005 ")
    path = tmp_path / "flexlink-m2-small-T.yaml"
    path.write_text(text)
    small_T = analyze(load_case(path), attraction=True)
    assert small_T.zero_verdict.minimum_phase
    assert not small_T.attraction.certified
    assert f"n = 6 states > MAX_MAP_STATES = {MAX_MAP_STATES}" in small_T.attraction.solver_status
