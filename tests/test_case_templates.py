"""`dtctl case new` templates analyze and simulate as written.

The oracles are closed forms of each template's model (given in the comments
of the template files): the relative degree read off the equations and the
zero-dynamics eigenvalues of the linearized internal dynamics.
"""

from __future__ import annotations

import cmath

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.optimize import linear_sum_assignment

from dtctl.cli.main import cli
from dtctl.templates import CASE_TEMPLATES

T = 0.01
EXPECTED = {
    # x3(k+1) = 0.5 x3 + 0.2 x1 with y = x1 = 0: eigenvalue 0.5; u reaches y at k + 2
    "discrete": (2, [0.5]),
    # Euler pendulum: q(k+2) sees u (g = n = 2): no zero dynamics
    "continuous": (2, []),
    # load J2 w2' = -ks q2 - d2 w2 with q1 = 0: s^2 + 2 s + 4 = 0, Euler z = 1 + T s
    "mechanics": (2, [1 + T * s for s in (-1 + cmath.sqrt(-3), -1 - cmath.sqrt(-3))]),
    # y1(k+1) = y0 = 0 and u1(k+1) = u = -(d/c) u1: eigenvalues 0 and -d/c = -0.4
    "io": (1, [0.0, -0.4]),
}


def _match(a, b, tol):
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    assert a.size == b.size, (a, b)
    if a.size:
        cost = np.abs(a[:, None] - b[None, :])
        rows, cols = linear_sum_assignment(cost)
        assert cost[rows, cols].max() <= tol, (a, b)


@pytest.mark.parametrize("kind", CASE_TEMPLATES)
def test_template_analyzes_and_simulates_as_written(kind, tmp_path):
    from dtctl import analyze, load_case, simulate

    runner = CliRunner()
    result = runner.invoke(cli, ["case", "new", "--template", kind, "--name", f"t-{kind}"])
    assert result.exit_code == 0, result.output
    path = tmp_path / "case.yaml"
    path.write_text(result.output)
    case = load_case(path)
    assert case.name == f"t-{kind}"
    assert case.spec.units is not None
    analysis = analyze(case)
    g, eigenvalues = EXPECTED[kind]
    assert analysis.degree.g == g
    found = [] if analysis.zero_verdict is None else analysis.zero_verdict.eigenvalues
    _match(found, eigenvalues, 1e-12)  # exact arithmetic up to one eigenvalue solve
    assert analysis.regressor is not None  # every template has something to estimate
    for name in case.spec.scenarios:
        run = simulate(case, name, analysis=analysis, engine="numpy").run_dict()
        assert run["stable"], (kind, name, run)
        assert run["held_steps"] == 0


def test_case_new_refuses_to_overwrite(tmp_path):
    target = tmp_path / "mine.yaml"
    target.write_text("keep me")
    result = CliRunner().invoke(cli, ["case", "new", "--out", str(target)])
    assert result.exit_code == 2
    assert target.read_text() == "keep me"
    fresh = tmp_path / "fresh.yaml"
    assert CliRunner().invoke(cli, ["case", "new", "--template", "io", "--out", str(fresh)]).exit_code == 0
    assert fresh.read_text().startswith("# An input-output model")
