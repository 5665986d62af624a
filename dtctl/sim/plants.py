"""Plants: the discrete map, and the continuous model behind a zero-order hold.

A plant is a small object with a pure ``step(x, u, values) -> x_next`` over
a batch: x (B, n_p), u (B,), values (B, V).  The engine talks to a plant
only through the interface of :class:`PlantInterface`: the plant's state may
differ from the controller's (a model with more modes, a test-bed with
sensor and filter states); ``view`` gives the true state in the
controller's coordinates, ``measure`` what the controller is shown.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dtctl.numeric.compile import CompiledModel
from dtctl.sim.step import numpy_backend


def map_step(backend, x: np.ndarray, u: np.ndarray, values: np.ndarray) -> np.ndarray:
    """x(k+1) = f(x, u) over a batch with a numpy backend's ``discrete_step``.

    Parameters
    ----------
    backend : types.SimpleNamespace
        :func:`dtctl.sim.step.numpy_backend` of the model.
    x : ndarray, shape (B, n)
    u : ndarray, shape (B,)
    values : ndarray, shape (B, V)

    Returns
    -------
    ndarray, shape (B, n)
    """
    out = np.empty((x.shape[1], x.shape[0]), dtype=x.dtype)
    backend.discrete_step(x.T, u, values.T, out)
    return out.T


def zoh_step(backend, x: np.ndarray, u: np.ndarray, values: np.ndarray, period: np.ndarray, substeps: int) -> np.ndarray:
    """One sampling period of the held input over a batch with a numpy backend's ``rk4_step``.

    Parameters
    ----------
    backend : types.SimpleNamespace
        :func:`dtctl.sim.step.numpy_backend` of the model (needs ``rhs``).
    x : ndarray, shape (B, n)
    u : ndarray, shape (B,)
    values : ndarray, shape (B, V)
    period : ndarray, shape (B,)
    substeps : int

    Returns
    -------
    ndarray, shape (B, n)
    """
    n, B = x.shape[1], x.shape[0]
    work = np.empty((6, n, B), dtype=x.dtype)
    with np.errstate(all="ignore"):
        backend.rk4_step(x.T, u, values.T, period / substeps, int(substeps), n, *work)
    return work[0].T


class PlantInterface:
    """Defaults of the plant interface: the plant's state is the controller's.

    Subclasses set ``compiled`` (the controller case's CompiledModel) and
    implement ``step``; the defaults below make the state fully and exactly
    measured and the input applied as computed.
    """

    def initial(self, x0: np.ndarray) -> np.ndarray:
        """The plant state (B, n_p) from an initial state in the controller's coordinates (B, n)."""
        return np.array(x0, dtype=float, copy=True)

    def view(self, xp: np.ndarray) -> np.ndarray:
        """The true state in the controller's coordinates: shape (B, n)."""
        return xp

    def measure(self, xp: np.ndarray, k: int) -> np.ndarray:
        """What the controller and the estimator are shown at sample ``k``: shape (B, n)."""
        return self.view(xp)

    def actuate(self, u: np.ndarray) -> np.ndarray:
        """The input the plant receives for a commanded ``u`` (B,)."""
        return u

    def outputs(self, xp: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True output y (B,) and named outputs (B, q), for the metrics."""
        x = self.view(xp)
        return self.compiled.output(x, values), self.compiled.named_outputs(x, values)

    def guarded(self, xp: np.ndarray) -> np.ndarray:
        """The part of the plant state the divergence guard checks (B, m): all of it by default.

        A plant whose state holds counters or memories (the test-bed's sample
        index, encoder count) returns only its physical state.
        """
        return xp

    def diagnostics(self, xp: np.ndarray) -> dict | None:
        """Per-run counts the plant kept in its state (e.g. saturated samples), or None."""
        return None


@dataclass(frozen=True)
class DiscretePlant(PlantInterface):
    """x(k+1) = f(x(k), u(k)): the case's map (or its Euler / taylor2 model)."""

    compiled: CompiledModel
    name: str = "discrete"

    @cached_property
    def backend(self):
        """The step functions bound to this model (numpy, batch-last)."""
        return numpy_backend(self.compiled.functions)

    def step(self, x: np.ndarray, u: np.ndarray, values: np.ndarray) -> np.ndarray:
        """One sample: shape (B, n)."""
        return map_step(self.backend, x, u, values)


@dataclass(frozen=True)
class ZohPlant(PlantInterface):
    """The continuous model dx/dt = F(x, u) with u held over each period.

    Fixed-step classical Runge-Kutta (RK4, :func:`dtctl.sim.step.plants.rk4_step`)
    with ``substeps`` steps per sampling period, vectorized over the batch.

    Attributes
    ----------
    compiled : CompiledModel
    period : ndarray, shape (B,)
        The sampling period of each run.
    substeps : int
    """

    compiled: CompiledModel
    period: np.ndarray
    substeps: int = 10
    name: str = "zoh"

    @cached_property
    def backend(self):
        """The step functions bound to this model (numpy, batch-last)."""
        return numpy_backend(self.compiled.functions)

    def step(self, x: np.ndarray, u: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Integrate one period (:func:`dtctl.sim.step.plants.rk4_step`): shape (B, n)."""
        return zoh_step(self.backend, np.asarray(x, dtype=float), np.asarray(u, dtype=float), values, np.asarray(self.period, dtype=float), self.substeps)


@dataclass(frozen=True)
class ReferenceZohPlant(PlantInterface):
    """The ZOH plant integrated by ``scipy.integrate.solve_ivp`` (DOP853, tight tolerances).

    A reference for the RK4 plant, one run at a time (slow; for tests and checks).
    """

    compiled: CompiledModel
    period: np.ndarray
    rtol: float = 1e-11
    atol: float = 1e-12
    name: str = "zoh-reference"

    def step(self, x: np.ndarray, u: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Integrate one period for every run: shape (B, n)."""
        import scipy.integrate  # here: the other plants (and the kernel's runs) do not load it (issue 13)

        out = np.empty_like(x)
        for b in range(x.shape[0]):
            def rhs(_t, state, b=b):
                return self.compiled.rhs(state[None, :], u[b : b + 1], values[b : b + 1])[0]

            if not np.all(np.isfinite(x[b])):
                out[b] = np.nan
                continue
            sol = scipy.integrate.solve_ivp(rhs, (0.0, float(self.period[b])), x[b], method="DOP853", rtol=self.rtol, atol=self.atol)
            out[b] = sol.y[:, -1] if sol.success else np.nan
        return out
