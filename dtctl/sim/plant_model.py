"""A plant taken from another case file, controlled by this case's design.

Thesis Table 4.1 applies the controller designed with one assumed mode to
models with two and three modes.  A scenario names the plant's case file
(``plant_case``); the plant keeps its own state, constants and output, and
shares with the controller case only the values that mean the same thing in
both: the uncertain ``parameters`` (the truth, e.g. the payload M_L) and the
``design`` symbols (T, beta1).  Constants are each model's own physics and
are never copied across.

The controller sees the plant's states of the same names (or those a
``plant_states`` mapping names); the metrics use the plant's own output and
named outputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from dtctl.numeric.compile import CompiledModel, lambdify_rows
from dtctl.sim.plants import PlantInterface, map_step, zoh_step
from dtctl.sim.step import numpy_backend


@dataclass(frozen=True)
class PlantModel:
    """The numeric functions of a plant case (no analysis needed).

    Attributes
    ----------
    file : str
        The plant's case file.
    state_names : tuple of str
    nominal_values : ndarray, shape (Vp,)
        The plant case's own values, in the order of its value symbols.
    view_index : ndarray of int, shape (n,)
        Plant-state column of each controller state.
    shared : tuple of (ndarray, ndarray)
        (controller columns, plant columns) of the shared parameters and design symbols.
    equilibrium : ndarray, shape (n_p,)
    output_names : tuple of str
        The plant's named outputs, in the controller's order.
    functions : dict
        ``rhs`` and ``map`` (x, u, values), ``output`` and ``outputs`` (x, values).
    symbols : tuple
        (states, input, value symbols) of the plant case: the arguments of the
        functions, for the kernel's scalar printing.
    """

    file: str
    state_names: tuple
    nominal_values: np.ndarray
    view_index: np.ndarray
    shared: tuple
    equilibrium: np.ndarray
    output_names: tuple
    functions: dict = field(repr=False)
    symbols: tuple = field(default=((), None, ()), repr=False, compare=False)

    @property
    def n(self) -> int:
        """Number of plant states."""
        return len(self.state_names)


def compile_plant_model(plant_case, controller_case, compiled: CompiledModel, state_map: dict | None = None) -> PlantModel:
    """Compile the plant of ``plant_case`` for the controller of ``controller_case``.

    Parameters
    ----------
    plant_case : dtctl.case.loader.Case
        A continuous case (its rhs) or any case (its map).
    controller_case : dtctl.case.loader.Case
    compiled : CompiledModel
        The controller case's compiled model.
    state_map : dict, optional
        Controller state name -> plant state name (default: the same names).

    Returns
    -------
    PlantModel

    Raises
    ------
    ValueError
        When a controller state, or a named output, has no counterpart in the plant.
    """
    model = plant_case.model
    plant_states = [s.name for s in model.states]
    state_map = dict(state_map or {})
    view = []
    for s in controller_case.model.states:
        target = state_map.get(s.name, s.name)
        if target not in plant_states:
            raise ValueError(f"controller state '{s.name}' has no plant state '{target}' in {plant_case.file} (states: {', '.join(plant_states)})")
        view.append(plant_states.index(target))
    plant_symbols = tuple(model.values)
    plant_column = {s.name: i for i, s in enumerate(plant_symbols)}
    controller_column = {s.name: i for i, s in enumerate(compiled.value_symbols)}
    shareable = set(plant_case.spec.parameters) | set(plant_case.spec.design)
    names = sorted(shareable & set(controller_column))
    shared = (np.array([controller_column[n] for n in names], dtype=int), np.array([plant_column[n] for n in names], dtype=int))
    missing = [n for n in compiled.output_names if n not in model.outputs]
    if missing:
        raise ValueError(f"the plant case {plant_case.file} has no named output {', '.join(missing)} (the controller case's outputs)")
    states = list(model.states)
    with_input = (*states, model.input, *plant_symbols)
    state_only = (*states, *plant_symbols)
    functions = {
        "map": lambdify_rows(with_input, list(model.f)),
        "output": lambdify_rows(state_only, [model.h]),
    }
    if model.continuous_rhs is not None:
        functions["rhs"] = lambdify_rows(with_input, list(model.continuous_rhs))
    if compiled.output_names:
        functions["outputs"] = lambdify_rows(state_only, [model.outputs[n] for n in compiled.output_names])
    return PlantModel(
        file=str(plant_case.file),
        state_names=tuple(plant_states),
        nominal_values=np.array([model.values[s] for s in plant_symbols], dtype=float),
        view_index=np.array(view, dtype=int),
        shared=shared,
        equilibrium=np.array(model.equilibrium, dtype=float),
        output_names=tuple(compiled.output_names),
        functions=functions,
        symbols=(tuple(states), model.input, plant_symbols),
    )


def _columns(matrix):
    return [matrix[:, j] for j in range(matrix.shape[1])]


@dataclass(frozen=True)
class ModelPlant(PlantInterface):
    """The plant of another case, behind a zero-order hold (RK4) or as its discrete map.

    Attributes
    ----------
    compiled : CompiledModel
        The controller's.
    model : PlantModel
    period : ndarray, shape (B,)
    substeps : int
    hold : bool
        True: the continuous model behind a ZOH; False: the plant case's discrete map.
    """

    compiled: CompiledModel
    model: PlantModel
    period: np.ndarray
    substeps: int = 10
    hold: bool = True
    name: str = "model"

    def _values(self, values: np.ndarray) -> np.ndarray:
        out = np.tile(self.model.nominal_values, (values.shape[0], 1))
        source, target = self.model.shared
        out[:, target] = values[:, source]
        return out

    def initial(self, x0: np.ndarray) -> np.ndarray:
        """Plant state at rest at the plant's equilibrium, with the controller's states from ``x0``."""
        xp = np.tile(self.model.equilibrium, (x0.shape[0], 1))
        xp[:, self.model.view_index] = x0
        return xp

    def view(self, xp: np.ndarray) -> np.ndarray:
        """The plant states the controller knows: shape (B, n)."""
        return xp[:, self.model.view_index]

    @cached_property
    def backend(self):
        """The step functions bound to the plant case's functions (numpy, batch-last)."""
        return numpy_backend(self.model.functions)

    def step(self, x: np.ndarray, u: np.ndarray, values: np.ndarray) -> np.ndarray:
        """One sample of the plant (the discrete map, or RK4 of :mod:`dtctl.sim.step.plants`): shape (B, n_p)."""
        pv = self._values(values)
        if not self.hold:
            return map_step(self.backend, x, u, pv)
        return zoh_step(self.backend, x, u, pv, np.asarray(self.period, dtype=float), self.substeps)

    def outputs(self, xp: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plant's own output and named outputs."""
        pv = _columns(self._values(values))
        y = self.model.functions["output"](*_columns(xp), *pv)[:, 0]
        if not self.model.output_names:
            return y, np.zeros((xp.shape[0], 0))
        return y, self.model.functions["outputs"](*_columns(xp), *pv)
