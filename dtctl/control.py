"""python-control interop: dtctl cases as python-control systems, and back.

* :func:`linearize` gives a ``control.StateSpace`` of the plant at its
  equilibrium, or of the whole closed loop at rest under the nominal
  linearizing law (the controller with the case's parameter values);
* :func:`nlsys` gives a ``control.NonlinearIOSystem`` of the plant (discrete,
  or continuous for a continuous case) or of the discrete closed loop, that
  python-control can simulate (``input_output_response``) and interconnect;
* :func:`from_control` builds a :class:`~dtctl.case.loader.Case` from a
  python-control system whose update and output functions sympy can trace.

The closed loop ("loop") has the plant states, then ``g`` delay states
``ym_lag1 ... ym_lag<g>`` holding y_m(k+g-1), ..., y_m(k); its input ``ym_ahead``
is y_m(k+g), the preview the law of eq 2.14 needs, so the loop is causal. Its
outputs are ``y``, the input ``u`` and the error ``e`` = y(k) - y_m(k). Its
poles are the tracking poles, the zero-dynamics eigenvalues and ``g`` zeros of
the delay line; from ``ym_ahead`` to ``y`` it is a pure delay of ``g`` samples.

python-control is imported here, never by ``import dtctl``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy

__all__ = ["linearize", "nlsys", "from_control", "TracingError"]

WHICH = ("plant", "loop")
"""The systems a case gives: its plant, or its closed loop under the nominal law."""


class TracingError(ValueError):
    """A python-control system that :func:`from_control` cannot convert."""


def _control():
    import control

    return control


@dataclass(frozen=True)
class _Pieces:
    """Numeric-valued sympy pieces of a case, built once per call."""

    model: object
    values: dict
    period: float
    discrete_map: sympy.Matrix
    outputs: tuple
    output_names: tuple


def _pieces(case, values: dict | None) -> _Pieces:
    """Substitute constants and design values (and ``values`` overrides) into the model."""
    from dtctl.sim.scenario import run_period

    model = case.model
    overrides = dict(values or {})
    unknown_names = set(overrides) - {s.name for s in model.values}
    if unknown_names:
        raise ValueError(f"values: unknown names {sorted(unknown_names)}; the case declares {sorted(s.name for s in model.values)}")
    numeric = {s: sympy.Float(overrides.get(s.name, v)) for s, v in model.values.items()}
    period = run_period(case, {k: v for k, v in overrides.items()})
    outputs = (model.h, *model.outputs.values())
    names = ("y", *model.outputs.keys())
    return _Pieces(model, numeric, period, model.f, outputs, names)


def _numbers(matrix, point: dict) -> np.ndarray:
    evaluated = sympy.Matrix(matrix).xreplace(point).evalf(30)
    try:
        return np.array(evaluated.tolist(), dtype=float)
    except TypeError as exc:
        free = sorted({s.name for s in evaluated.free_symbols})
        raise ValueError(f"the linearization still depends on {free}: give their values") from exc


def _operating_point(pieces: _Pieces, at: dict | None) -> dict:
    model = pieces.model
    point = dict(zip(model.states, (sympy.Float(v) for v in model.equilibrium)))
    point[model.input] = sympy.Float(0)
    names = {s.name: s for s in (*model.states, model.input)}
    for key, value in (at or {}).items():
        if key not in names:
            raise ValueError(f"at: '{key}' is not a state or the input; expected one of {sorted(names)}")
        point[names[key]] = sympy.Float(value)
    return point


def linearize(case, which: str = "plant", at: dict | None = None, values: dict | None = None, analysis=None):
    """The linearization of a case's plant or closed loop, as a ``control.StateSpace``.

    Parameters
    ----------
    case : Case
        From :func:`dtctl.load_case`.
    which : {"plant", "loop"}
        ``plant``: the discrete model x(k+1) = f(x(k), u(k)) (the Euler or
        taylor2 model of a continuous case) at the operating point, outputs
        ``y`` and the named outputs. ``loop``: the closed loop at rest under
        the nominal law (module docstring), input ``ym_ahead``, outputs ``y``,
        ``u``, ``e``.
    at : dict, optional
        State (and input) name -> value of the plant's operating point
        (default: the case's equilibrium with u = 0). Only for ``plant``.
    values : dict, optional
        Parameter, constant or design name -> value, overriding the case's
        (e.g. ``{"T": 0.005}``).
    analysis : AnalysisResult, optional
        Reuse an analysis of ``case`` (``loop`` needs one; made when absent).

    Returns
    -------
    control.StateSpace
        Discrete, with ``dt`` the case's sampling period (1 for a discrete
        case) and named states, inputs and outputs.

    Raises
    ------
    ValueError
        For an unknown ``which``, name or value, or a loop whose law is not
        affine in u.
    """
    control = _control()
    pieces = _pieces(case, values)
    model = pieces.model
    if which == "plant":
        point = {**pieces.values, **_operating_point(pieces, at)}
        f = pieces.discrete_map
        x = sympy.Matrix(model.states)
        u = sympy.Matrix([model.input])
        outs = sympy.Matrix(pieces.outputs)
        A = _numbers(f.jacobian(x), point)
        B = _numbers(f.jacobian(u), point)
        C = _numbers(outs.jacobian(x), point)
        D = _numbers(outs.jacobian(u), point)
        return control.ss(
            A, B, C, D, pieces.period,
            states=[s.name for s in model.states], inputs=[model.input.name],
            outputs=list(pieces.output_names), name=f"{case.name}-plant",
        )
    if which == "loop":
        if at:
            raise ValueError("at: the loop is linearized at rest (its equilibrium); 'at' applies to which='plant'")
        loop = _loop_expressions(case, pieces, analysis)
        point = {**pieces.values, **loop.rest}
        state = sympy.Matrix(loop.states)
        inp = sympy.Matrix([loop.input])
        return control.ss(
            _numbers(loop.update.jacobian(state), point),
            _numbers(loop.update.jacobian(inp), point),
            _numbers(loop.output.jacobian(state), point),
            _numbers(loop.output.jacobian(inp), point),
            pieces.period,
            states=[s.name for s in loop.states], inputs=[loop.input.name],
            outputs=list(loop.output_names), name=f"{case.name}-loop",
        )
    raise ValueError(f"which='{which}': expected one of {', '.join(WHICH)}")


@dataclass(frozen=True)
class _Loop:
    states: tuple
    input: sympy.Symbol
    update: sympy.Matrix
    output: sympy.Matrix
    output_names: tuple
    rest: dict


def _loop_expressions(case, pieces: _Pieces, analysis) -> _Loop:
    """The nominal closed loop with a delay line of the reference (module docstring)."""
    from dtctl.analysis import analyze

    analysis = analysis if analysis is not None else analyze(case)
    form = analysis.form
    if form is None:
        raise ValueError(f"{case.file}: the relative degree is not defined at the equilibrium; there is no linearizing law to close the loop with")
    if not form.affine:
        raise ValueError(f"{case.file}: y(k+g) is not affine in u; the loop of a non-affine law (a Newton inversion) is not converted")
    model = pieces.model
    g = form.g
    alpha = [float(a) for a in analysis.tracking.alpha]
    taken = {s.name for s in (*model.states, model.input, *model.parameters, *model.constants, *model.design)}
    lags = tuple(sympy.Symbol(_fresh(f"ym_lag{i}", taken)) for i in range(1, g + 1))
    ahead = sympy.Symbol(_fresh("ym_ahead", taken))
    window = [*reversed(lags), ahead]  # y_m(k), ..., y_m(k+g)
    v = window[g] + sum(alpha[i - 1] * (window[g - i] - form.xi[g - i]) for i in range(1, g + 1))
    law = (v - form.A) / form.B
    x_next = pieces.discrete_map.xreplace({model.input: law})
    update = sympy.Matrix([*x_next, ahead, *lags[:-1]])
    output = sympy.Matrix([model.h, law, model.h - lags[-1]])
    equilibrium = dict(zip(model.states, (sympy.Float(v) for v in model.equilibrium)))
    y_rest = sympy.Float(model.h.xreplace({**pieces.values, **equilibrium}).evalf(30))
    rest = {**equilibrium, ahead: y_rest, **{lag: y_rest for lag in lags}}
    return _Loop((*model.states, *lags), ahead, update, output, ("y", "u", "e"), rest)


def _fresh(name: str, taken: set) -> str:
    while name in taken:
        name = name + "_"
    return name


# --- nonlinear systems -----------------------------------------------------------------------


def _lambdify(args, matrix):
    return sympy.lambdify(args, list(matrix), modules="numpy", cse=True)


def nlsys(case, which: str = "plant", values: dict | None = None, analysis=None):
    """A case's plant or closed loop as a ``control.NonlinearIOSystem``.

    Parameters
    ----------
    case : Case
        From :func:`dtctl.load_case`.
    which : {"plant", "loop"}
        ``plant``: the discrete map of a discrete case, or the continuous
        right-hand side dx/dt = F(x, u) of a continuous case (``dt = 0``).
        ``loop``: the discrete closed loop under the nominal law (module
        docstring), whatever the case's kind.
    values : dict, optional
        Constant or design name -> value, overriding the case's.
    analysis : AnalysisResult, optional
        Reuse an analysis of ``case`` (``loop`` only).

    Returns
    -------
    control.NonlinearIOSystem
        Its ``params`` are the case's physical parameters (name -> value):
        ``input_output_response(..., params={"M_L": 0.6})`` simulates another
        plant. The update and output functions are compiled with
        ``sympy.lambdify`` once and use numpy's elementary functions, so
        :func:`from_control` can trace them back.

    Raises
    ------
    ValueError
        For an unknown ``which`` or name, or a loop whose law is not affine.
    """
    control = _control()
    pieces = _pieces(case, values)
    model = pieces.model
    params = tuple(model.parameters)
    fixed = {s: v for s, v in pieces.values.items() if s not in params}
    defaults = {s.name: float(pieces.values[s]) for s in params}
    if which == "plant":
        continuous = model.continuous_rhs is not None
        rhs = model.continuous_rhs if continuous else pieces.discrete_map
        states, inputs = tuple(model.states), (model.input,)
        update = sympy.Matrix(rhs).xreplace(fixed)
        output = sympy.Matrix(pieces.outputs).xreplace(fixed)
        output_names, dt, name = pieces.output_names, (0 if continuous else pieces.period), f"{case.name}-plant"
    elif which == "loop":
        loop = _loop_expressions(case, pieces, analysis)
        states, inputs = loop.states, (loop.input,)
        update, output = loop.update.xreplace(fixed), loop.output.xreplace(fixed)
        output_names, dt, name = loop.output_names, pieces.period, f"{case.name}-loop"
    else:
        raise ValueError(f"which='{which}': expected one of {', '.join(WHICH)}")
    args = (*states, *inputs, *params)
    f_update = _lambdify(args, update)
    f_output = _lambdify(args, output)
    names = tuple(s.name for s in params)

    def _call(function, x, u, given):
        given = given or {}
        theta = [given.get(n, defaults[n]) for n in names]
        return np.array(function(*x, *np.atleast_1d(u), *theta))

    def updfcn(t, x, u, params=None):
        return _call(f_update, x, u, params)

    def outfcn(t, x, u, params=None):
        return _call(f_output, x, u, params)

    return control.nlsys(
        updfcn, outfcn,
        states=[s.name for s in states], inputs=[s.name for s in inputs],
        outputs=list(output_names), dt=dt, params=defaults, name=name,
    )


# --- from python-control -----------------------------------------------------------------------

_UFUNCS = {
    "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "exp": sympy.exp, "log": sympy.log,
    "sqrt": sympy.sqrt, "tanh": sympy.tanh, "sinh": sympy.sinh, "cosh": sympy.cosh,
    "absolute": sympy.Abs, "sign": sympy.sign, "negative": lambda a: -a, "positive": lambda a: a,
    "square": lambda a: a**2, "add": lambda a, b: a + b, "subtract": lambda a, b: a - b,
    "multiply": lambda a, b: a * b, "true_divide": lambda a, b: a / b, "divide": lambda a, b: a / b,
    "power": lambda a, b: a**b, "minimum": sympy.Min, "maximum": sympy.Max,
}
"""numpy ufuncs a traced function may call, and the sympy function each becomes
(the functions of the case-file grammar, plus arithmetic)."""


def _unwrap(value):
    if isinstance(value, _Tracer):
        return value.expr
    if isinstance(value, (bool, np.bool_)):
        raise TracingError("a boolean entered the arithmetic")
    if isinstance(value, (int, float, np.integer, np.floating)):
        return sympy.Float(float(value)) if not float(value).is_integer() else sympy.Integer(int(value))
    if isinstance(value, sympy.Basic):
        return value
    raise TracingError(f"cannot trace a value of type {type(value).__name__}")


class _Tracer:
    """A sympy expression that behaves like a number under arithmetic and numpy ufuncs.

    Anything that needs a concrete value (a comparison, ``float()``,
    ``math.sin``, indexing a table) raises :class:`TracingError`.
    """

    __array_priority__ = 1000

    def __init__(self, expr):
        self.expr = expr

    def _binary(op):  # noqa: N805
        def forward(self, other):
            return _Tracer(op(self.expr, _unwrap(other)))

        def backward(self, other):
            return _Tracer(op(_unwrap(other), self.expr))

        return forward, backward

    __add__, __radd__ = _binary(lambda a, b: a + b)
    __sub__, __rsub__ = _binary(lambda a, b: a - b)
    __mul__, __rmul__ = _binary(lambda a, b: a * b)
    __truediv__, __rtruediv__ = _binary(lambda a, b: a / b)
    __pow__, __rpow__ = _binary(lambda a, b: a**b)
    del _binary

    def __neg__(self):
        return _Tracer(-self.expr)

    def __pos__(self):
        return self

    def __abs__(self):
        return _Tracer(sympy.Abs(self.expr))

    def _refuse(self, *args):
        raise TracingError(
            "the function needs a concrete value of a state, input or parameter (a comparison, "
            "float(), math.*, a table look-up or a branch): only arithmetic and numpy's "
            "sin cos tan exp log sqrt tanh sinh cosh abs sign minimum maximum can be traced"
        )

    __lt__ = __le__ = __gt__ = __ge__ = __bool__ = __float__ = __int__ = __index__ = _refuse

    def __eq__(self, other):
        return self._refuse()

    __hash__ = None

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs or ufunc.__name__ not in _UFUNCS:
            raise TracingError(f"numpy.{ufunc.__name__} cannot be converted to a case-file expression")
        arrays = [np.asarray(a, dtype=object) if isinstance(a, (list, np.ndarray)) else a for a in inputs]
        if any(isinstance(a, np.ndarray) and a.ndim for a in arrays):
            return np.frompyfunc(lambda *xs: _Tracer(_UFUNCS[ufunc.__name__](*map(_unwrap, xs))), len(inputs), 1)(*arrays)
        return _Tracer(_UFUNCS[ufunc.__name__](*map(_unwrap, inputs)))


def _vector(values, size: int, what: str) -> list:
    flat = np.asarray(values, dtype=object).reshape(-1)
    if flat.size != size:
        raise TracingError(f"the {what} function returned {flat.size} values, expected {size}")
    return [_unwrap(v) for v in flat]


def _name(label: str, taken: set) -> str:
    import re

    name = re.sub(r"[^A-Za-z0-9_]", "_", str(label))
    if not name or not name[0].isalpha():
        name = "s" + name
    while name in taken or name in ("k", "t", "pi", "e"):
        name += "_"
    taken.add(name)
    return name


def from_control(sys, *, name: str | None = None, poles=None, unknown=(), method: str = "euler", period=None, params: dict | None = None):
    """Build a case from a python-control system.

    What converts: a ``StateSpace`` (continuous or discrete), and a
    ``NonlinearIOSystem`` with one input whose update and output functions
    use only arithmetic (``+ - * / **``) and numpy's ``sin cos tan exp log sqrt
    tanh sinh cosh abs sign minimum maximum`` on the state, input and
    parameters: each is called once with sympy symbols in place of numbers.
    What is refused, with a :class:`TracingError`: several inputs,
    time-varying functions (the result depends on ``t``), and functions that
    need concrete values (comparisons, ``if x[0] > 0``, ``float()``,
    ``math.sin``, interpolation tables, scipy calls). Float constants become
    exact rationals (``nsimplify``), as float literals in a case file do.

    Parameters
    ----------
    sys : control.StateSpace or control.NonlinearIOSystem
        The system; its first output becomes the controlled output ``y``, the
        others named outputs.
    name : str, optional
        The case name (default: from ``sys.name``).
    poles : sequence of float, optional
        Tracking poles (default: 0.5, g times, g the relative degree found).
    unknown : sequence of str
        Names of ``sys.params`` to mark ``unknown: true`` (to be estimated).
    method : {"euler", "taylor2"}
        Discretization of a continuous system.
    period : float, optional
        Sampling period of a continuous system (required for one).
    params : dict, optional
        Parameter values overriding ``sys.params``; every parameter becomes a
        case parameter with its value.

    Returns
    -------
    Case
        A validated case (``case.spec`` is its YAML content as data).

    Raises
    ------
    TracingError
        When the system is not one of those that convert.
    """
    from dtctl.case.expr import to_text
    from dtctl.case.loader import case_from_spec
    from dtctl.case.schema import CaseSpec
    from dtctl.symbolic.relative_degree import relative_degree
    from dtctl.tolerances import DEFAULT

    control = _control()
    if sys.ninputs != 1:
        raise TracingError(f"{sys.name}: dtctl cases have one input, the system has {sys.ninputs}")
    if sys.noutputs < 1 or sys.nstates < 1:
        raise TracingError(f"{sys.name}: the system needs at least one state and one output")
    continuous = sys.isctime(strict=True) if hasattr(sys, "isctime") else sys.dt == 0
    if continuous and period is None:
        raise TracingError(f"{sys.name}: a continuous system needs period= (and method=) to be discretized")
    taken: set = set()
    state_names = [_name(s, taken) for s in sys.state_labels]
    input_name = _name(sys.input_labels[0], taken)
    given = {**(getattr(sys, "params", None) or {}), **(params or {})}
    param_names = {key: _name(key, taken) for key in given}
    missing = set(unknown) - set(given)
    if missing:
        raise TracingError(f"unknown={sorted(missing)}: not parameters of the system (it has {sorted(given)})")
    x = np.array([_Tracer(sympy.Symbol(n)) for n in state_names], dtype=object)
    u = np.array([_Tracer(sympy.Symbol(input_name))], dtype=object)
    theta = {key: _Tracer(sympy.Symbol(param_names[key])) for key in given}
    time = _Tracer(sympy.Symbol("t_trace"))
    if isinstance(sys, control.StateSpace):
        A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
        if np.any(D != 0):
            raise TracingError(f"{sys.name}: a direct feedthrough D != 0 has no place in a case (y = h(x))")
        update = [sum((xi * float(a) for a, xi in zip(row, x)), _Tracer(0)) + u[0] * float(B[i, 0]) for i, row in enumerate(A)]
        output = [sum((xi * float(c) for c, xi in zip(row, x)), _Tracer(0)) for row in C]
    elif isinstance(sys, control.NonlinearIOSystem):
        try:
            update = sys.updfcn(time, x, u, theta)
            output = sys.outfcn(time, x, u, theta) if sys.outfcn is not None else x
        except TracingError as exc:
            raise TracingError(f"{sys.name}: {exc}") from None
        except (TypeError, AttributeError, ValueError) as exc:
            raise TracingError(f"{sys.name}: the functions could not be traced with sympy symbols ({type(exc).__name__}: {exc}); only arithmetic and numpy ufuncs convert") from None
    else:
        raise TracingError(f"cannot convert a {type(sys).__name__}: expected a StateSpace or a NonlinearIOSystem")
    update = _vector(update, sys.nstates, "update")
    output = _vector(output, sys.noutputs, "output")
    for expr in (*update, *output):
        if sympy.Symbol("t_trace") in expr.free_symbols:
            raise TracingError(f"{sys.name}: the functions depend on the time t; time-varying systems are not converted")
    u_sym = sympy.Symbol(input_name)
    if any(u_sym in e.free_symbols for e in output):
        raise TracingError(f"{sys.name}: the output depends on the input (direct feedthrough); a case's output is y = h(x)")
    out_names = [_name(lab, set(taken)) for lab in sys.output_labels[1:]]
    document = {
        "name": _case_name(name or sys.name),
        "title": f"converted from python-control system {sys.name}",
        "kind": "continuous" if continuous else "discrete",
        "states": state_names,
        "input": input_name,
        "parameters": {param_names[key]: {"value": float(value), "unknown": key in unknown} for key, value in given.items()},
        "dynamics": {n: to_text(e) for n, e in zip(state_names, update)},
        "output": to_text(output[0]),
        "outputs": {n: to_text(e) for n, e in zip(out_names, output[1:])},
        "tracking": {"poles": list(poles) if poles is not None else [0.5]},
    }
    if continuous:
        document["discretization"] = {"method": method, "period": float(period)}
    spec = CaseSpec.model_validate(document)
    case = case_from_spec(spec, f"<from_control {sys.name}>")
    if poles is None:
        g = relative_degree(case.model, DEFAULT).g
        if g is not None and g != 1:
            spec = CaseSpec.model_validate({**document, "tracking": {"poles": [0.5] * g}})
            case = case_from_spec(spec, f"<from_control {sys.name}>")
    return case


def _case_name(text: str) -> str:
    import re

    cleaned = re.sub(r"[^a-z0-9]+", "-", str(text).lower()).strip("-")
    return cleaned or "converted"
