"""Closed-loop benchmark of dtctl's two backends against python-control and a hand-written numba loop.

Run from the repository root (it is never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_closed_loop.py            # ~3 min idle on 2 cores
    PYTHONPATH=. python benchmarks/bench_closed_loop.py --steps 2000 --batch 200   # a quick look

Two closed loops, ``--steps`` (10,000) samples each:

* ``ch3-partial`` scenario ``adaptive``: the discrete plant of thesis eq 3.30, the
  certainty-equivalence law u = (v_hat - A_hat)/B_hat (eq 3.32), multi-output RLS
  (eqs 2.8-2.9) on the diagonal regressor of section 3.5 (r = p = 4);
* ``flexlink`` scenario ``fig4.5``: the continuous flexible link behind a zero-order hold
  (RK4, 10 substeps per T = 0.01 s), the adaptive law of the Euler model, RLS on the
  2-row mechanics regressor (r = 2, p = 1).

Implementations, one run of this script, every ratio against baselines of the same run:

* ``dtctl``: ``run_batch`` (the numpy engine) at B = 1 and B = ``--batch`` (the unknown
  parameters of the plant perturbed by +-1 % per run, seeded); analysis and compilation timed
  separately;
* ``dtctl-numba``: ``dtctl.sim.kernel.run_batch_compiled`` on the same specs: the case's
  functions generated from the sympy model (``dtctl.sim.codegen``) and a generic njit loop,
  serial; its JIT time (``compile_kernel``) reported separately.  The same call with
  ``parallel=True`` (numba ``prange`` over the runs, every core) is timed for information;
* ``python-control``: the whole closed loop (plant, law, RLS) as one discrete-time
  ``control.NonlinearIOSystem`` with state [x, theta_hat, vec(P), u_prev] and input
  [y_m(k), ..., y_m(k+g)], simulated by ``control.input_output_response``.  Main variant:
  the model equations hand-written in plain Python (``math`` scalars, the functions of
  ``*_equations`` below) and the RLS in numpy (``np.linalg.solve``); a second variant,
  for information, calls dtctl's compiled functions (``compiled.xi``, ``law_terms``,
  ``map`` / ``ZohPlant.step``, ``regressor``) inside the same ``updfcn``;
* ``numba``: the very same hand-written equation functions compiled with ``numba.njit``
  (no fastmath, serial, one thread) inside a hand-written njit loop over runs and steps,
  RLS by a small LU solve; JIT time excluded (warm-up) and reported.

Checks (printed; a benchmark of a different computation is worthless): the trajectories
y, u and theta_hat of python-control, numba and dtctl-numba against a recorded dtctl B = 1
run over the first ``--check-steps`` (1000) steps (pass: max |y diff| < 1e-8), and the
per-run metrics (max error, steady-state error, max input, estimation error) over all steps
at B = 1 and, for numba and dtctl-numba, at B = ``--batch`` (with the stable flags; the
parallel dtctl-numba result must equal the serial one bit for bit).

Timing: ``time.perf_counter``, best of 3 for anything under 10 s (one run otherwise).
The table is printed and written to ``benchmarks/results.md`` (overwritten).
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import datetime
import io
import math
import os
import platform
import pstats
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import control  # noqa: E402
import numba  # noqa: E402

from dtctl.analysis import analyze  # noqa: E402
from dtctl.case.loader import load_case  # noqa: E402
from dtctl.numeric.compile import compile_model  # noqa: E402
from dtctl.sim.controllers import SINGULAR_GAIN  # noqa: E402
from dtctl.sim.engine import run_batch  # noqa: E402
from dtctl.sim.kernel import compile_kernel, run_batch_compiled  # noqa: E402
from dtctl.sim.plants import DiscretePlant, ZohPlant  # noqa: E402
from dtctl.sim.scenario import build_run, reference_function  # noqa: E402

REPEAT_BELOW = 10.0
"""Seconds: a measurement shorter than this is repeated, best of 3."""

Y_TOLERANCE = 1e-8
"""Pass mark of the trajectory check: max |y_impl - y_dtctl| over the first check steps."""

METRIC_TOLERANCE = 1e-6
"""Pass mark of the metric check: max relative difference of the per-run metrics."""

TARGETS = {"b1_vs_pc": 5.0, "batch_vs_pc": 200.0, "batch_vs_numba": 3.0}


# ---------------------------------------------------------------------------
# Hand-written model equations, shared by the python-control updfcn (plain Python)
# and the numba loop (the same source under numba.njit).
#
# x is a sequence of the n states, v the values vector (every valued symbol, in the order
# of compiled.value_symbols; the controller's with theta_hat in the unknown columns).
# Functions return tuples:
#   step(x, u, v, period) -> x(k+1)          the plant (map, or RK4 of the ZOH plant)
#   output(x, v) -> y                       y = h(x)
#   named(x, v) -> (yt, ...)                the case's extra outputs (a dummy (0.0,) if none)
#   xi(x, v) -> (y(k), ..., y(k+g-1))
#   law(x, v) -> (A, B)                     y(k+g) = A(x) + B(x) u
#   reg(x, u, x_next, v) -> (Y, Psi' row-major)   Y = Psi' theta
# ---------------------------------------------------------------------------


def ch3_equations(index, jit, substeps):
    """Thesis eqs 3.30 (plant), 3.32 (A, B) and the diagonal regressor of section 3.5."""
    t1, t2, t3, t4 = (index[f"theta{i}"] for i in range(1, 5))

    @jit
    def step(x, u, v, period):
        return (
            x[0] + v[t1] * (1.0 + x[1]) * u,
            0.2 * x[1] + v[t2] * x[0] * x[2],
            0.5 * x[2] + v[t3] * x[3] * x[3],
            x[3] + v[t4] * x[0],
        )

    @jit
    def output(x, v):
        return x[2] + x[3]

    @jit
    def named(x, v):
        return (0.0,)

    @jit
    def xi(x, v):
        return (x[2] + x[3], 0.5 * x[2] + v[t3] * x[3] * x[3] + x[3] + v[t4] * x[0])

    @jit
    def law(x, v):
        w = v[t4] * x[0] + x[3]  # x4(k+1)
        a = 0.25 * x[2] + 0.5 * v[t3] * x[3] * x[3] + v[t3] * w * w + 2.0 * v[t4] * x[0] + x[3]
        return a, v[t1] * v[t4] * (1.0 + x[1])

    @jit
    def reg(x, u, xn, v):
        obs = (xn[0] - x[0], xn[1] - 0.2 * x[1], xn[2] - 0.5 * x[2], xn[3] - x[3])
        psi = (
            u * (1.0 + x[1]), 0.0, 0.0, 0.0,
            0.0, x[0] * x[2], 0.0, 0.0,
            0.0, 0.0, x[3] * x[3], 0.0,
            0.0, 0.0, 0.0, x[0],
        )
        return obs, psi

    return SimpleNamespace(step=step, output=output, named=named, xi=xi, law=law, reg=reg)


def flexlink_equations(index, jit, substeps):
    """Flexible link (section 4.6): M(x3) [dx2, dx4] = [u, 0] - F, RK4 ZOH plant, Euler-model law."""
    iML, ir1, ir2, ir3 = index["ML"], index["r1"], index["r2"], index["r3"]
    ip1, ip2, iq1, iq2 = index["p1"], index["p2"], index["q1"], index["q2"]
    iphi, irho, ik2, iD1, iD2 = index["phi1L"], index["rhoA"], index["k2"], index["D1"], index["D2"]
    iL, iFc, iT, ib1 = index["Llink"], index["Fc"], index["T"], index["beta1"]

    @jit
    def accel(x2, x3, x4, u, v):
        """dx2/dt, dx4/dt and the mass matrix (m11, m12, m22, det)."""
        ML = v[iML]
        m11 = v[ir1] + v[ir2] * ML + (v[irho] + v[ir3] * ML) * x3 * x3
        m12 = v[ip1] + v[ip2] * ML
        m22 = v[iq1] + v[iq2] * ML
        c = v[iphi] * v[iphi] * ML + v[irho]
        f1 = 2.0 * c * x2 * x3 * x4 + v[iD1] * x2 + v[iFc] * math.tanh(50.0 * x2) - u
        f2 = -c * x2 * x2 * x3 + v[iD2] * x4 + v[ik2] * x3
        det = m11 * m22 - m12 * m12
        return (m12 * f2 - m22 * f1) / det, (m12 * f1 - m11 * f2) / det, m12, m22, det

    @jit
    def step(x, u, v, period):
        h = period / substeps
        hh = 0.5 * h
        h6 = h / 6.0
        x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
        for _ in range(substeps):
            a12, a14, _m12, _m22, _d = accel(x2, x3, x4, u, v)
            k11, k12, k13, k14 = x2, a12, x4, a14
            y1, y2, y3, y4 = x1 + hh * k11, x2 + hh * k12, x3 + hh * k13, x4 + hh * k14
            a22, a24, _m12, _m22, _d = accel(y2, y3, y4, u, v)
            k21, k22, k23, k24 = y2, a22, y4, a24
            y1, y2, y3, y4 = x1 + hh * k21, x2 + hh * k22, x3 + hh * k23, x4 + hh * k24
            a32, a34, _m12, _m22, _d = accel(y2, y3, y4, u, v)
            k31, k32, k33, k34 = y2, a32, y4, a34
            y1, y2, y3, y4 = x1 + h * k31, x2 + h * k32, x3 + h * k33, x4 + h * k34
            a42, a44, _m12, _m22, _d = accel(y2, y3, y4, u, v)
            k41, k42, k43, k44 = y2, a42, y4, a44
            x1 = x1 + h6 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
            x2 = x2 + h6 * (k12 + 2.0 * k22 + 2.0 * k32 + k42)
            x3 = x3 + h6 * (k13 + 2.0 * k23 + 2.0 * k33 + k43)
            x4 = x4 + h6 * (k14 + 2.0 * k24 + 2.0 * k34 + k44)
        return x1, x2, x3, x4

    @jit
    def output(x, v):
        return x[0] + v[ib1] * x[2]

    @jit
    def named(x, v):
        return (x[0] + v[iphi] / v[iL] * x[2],)

    @jit
    def xi(x, v):
        T, b1 = v[iT], v[ib1]
        return (x[0] + b1 * x[2], x[0] + T * x[1] + b1 * x[2] + T * b1 * x[3])

    @jit
    def law(x, v):
        T, b1 = v[iT], v[ib1]
        a2, a4, m12, m22, det = accel(x[1], x[2], x[3], 0.0, v)
        a = x[0] + 2.0 * T * x[1] + b1 * x[2] + 2.0 * T * b1 * x[3] + T * T * (a2 + b1 * a4)
        return a, T * T * (m22 - b1 * m12) / det

    @jit
    def reg(x, u, xn, v):
        T = v[iT]
        x2, x3, x4 = x[1], x[2], x[3]
        dv1 = (xn[1] - x2) / T
        dv2 = (xn[3] - x4) / T
        rho, phi2 = v[irho], v[iphi] * v[iphi]
        obs = (
            (v[ir1] + rho * x3 * x3) * dv1 + v[ip1] * dv2 + 2.0 * rho * x2 * x3 * x4
            + v[iD1] * x2 + v[iFc] * math.tanh(50.0 * x2) - u,
            v[ip1] * dv1 + v[iq1] * dv2 - rho * x2 * x2 * x3 + v[iD2] * x4 + v[ik2] * x3,
        )
        psi = (
            -((v[ir2] + v[ir3] * x3 * x3) * dv1 + v[ip2] * dv2 + 2.0 * phi2 * x2 * x3 * x4),
            -(v[ip2] * dv1 + v[iq2] * dv2 - phi2 * x2 * x2 * x3),
        )
        return obs, psi

    return SimpleNamespace(step=step, output=output, named=named, xi=xi, law=law, reg=reg)


def dtctl_kernels(compiled, spec):
    """The same interface as ``*_equations``, backed by dtctl's compiled (B = 1) functions."""
    plant = ZohPlant(compiled, spec.period[:1], spec.substeps) if spec.plant == "zoh" else DiscretePlant(compiled)
    q = len(compiled.output_names)
    row = lambda a: np.asarray(a, dtype=float)[None, :]  # noqa: E731

    def step(x, u, v, period):
        return plant.step(row(x), np.array([u]), row(v))[0].tolist()

    def output(x, v):
        return float(compiled.output(row(x), row(v))[0])

    def named(x, v):
        return compiled.named_outputs(row(x), row(v))[0].tolist() if q else (0.0,)

    def xi(x, v):
        return compiled.xi(row(x), row(v))[0].tolist()

    def law(x, v):
        a, b = compiled.law_terms(row(x), row(v))
        return float(a[0]), float(b[0])

    def reg(x, u, xn, v):
        obs, psi = compiled.regressor(row(x), np.array([u]), row(xn), row(v))
        return obs[0].tolist(), psi[0].ravel().tolist()

    return SimpleNamespace(step=step, output=output, named=named, xi=xi, law=law, reg=reg)


