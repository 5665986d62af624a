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
(:func:`dtctl.numeric.compile.lambdify_rows`): the model function
``model_tangent`` that every backend binds.  The prediction itself (the map, or
RK4 with its tangent recursion) is written once, in
:mod:`dtctl.sim.step.observers` (``map_tangent_step``, ``rk4_tangent_step``);
:meth:`ObserverModel.predict` is those bound to numpy, batch-first in and out
(like :class:`dtctl.numeric.compile.CompiledModel`), the kernels bind them to
numba with :meth:`ObserverModel.scalar_tangent`.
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
        ``tangent``: the map or continuous right-hand side f and its Jacobians (rows f, then
        df/dx and df/dtheta row-major, one common-subexpression pass: the model function
        ``model_tangent`` of :mod:`dtctl.sim.step.observers`); ``f``: f alone.
    symbols : tuple
        (states, input, value symbols): the sympy arguments, for printing ``model_tangent``
        per backend (:meth:`scalar_tangent`).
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
    symbols: tuple = field(default=(), repr=False, compare=False)
    _bound: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def r(self) -> int:
        """Number of measurements."""
        return len(self.measured) if self.output_rows is None else int(self.output_rows.shape[0])

    @property
    def key(self) -> tuple:
        """(kind, what is measured, substeps): the compiled loops' key of this model.

        What is measured: the state columns, or ``("C", rows)`` for outputs y = C x.
        """
        measured = tuple(self.measured) if self.output_rows is None else ("C", tuple(map(tuple, np.asarray(self.output_rows, dtype=float).tolist())))
        return (self.kind, measured, int(self.substeps))

    def measurement_matrix(self) -> np.ndarray:
        """H of y = H x: shape (r, n) (rows of the identity, or ``output_rows``)."""
        if self.output_rows is not None:
            return np.array(self.output_rows, dtype=float)
        return np.eye(self.n)[list(self.measured)]

    def backend(self):
        """The step functions bound to numpy in float64 over this model's ``model_tangent`` (built once)."""
        if "numpy" not in self._bound:
            from dtctl.sim.step import numpy_backend

            self._bound["numpy"] = numpy_backend({"tangent": self.functions["tangent"]})
        return self._bound["numpy"]

    def predict(self, x, u, values, period):
        """x(k+1) and its Jacobians in x(k) and theta.

        The one definition (:func:`dtctl.sim.step.observers.map_tangent_step`,
        :func:`~dtctl.sim.step.observers.rk4_tangent_step`) bound to numpy in float64,
        on batch-last views; the kernels bind the same functions to numba.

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
        ops = self.backend()
        n, p = self.n, self.p
        xb = np.ascontiguousarray(np.asarray(x, dtype=float).T)
        B = xb.shape[1]
        ub = np.broadcast_to(np.asarray(u, dtype=float), (B,))
        vb = np.ascontiguousarray(np.asarray(values, dtype=float).T)
        xn, phi, gamma = np.empty((n, B)), np.empty((n, n, B)), np.empty((n, p, B))
        rows = np.empty((n + n * n + n * p, B))
        if self.kind == "map":
            ops.map_tangent_step(xb, ub, vb, n, p, xn, phi, gamma, rows)
        else:
            h = np.asarray(period, dtype=float) / self.substeps
            work = [np.empty(shape + (B,)) for shape in ((n,), (n,), (n,), (n, n), (n, n), (n, n), (n, p), (n, p), (n, p))]
            ops.rk4_tangent_step(xb, ub, vb, h, self.substeps, n, p, xn, phi, gamma, *work, rows)
        return to_batch_first(xn), to_batch_first(phi), to_batch_first(gamma)

    def scalar_tangent(self, dtype=np.float64):
        """``model_tangent`` printed as a scalar function (:func:`dtctl.sim.codegen.scalar_function`) for the kernels.

        Parameters
        ----------
        dtype : numpy float type

        Returns
        -------
        dtctl.sim.codegen.ScalarFunction
        """
        from dtctl.sim.codegen import scalar_function

        states, u, value_symbols = self.symbols
        where = {s: f"_dtx[{i}]" for i, s in enumerate(states)}
        where[u] = "_dtu"
        where.update({s: f"_dtv[{i}]" for i, s in enumerate(value_symbols)})
        return scalar_function("tangent", (*states, u, *value_symbols), list(self.functions["tangent"].expressions), where, dtype)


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
        "tangent": lambdify_rows(args, list(rows) + list(jac_x) + list(jac_t)),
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
        symbols=(tuple(states), model.input, value_symbols),
    )
