"""The closed-loop verdict: the spectral radius of the whole loop linearized at rest.

The analytic verdict of a run used to be the zero dynamics alone.  For
x(k+1) = 2 x + b u under the nominal law of b = 1 with pole 0.5, a true
b = s gives the closed-loop pole 2 - 1.5 s: unstable for s < 2/3 and s > 2,
while there are no zero dynamics at all.  The verdict here is the whole
loop: the plant at the run's true values, the law at the controller's
values, the reference held at rest, every state of the loop together.

What is linearized
------------------
The loop state is the plant state x (n), plus the previous output error for
the ``pd`` law.  (The tracking errors e(k), ..., e(k+g-1) and the internal
coordinates eta are a change of coordinates of x, so the eigenvalues are the
same in either set of coordinates; x is used because the compiled functions
take x.)  The rest point is the case's equilibrium x_e with the reference
held at y_e = h(x_e): the law then computes the input at rest itself.

* ``nominal``: the law at the controller's values (the case's, or the
  scenario's ``initial``).
* ``adaptive`` / ``direct-adaptive``: the estimates frozen at their initial
  values theta_hat(0) (:attr:`LoopVerdict.radius`) and at the true values
  (:attr:`LoopVerdict.radius_true`: the loop the estimator aims at).  The
  estimator's own states are not linearized: at rest the regressor carries
  no excitation and the estimates do not move, so they add eigenvalues at 1
  (neutral), which say nothing about stability of the tracking loop.
* ``pd``: u = kp e + kd (e(k) - e(k-1))/T with the previous error as a state.
* plant ``discrete``: the case's discrete map.  ``zoh`` / ``zoh-reference``:
  the continuous model behind a zero-order hold, linearized exactly,
  A_d = expm(A_c T), B_d = int_0^T expm(A_c s) ds B_c (one ``expm`` of the
  augmented matrix).  ``testbed`` and ``plant_case`` runs: not computed
  (NaN) - the board's delay, filter and quantization, or another case's
  states, are outside the model.

How
---
The Jacobian f_x + f_u kappa_x of the step x+ = f(x, kappa(x)), with the
law's derivative by the implicit function theorem, kappa_x = (v_x - S_x)/S_u
(S(x, u) = y(k+g) at the law's values, v the external input).  Given the
case's model, f_x, f_u, S_x and the xi_x are exact: f_x, f_u and h_x are
sympy derivatives of the very expressions the simulation compiled, compiled
once per model (:func:`loop_pieces`, then microseconds per cell), and S_x and
the xi_x follow by the chain rule along the law model's own orbit from the
rest point (:func:`output_chain`: xi_i = h(f^(i-1)(x)), S = h(f^g(x, u)));
S_u is the compiled dy(k+g)/du.  (Differentiating y(k+g) symbolically took
minutes per state for a generated taylor2 case with n = g = 7, whose y(k+g)
has ~1e5 operations.)  Exact derivatives rather than finite differences because the
law's gain 1/S_u can be large (an Euler model's y(k+g) carries T^g): central
differences, right to ~1e-10 per entry, then err by 1e-10 |S_x / S_u| - a
3e-3 error in the radius of a generated g = 6 Euler case.  Without the model
(or for a ``zoh`` plant, whose A_d = expm(A_c T) comes from central
differences of the continuous right-hand side at h_j = 1e-6 (1 + |x_e,j|))
finite differences are used.  Accuracy with exact pieces: a simple
eigenvalue to rounding (~1e-15 cond), a double one (two equal tracking
poles, a Jordan block) to ~sqrt(eps) = 1e-8; for the finite-difference
(zoh) pieces, truncation O(h^2 x third derivative) ~ 1e-12 and rounding O(eps |F| / h)
~ 1e-10 per entry.  All of it is far below what decides ``radius < 1``
except at the frontier itself, where a sweep's bisection tolerance is the
resolution anyway.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FD_STEP = 1e-6
"""Relative finite-difference step: h_j = FD_STEP (1 + |x_e,j|)."""

LAW_CONTROLLERS = ("nominal", "adaptive", "direct-adaptive")
"""Controllers that run the linearizing law (the others: ``pd``)."""


@dataclass(frozen=True)
class LoopVerdict:
    """The closed-loop verdict of B runs.

    Attributes
    ----------
    radius : ndarray, shape (B,)
        Spectral radius of the loop linearized at rest, the law at the
        controller's values (nominal: the case's; adaptive: the initial
        estimates).  NaN where it is not computed (test-bed, plant_case),
        inf where the law is singular at rest.
    radius_true : ndarray, shape (B,)
        The same with the law at the run's true values (adaptive: the loop
        the estimates aim at; nominal: the loop of a law that knew the truth).
    zero_dynamics_radius : ndarray, shape (B,)
        Spectral radius of the zero dynamics at the true values (0 without).
    estimating : bool
        Whether the controller estimates (adaptive): then the verdict needs
        both loops stable.
    reason : str
        Why the radius is NaN (empty otherwise).
    """

    radius: np.ndarray
    radius_true: np.ndarray
    zero_dynamics_radius: np.ndarray
    estimating: bool = False
    reason: str = ""

    @property
    def computed(self) -> np.ndarray:
        """Where the radius was computed (not NaN), shape (B,)."""
        return ~np.isnan(self.radius)

    @property
    def stable(self) -> np.ndarray:
        """The loop verdict, shape (B,): ``radius < 1``, and ``radius_true < 1`` when estimating.

        An adaptive loop is called stable at rest only when it is stable
        both as it starts (initial estimates) and where it aims (true values):
        a divergence is "large signal" only then.  False where not computed.
        """
        with np.errstate(invalid="ignore"):
            ok = np.asarray(self.radius < 1.0)
            if self.estimating:
                ok = ok & np.asarray(self.radius_true < 1.0)
        return ok

    def column(self) -> np.ndarray:
        """``stable`` where computed, the zero-dynamics verdict elsewhere (the sweep's ``loop_stable``).

        Returns
        -------
        ndarray of bool, shape (B,)
        """
        return np.where(self.computed, self.stable, self.zero_dynamics_radius < 1.0)

    def run_dict(self, b: int = 0) -> dict:
        """The ``simulate --json`` fields of run ``b``.

        Parameters
        ----------
        b : int

        Returns
        -------
        dict
            ``loop_radius``, ``loop_radius_true`` (None where not finite) and
            ``loop_stable`` (None where not computed), plus ``loop_reason``
            when not computed.
        """
        number = lambda a: float(a[b]) if np.isfinite(a[b]) else None  # noqa: E731
        out = {
            "loop_radius": number(self.radius),
            "loop_radius_true": number(self.radius_true),
            "loop_stable": bool(self.stable[b]) if self.computed[b] else None,
        }
        if self.reason:
            out["loop_reason"] = self.reason
        return out


def spectral_radius(matrices: np.ndarray) -> np.ndarray:
    """Largest eigenvalue modulus of each matrix; inf where a matrix is not finite.

    Parameters
    ----------
    matrices : ndarray, shape (B, m, m)

    Returns
    -------
    ndarray, shape (B,)
    """
    matrices = np.asarray(matrices, dtype=float)
    if matrices.shape[-1] == 0:
        return np.zeros(matrices.shape[0])
    finite = np.all(np.isfinite(matrices), axis=(1, 2))
    safe = np.where(finite[:, None, None], matrices, 0.0)
    radius = np.max(np.abs(np.linalg.eigvals(safe)), axis=1)
    return np.where(finite, radius, np.inf)


def _law_input(compiled, alpha, x, y_rest, values, u_start):
    """u of the linearizing law with the reference held at ``y_rest``: (u, held), each (B,)."""
    from dtctl.sim.controllers import LinearizingLaw

    g = compiled.g
    y_m_ahead = np.repeat(np.asarray(y_rest, dtype=float)[:, None], g + 1, axis=1)
    return LinearizingLaw(compiled, np.asarray(alpha, dtype=float)).input(x, y_m_ahead, values, u_start)


def _zoh_matrices(compiled, x_rest, u_rest, values, period):
    """A_d (B, n, n) and B_d (B, n) of the continuous model behind a ZOH at the rest point."""
    from scipy.linalg import expm

    B, n = x_rest.shape
    h = FD_STEP * (1.0 + np.abs(x_rest))
    a_c = np.empty((B, n, n))
    for j in range(n):
        dx = np.zeros_like(x_rest)
        dx[:, j] = h[:, j]
        a_c[:, :, j] = (compiled.rhs(x_rest + dx, u_rest, values) - compiled.rhs(x_rest - dx, u_rest, values)) / (2 * h[:, j : j + 1])
    hu = FD_STEP * (1.0 + np.abs(u_rest))
    b_c = (compiled.rhs(x_rest, u_rest + hu, values) - compiled.rhs(x_rest, u_rest - hu, values)) / (2 * hu[:, None])
    block = np.zeros((B, n + 1, n + 1))
    block[:, :n, :n] = a_c
    block[:, :n, n] = b_c
    finite = np.all(np.isfinite(block), axis=(1, 2))
    block *= np.asarray(period, dtype=float).reshape(B, 1, 1)
    exp = np.full_like(block, np.nan)
    if finite.any():  # one stacked expm (scipy loops in C; the same result as one call per cell, 45x faster)
        with np.errstate(all="ignore"):
            exp[finite] = expm(block[finite])
    return exp[:, :n, :n], exp[:, :n, n]


def loop_pieces(compiled, model) -> dict:
    """Compiled exact derivatives of the closed loop's pieces, made once per compiled model.

    ``f_x`` (n x n) and ``f_u`` (n) of the discrete map and ``h_x`` (n) of
    the output, by sympy differentiation of the very expressions
    :func:`dtctl.numeric.compile.compile_model` compiled, compiled by its
    :func:`~dtctl.numeric.compile.lambdify_rows`.  Stored in
    ``compiled.functions["loop_pieces"]``.  The derivatives of y(k+g) and
    of the output coordinates xi are chained from these
    (:func:`output_chain`), never by differentiating y(k+g) itself, whose
    expression can be very large.

    Parameters
    ----------
    compiled : dtctl.numeric.compile.CompiledModel
    model : dtctl.symbolic.model.SymbolicModel
        The case's model (its state and input symbols order the arguments).

    Returns
    -------
    dict
        Name -> compiled function of (states, input, values).
    """
    import sympy

    from dtctl.numeric.compile import lambdify_rows

    cached = compiled.functions.get("loop_pieces")
    if cached is not None:
        return cached
    states, u = list(model.states), model.input
    args = (*states, u, *compiled.value_symbols)
    f = list(compiled.functions["map"].expressions)
    h = compiled.functions["output"].expressions[0]
    pieces = {
        "f_x": lambdify_rows(args, [sympy.diff(fi, x) for fi in f for x in states]),
        "f_u": lambdify_rows(args, [sympy.diff(fi, u) for fi in f]),
        "h_x": lambdify_rows(args, [sympy.diff(h, x) for x in states]),
    }
    compiled.functions["loop_pieces"] = pieces
    return pieces


def output_chain(compiled, pieces, x, u, values, g: int):
    """d xi_i / dx (i = 1..g) and dS/dx, S = y(k+g), by the chain rule along the orbit from ``x``.

    With relative degree g, xi_i = y(k+i-1) = h(f^(i-1)(x)) does not depend
    on the inputs, and y(k+g) = h(f^g(x)) depends on the first input only;
    every input of the orbit is therefore taken as ``u``, and
    d h(f^j(x))/dx = h_x(z_j) f_x(z_(j-1), u) ... f_x(z_0, u), z_0 = x,
    z_j = f(z_(j-1), u).  At the rest point of the law's own model the orbit
    stays at x; it is followed anyway, so that a rest point that is not a
    fixed point of the law's model (mismatched parameters in an
    equilibrium) is still differentiated where y(k+g) is evaluated.

    Parameters
    ----------
    compiled : dtctl.numeric.compile.CompiledModel
    pieces : dict
        :func:`loop_pieces`.
    x : ndarray, shape (B, n)
    u : ndarray, shape (B,)
    values : ndarray, shape (B, V)
    g : int

    Returns
    -------
    xi_x : ndarray, shape (B, g, n)
    s_x : ndarray, shape (B, n)
    """
    B, n = x.shape
    cols = lambda a: [a[:, j] for j in range(a.shape[1])]  # noqa: E731
    z = np.array(x, dtype=float)
    chain = np.broadcast_to(np.eye(n), (B, n, n)).copy()  # d z_j / dx
    xi_x = np.empty((B, g, n))
    for j in range(g + 1):
        row = np.einsum("bi,bij->bj", pieces["h_x"](*cols(z), u, *cols(values)), chain)
        if j == g:
            return xi_x, row
        xi_x[:, j, :] = row
        chain = pieces["f_x"](*cols(z), u, *cols(values)).reshape(B, n, n) @ chain
        z = compiled.map(z, u, values)


def _state_jacobian(fn, x, h):
    """Central differences of ``fn(x) -> (B, m)`` in each state: shape (B, m, n)."""
    B, n = x.shape
    columns = []
    for j in range(n):
        dx = np.zeros_like(x)
        dx[:, j] = h[:, j]
        columns.append((fn(x + dx) - fn(x - dx)) / (2 * h[:, j : j + 1]))
    return np.stack(columns, axis=2)


def closed_loop_jacobian(
    compiled,
    alpha,
    plant_values,
    law_values,
    x_rest,
    *,
    controller: str = "nominal",
    plant: str = "discrete",
    period=None,
    kp=None,
    kd=None,
    model=None,
) -> np.ndarray:
    """The Jacobian of the closed-loop step at rest, for B runs at once.

    The step is x+ = f(x, kappa(x)).  Its Jacobian is assembled as
    f_x + f_u kappa_x, with the law's derivative from the implicit function
    theorem, kappa_x = (v_x - S_x) / S_u, where S(x, u) = y(k+g) at the
    law's values and v the external input.  Finite differences are taken of
    the smooth compiled pieces only (f, S, xi), never through the law's
    division or Newton inversion: a law with a small gain S_u (y(k+g) of an
    Euler model carries T^g) moves u by h / S_u per state step, which would
    leave the linear range of a non-affine input.

    Parameters
    ----------
    compiled : dtctl.numeric.compile.CompiledModel
    alpha : ndarray, shape (g,)
        alpha_1, ..., alpha_g of the tracking polynomial.
    plant_values : ndarray, shape (B, V)
        The plant's (true) values.
    law_values : ndarray, shape (B, V)
        The values the law computes with (estimates in the unknown columns).
    x_rest : ndarray, shape (n,) or (B, n)
        The rest point (the case's equilibrium).
    controller : {"nominal", "adaptive", "direct-adaptive", "pd"}
    plant : {"discrete", "zoh", "zoh-reference"}
    period : ndarray, shape (B,), optional
        The sampling period (``zoh`` plants and the ``pd`` law).
    kp, kd : float or ndarray, shape (B,), optional
        The PD gains.
    model : dtctl.symbolic.model.SymbolicModel, optional
        With it, the derivatives are exact (:func:`loop_pieces`); without
        it, central differences of the compiled functions (right to ~1e-10
        per entry, which a law of small gain S_u amplifies by |S_x / S_u|).

    Returns
    -------
    ndarray, shape (B, m, m)
        m = n, or n + 1 for ``pd`` (the previous error is a state).  A run
        whose law is singular at rest (S_u = 0, or no input solves the law)
        gets a matrix of inf.
    """
    plant_values = np.atleast_2d(np.asarray(plant_values, dtype=float))
    law_values = np.atleast_2d(np.asarray(law_values, dtype=float))
    B, n = plant_values.shape[0], compiled.n
    x_rest = np.broadcast_to(np.asarray(x_rest, dtype=float), (B, n)).copy()
    period = np.ones(B) if period is None else np.broadcast_to(np.asarray(period, dtype=float), (B,))
    h = FD_STEP * (1.0 + np.abs(x_rest))
    is_pd = controller == "pd"
    if is_pd:
        u_rest = np.zeros(B)
    else:
        y_rest = compiled.output(x_rest, law_values)
        u_rest, held = _law_input(compiled, alpha, x_rest, y_rest, law_values, np.zeros(B))
        u_rest = np.where(held, np.nan, u_rest)
    u_safe = np.nan_to_num(u_rest)
    pieces = loop_pieces(compiled, model) if model is not None else None
    cols = lambda a: [a[:, j] for j in range(a.shape[1])]  # noqa: E731
    exact = lambda name, values: pieces[name](*cols(x_rest), u_safe, *cols(values))  # noqa: E731
    # the plant's linearization at (x_rest, u_rest)
    if plant in ("zoh", "zoh-reference"):
        f_x, f_u = _zoh_matrices(compiled, x_rest, u_safe, plant_values, period)
    elif pieces is not None:
        f_x = exact("f_x", plant_values).reshape(B, n, n)
        f_u = exact("f_u", plant_values)
    else:
        f_x = _state_jacobian(lambda x: compiled.map(x, u_safe, plant_values), x_rest, h)
        hu = FD_STEP * (1.0 + np.abs(u_safe))
        f_u = (compiled.map(x_rest, u_safe + hu, plant_values) - compiled.map(x_rest, u_safe - hu, plant_values)) / (2 * hu[:, None])
    with np.errstate(all="ignore"):
        if is_pd:
            kp_b = np.broadcast_to(np.asarray(kp, dtype=float), (B,))
            kd_b = np.broadcast_to(np.asarray(kd, dtype=float), (B,))
            h_x = (exact("h_x", law_values) if pieces is not None
               else _state_jacobian(lambda x: compiled.output(x, law_values)[:, None], x_rest, h)[:, 0, :])  # (B, n): xi_0 = h
            # u = -kp e - kd (e - e_prev)/T with e = h(x) - y_m: state (x, e_prev)
            u_x = -(kp_b + kd_b / period)[:, None] * h_x
            u_e = kd_b / period
            jac = np.zeros((B, n + 1, n + 1))
            jac[:, :n, :n] = f_x + f_u[:, :, None] * u_x[:, None, :]
            jac[:, :n, n] = f_u * u_e[:, None]
            jac[:, n, :n] = h_x
            return jac
        g = compiled.g
        _, s_u = compiled.y_ahead(x_rest, u_safe, law_values)
        if pieces is not None:
            xi_x, s_x = output_chain(compiled, pieces, x_rest, u_safe, law_values, g)
        else:
            s_x = _state_jacobian(lambda x: compiled.y_ahead(x, u_safe, law_values)[0][:, None], x_rest, h)[:, 0, :]
            xi_x = _state_jacobian(lambda x: compiled.xi(x, law_values), x_rest, h)  # (B, g, n)
        alpha = np.asarray(alpha, dtype=float)
        # v = y_m(k+g) + sum_i alpha_i (y_m(k+g-i) - xi_{g-i}(x)): v_x = -sum_i alpha_i d xi_{g-i}/dx
        v_x = -sum(alpha[i - 1] * xi_x[:, g - i, :] for i in range(1, g + 1))
        kappa_x = (v_x - s_x) / s_u[:, None]
        jac = f_x + f_u[:, :, None] * kappa_x[:, None, :]
    bad = ~np.isfinite(u_rest) | ~(np.abs(s_u) > 0) | ~np.all(np.isfinite(jac), axis=(1, 2))
    jac[bad] = np.inf
    return jac


def loop_verdict(spec, compiled, x_rest, model=None) -> LoopVerdict:
    """The closed-loop verdict of the B runs of a RunSpec.

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
    compiled : dtctl.numeric.compile.CompiledModel
    x_rest : ndarray, shape (n,)
        The case's equilibrium.
    model : dtctl.symbolic.model.SymbolicModel, optional
        The case's model: exact derivatives (:func:`loop_pieces`, compiled
        once per model); without it, finite differences.

    Returns
    -------
    LoopVerdict
    """
    B = spec.plant_values.shape[0]
    zero = compiled.zero_dynamics_radius(spec.plant_values)
    nan = np.full(B, np.nan)
    estimating = spec.controller in ("adaptive", "direct-adaptive")
    if spec.plant == "testbed":
        return LoopVerdict(nan, nan.copy(), zero, estimating, "not computed for plant: testbed (the board's delay, filter and quantization are not in the model)")
    if spec.plant_model is not None:
        return LoopVerdict(nan, nan.copy(), zero, estimating, "not computed for a plant_case run (the plant is another case's model)")
    if spec.plant in ("zoh", "zoh-reference") and "rhs" not in compiled.functions:
        return LoopVerdict(nan, nan.copy(), zero, estimating, "not computed: a zoh plant needs the continuous model")
    common = dict(controller=spec.controller, plant=spec.plant, period=spec.period, kp=spec.kp, kd=spec.kd, model=model)
    truth_law = compiled.values_with(spec.controller_values, spec.plant_values[:, compiled.unknown_index])
    if spec.controller == "nominal":
        start = spec.controller_values
    elif spec.controller == "pd":
        start = spec.controller_values
    else:
        start = compiled.values_with(spec.controller_values, spec.theta0)
    with np.errstate(all="ignore"):
        radius = spectral_radius(closed_loop_jacobian(compiled, spec.alpha, spec.plant_values, start, x_rest, **common))
        if spec.controller == "pd":
            radius_true = radius.copy()
        else:
            radius_true = spectral_radius(closed_loop_jacobian(compiled, spec.alpha, spec.plant_values, truth_law, x_rest, **common))
    return LoopVerdict(radius, radius_true, zero, estimating)
