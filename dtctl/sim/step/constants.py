"""Every tuning number of the closed loop, in one place (read by every backend).

The step functions read these as globals of their namespace
(:func:`dtctl.sim.step.lang.namespace`); the drivers read them from here.
No other module writes these numbers.
"""

from __future__ import annotations

import numpy as np

SINGULAR_GAIN = 1e-12
"""|B(x)| at or below this, relative to 1 + |A| + |v|, counts as singular: the previous input is held."""

DECOUPLING_RCOND = 1e-12
"""The m-input decoupling law holds u when min pivot(D'D) <= this x max diag(D'D) (dtctl.sim.step.mimo_law)."""

NEWTON_ITERATIONS = 30
"""Newton steps of the numerical inversion of y(k+g) = S(x, u) when it is not affine in u."""

NEWTON_TOLERANCE_FLOAT64 = 1e-9
"""A Newton solution is accepted when |S - v| <= this x (1 + |v|) (float64 arithmetic)."""

NEWTON_TOLERANCE_FLOAT32 = float(64.0 * np.finfo(np.float32).eps)
"""The same acceptance in float32 arithmetic (the test-bed's board): 64 float32 ulps of 1."""

STEADY_STATE_FRACTION = 10
"""The steady-state window is the last max(1, K // STEADY_STATE_FRACTION) steps of a run of K steps."""

PROGRESS_EVERY = 250
"""Steps between two progress calls of a driver."""

REFERENCE_WINDOW = 1 << 14
"""Steps per call of a compiled loop (the discrete/ZOH, test-bed and MIMO kernels) and per reference
table: (rows, window + g) samples, 128 KiB a row, so that memory does not grow with the horizon."""

DIVERGENCE_BOUND = 1e6
"""Default bound on |x| and |u| beyond which a run is declared unstable."""

RK4_SUBSTEPS = 10
"""Default RK4 steps per sampling period of a plant behind a zero-order hold."""


def newton_tolerance(dtype) -> float:
    """The Newton acceptance of a float dtype (float32 or float64).

    Parameters
    ----------
    dtype : numpy dtype or type

    Returns
    -------
    float
    """
    return NEWTON_TOLERANCE_FLOAT32 if np.dtype(dtype) == np.float32 else NEWTON_TOLERANCE_FLOAT64


def steady_state_start(steps: int) -> int:
    """First step of the steady-state window of a run of ``steps`` steps.

    Parameters
    ----------
    steps : int

    Returns
    -------
    int
        ``steps - max(1, steps // STEADY_STATE_FRACTION)``.
    """
    return steps - max(1, steps // STEADY_STATE_FRACTION)
