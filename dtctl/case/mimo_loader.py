"""Build the symbolic model of a case with ``inputs:`` (several inputs and outputs; issue 17).

Called by :func:`dtctl.case.loader.build_model` when the case gives
``inputs``; it reuses the loader's builder (names, parsing, issues), so the
messages have the same form as for one input.
"""

from __future__ import annotations

import sympy

from dtctl.case.loader import (
    _build_dynamics,
    _build_equilibrium,
    _build_period,
    _Builder,
    _check_equilibrium,
    _check_run_keys,
    _declare_parameters_and_definitions,
    _values_bounds_unknown,
)
from dtctl.symbolic.mimo_model import MimoModel, mimo_mechanics_rhs
from dtctl.symbolic.model import MechanicsModel, discretized_map


def build_mimo_model(spec, file: str) -> MimoModel:
    """Turn a validated MIMO spec into a :class:`MimoModel`.

    Parameters
    ----------
    spec : CaseSpec
        With ``inputs`` (checked by :mod:`dtctl.case.mimo_schema`).
    file : str
        The file name, for error messages.

    Returns
    -------
    MimoModel

    Raises
    ------
    CaseError
    """
    b, states, inputs, (parameters, constants, design), (values, bounds, unknown) = _declare(spec, file)

    mechanics = _build_mimo_mechanics(b, states) if spec.mechanics is not None else None
    rhs = _build_dynamics(b, states) if spec.dynamics is not None else None
    controlled = tuple(b.parse(text, f"output[{i}]") for i, text in enumerate(spec.output))
    outputs = {name: b.parse(text, f"outputs.{name}") for name, text in spec.outputs.items()}
    internal = None
    if spec.internal is not None:
        internal = tuple(b.parse(text, f"internal[{i}]") for i, text in enumerate(spec.internal))
    period = _build_period(b, design)
    equilibrium, _ = _build_equilibrium(b, states, values)  # MIMO: states only (an equilibrium input is SISO this release)
    _check_run_keys(b, states, unknown)
    b.raise_if_failed()

    if mechanics is not None:
        rhs = mimo_mechanics_rhs(states, mechanics, inputs)
    continuous_rhs = None
    if spec.kind == "continuous":
        continuous_rhs = rhs
        f = discretized_map(spec.discretization.method, states, rhs, period)
    else:
        f = rhs
    model = MimoModel(
        name=spec.name,
        states=states,
        input=inputs[0],
        parameters=parameters,
        unknown=unknown,
        constants=constants,
        design=design,
        values=values,
        bounds=bounds,
        f=f,
        h=controlled[0],
        outputs=outputs,
        internal=internal,
        equilibrium=equilibrium,
        continuous_rhs=continuous_rhs,
        period=period,
        discretization=spec.discretization.method if spec.discretization else None,
        mechanics=mechanics,
        inputs=inputs,
        controlled=controlled,
    )
    _check_equilibrium(b, model)  # a fast evaluation first, the exact check where it is not conclusive
    b.raise_if_failed()
    return model


def _declare(spec, file: str):
    """The builder, the states and inputs declared, (parameters, constants, design) and (values, bounds, unknown)."""
    b = _Builder(spec, file)
    states = tuple(b.declare(name, f"states[{i}]") for i, name in enumerate(spec.states))
    inputs = tuple(b.declare(name, f"inputs[{i}]") for i, name in enumerate(spec.inputs))
    declared = _declare_parameters_and_definitions(b)
    return b, states, inputs, declared, _values_bounds_unknown(spec, *declared)


def _build_mimo_mechanics(b: _Builder, states) -> MechanicsModel | None:
    mech = b.spec.mechanics
    declared = list(mech.positions) + list(mech.velocities)
    if sorted(declared) != sorted(b.spec.states):
        b.fail("mechanics", "positions and velocities together must list every state exactly once")
        return None
    mass = [[b.parse(v, f"mechanics.mass[{i}][{j}]") for j, v in enumerate(row)] for i, row in enumerate(mech.mass)]
    forces = [b.parse(v, f"mechanics.forces[{i}]") for i, v in enumerate(mech.forces)]
    input_map = [[b.parse(v, f"mechanics.input_map[{i}][{j}]") for j, v in enumerate(row)] for i, row in enumerate(mech.input_map)]
    if any(v is None for row in mass for v in row) or None in forces or any(v is None for row in input_map for v in row):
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


def build_mimo_mechanics(spec, file: str):
    """The mechanical part of a MIMO case without the symbolic M(x)^-1 solve (for numeric routes).

    :func:`build_mimo_model` solves M(x) qdd = G u - F symbolically, which
    costs 18 s for the arm with two flexible links; a linearization at the
    equilibrium needs only M, F and G (:mod:`dtctl.numeric.mimo_region`).

    Parameters
    ----------
    spec : CaseSpec
        With ``inputs`` and ``mechanics``.
    file : str

    Returns
    -------
    tuple
        (states, inputs, mechanics : MechanicsModel, controlled outputs, values :
        dict symbol -> float, design symbols, equilibrium state values).

    Raises
    ------
    CaseError
    """
    b, states, inputs, (_, _, design), (values, _, _) = _declare(spec, file)
    if spec.mechanics is None:
        b.fail("mechanics", "the numeric linearization reads a 'mechanics' block (M, F, G)")
    mechanics = _build_mimo_mechanics(b, states) if spec.mechanics is not None else None
    controlled = tuple(b.parse(text, f"output[{i}]") for i, text in enumerate(spec.output))
    equilibrium, _ = _build_equilibrium(b, states, values)
    b.raise_if_failed()
    return states, inputs, mechanics, controlled, values, design, equilibrium


def load_mimo_mechanics(path):
    """:func:`build_mimo_mechanics` of a case file (read and validated as :func:`dtctl.case.loader.load_case` does)."""
    from dtctl.case.loader import read_case_document, validate_document

    file = str(path)
    document, _ = read_case_document(path)
    return build_mimo_mechanics(validate_document(document, file), file)
