"""q0(eta), the zero dynamics' nonlinear map, stays cheap on large polynomial cases (issue 11 item 5).

``sympy.simplify`` was unbounded in :mod:`dtctl.symbolic.zero_dynamics` and
:mod:`dtctl.numeric.attraction.maps`; large expressions are now only
cancelled (:func:`~dtctl.symbolic.zero_dynamics.bounded_simplify`).  The map
is checked against the plant's own rows on the zero manifold, evaluated
without dtctl's symbolic path.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy

from dtctl.analysis import analyze
from dtctl.case.loader import load_case
from dtctl.numeric.attraction.maps import prepare
from dtctl.symbolic.zero_dynamics import SIMPLIFY_MAX_OPS, bounded_simplify

# analyze took 17 s here, 15 of them in simplify of the degree-7 q0; now ~3 s (cancel)
LARGE = """
name: zd-large
kind: discrete
states: [x1, x2, x3, x4, x5]
input: u
dynamics:
  x1: 0.5*x2 + u
  x2: 0.3*x2 + 0.01*(x1 + x2 - x3 + 2*x4 + x5)**7 + 0.2*u
  x3: 0.2*x3 + 0.1*x2*x4 - 0.05*(x3 + x5)**5
  x4: 0.4*x4 - 0.02*(x2 + x3 + x4)**6
  x5: 0.1*x5 + 0.03*(x2 - x4)**4 + 0.1*u
output: x1
tracking: {poles: [0.5]}
"""


def _rows(x, u):
    x1, x2, x3, x4, x5 = x
    return np.array([
        0.5 * x2 + u,
        0.3 * x2 + 0.01 * (x1 + x2 - x3 + 2 * x4 + x5) ** 7 + 0.2 * u,
        0.2 * x3 + 0.1 * x2 * x4 - 0.05 * (x3 + x5) ** 5,
        0.4 * x4 - 0.02 * (x2 + x3 + x4) ** 6,
        0.1 * x5 + 0.03 * (x2 - x4) ** 4 + 0.1 * u,
    ])


def test_large_polynomial_zero_dynamics_map_is_the_plants_rows_on_the_zero_manifold(tmp_path):
    path = tmp_path / "zd-large.yaml"
    path.write_text(LARGE)
    result = analyze(load_case(path))
    data = result.to_dict()
    assert data["relative_degree"] == 1 and data["xi"] == ["x1"]
    # dtctl's internal coordinates (x4, x3, x2 - x1/5, x5 - x1/10); on the zero manifold x1 = 0 and
    # the law holds y(k+1) = x1(k+1) = 0.5 x2 + u = 0, so u = -x2/2
    assert data["internal"] == ["x4", "x3", "-x1/5 + x2", "-x1/10 + x5"]
    q0, eta = result.zero.q0, result.zero.eta_symbols
    assert q0 is not None and any(sympy.count_ops(q) > SIMPLIFY_MAX_OPS for q in q0)  # the bounded path ran
    functions = sympy.lambdify(eta, list(q0), "math")
    rng = np.random.default_rng(11)
    for point in rng.uniform(-0.6, 0.6, (6, 4)):
        x = np.array([0.0, point[2], point[1], point[0], point[3]])
        nxt = _rows(x, -x[1] / 2)
        assert abs(nxt[0]) <= 1e-15  # stays on the zero manifold
        expected = np.array([nxt[3], nxt[2], nxt[1] - nxt[0] / 5, nxt[4] - nxt[0] / 10])
        # rational coefficients evaluated in double precision: terms of size <= 1, ~1e-15 each, tens of terms
        np.testing.assert_allclose(functions(*point), expected, rtol=0, atol=1e-12)
    # the Jacobian of q0 at 0 is the implicit-function-theorem Jacobian
    jac = np.array(sympy.Matrix(q0).jacobian(eta).subs({e: 0 for e in eta}), dtype=float)
    np.testing.assert_allclose(jac, np.array(data["zero_dynamics"]["jacobian"], dtype=float), atol=1e-15)


def test_bounded_simplify_simplifies_small_expressions_and_cancels_large_ones():
    a, b = sympy.symbols("a b", real=True)
    assert bounded_simplify(sympy.sin(a) ** 2 + sympy.cos(a) ** 2) == 1
    large = sympy.expand((1 + a + b) ** 12) / sympy.expand((1 + a + b) ** 10)
    assert sympy.count_ops(large) > SIMPLIFY_MAX_OPS
    assert sympy.expand(bounded_simplify(large) - (1 + a + b) ** 2) == 0  # cancel is exact


def test_fixed_point_check_of_a_large_map_whose_constant_is_a_sum_of_nested_radicals():
    # sqrt(k + 2 + 2 sqrt(k + 1)) = 1 + sqrt(k + 1): each term is 0, but neither sympy's automatic
    # evaluation nor cancel denests it; 40 such terms exceed SIMPLIFY_MAX_OPS, so simplify is not tried
    # and the 50-digit check decides (an exact zero evaluates below 1e-40; 1e-6 is not zero)
    e = sympy.Symbol("e1", real=True)
    zero = sum(sympy.Rational(1, k) * (sympy.sqrt(k + 2 + 2 * sympy.sqrt(k + 1)) - 1 - sympy.sqrt(k + 1)) for k in range(1, 41))
    assert not zero.is_Number and sympy.count_ops(zero) > SIMPLIFY_MAX_OPS
    exprs, _ = prepare([sympy.Rational(1, 2) * e + zero], [e], {})
    assert len(exprs) == 1
    with pytest.raises(ValueError, match="not a fixed point"):
        prepare([sympy.Rational(1, 2) * e + zero + sympy.Rational(1, 10**6)], [e], {})


# ---------------------------------------------------------------- maps about an equilibrium that needs an input

# x(k+1) with the rest point x_e = (1, 0), u_e = 1 (the input's name in `equilibrium`): y_e = 1 and
# eta = x2 - x1/5 is -1/5 at rest.  The same plant written about the origin is SHIFTED_BACK (x1 -> x1 + 1).
HELD_AT_ONE = """
name: held-at-one
kind: discrete
states: [x1, x2]
input: u
dynamics:
  x1: 0.5*x2 + u
  x2: 0.8*x2 - x2**3 + (x1 - 1) + 0.2*(u - 1)