# ---------------------------------------------------------------------------
# python-control: the closed loop as one discrete-time NonlinearIOSystem
# ---------------------------------------------------------------------------


def rls_numpy(theta, P, psi_t, Y, R):
    """Eqs 2.8-2.9 for one run, as dtctl's rls_update (one solve, P symmetrized)."""
    P_psi = P @ psi_t.T
    S = psi_t @ P_psi + R
    innovation = Y - psi_t @ theta
    solved = np.linalg.solve(S, np.column_stack([innovation, P_psi.T]))
    theta = theta + P_psi @ solved[:, 0]
    P = P - P_psi @ solved[:, 1:]
    return theta, 0.5 * (P + P.T)


def pc_system(setup, spec, eq):
    """``control.NonlinearIOSystem`` of the whole loop; state [x, theta, vec(P), u_prev]."""
    compiled = setup.compiled
    n, g, p, r, q = compiled.n, compiled.g, setup.p, setup.r, setup.q
    unknown = [int(i) for i in compiled.unknown_index]
    alpha = [float(a) for a in spec.alpha]
    R = np.asarray(spec.R, dtype=float)
    plant_v = spec.plant_values[0].tolist()
    nominal_v = spec.controller_values[0].tolist()
    period = float(spec.period[0])
    tol = SINGULAR_GAIN

    def updfcn(t, z, w, params):
        zl = z.tolist()
        x = zl[:n]
        theta = z[n : n + p]
        P = z[n + p : n + p + p * p].reshape(p, p)
        u_prev = zl[-1]
        ym = w.tolist()
        cv = list(nominal_v)
        for j, i in enumerate(unknown):
            cv[i] = zl[n + j]
        xi = eq.xi(x, cv)
        v = ym[g]
        for i in range(1, g + 1):
            v += alpha[i - 1] * (ym[g - i] - xi[g - i])
        a, b = eq.law(x, cv)
        u = (v - a) / b if abs(b) > tol * (1.0 + abs(a) + abs(v)) and math.isfinite(a) else u_prev
        xn = eq.step(x, u, plant_v, period)
        obs, psi = eq.reg(x, u, xn, nominal_v)
        theta, P = rls_numpy(theta, P, np.array(psi).reshape(r, p), np.array(obs), R)
        return np.concatenate([xn, theta, P.ravel(), [u]])

    def outfcn(t, z, w, params):
        x = z[:n].tolist()
        return [eq.output(x, plant_v), *eq.named(x, plant_v)[:q]]

    return control.NonlinearIOSystem(
        updfcn, outfcn, inputs=g + 1, outputs=1 + q, states=n + p + p * p + 1, dt=period, name=f"{setup.label}-loop"
    )


