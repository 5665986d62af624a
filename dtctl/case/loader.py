"""Load a case file: read, validate the schema, parse expressions, build the model."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sympy
from pydantic import ValidationError

from dtctl.case.checks import number_issues, resolve_inside, spec_issues
from dtctl.case.expr import RESERVED_NAMES, parse_expression
from dtctl.case.schema import CaseSpec
from dtctl.case.validation_errors import issues_from_validation
from dtctl.case.yaml_io import read_case_document
from dtctl.errors import CaseError, CaseIssue, ExpressionError, ModelError
from dtctl.symbolic import dag
from dtctl.symbolic.model import (
    MechanicsModel,
    SymbolicModel,
    discretized_map,
    mechanics_rhs,
)

TIME_NAMES = ("k", "t")
"""Names every expression may use: the sample index and the time."""


@dataclass(frozen=True)
class Case:
    """A validated case.

    Attributes
    ----------
    file : str
        The path the case was read from.
    spec : CaseSpec
        The validated case file (plain data, immutable).
    model : SymbolicModel
        The sympy model built from it.
    sha256 : str
        Hash of the file's bytes.
    """

    file: str
    spec: CaseSpec
    model: SymbolicModel
    sha256: str

    @property
    def name(self) -> str:
        """The case name."""
        return self.spec.name


def load_case(path: str | Path) -> Case:
    """Read, validate and build a case.

    Parameters
    ----------
    path : str or Path
        A YAML case file (CASE_FORMAT.md).

    Returns
    -------
    Case

    Raises
    ------
    CaseError
        Naming the file, the key path and what was expected, for every
        problem found.
    """
    file = str(path)
    document, raw = read_case_document(path)
    spec = validate_document(document, file)
    model = build_model(spec, file)
    return Case(file=file, spec=spec, model=model, sha256=hashlib.sha256(raw).hexdigest())


def validate_document(document: dict, file: str) -> CaseSpec:
    """Validate a parsed case document: numbers finite, schema, weights and periods.

    Every issue found at this stage is reported at once.

    Parameters
    ----------
    document : dict
        The parsed YAML.
    file : str
        The file name, for messages.

    Returns
    -------
    CaseSpec

    Raises
    ------
    CaseError
    """
    issues = number_issues(document)
    try:
        spec = CaseSpec.model_validate(document)
    except ValidationError as exc:
        reported = {issue.path for issue in issues}
        issues += [issue for issue in issues_from_validation(exc, CaseSpec) if issue.path not in reported]
        raise CaseError(file, issues) from None
    except RecursionError:
        raise CaseError(file, issues + [CaseIssue("", "nested too deeply")]) from None
    if issues:  # non-finite or oversized numbers: the value checks below would overflow on them
        raise CaseError(file, issues)
    issues = spec_issues(spec)
    if issues:
        raise CaseError(file, issues)
    return spec


def load_linked_case(case_file: str, relative: str, where: str) -> Case:
    """Load a case named by another case file (``plant_case``), inside that file's folder tree.

    The other file's problems are not echoed (it may be any file): the
    message names its path and how to check it.

    Parameters
    ----------
    case_file : str
        The naming case file.
    relative : str
        The path as written there (relative to its folder).
    where : str
        The key path, e.g. ``"scenarios.run.plant_case"``.

    Returns
    -------
    Case

    Raises
    ------
    CaseError
        On ``case_file`` at ``where``.
    """
    path, problem = resolve_inside(case_file, relative)
    if problem is not None:
        raise CaseError.single(case_file, where, problem)
    try:
        return load_case(path)
    except CaseError as exc:
        raise CaseError.single(
            case_file, where,
            f"{relative} is not a valid case file ({len(exc.issues)} problem(s)); run 'dtctl validate {path}' to see them",
        ) from None
    except ModelError as exc:
        raise CaseError.single(case_file, where, f"{relative}: the plant case's model is refused: {exc.message}") from None


def case_from_spec(spec: CaseSpec, file: str = "<spec>") -> Case:
    """Build a case from an already validated spec (e.g. a variant made with ``model_copy``)."""
    return Case(file=file, spec=spec, model=build_model(spec, file), sha256="")


class _Builder:
    """Collects issues while turning a CaseSpec into a SymbolicModel."""

    def __init__(self, spec: CaseSpec, file: str):
        self.spec = spec
        self.file = file
        self.issues: list[CaseIssue] = []
        self.names: dict[str, sympy.Expr] = {}

    def fail(self, path: str, message: str) -> None:
        self.issues.append(CaseIssue(path, message))

    def raise_if_failed(self) -> None:
        if self.issues:
            raise CaseError(self.file, self.issues)

    def declare(self, name: str, path: str) -> sympy.Symbol | None:
        if name in RESERVED_NAMES or name in TIME_NAMES:
            self.fail(path, f"'{name}' is a reserved name (a function, keyword, pi, k or t); choose another")
            return None
        if name in self.names:
            self.fail(path, f"'{name}' is declared twice; every name must be unique")
            return None
        symbol = sympy.Symbol(name, real=True)
        self.names[name] = symbol
        return symbol

    def parse(self, text, path: str):
        try:
            return parse_expression(text, self.names)
        except ExpressionError as exc:
            self.fail(path, str(exc))
            return None


def build_model(spec: CaseSpec, file: str) -> SymbolicModel:
    """Turn a validated spec into a :class:`SymbolicModel`.

    Definitions are substituted in order; a continuous case is discretized
    with ``euler`` (thesis eq 4.5) or ``taylor2`` (eq 4.8); ``mechanics`` is
    turned into dynamics with eq 4.2.

    Parameters
    ----------
    spec : CaseSpec
    file : str
        The file name, for error messages.

    Returns
    -------
    SymbolicModel

    Raises
    ------
    CaseError
    """
    if spec.inputs is not None:  # several inputs and outputs (issue 17): dtctl/case/mimo_loader.py
        from dtctl.case.mimo_loader import build_mimo_model

        return build_mimo_model(spec, file)
    b = _Builder(spec, file)
    states = tuple(b.declare(name, f"states[{i}]") for i, name in enumerate(spec.states))
    input_symbol = b.declare(spec.input, "input")
    parameters, constants, design = _declare_parameters_and_definitions(b)
    values, bounds, unknown = _values_bounds_unknown(spec, parameters, constants, design)

    mechanics = _build_mechanics(b, states) if spec.mechanics is not None else None
    rhs = _build_dynamics(b, states) if spec.dynamics is not None else None
    output = b.parse(spec.output, "output")
    outputs = {}
    for name, text in spec.outputs.items():
        outputs[name] = b.parse(text, f"outputs.{name}")
    internal = None
    if spec.internal is not None:
        internal = tuple(b.parse(text, f"internal[{i}]") for i, text in enumerate(spec.internal))
    period = _build_period(b, design)
    equilibrium, equilibrium_input = _build_equilibrium(b, states, values)
    _check_run_keys(b, states, unknown)
    b.raise_if_failed()

    if mechanics is not None:
        _check_mass(b, mechanics, equilibrium, values, states)
        rhs = mechanics_rhs(states, mechanics, input_symbol)
    continuous_rhs = None
    if spec.kind == "continuous":
        continuous_rhs = rhs
        f = discretized_map(spec.discretization.method, states, rhs, period)
    else:
        f = rhs
    model = SymbolicModel(
        name=spec.name,
        states=states,
        input=input_symbol,
        parameters=parameters,
        unknown=unknown,
        constants=constants,
        design=design,
        values=values,
        bounds=bounds,
        f=f,
        h=output,
        outputs=outputs,
        internal=internal,
        equilibrium=equilibrium,
        continuous_rhs=continuous_rhs,
        period=period,
        discretization=spec.discretization.method if spec.discretization else None,
        mechanics=mechanics,
        equilibrium_input=equilibrium_input,
    )
    _check_equilibrium(b, model)
    b.raise_if_failed()
    return model


def _build_dynamics(b: _Builder, states) -> sympy.Matrix | None:
    dynamics = b.spec.dynamics
    rows = []
    for i, x in enumerate(states):
        if x.name not in dynamics:
            b.fail("dynamics", f"missing equation for state '{x.name}' (every state needs one)")
            rows.append(None)
            continue
        rows.append(b.parse(dynamics[x.name], f"dynamics.{x.name}"))
    for key in dynamics:
        if key not in b.spec.states:
            b.fail(f"dynamics.{key}", f"'{key}' is not a state; states are {', '.join(b.spec.states)}")
    if any(row is None for row in rows):
        return None
    return sympy.Matrix(rows)


def _build_mechanics(b: _Builder, states) -> MechanicsModel | None:
    mech = b.spec.mechanics
    declared = list(mech.positions) + list(mech.velocities)
    strangers = [name for name in declared if name not in b.spec.states]
    if strangers:
        b.fail("mechanics", f"{strangers} are not states; positions and velocities must be states")
        return None
    if sorted(declared) != sorted(b.spec.states):
        b.fail("mechanics", "positions and velocities together must list every state exactly once")
        return None
    mass = [[b.parse(v, f"mechanics.mass[{i}][{j}]") for j, v in enumerate(row)] for i, row in enumerate(mech.mass)]
    forces = [b.parse(v, f"mechanics.forces[{i}]") for i, v in enumerate(mech.forces)]
    input_map = [b.parse(v, f"mechanics.input_map[{i}]") for i, v in enumerate(mech.input_map)]
    if any(v is None for row in mass for v in row) or None in forces or None in input_map:
        return None
    mass_matrix = sympy.Matrix(mass)
    if mass_matrix != mass_matrix.T:
        b.fail("mechanics.mass", "the mass matrix must be symmetric")
    by_name = {x.name: x for x in states}
    return MechanicsModel(
        positions=tuple(by_name[name] for name in mech.positions),
        velocities=tuple(by_name[name] for name in mech.velocities),
        mass=mass_matrix,
        forces=sympy.Matrix(forces),
        input_map=sympy.Matrix(input_map),
    )


def _build_period(b: _Builder, design):
    disc = b.spec.discretization
    if disc is None:
        return None
    if isinstance(disc.period, str):
        for sym in design:
            if sym.name == disc.period:
                return sym
        b.fail("discretization.period", f"'{disc.period}' is not a design symbol; give a number or a name from 'design'")
        return None
    return sympy.Rational(repr(float(disc.period)))


def _declare_parameters_and_definitions(b: _Builder) -> tuple:
    """Declare parameters, constants, design symbols and time names, then parse the definitions (after states and inputs).

    Parameters
    ----------
    b : _Builder

    Returns
    -------
    (parameters, constants, design) : tuples of sympy.Symbol
    """
    spec = b.spec
    parameters = tuple(b.declare(name, f"parameters.{name}") for name in spec.parameters)
    constants = tuple(b.declare(name, f"constants.{name}") for name in spec.constants)
    design = tuple(b.declare(name, f"design.{name}") for name in spec.design)
    for name in TIME_NAMES:
        b.names[name] = sympy.Symbol(name, real=True)
    b.raise_if_failed()
    for name, text in spec.definitions.items():
        path = f"definitions.{name}"
        if name in RESERVED_NAMES or name in TIME_NAMES or name in b.names:
            b.fail(path, f"'{name}' is already declared or reserved; a definition needs a new name")
            continue
        value = b.parse(text, path)
        if value is not None:
            b.names[name] = value
    return parameters, constants, design


def _values_bounds_unknown(spec, parameters, constants, design) -> tuple:
    """The numeric value of every valued symbol, the parameters' bounds, and the unknown parameters.

    Parameters
    ----------
    spec : CaseSpec
    parameters, constants, design : tuples of sympy.Symbol
        In the spec's order.

    Returns
    -------
    (dict, dict, tuple)
    """
    values = {}
    for sym, parameter in zip(parameters, spec.parameters.values()):
        values[sym] = float(parameter.value)
    for sym, value in zip(constants, spec.constants.values()):
        values[sym] = float(value)
    for sym, value in zip(design, spec.design.values()):
        values[sym] = float(value)
    bounds = {
        sym: (float(p.bounds[0]), float(p.bounds[1]))
        for sym, p in zip(parameters, spec.parameters.values())
        if p.bounds is not None
    }
    unknown = tuple(sym for sym, p in zip(parameters, spec.parameters.values()) if p.unknown)
    return values, bounds, unknown


def _build_equilibrium(b: _Builder, states, values: dict) -> tuple:
    """(state values, input value) of ``equilibrium:``: numbers or expressions in parameters, constants, design symbols (issue 11)."""
    known = {sym: sympy.Rational(repr(float(v))) for sym, v in values.items()}
    out = {}
    for key, raw in b.spec.equilibrium.items():
        path = f"equilibrium.{key}"
        if key not in b.spec.states and key != b.spec.input:
            b.fail(path, f"'{key}' is not a state or the input; states are {', '.join(b.spec.states)}, the input is '{b.spec.input}'")
            continue
        if not isinstance(raw, str):
            out[key] = float(raw)
            continue
        expr = b.parse(raw, path)
        if expr is None:
            continue
        strangers = sorted(s.name for s in expr.free_symbols if s not in known)
        if strangers:
            b.fail(path, f"an equilibrium value may use parameters, constants and design symbols only; found {', '.join(strangers)}")
            continue
        value = complex(expr.xreplace(known).evalf(30))
        if abs(value.imag) > 1e-12 * (1 + abs(value.real)) or not math.isfinite(value.real):
            b.fail(path, f"'{raw}' does not evaluate to a finite real number at the parameters' values (got {value})")
            continue
        out[key] = value.real
    return tuple(float(out.get(x.name, 0.0)) for x in states), float(out.get(b.spec.input, 0.0))


def _check_run_keys(b: _Builder, states, unknown) -> None:
    state_names = set(b.spec.states)
    unknown_names = {sym.name for sym in unknown}
    if b.spec.estimator is not None:
        for key in b.spec.estimator.initial:
            if key not in unknown_names:
                b.fail(f"estimator.initial.{key}", f"'{key}' is not an unknown parameter; expected one of {sorted(unknown_names)}")
    for name, scenario in b.spec.scenarios.items():
        for key in scenario.x0:
            if key not in state_names:
                b.fail(f"scenarios.{name}.x0.{key}", f"'{key}' is not a state")
        for key in scenario.initial:
            if key not in unknown_names:
                b.fail(f"scenarios.{name}.initial.{key}", f"'{key}' is not an unknown parameter; expected one of {sorted(unknown_names)}")
        for key in scenario.design:
            if key not in b.spec.design:
                b.fail(f"scenarios.{name}.design.{key}", f"'{key}' is not a design symbol; design symbols are {sorted(b.spec.design)}")
        for key in scenario.truth:
            if key != "scale" and key not in b.spec.parameters:
                b.fail(f"scenarios.{name}.truth.{key}", f"'{key}' is not a parameter (or 'scale')")
        if scenario.plant_case is not None:
            _, problem = resolve_inside(b.file, scenario.plant_case)
            if problem is not None:
                b.fail(f"scenarios.{name}.plant_case", problem)
        if scenario.controller == "pd" and (scenario.kp is None or scenario.kd is None):
            b.fail(f"scenarios.{name}", "a 'pd' controller needs both kp and kd")


def _check_mass(b: _Builder, mechanics: MechanicsModel, equilibrium, values, states) -> None:
    """The mass matrix must be invertible: identically (exit 2) and at the equilibrium (exit 1)."""
    mass = mechanics.mass
    if mass.shape[0] <= 4 and sympy.count_ops(mass) <= 400:
        determinant = sympy.expand(mass.det(method="berkowitz"))
        if determinant == 0:
            raise CaseError.single(b.file, "mechanics.mass", "the mass matrix is singular (its determinant is identically 0); expected an invertible matrix")
    point = dict(values)
    point.update({x: value for x, value in zip(states, equilibrium)})
    point.update({sym: 0.0 for sym in (b.names["k"], b.names["t"])})
    try:
        numeric = np.array([[complex(entry.evalf(subs=point)) for entry in row] for row in mass.tolist()])
        finite = bool(np.all(np.isfinite(numeric)))
    except (TypeError, ValueError, ZeroDivisionError, OverflowError, ArithmeticError):
        finite = False
    if not finite:
        raise ModelError(b.file, "mechanics.mass", "the mass matrix is not finite at the equilibrium with the parameter values")
    singular = np.linalg.svd(numeric, compute_uv=False)
    if singular[-1] <= 1e-12 * max(singular[0], 1e-300):
        raise ModelError(b.file, "mechanics.mass", f"the mass matrix is singular at the equilibrium with the parameter values (smallest singular value {singular[-1]:.3g})")


EQUILIBRIUM_DIGITS = 30
"""Working precision (decimal digits) of :func:`_clearly_an_equilibrium`'s evaluation."""


