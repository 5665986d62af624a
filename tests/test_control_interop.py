"""dtctl.control against python-control on every shipped case.

Oracles, all independent of dtctl's own numbers:

* python-control's ``zeros`` of the plant linearization are the zero-dynamics
  eigenvalues dtctl's analysis computes (for a system of relative degree g the
  n - g invariant zeros of the linearization are the eigenvalues of the
  linearized zero dynamics: thesis Definition 3.1 linearized);
* python-control's ``poles`` of the closed loop at rest are the tracking poles
  of the case file, the zero-dynamics eigenvalues and g zeros of the reference
  delay line (the nominal law makes the loop block triangular in (xi, eta));
* python-control's ``input_output_response`` of ``nlsys(case, "loop")``
  reproduces ``dtctl.sim.scenario.simulate`` of a nominal run step by step;
* python-control's own finite-difference ``linearize`` of ``nlsys(case)``
  agrees with dtctl's symbolic Jacobians;
* the round trip ``from_control(nlsys(case))`` analyzes to the same relative
  degree and zero dynamics.

Eigenvalue sets are compared by matching (linear_sum_assignment on distances),
never by sorting complex numbers.
"""

from __future__ import annotations

from functools import lru_cache

import control
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from dtctl import control as dc
from tests.conftest import analysis, loaded

SHIPPED = ["ch2-full", "ch3-partial", "ch5-io", "flexlink", "flexlink-sigma2", "flexlink-testbed"]


def _match(a, b, tol):
    """Largest distance between two multisets of complex numbers, paired optimally."""
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    assert a.size == b.size, (a, b)
    if a.size == 0:
        return
    cost = np.abs(a[:, None] - b[None, :])
    rows, cols = linear_sum_assignment(cost)
    worst = cost[rows, cols].max()
    assert worst <= tol, (a, b, worst)


@lru_cache(maxsize=None)
def _plant(name):
    return dc.linearize(loaded(name))


@lru_cache(maxsize=None)
def _loop(name):
    return dc.linearize(loaded(name), "loop", analysis=analysis(name))


@pytest.mark.parametrize("name", SHIPPED)
def test_plant_zeros_are_the_zero_dynamics_eigenvalues(name):
    sys = _plant(name)
    assert sys.isdtime(strict=True)
    assert sys.state_labels == [s.name for s in loaded(name).model.states]
    assert sys.output_labels[0] == "y" and sys.input_labels == [loaded(name).model.input.name]
    zeros = control.zeros(sys[0, 0])
    verdict = analysis(name).zero_verdict
    expected = [] if verdict is None else verdict.eigenvalues
    # 1e-7: the zeros come from a generalized eigenvalue problem of a 4x4 pencil whose
    # entries reach 1e3 (flexible link, T = 0.01); its conditioning costs ~1e-9 here.
    _match(zeros, expected, 1e-7)


@pytest.mark.parametrize("name", SHIPPED)
def test_loop_poles_are_tracking_poles_zero_dynamics_and_the_delay_line(name):
    sys = _loop(name)
    case, result = loaded(name), analysis(name)
    g = result.degree.g
    zero = [] if result.zero_verdict is None else list(result.zero_verdict.eigenvalues)
    expected = list(case.spec.tracking.poles) + zero + [0.0] * g
    # ch3's tracking poles are a double 0.9 (a Jordan block): eigenvalues of a defective
    # matrix move by sqrt(eps * |A|) ~ 1e-8; 1e-6 leaves room for that.
    _match(control.poles(sys), expected, 1e-6)
    assert sys.dt == pytest.approx(dc._pieces(case, None).period)
    # From y_m(k+g) to y the nominal loop is a pure delay of g samples: G(z) = z^-g.
    for z in np.exp(1j * np.array([0.3, 1.1, 2.5])):
        assert abs(sys(z)[0, 0] - z ** (-g)) < 1e-6


@pytest.mark.parametrize("name", SHIPPED)
def test_nlsys_loop_reproduces_a_nominal_dtctl_run(name):
    from dtctl.case.loader import case_from_spec
    from dtctl.case.schema import ReferenceSpec, ScenarioSpec
    from dtctl.sim.scenario import simulate

    base = loaded(name)
    steps = 60
    # the case's reference, or (flexlink-sigma2 has no runs) a 0.1 rad quintic move in 0.3 s
    reference = base.spec.reference or ReferenceSpec(type="quintic", segments=[{"to": 0.1, "duration": 0.3}])
    probe = ScenarioSpec(controller="nominal", plant="discrete", steps=steps, reference=reference)
    spec = base.spec.model_copy(update={"scenarios": {"probe": probe}})
    case = case_from_spec(spec, base.file)
    result = analysis(name)
    run = simulate(case, result, "probe", engine="numpy")
    tr = run.batch.trajectories
    y, y_m = tr.y[:, 0], tr.y_m[:, 0]
    g = result.degree.g
    sys = dc.nlsys(case, "loop", analysis=result)
    n_points = steps + 1 - g
    t = np.arange(n_points) * sys.dt
    x0 = [*case.model.equilibrium, *[y_m[g - i] for i in range(1, g + 1)]]
    response = control.input_output_response(sys, t, y_m[g:g + n_points], x0)
    scale = max(1.0, float(np.max(np.abs(y))))
    # Same expressions, evaluated by two compilations (dtctl's cse'd lambdify and this
    # module's): rounding differences of ~1e-15 per step, amplified by at most
    # the loop's gain over 60 steps (radius < 1): 1e-9 is generous.
    assert np.max(np.abs(response.outputs[0] - y[:n_points])) <= 1e-9 * scale
    assert np.max(np.abs(response.outputs[0] - y_m[:n_points])) <= np.max(np.abs(y - y_m)) + 1e-12