def run_python_control(setup, spec, eq, ym):
    """Simulate ``spec.steps`` samples; returns trajectories and the metrics of dtctl's BatchResult."""
    K, n, g, p, q = spec.steps, setup.compiled.n, setup.compiled.g, setup.p, setup.q
    system = pc_system(setup, spec, eq)
    period = float(spec.period[0])
    timepts = np.arange(K + 1) * period
    inputs = np.stack([ym[i : i + K + 1] for i in range(g + 1)])  # y_m(k), ..., y_m(k+g)
    z0 = np.concatenate([spec.x0[0], spec.theta0[0], np.asarray(spec.P0, dtype=float).ravel(), [0.0]])
    response = control.input_output_response(system, timepts=timepts, inputs=inputs, initial_state=z0, return_states=True)
    y = np.atleast_2d(response.outputs)  # (1+q, K+1)
    states = response.states  # (nz, K+1): z_k
    theta = states[n : n + p].T  # (K+1, p)
    u = states[-1, 1:]  # u(k), k = 0..K-1
    return SimpleNamespace(y=y[0], named=y[1:], u=u, theta=theta, metrics=trajectory_metrics(setup, spec, y[0], y[1:], u, theta[-1], ym))


def trajectory_metrics(setup, spec, y, named, u, theta_end, ym):
    """max/steady-state error, max input, estimation error of one run, as the engine defines them."""
    K = spec.steps
    steady_from = K - max(1, K // 10)
    error = np.abs(y - ym[: K + 1])
    theta_true = spec.plant_values[0, setup.compiled.unknown_index]
    out = {
        "max_error": error.max(),
        "steady_state_error": error[steady_from:].max(),
        "max_input": np.abs(u).max(),
        "estimation_error": np.linalg.norm(theta_end - theta_true),
    }
    for i in range(setup.q):
        out[f"max_error_{setup.compiled.output_names[i]}"] = np.abs(named[i] - ym[: K + 1]).max()
    return {k: np.array([v]) for k, v in out.items()}


# ---------------------------------------------------------------------------
# numba: a hand-written loop over runs and steps
# ---------------------------------------------------------------------------


@numba.njit(cache=False)
def _solve_inplace(S, M):
    """S X = M by LU with partial pivoting; M is overwritten by X, S by its LU factors."""
    r = S.shape[0]
    m = M.shape[1]
    for c in range(r):
        piv = c
        best = abs(S[c, c])
        for i in range(c + 1, r):
            if abs(S[i, c]) > best:
                piv = i
                best = abs(S[i, c])
        if piv != c:
            for j in range(r):
                S[c, j], S[piv, j] = S[piv, j], S[c, j]
            for j in range(m):
                M[c, j], M[piv, j] = M[piv, j], M[c, j]
        d = S[c, c]
        for i in range(c + 1, r):
            f = S[i, c] / d
            if f != 0.0:
                for j in range(c + 1, r):
                    S[i, j] -= f * S[c, j]
                for j in range(m):
                    M[i, j] -= f * M[c, j]
    for i in range(r - 1, -1, -1):
        for j in range(m):
            s = M[i, j]
            for l in range(i + 1, r):
                s -= S[i, l] * M[l, j]
            M[i, j] = s / S[i, i]


@numba.njit(cache=False)
def _rls_inplace(theta, P, psi, obs, R, P_psi, S, M):
    """Eqs 2.8-2.9 in place, as dtctl's rls_update."""
    p = theta.shape[0]
    r = obs.shape[0]
    for i in range(p):
        for j in range(r):
            s = 0.0
            for l in range(p):
                s += P[i, l] * psi[j, l]
            P_psi[i, j] = s
    for i in range(r):
        for j in range(r):
            s = 0.0
            for l in range(p):
                s += psi[i, l] * P_psi[l, j]
            S[i, j] = s + R[i, j]
        s = 0.0
        for l in range(p):
            s += psi[i, l] * theta[l]
        M[i, 0] = obs[i] - s
        for j in range(p):
            M[i, 1 + j] = P_psi[j, i]
    _solve_inplace(S, M)
    for i in range(p):
        s = 0.0
        for j in range(r):
            s += P_psi[i, j] * M[j, 0]
        theta[i] += s
    for i in range(p):
        for j in range(p):
            s = 0.0
            for l in range(r):
                s += P_psi[i, l] * M[l, 1 + j]
            P[i, j] -= s
    for i in range(p):
        for j in range(i + 1, p):
            a = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = a
            P[j, i] = a


def make_numba_loop(eq, n, g, p, r, q):
    """The njit closed loop of ``eq`` (jitted equations), with the engine's guards and metrics."""
    step, output, named, xi, law, reg = eq.step, eq.output, eq.named, eq.xi, eq.law, eq.reg
    tol = SINGULAR_GAIN

    @numba.njit(cache=False)
    def loop(x0, plant_values, controller_values, theta0, P0, R, alpha, unknown, ym, steps, bound, period, rec):
        """rec (rows, 2 + p): y, u, theta of run 0 for the first rows steps (0 rows: off)."""
        B = x0.shape[0]
        stable = np.ones(B, np.bool_)
        unstable_at = np.full(B, -1, np.int64)
        held_steps = np.zeros(B, np.int64)
        max_error = np.zeros(B)
        steady = np.zeros(B)
        max_input = np.zeros(B)
        estimation = np.zeros(B)
        out_max = np.zeros((B, q))
        out_steady = np.zeros((B, q))
        steady_from = steps - max(1, steps // 10)
        x = np.empty(n)
        xn = np.empty(n)
        theta = np.empty(p)
        P = np.empty((p, p))
        cv = np.empty(controller_values.shape[1])
        psi = np.empty((r, p))
        obs = np.empty(r)
        P_psi = np.empty((p, r))
        S = np.empty((r, r))
        M = np.empty((r, 1 + p))
        for b in range(B):
            x[:] = x0[b]
            theta[:] = theta0[b]
            P[:, :] = P0
            cv[:] = controller_values[b]
            nominal = controller_values[b]
            pv = plant_values[b]
            u_prev = 0.0
            alive = True
            for k in range(steps + 1):
                y = output(x, pv)
                e = abs(y - ym[k])
                if e > max_error[b]:
                    max_error[b] = e
                if k >= steady_from and e > steady[b]:
                    steady[b] = e
                if q > 0:
                    extra = named(x, pv)
                    for i in range(q):
                        d = abs(extra[i] - ym[k])
                        if d > out_max[b, i]:
                            out_max[b, i] = d
                        if k >= steady_from and d > out_steady[b, i]:
                            out_steady[b, i] = d
                if b == 0 and k < rec.shape[0]:
                    rec[k, 0] = y
                    for j in range(p):
                        rec[k, 2 + j] = theta[j]
                if k == steps:
                    break
                for j in range(p):
                    cv[unknown[j]] = theta[j]
                xv = xi(x, cv)
                v = ym[k + g]
                for i in range(1, g + 1):
                    v += alpha[i - 1] * (ym[k + g - i] - xv[g - i])
                a, gain = law(x, cv)
                if abs(gain) > tol * (1.0 + abs(a) + abs(v)) and np.isfinite(a):
                    u = (v - a) / gain
                else:
                    u = u_prev
                    held_steps[b] += 1
                nxt = step(x, u, pv, period[b])
                ok = np.isfinite(u) and abs(u) <= bound
                for i in range(n):
                    xn[i] = nxt[i]
                    if not (np.isfinite(xn[i]) and abs(xn[i]) <= bound):
                        ok = False
                if not ok:
                    alive = False
                    stable[b] = False
                    unstable_at[b] = k
                    break
                if abs(u) > max_input[b]:
                    max_input[b] = abs(u)
                if b == 0 and k < rec.shape[0]:
                    rec[k, 1] = u
                ob, ps = reg(x, u, xn, nominal)
                usable = True
                for i in range(r):
                    obs[i] = ob[i]
                    usable = usable and np.isfinite(obs[i])
                    for j in range(p):
                        psi[i, j] = ps[i * p + j]
                        usable = usable and np.isfinite(psi[i, j])
                if usable:
                    _rls_inplace(theta, P, psi, obs, R, P_psi, S, M)
                x[:] = xn
                u_prev = u
            if alive:
                s = 0.0
                for j in range(p):
                    d = theta[j] - pv[unknown[j]]
                    s += d * d
                estimation[b] = math.sqrt(s)
            else:
                max_error[b] = np.nan
                steady[b] = np.nan
                max_input[b] = np.nan
                estimation[b] = np.nan
                out_max[b, :] = np.nan
                out_steady[b, :] = np.nan
        return stable, unstable_at, held_steps, max_error, steady, max_input, estimation, out_max, out_steady

    return loop


def run_numba(setup, spec, ym, rec_rows=0):
    """The numba loop over every run of ``spec``: metrics keyed like ``dtctl_metrics``, and the record."""
    p = setup.p
    rec = np.full((rec_rows, 2 + p), np.nan)
    out = setup.numba_loop(
        np.ascontiguousarray(spec.x0, dtype=float),
        np.ascontiguousarray(spec.plant_values, dtype=float),
        np.ascontiguousarray(spec.controller_values, dtype=float),
        np.ascontiguousarray(spec.theta0, dtype=float),
        np.ascontiguousarray(spec.P0, dtype=float),
        np.ascontiguousarray(spec.R, dtype=float),
        np.ascontiguousarray(spec.alpha, dtype=float),
        np.ascontiguousarray(setup.compiled.unknown_index, dtype=np.int64),
        ym,
        int(spec.steps),
        float(spec.divergence_bound),
        np.ascontiguousarray(spec.period, dtype=float),
        rec,
    )
    stable, _unstable_at, held, max_error, steady, max_input, estimation, out_max, _out_steady = out
    metrics = {"max_error": max_error, "steady_state_error": steady, "max_input": max_input, "estimation_error": estimation}
    for i, name in enumerate(setup.compiled.output_names):
        metrics[f"max_error_{name}"] = out_max[:, i]
    return SimpleNamespace(metrics=metrics, stable=stable, held=held, rec=rec)


# ---------------------------------------------------------------------------
# dtctl
# ---------------------------------------------------------------------------


def dtctl_spec(setup, batch, steps, record=False, seed=20240601):
    """``build_run`` with ``steps``; for B > 1 the plant's unknown parameters perturbed by +-1 %."""
    compiled = setup.compiled
    spec = dataclasses.replace(build_run(setup.case, setup.analysis, compiled, setup.scenario, batch=batch, record=record), steps=steps)
    if batch > 1:
        rng = np.random.default_rng(seed)
        values = spec.plant_values.copy()
        values[:, compiled.unknown_index] *= 1.0 + rng.uniform(-0.01, 0.01, size=(batch, len(compiled.unknown_index)))
        spec = dataclasses.replace(spec, plant_values=values)
    return spec


def run_dtctl(setup, spec):
    return run_batch(spec, setup.compiled, reference_function(setup.case, spec))


def run_dtctl_numba(setup, spec, parallel=False):
    return run_batch_compiled(spec, setup.kernel, reference_function(setup.case, spec), parallel=parallel)


def dtctl_metrics(setup, result):
    metrics = {
        "max_error": result.max_error,
        "steady_state_error": result.steady_state_error,
        "max_input": result.max_input,
        "estimation_error": result.estimation_error,
    }
    for i, name in enumerate(setup.compiled.output_names):
        metrics[f"max_error_{name}"] = result.output_max_error[:, i]
    return metrics


# ---------------------------------------------------------------------------
# measurement helpers
# ---------------------------------------------------------------------------


def best_time(fn, repeat_below=REPEAT_BELOW, repeats=3):
    """(best wall seconds, CPU seconds of that repeat, number of runs, last result).

    Best of ``repeats`` (by ``time.perf_counter``) when the first run is under
    ``repeat_below`` s.  The CPU time (``time.process_time``, this process only) is kept
    as a cross-check on a machine shared with other jobs.
    """
    times, result = [], None
    for i in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        result = fn()
        times.append((time.perf_counter() - start, time.process_time() - cpu))
        if i == 0 and times[0][0] >= repeat_below:
            break
    wall, cpu = min(times)
    return wall, cpu, len(times), result


def max_relative(a, b):
    """Largest relative difference of two metric dicts over common keys and runs (NaN == NaN)."""
    worst = 0.0
    for key in a:
        if key not in b:
            continue
        x, y = np.asarray(a[key], dtype=float), np.asarray(b[key], dtype=float)
        both_nan = np.isnan(x) & np.isnan(y)
        diff = np.abs(x - y) / np.maximum(np.abs(y), 1e-300)
        diff = np.where(both_nan, 0.0, diff)
        worst = max(worst, float(np.nanmax(np.where(np.isnan(diff), np.inf, diff))))
    return worst


class Report:
    """Collects lines for stdout and results.md."""

    def __init__(self):
        self.lines = []

    def __call__(self, text=""):
        print(text, flush=True)
        self.lines.append(text)


def fmt_time(t):
    return f"{t:.3f}" if t >= 0.1 else f"{t:.2g}" if t < 0.001 else f"{t:.4f}"


def fmt_rate(x):
    return f"{x:,.0f}" if x >= 100 else f"{x:,.1f}"


def profile_dtctl(setup, batch, steps, top=10):
    """cProfile of one dtctl run: top functions by own time, and the cumulative time of key dtctl functions."""
    spec = dtctl_spec(setup, batch, steps)
    reference = reference_function(setup.case, spec)
    profiler = cProfile.Profile()
    profiler.enable()
    run_batch(spec, setup.compiled, reference)
    profiler.disable()
    stats = pstats.Stats(profiler, stream=io.StringIO())
    total = sum(entry[2] for entry in stats.stats.values())

    def label(key):
        file, line, func = key
        if file.startswith("~") or file == "":
            return func
        path = Path(file)
        try:
            short = str(path.relative_to(ROOT))
        except ValueError:
            parts = path.parts
            short = "/".join(parts[parts.index("site-packages") + 1 :]) if "site-packages" in parts else path.name
        if short.startswith("<lambdifygenerated"):
            short = "<lambdifygenerated>"
        return f"{short}:{line}({func})"

    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    top_rows = [(label(k), v[1], v[2], v[3]) for k, v in rows]
    # all sympy-generated kernels together
    lambdified = sum(v[2] for k, v in stats.stats.items() if k[0].startswith("<lambdifygenerated"))
    key_functions = {
        "plant step (ZohPlant.step / DiscretePlant.step)": ("dtctl/sim/plants.py", "step"),
        "control law (LinearizingLaw.input)": ("dtctl/sim/controllers.py", "input"),
        "regressor (CompiledModel.regressor)": ("dtctl/numeric/compile.py", "regressor"),
        "RLS (estimators.rls_update)": ("dtctl/sim/estimators.py", "rls_update"),
        "reference (scenario.reference_function lambda)": ("dtctl/sim/scenario.py", "<lambda>"),
        "outputs for metrics (CompiledModel.output, named_outputs)": ("dtctl/numeric/compile.py", ("output", "named_outputs")),
        "engine loop body itself (run_batch own time)": ("dtctl/sim/engine.py", "run_batch"),
        "all compiled-function calls (compile.py evaluate: lambdified code + np.stack/broadcast_to; spans the rows above)": ("dtctl/numeric/compile.py", "evaluate"),
    }
    cumulative = []
    for name, (file, funcs) in key_functions.items():
        funcs = (funcs,) if isinstance(funcs, str) else funcs
        column = 2 if funcs == ("run_batch",) else 3  # own time for the loop body, cumulative otherwise
        cum = sum(v[column] for k, v in stats.stats.items() if k[0].endswith(file) and k[2] in funcs)
        # "evaluate" is re-entered only through the CompiledModel methods, so no double counting
        cumulative.append((name, cum))
    return SimpleNamespace(total=total, top=top_rows, cumulative=cumulative, lambdified=lambdified, steps=steps, batch=batch)


# ---------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------

LOOPS = [
    ("ch3-partial adaptive", "cases/ch3-partial.yaml", "adaptive", ch3_equations),
    ("flexlink ZOH adaptive", "cases/flexlink.yaml", "fig4.5", flexlink_equations),
]


def prepare(label, file, scenario, equations):
    t0 = time.perf_counter()
    case = load_case(ROOT / file)
    t1 = time.perf_counter()
    analysis = analyze(case)
    t2 = time.perf_counter()
    compiled = compile_model(analysis)
    t3 = time.perf_counter()
    probe = build_run(case, analysis, compiled, scenario, batch=1, record=False)
    index = {s.name: i for i, s in enumerate(compiled.value_symbols)}
    setup = SimpleNamespace(
        label=label, file=file, scenario=scenario, case=case, analysis=analysis, compiled=compiled,
        p=len(compiled.unknown_index), r=compiled.regressor_rows, q=len(compiled.output_names),
        load_s=t1 - t0, analyze_s=t2 - t1, compile_s=t3 - t2,
    )
    setup.eq_py = equations(index, lambda f: f, probe.substeps)
    t4 = time.perf_counter()
    eq_nb = equations(index, numba.njit(cache=False), probe.substeps)
    setup.numba_loop = make_numba_loop(eq_nb, compiled.n, compiled.g, setup.p, setup.r, setup.q)
    warm = dataclasses.replace(probe, steps=2)
    ym_warm = reference_function(case, warm)(np.arange(2 + compiled.g + 1))[0].copy()
    run_numba(setup, warm, ym_warm, rec_rows=1)
    setup.jit_s = time.perf_counter() - t4
    kernel = compile_kernel(analysis, compiled, parallel=True)  # codegen + JIT of the serial and parallel loops
    setup.kernel = kernel
    setup.kernel_jit_s = kernel.codegen_seconds + kernel.jit_seconds["serial"]
    setup.kernel_jit_parallel_s = kernel.jit_seconds["parallel"]
    return setup


def reference_array(setup, spec):
    """y_m(0..K+g) of run 0 (one period per loop, so shared by every run)."""
    return np.ascontiguousarray(reference_function(setup.case, spec)(np.arange(spec.steps + setup.compiled.g + 1))[0], dtype=float)


def bench_loop(setup, args, report):
    steps, batch, check = args.steps, args.batch, min(args.check_steps, args.steps)
    out = SimpleNamespace(setup=setup, times={}, cpu={}, counts={}, checks=[])
    spec1 = dtctl_spec(setup, 1, steps)
    specB = dtctl_spec(setup, batch, steps)

    def timed(key, fn):
        seconds, cpu, count, result = best_time(fn)
        out.times[key], out.cpu[key], out.counts[key] = seconds, cpu, count
        load = " load %.1f" % os.getloadavg()[0] if hasattr(os, "getloadavg") else ""
        report(f"  {key:<28} {fmt_time(seconds):>9} s wall, {fmt_time(cpu):>9} s CPU  ({'best of ' + str(count) if count > 1 else 'one run'};{load})")
        return result

    report(f"[{setup.label}] {setup.file} scenario {setup.scenario}: {steps} steps, B = 1 and {batch}")
    report(f"  load {setup.load_s:.3f} s, analyze {setup.analyze_s:.3f} s, compile {setup.compile_s:.3f} s, numba JIT {setup.jit_s:.2f} s, "
           f"dtctl-numba codegen + JIT {setup.kernel_jit_s:.2f} s (+ {setup.kernel_jit_parallel_s:.2f} s parallel loop) (not timed below)")
    res1 = timed("dtctl B=1", lambda: run_dtctl(setup, spec1))
    resB = timed(f"dtctl B={batch}", lambda: run_dtctl(setup, specB))
    rk1 = timed("dtctl-numba B=1", lambda: run_dtctl_numba(setup, spec1))
    rkB = timed(f"dtctl-numba B={batch}", lambda: run_dtctl_numba(setup, specB))
    rkP = timed(f"dtctl-numba B={batch} parallel", lambda: run_dtctl_numba(setup, specB, parallel=True))

    def pc_run(eq):
        return run_python_control(setup, spec1, eq, reference_array(setup, spec1))

    pc = timed("python-control", lambda: pc_run(setup.eq_py))
    if args.with_pc_kernels:
        pck = timed("python-control (dtctl fns)", lambda: pc_run(dtctl_kernels(setup.compiled, spec1)))
    nb1 = timed("numba B=1", lambda: run_numba(setup, spec1, reference_array(setup, spec1)))
    nbB = timed(f"numba B={batch}", lambda: run_numba(setup, specB, reference_array(setup, specB)))

    # --- checks -------------------------------------------------------------------
    ref_spec = dtctl_spec(setup, 1, check, record=True)
    tr = run_dtctl(setup, ref_spec).trajectories
    y_ref, u_ref, th_ref = tr.y[:, 0], tr.u[:check, 0], tr.theta[:, 0, :]
    nb_rec = run_numba(setup, spec1, reference_array(setup, spec1), rec_rows=check + 1).rec
    kr = run_dtctl_numba(setup, ref_spec).trajectories
    candidates = [("python-control", pc.y[: check + 1], pc.u[:check], pc.theta[: check + 1])]
    if args.with_pc_kernels:
        candidates.append(("python-control (dtctl fns)", pck.y[: check + 1], pck.u[:check], pck.theta[: check + 1]))
    candidates.append(("numba B=1", nb_rec[:, 0], nb_rec[:check, 1], nb_rec[:, 2:]))
    candidates.append(("dtctl-numba B=1", kr.y[:, 0], kr.u[:check, 0], kr.theta[:, 0, :]))
    m1 = dtctl_metrics(setup, res1)
    metric_sets = {"python-control": pc.metrics, "numba B=1": nb1.metrics, "dtctl-numba B=1": dtctl_metrics(setup, rk1)}
    if args.with_pc_kernels:
        metric_sets["python-control (dtctl fns)"] = pck.metrics
    for name, y, u, th in candidates:
        dy = float(np.max(np.abs(y - y_ref)))
        du = float(np.max(np.abs(u - u_ref)))
        dth = float(np.max(np.abs(th - th_ref)))
        rel = max_relative(metric_sets[name], m1)
        ok = dy < Y_TOLERANCE and rel < METRIC_TOLERANCE
        out.checks.append((name, ok))
        report(
            f"  check {name:<27} first {check} steps: max|dy| {dy:.1e}, max|du| {du:.1e}, max|dtheta| {dth:.1e}; "
            f"{steps}-step metrics rel. diff {rel:.1e} -> {'PASS' if ok else 'FAIL'}"
        )
    for name, metrics, stable in (("numba", nbB.metrics, nbB.stable), ("dtctl-numba", dtctl_metrics(setup, rkB), rkB.stable)):
        relB = max_relative(metrics, dtctl_metrics(setup, resB))
        same_stable = bool(np.array_equal(stable, resB.stable))
        okB = relB < METRIC_TOLERANCE and same_stable
        out.checks.append((f"{name} B={batch}", okB))
        report(
            f"  check {name + ' B=' + str(batch):<27} per-run metrics over {steps} steps vs dtctl B={batch}: max rel. diff {relB:.1e}, "
            f"stable flags {'equal' if same_stable else 'DIFFER'} -> {'PASS' if okB else 'FAIL'}"
        )
    same_bits = all(np.array_equal(getattr(rkP, f), getattr(rkB, f), equal_nan=True)
                    for f in ("stable", "unstable_at", "held_steps", "max_error", "steady_state_error", "max_input", "estimation_error"))
    out.checks.append((f"dtctl-numba B={batch} parallel", same_bits))
    report(f"  check dtctl-numba B={batch} parallel   metrics equal to the serial loop's bit for bit: {'PASS' if same_bits else 'FAIL'}")
    report(
        f"  dtctl B=1: stable {bool(res1.stable[0])}, held steps {int(res1.held_steps[0])}, max |e| {res1.max_error[0]:.4g}, "
        f"max |u| {res1.max_input[0]:.4g}, |theta_hat - theta| {res1.estimation_error[0]:.3g}; "
        f"B={batch}: {int(resB.stable.sum())}/{batch} stable"
    )
    report()
    return out


def _target_entries(backend, t, c, steps, batch):
    """The issue's three targets for one backend ("dtctl" or "dtctl-numba"): (name, wall ratio, CPU ratio, target, met, miss)."""
    pc, pc_cpu = t["python-control"], c["python-control"]
    one, many = f"{backend} B=1", f"{backend} B={batch}"
    r1, r1c = pc / t[one], pc_cpu / c[one]
    rB, rBc = (batch * steps / t[many]) / (steps / pc), batch * pc_cpu / c[many]
    rN, rNc = t[many] / t[f"numba B={batch}"], c[many] / c[f"numba B={batch}"]
    at_least = lambda value, goal: "met" if value >= goal else f"MISSED (needs {goal / value:.1f}x faster)"  # noqa: E731
    at_most = lambda value, goal: "met" if value <= goal else f"MISSED (needs {value / goal:.1f}x faster)"  # noqa: E731
    b1, bB, bN = TARGETS["b1_vs_pc"], TARGETS["batch_vs_pc"], TARGETS["batch_vs_numba"]
    return [
        (f"{one} speed-up over python-control", r1, r1c, f">= {b1:g}x", r1 >= b1, at_least(r1, b1), at_least(r1c, b1)),
        (f"{many} run-steps/s over python-control steps/s", rB, rBc, f">= {bB:g}x", rB >= bB, at_least(rB, bB), at_least(rBc, bB)),
        (f"{many} time / numba B={batch} time", rN, rNc, f"<= {bN:g}x", rN <= bN, at_most(rN, bN), at_most(rNc, bN)),
    ]


def summarize(results, args, report):
    steps, batch = args.steps, args.batch
    report(f"## Results: {steps} steps per run, B = {batch} for the batch rows")
    report()
    report("| loop | method | B | wall [s] | CPU [s] | steps/s | run-steps/s |")
    report("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    verdicts = []
    for res in results:
        label = res.setup.label
        rows = [("dtctl (numpy)", 1, "dtctl B=1"), ("dtctl (numpy)", batch, f"dtctl B={batch}"),
                ("dtctl-numba", 1, "dtctl-numba B=1"), ("dtctl-numba", batch, f"dtctl-numba B={batch}"),
                ("dtctl-numba, parallel (all cores)", batch, f"dtctl-numba B={batch} parallel"),
                ("python-control", 1, "python-control")]
        if "python-control (dtctl fns)" in res.times:
            rows.append(("python-control, dtctl fns in updfcn", 1, "python-control (dtctl fns)"))
        rows += [("numba (hand-written)", 1, "numba B=1"), ("numba (hand-written)", batch, f"numba B={batch}")]
        for method, B, key in rows:
            t = res.times[key]
            report(f"| {label} | {method} | {B} | {fmt_time(t)} | {fmt_time(res.cpu[key])} | {fmt_rate(steps / t)} | {fmt_rate(B * steps / t)} |")
    report()
    report("Steps/s and run-steps/s are from the wall time.  Each ratio is given from the wall times and from the")
    report("process CPU times; on a machine shared with other jobs the CPU ratio is the better estimate (every")
    report("timed loop is single-threaded except the parallel row, whose CPU adds its threads').  The summary")
    report("count below uses the wall verdicts.  JIT times are in the log above, not in these figures.")
    report()
    report("| loop | ratio | measured (wall) | (CPU) | target | verdict (wall) | verdict (CPU) |")
    report("| --- | --- | ---: | ---: | ---: | --- | --- |")
    for res in results:
        label, t, c = res.setup.label, res.times, res.cpu
        for backend in ("dtctl", "dtctl-numba"):
            for name, value, cpu_value, target, met, verdict, verdict_cpu in _target_entries(backend, t, c, steps, batch):
                report(f"| {label} | {name} | {value:.3g}x | {cpu_value:.3g}x | {target} | {verdict} | {verdict_cpu} |")
                verdicts.append((label, backend, name, met))
        pc, pc_cpu = t["python-control"], c["python-control"]
        ceiling = (batch * steps / t[f"numba B={batch}"]) / (steps / pc)
        ceiling_cpu = batch * pc_cpu / c[f"numba B={batch}"]
        reach = lambda value: "reaches 200x" if value >= TARGETS["batch_vs_pc"] else "below 200x"  # noqa: E731
        report(f"| {label} | (ceiling) hand numba B={batch} run-steps/s over python-control steps/s | {ceiling:.3g}x | {ceiling_cpu:.3g}x | - | "
               f"{reach(ceiling)} | {reach(ceiling_cpu)} |")
        par = f"dtctl-numba B={batch} parallel"
        report(f"| {label} | (info) {par} run-steps/s over python-control steps/s | {(batch * steps / t[par]) / (steps / pc):.3g}x | - | - | - | - |")
        report(f"| {label} | (info) {par} time / numba B={batch} time | {t[par] / t[f'numba B={batch}']:.3g}x | - | - | - | - |")
        if "python-control (dtctl fns)" in t:
            alt = t["python-control (dtctl fns)"] / t["dtctl B=1"]
            alt_cpu = c["python-control (dtctl fns)"] / c["dtctl B=1"]
            report(f"| {label} | (info) dtctl B=1 over python-control with dtctl fns in updfcn | {alt:.3g}x | {alt_cpu:.3g}x | - | - | - |")
    report()
    return verdicts


def environment():
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", load average %.2f %.2f %.2f" % os.getloadavg() if hasattr(os, "getloadavg") else ""
    return (
        f"{datetime.date.today().isoformat()}, {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, control {control.__version__}, numba {numba.__version__}{load}"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--check-steps", type=int, default=1000, help="steps of the trajectory check")
    parser.add_argument("--profile-steps", type=int, default=1000, help="steps of the cProfile'd dtctl B=1 run")
    parser.add_argument("--profile-batch-steps", type=int, default=300, help="steps of the cProfile'd dtctl B=batch run")
    parser.add_argument("--no-profile", action="store_true")
    parser.add_argument("--with-pc-kernels", action="store_true",
                        help="also time python-control with dtctl's compiled functions in updfcn (+~1 min)")
    parser.add_argument("--output", type=Path, default=ROOT / "benchmarks" / "results.md")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    report = Report()
    report("# dtctl closed-loop benchmark")
    report()
    report(f"Machine: {environment()}")
    report()
    report("The tree before the one definition against this one, row by row: `benchmarks/results_vs_old.md` "
           "(`benchmarks/bench_vs_old.py`).")
    report()
    report("```")
    results = []
    for label, file, scenario, equations in LOOPS:
        setup = prepare(label, file, scenario, equations)
        results.append(bench_loop(setup, args, report))
    report("```")
    report()
    verdicts = summarize(results, args, report)
    failed_checks = [(r.setup.label, name) for r in results for name, ok in r.checks if not ok]
    if failed_checks:
        report("**Consistency checks FAILED** (timings of a different computation):")
        for label, name in failed_checks:
            report(f"* {label}: {name}")
        report()
    else:
        report("All consistency checks passed: the four implementations compute the same closed loops.")
        report()
    for backend in ("dtctl", "dtctl-numba"):
        mine = [ok for _, b, _, ok in verdicts if b == backend]
        report(f"Targets met by {backend if backend != 'dtctl' else 'dtctl (numpy)'}: {sum(mine)} of {len(mine)}.")
    report()

    if not args.no_profile:
        report("## Where the numpy engine (dtctl run_batch) spends its time (cProfile)")
        report()
        for res in results:
            setup = res.setup
            missed = [name for label, backend, name, ok in verdicts if label == setup.label and backend == "dtctl" and not ok]
            if not missed:
                continue
            wanted = [(1, min(args.profile_steps, args.steps))]
            if any(f"B={args.batch}" in name for name in missed):
                wanted.append((args.batch, min(args.profile_batch_steps, args.steps)))
            for B, nsteps in wanted:
                prof = profile_dtctl(setup, B, nsteps)
                report(f"### {setup.label}, dtctl B={B}, {nsteps} steps: {prof.total:.2f} s of own time under the profiler")
                report()
                report("| function | calls | own time [s] | own % | cumulative [s] |")
                report("| --- | ---: | ---: | ---: | ---: |")
                for name, calls, own, cum in prof.top:
                    report(f"| `{name}` | {calls} | {own:.3f} | {100 * own / prof.total:.1f} | {cum:.3f} |")
                report()
                report(f"Sympy-generated kernel code (all `<lambdifygenerated>` bodies): {prof.lambdified:.3f} s own time "
                       f"({100 * prof.lambdified / prof.total:.1f} %). Cumulative time of the main dtctl pieces:")
                report()
                for name, cum in prof.cumulative:
                    report(f"* {name}: {cum:.3f} s ({100 * cum / prof.total:.1f} %)")
                report()
    load = " (load average at the end %.2f %.2f %.2f)" % os.getloadavg() if hasattr(os, "getloadavg") else ""
    report(f"Total benchmark wall time: {time.perf_counter() - start:.0f} s{load}.")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text("\n".join(report.lines) + "\n")
    print(f"(written to {args.output})")
    return 0 if not failed_checks else 1


if __name__ == "__main__":
    sys.exit(main())