def _check_equilibrium(b: _Builder, model: SymbolicModel) -> None:
    """The equilibrium must be a fixed point of the map with the equilibrium input (default 0).

    A fast evaluation decides first (:func:`_clearly_an_equilibrium`); only where it is not
    conclusive is every row evaluated exactly, and a failure reported with the residuals.
    The MIMO loader (:mod:`dtctl.case.mimo_loader`) calls it too.
    """
    point = model.equilibrium_point()
    point.update({sym: value for sym, value in model.values.items()})
    point.update({sym: 0.0 for sym in (b.names["k"], b.names["t"])})
    tolerance = 1e-9 * (1 + max(abs(v) for v in model.equilibrium))
    if not _clearly_an_equilibrium(model, point, tolerance):
        _exact_equilibrium_check(b, model, point, tolerance)


def _exact_equilibrium_check(b: _Builder, model, point: dict, tolerance: float) -> None:
    """Every row of f at ``point`` by ``evalf(subs=...)``: a residual above ``tolerance`` (or not finite) fails, naming them."""
    residual = []
    for x, row in zip(model.states, model.f):
        try:
            value = complex(row.evalf(subs=point))
        except (TypeError, ValueError, ZeroDivisionError, OverflowError, ArithmeticError):
            value = complex("nan")
        residual.append(value - point[x])
    worst = max(abs(r) for r in residual)
    if not math.isfinite(worst) or worst > tolerance:
        detail = ", ".join(f"{x.name}: {r.real:.3g}" for x, r in zip(model.states, residual))
        u_eq = model.equilibrium_input
        hint = "" if u_eq else f"; a plant that needs an input at rest gives it as equilibrium: {{{model.input.name}: ...}}"
        b.fail("equilibrium", f"not an equilibrium of the model with input {u_eq:g}: f(x_eq, u_eq) - x_eq = [{detail}]{hint}")