output: x1
equilibrium: {x1: 1, u: 1}
tracking: {poles: [0.5]}
"""
SHIFTED_BACK = """
name: held-at-zero
kind: discrete
states: [x1, x2]
input: u
dynamics:
  x1: 0.5*x2 + u - 1
  x2: 0.8*x2 - x2**3 + x1 + 0.2*(u - 1)
output: x1
equilibrium: {u: 1}
tracking: {poles: [0.5]}
"""


def _analysis(tmp_path, name, text, **options):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return analyze(load_case(path), **options)


def test_zero_dynamics_about_an_equilibrium_with_an_input_at_rest(tmp_path):
    # on e = 0 (y = 1): u = 1 - x2/2 and x2+ = 0.7 x2 - x2^3, eta - eta_e = x2: q0(eta) = 0.7 eta - eta^3.
    # Before, the map was that of y = 0 (q0 = 0.7 eta - eta^3 - 6/5, origin not a fixed point: an
    # internal error under --attraction).  Basin: the period-2 orbit eta^2 = 1.7 bounds it.
    result = _analysis(tmp_path, "held-at-one", HELD_AT_ONE, attraction=True)
    (q,), (eta,) = result.zero.q0, result.zero.eta_symbols
    assert sympy.expand(q - (sympy.Rational(7, 10) * eta - eta**3)) == 0
    region = result.to_dict()["attraction"]
    edge = 1.7 ** 0.5
    assert region["certified"] and 0.99 * edge <= region["ball_radius"] <= edge, region["ball_radius"]


def test_tracking_loop_map_about_an_equilibrium_with_an_input_at_rest(tmp_path):
    from dtctl.numeric import attraction as att

    maps = {}
    for name, text in (("held-at-one", HELD_AT_ONE), ("held-at-zero", SHIFTED_BACK)):
        result = _analysis(tmp_path, name, text)
        loop = att.tracking_loop(result.case.model, result.form, result.internal.eta, result.tracking.alpha)
        assert loop.next is not None, loop.reason
        maps[name] = sympy.lambdify(loop.symbols, list(loop.next), "math")
    # by hand, e = x1 - 1, w = eta - eta_e = x2 - e/5: the law u = 1 + e/2 - x2/2 gives e+ = e/2 and
    # x2+ = 0.7 x2 - x2^3 + 1.1 e, so w+ = 0.7 (w + e/5) - (w + e/5)^3 + e
    rng = np.random.default_rng(5)
    for e, w in rng.uniform(-0.8, 0.8, (6, 2)):
        expected = [0.5 * e, 0.7 * (w + e / 5) - (w + e / 5) ** 3 + e]
        for name, fn in maps.items():  # exact rationals, a few terms: rounding only
            np.testing.assert_allclose(fn(e, w), expected, rtol=0, atol=1e-14, err_msg=name)
    certified = att.certify_loop(att.tracking_loop(result.case.model, result.form, result.internal.eta, result.tracking.alpha))
    assert certified.certified