@pytest.mark.parametrize("name", SHIPPED)
def test_python_control_linearize_agrees_with_the_symbolic_jacobians(name):
    case = loaded(name)
    sys = dc.nlsys(case)
    x0 = np.array(case.model.equilibrium, dtype=float)
    numeric = control.linearize(sys, x0, [0.0])
    plant = _plant(name)
    if sys.isctime(strict=True):
        if case.model.discretization != "euler":
            pytest.skip("taylor2: the discrete Jacobian is not I + T A_c")
        T = plant.dt
        A, B = np.eye(len(x0)) + T * numeric.A, T * numeric.B
    else:
        A, B = numeric.A, numeric.B
    # python-control differentiates numerically (forward differences, step 1e-6):
    # its error is about 1e-6 times the second derivative, relative to the entries.
    scale = max(1.0, np.max(np.abs(plant.A)))
    assert np.max(np.abs(A - plant.A)) <= 1e-4 * scale
    assert np.max(np.abs(B - plant.B)) <= 1e-4 * max(1.0, np.max(np.abs(plant.B)))


@pytest.mark.parametrize("name", SHIPPED)
def test_round_trip_from_control_keeps_relative_degree_and_zero_dynamics(name):
    from dtctl.analysis import analyze

    case = loaded(name)
    period = dc._pieces(case, None).period
    back = dc.from_control(dc.nlsys(case), method=case.model.discretization or "euler", period=period, unknown=[s.name for s in case.model.unknown])
    again = analyze(back)
    original = analysis(name)
    assert again.degree.g == original.degree.g
    assert [s.name for s in back.model.unknown] == [s.name for s in case.model.unknown]
    if original.zero_verdict is None:
        assert again.zero_verdict is None
    else:
        # the traced model carries the design values as rationals of their floats: 1e-9
        _match(again.zero_verdict.eigenvalues, original.zero_verdict.eigenvalues, 1e-9)


def test_from_control_state_space_and_refusals():
    from dtctl.analysis import analyze

    sys = control.ss([[0.5, 1.0], [0.0, 0.2]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], 1)
    case = dc.from_control(sys, name="two-states")
    result = analyze(case)
    assert result.degree.g == 2
    assert result.zero_verdict is None

    def branching(t, x, u, params):
        return [x[0] if x[0] > 0 else -x[0] + u[0]]

    with pytest.raises(dc.TracingError, match="concrete value"):
        dc.from_control(control.nlsys(branching, None, states=1, inputs=1, outputs=1, dt=1))

    def time_varying(t, x, u, params):
        return [0.5 * x[0] + t * u[0]]

    with pytest.raises(dc.TracingError, match="time"):
        dc.from_control(control.nlsys(time_varying, None, states=1, inputs=1, outputs=1, dt=1))
    with pytest.raises(dc.TracingError, match="period"):
        dc.from_control(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]))
    with pytest.raises(dc.TracingError, match="one input"):
        dc.from_control(control.ss([[0.5]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]], 1))


def test_from_control_traces_numpy_functions():
    def update(t, x, u, params):
        return [0.5 * x[0] + params["a"] * np.tanh(x[1]), 0.2 * x[1] + np.sin(x[0]) ** 2 + u[0]]

    def output(t, x, u, params):
        return [x[0]]

    sys = control.nlsys(update, output, states=["p", "q"], inputs=["f"], outputs=["y"], dt=1, params={"a": 0.3})
    case = dc.from_control(sys, unknown=["a"])
    assert case.spec.dynamics["p"].replace(" ", "") in ("0.5*p+a*tanh(q)", "a*tanh(q)+0.5*p", "p/2+a*tanh(q)", "a*tanh(q)+p/2")
    assert case.spec.parameters["a"].unknown
    # the case's map and the python-control function agree at a random point
    from dtctl.numeric.compile import compile_model  # noqa: F401  (import check only)

    point = {"p": 0.3, "q": -0.7, "f": 0.1}
    symbols = {s.name: s for s in (*case.model.states, case.model.input, *case.model.parameters)}
    subs = {symbols[k]: v for k, v in point.items()}
    subs[symbols["a"]] = 0.3
    mapped = [float(e.xreplace(subs)) for e in case.model.f]
    direct = update(0, np.array([0.3, -0.7]), np.array([0.1]), {"a": 0.3})
    assert np.allclose(mapped, direct, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", SHIPPED)
def test_loop_agrees_with_the_closed_loop_verdicts_jacobian(name):
    """Two independent implementations of the same loop: this module's symbolic Jacobian and
    dtctl.numeric.loop's finite differences of the compiled step (anysys branch; skipped
    until it is merged). Their plant-state blocks must have the same spectrum."""
    loop = pytest.importorskip("dtctl.numeric.loop", reason="dtctl.numeric.loop (closed-loop verdict) not merged yet")
    from dtctl.numeric.compile import compile_model

    case, result = loaded(name), analysis(name)
    compiled = compile_model(result)
    values = np.array([case.model.values[s] for s in compiled.value_symbols], dtype=float)[None, :]
    jacobian = loop.closed_loop_jacobian(compiled, np.asarray(result.tracking.alpha, dtype=float), values, values,
                                         np.asarray(case.model.equilibrium, dtype=float), controller="nominal", plant="discrete")
    n = case.model.n
    mine = np.linalg.eigvals(_loop(name).A[:n, :n])
    # finite differences: ~1e-9 for simple eigenvalues, ~3e-5 for ch3's double 0.9 (its docstring)
    _match(np.linalg.eigvals(jacobian[0]), mine, 1e-4)