def _clearly_an_equilibrium(model, point: dict, tolerance: float) -> bool:
    """Whether f(x_eq, u_eq) = x_eq to within half of ``tolerance``, by a fast evaluation.

    :func:`_check_equilibrium`'s exact check evaluates every row of f by
    ``evalf(subs=...)``, which walks the expression as a tree: f of the arm
    with two flexible links (M(x)^-1 by ``LUsolve``) is a DAG of ~500 distinct
    nodes but a tree of ~2.6 million, 9 s.  ``xreplace`` with
    ``EQUILIBRIUM_DIGITS``-digit Floats (:func:`dtctl.symbolic.dag.xreplace`:
    the same result, each distinct node visited once) takes 0.05 s.  The point's values are the same binary floats as
    the exact check's, and 30 digits leave a rounding error far below the
    tolerance (1e-9 relative), so True here means the exact check passes;
    anything else (a residual above half the tolerance, a value that is not a
    finite number) returns False and the exact check decides, with its message.

    Parameters
    ----------
    model : SymbolicModel or MimoModel
    point : dict
        Every state, input, parameter, ``k`` and ``t`` -> its value at the equilibrium.
    tolerance : float
        The exact check's bound on |f(x_eq, u_eq) - x_eq|.

    Returns
    -------
    bool
    """
    floats = {sym: sympy.Float(float(value), EQUILIBRIUM_DIGITS) for sym, value in point.items()}
    try:
        for x, row in zip(model.states, model.f):
            residual = complex(dag.xreplace(row, floats)) - point[x]  # = row.xreplace(floats), each distinct node once
            if not (abs(residual) <= 0.5 * tolerance):  # also False for nan
                return False
    except (TypeError, ValueError, ZeroDivisionError, OverflowError, ArithmeticError, RecursionError):
        return False
    return True
