"""The MIMO closed loop linearized at rest, per design point (issue 17; docs/sweeps.md "Several inputs").

The MIMO counterpart of :mod:`dtctl.numeric.loop`: the plant at a run's true
values, the law (decoupling or PD per joint) at the controller's, on the
linearization of :mod:`dtctl.numeric.mimo_region` (no M^-1 for mechanical
cases).  A sweep computes it per cell (``loop_radius``, ``loop_radius_true``).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from dtctl.numeric.mimo_region import vector_degrees

__all__ = ["loop_matrix", "loop_radius"]


def loop_matrix(lin, plant_values, law_values, controller: str, *, alpha=None, kp=None, kd=None, period=None, plant: str = "discrete") -> np.ndarray:
    """The MIMO closed loop linearized at rest (y_m = 0): the plant at ``plant_values``, the law at ``law_values``.

    The MIMO counterpart of :mod:`dtctl.numeric.loop` (whose construction it
    follows, on the linearization instead of exact derivatives of the law):

    * ``nominal`` / ``adaptive`` (estimates frozen): u = D^-1 (v - A(x)) with
      v_i = -sum_j alpha_i,j y_i(k+g_i-j); at rest (v - A = 0) the derivative
      of D^-1 drops out, so du/dx = D_c^-1 (V L_c - A_c) with the law model's
      rows L_c = [C_i Phi_c^s, s < g_i], A_c = [C_i Phi_c^g_i] and
      D_c = [C_i Phi_c^(g_i-1) Gamma_c]: x+ = (Phi_p + Gamma_p du/dx) x.
      With the law at the plant's values its eigenvalues are the tracking
      poles of every channel and the zero dynamics' (tests/test_sweep_mimo.py).
    * ``pd`` (per joint, :func:`dtctl.sim.step.mimo_law.joint_pd_input`):
      u = -Kp C_c x + Kd (C_c x_prev - C_c x)/T, the previous output a state:
      [[Phi_p - Gamma_p (Kp + Kd/T) C_c, Gamma_p Kd/T], [C_c, 0]].
    * plant ``discrete``: the case's (Euler or map) linearization; ``zoh``:
      the continuous model behind a hold, Phi_p = expm(A_c T) and Gamma_p from
      one ``scipy.linalg.expm`` of the augmented matrix (mechanical cases).

    Parameters
    ----------
    lin : MechanicalLinearization or MapLinearization
    plant_values, law_values : ndarray, shape (V,)
    controller : {"nominal", "adaptive", "pd"}
    alpha : sequence of sequence of float
        Tracking polynomial coefficients per output (nominal, adaptive).
    kp, kd : sequence of float, length m
        PD gains per joint.
    period : float
        The sampling period (pd, zoh).
    plant : {"discrete", "zoh"}

    Returns
    -------
    ndarray, shape (n, n) or (n + m, n + m) for pd

    Raises
    ------
    ValueError
        No relative degree at the law's values, or ``zoh`` without a continuous model.
    numpy.linalg.LinAlgError
        A singular decoupling matrix.
    """
    if plant == "zoh":
        if not hasattr(lin, "continuous"):
            raise ValueError("plant zoh needs the continuous (mechanical) model")
        A, Bc, _ = lin.continuous(plant_values)
        n, m = Bc.shape
        augmented = np.zeros((n + m, n + m))
        augmented[:n, :n], augmented[:n, n:] = A * period, Bc * period
        E = scipy.linalg.expm(augmented)
        Phi_p, Gamma_p = E[:n, :n], E[:n, n:]
    else:
        Phi_p, Gamma_p, _ = lin.discrete(plant_values)
    Phi, Gamma, C = lin.discrete(law_values)
    n, m = Gamma.shape
    if controller == "pd":
        gain = np.diag(np.asarray(kp, dtype=float) + np.asarray(kd, dtype=float) / period)
        rate = np.diag(np.asarray(kd, dtype=float) / period)
        return np.block([[Phi_p - Gamma_p @ gain @ C, Gamma_p @ rate], [C, np.zeros((m, m))]])
    degrees = vector_degrees(Phi, Gamma, C, lin.step_matrix(law_values))
    rows, ahead, D, V = [], [], [], np.zeros((m, sum(degrees)))
    offset = 0
    for i, (row, g) in enumerate(zip(C, degrees)):
        power = row.copy()
        for _ in range(g):
            rows.append(power)
            power = power @ Phi
        ahead.append(power)
        D.append(row @ np.linalg.matrix_power(Phi, g - 1) @ Gamma)
        for j in range(1, g + 1):
            V[i, offset + g - j] = -float(alpha[i][j - 1])
        offset += g
    law = np.linalg.solve(np.array(D), V @ np.array(rows) - np.array(ahead))
    return Phi_p + Gamma_p @ law


def loop_radius(lin, plant_values, law_values, controller: str, **options) -> float:
    """Spectral radius of :func:`loop_matrix` (inf where the law is singular at rest or has no relative degree).

    Parameters
    ----------
    lin, plant_values, law_values, controller, **options
        As :func:`loop_matrix`.

    Returns
    -------
    float
    """
    with np.errstate(all="ignore"):
        try:
            K = loop_matrix(lin, plant_values, law_values, controller, **options)
        except (np.linalg.LinAlgError, ValueError):
            return float("inf")
    if not np.all(np.isfinite(K)):
        return float("inf")
    return float(np.max(np.abs(np.linalg.eigvals(K))))
