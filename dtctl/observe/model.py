"""The observer's model of the plant: one-step prediction and its Jacobians, from sympy, compiled once.

Two discrete models (``model`` option of an observer):

* ``map``: the case's own discrete map x(k+1) = f(x, u, theta) (for a
  continuous case: its ``discretization``, e.g. Euler);
* ``zoh``: the continuous case behind the zero-order hold, RK4 with
  ``substeps`` steps per period (the plant the test-bed and ``plant: zoh``
  integrate), its Jacobians by the RK4 tangent (variational) recursion.

The Jacobians d f/dx and d f/dtheta (theta: the case's unknown parameters)
are sympy derivatives of the map or of the continuous right-hand side,
lambdified once with common-subexpression elimination
(:func:`dtctl.numeric.compile.lambdify_rows`).  The model layer is
batch-first, like :class:`dtctl.numeric.compile.CompiledModel`; the step
functions of :mod:`dtctl.sim.step.observers` are batch-last
(:func:`to_batch_last`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy

from dtctl.numeric.compile import lambdify_rows

__all__ = ["ObserverModel", "build_observer_model", "to_batch_first", "to_batch_last"]


def to_batch_last(array: np.ndarray) -> np.ndarray:
    """(B, ...) -> (..., B), contiguous."""
    return np.ascontiguousarray(np.moveaxis(array, 0, -1))


def to_batch_first(array: np.ndarray) -> np.ndarray:
    """(..., B) -> (B, ...), contiguous."""
    return np.ascontiguousarray(np.moveaxis(array, -1, 0))


@dataclass(frozen=True)
class ObserverModel:
    """The compiled prediction model of an observer.

    Attributes
    ----------
    n : int
        States.
    p : int
        Unknown parameters (theta).
    kind : str
        ``map`` or ``zoh``.
    substeps : int
        RK4 steps per period (``zoh``).
    unknown_index : ndarray of int, shape (p,)
        Columns of ``values`` holding theta.
    measured : tuple of int or None
        State columns the controller measures (y = x[measured]); None when ``output_rows`` is
        set (so that code reading only ``measured`` fails loudly instead of measuring nothing).
    functions : dict
        ``all``: the map or continuous right-hand side f and its Jacobians (rows f, then
        df/dx and df/dtheta row-major, one common-subexpression pass); ``f``: f alone.
    output_rows : ndarray, shape (r, n), optional
        The measurement y = C x when it names an output linear in the states (the case's
        ``y`` or one of its ``outputs``; issue 15, obscase); None when only states are measured.
    """

    n: int
    p: int
    kind: str
    substeps: int
    unknown_index: np.ndarray
    measured: tuple | None
    functions: dict = field(repr=False)
    output_rows: np.ndarray | None = field(default=None, repr=False)

    @property
    def r(self) -> int:
        """Number of measurements."""
        return len(self.measured) if self.output_rows is None else int(self.output_rows.shape[0])

    def measurement_matrix(self) -> np.ndarray:
        """H of y = H x: shape (r, n) (rows of the identity, or ``output_rows``)."""
        if self.output_rows is not None:
            return np.array(self.output_rows, dtype=float)
        return np.eye(self.n)[list(self.measured)]

    def _evaluate(self, x, u, values):
        columns = [x[:, i] for i in range(self.n)] + [u] + [values[:, j] for j in range(values.shape[1])]
        B, n, p = x.shape[0], self.n, self.p
        rows = self.functions["all"](*columns)  # f, df/dx, df/dtheta with one common-subexpression pass
        return rows[:, :n], rows[:, n:n + n * n].reshape(B, n, n), rows[:, n + n * n:].reshape(B, n, p)

    def predict(self, x, u, values, period):
        """x(k+1) and its Jacobians in x(k) and theta.

        Parameters
        ----------
        x : ndarray, shape (B, n)
        u : ndarray, shape (B,)
            The input held over the period.
        values : ndarray, shape (B, V)
            Every valued symbol, theta in its columns.
        period : ndarray, shape (B,)

        Returns
        -------
        x_next : ndarray, shape (B, n)
        jacobian_x : ndarray, shape (B, n, n)
        jacobian_theta : ndarray, shape (B, n, p)
        """
        with np.errstate(all="ignore"):  # a diverging run's NaN/inf is the caller's guard's business
            return self._predict(x, u, values, period)

    def _predict(self, x, u, values, period):
        if self.kind == "map":
            return self._evaluate(x, u, values)
        h = (np.asarray(period, dtype=float) / self.substeps)[:, None]
        hh = h[:, :, None]
        B = x.shape[0]
        phi = np.broadcast_to(np.eye(self.n), (B, self.n, self.n)).copy()
        gamma = np.zeros((B, self.n, self.p))
        for _ in range(self.substeps):
            k1, a1, b1 = self._evaluate(x, u, values)
            d1, e1 = a1 @ phi, a1 @ gamma + b1
            k2, a2, b2 = self._evaluate(x + 0.5 * h * k1, u, values)
            d2, e2 = a2 @ (phi + 0.5 * hh * d1), a2 @ (gamma + 0.5 * hh * e1) + b2
            k3, a3, b3 = self._evaluate(x + 0.5 * h * k2, u, values)
            d3, e3 = a3 @ (phi + 0.5 * hh * d2), a3 @ (gamma + 0.5 * hh * e2) + b3
            k4, a4, b4 = self._evaluate(x + h * k3, u, values)
            d4, e4 = a4 @ (phi + hh * d3), a4 @ (gamma + hh * e3) + b4
            x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            phi = phi + hh / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
            gamma = gamma + hh / 6.0 * (e1 + 2.0 * e2 + 2.0 * e3 + e4)
        return x, phi, gamma


def build_observer_model(analysis, measured, kind: str | None = None, substeps: int = 5) -> ObserverModel:
    """Compile the observer's prediction model of an analyzed case (once per case).

    Parameters
    ----------
    analysis : dtctl.analysis.AnalysisResult
    measured : sequence of str or int
        The measured states (names or columns), or outputs linear in the states
        (``y`` or a name of the case's ``outputs``: :func:`dtctl.observe.spec.output_rows`).
    kind : str, optional
        ``map`` or ``zoh``; default ``zoh`` for a continuous case, else ``map``.
    substeps : int
        RK4 steps per period for ``zoh``.

    Returns
    -------
    ObserverModel

    Raises
    ------
    ValueError
        For a name that is neither a state nor an output linear in the states,
        ``zoh`` on a discrete case, or an unknown kind.
    """
    from dtctl.observe.spec import output_rows

    model = analysis.model
    states = list(model.states)
    names = [s.name for s in states]
    rows_out = output_rows(model, measured)  # None when every measured item is a state
    columns = []
    for item in measured if rows_out is None else ():
        columns.append(names.index(item) if isinstance(item, str) else int(item))
    if kind is None:
        kind = "zoh" if model.continuous_rhs is not None else "map"
    if kind == "zoh":
        if model.continuous_rhs is None:
            raise ValueError("observer model 'zoh' needs a continuous case")
        rows = sympy.Matrix(model.continuous_rhs)
    elif kind == "map":
        rows = sympy.Matrix(model.f)
    else:
        raise ValueError(f"observer model must be 'map' or 'zoh', got {kind!r}")
    value_symbols = tuple(model.values)
    unknown = list(model.unknown)
    args = (*states, model.input, *value_symbols)
    jac_x = rows.jacobian(states)
    jac_t = rows.jacobian(unknown) if unknown else sympy.zeros(len(states), 0)
    functions = {
        "all": lambdify_rows(args, list(rows) + list(jac_x) + list(jac_t)),
        "f": lambdify_rows(args, list(rows)),
    }
    return ObserverModel(
        n=len(states),
        p=len(unknown),
        kind=kind,
        substeps=int(substeps),
        unknown_index=np.array([value_symbols.index(s) for s in unknown], dtype=int),
        measured=tuple(columns) if rows_out is None else None,
        functions=functions,
        output_rows=rows_out,
    )
