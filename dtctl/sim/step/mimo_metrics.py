"""The m-output metric updates of the MIMO loop, written once (restricted scalar style, docs/architecture.md).

The MIMO metrics are the maxima over the samples that ``numpy.nanmax`` takes over the
recorded trajectories (NaN samples ignored, NaN when every sample is NaN): max |y_i - y_m,i|
over k = 0..K and over the steady window, max |u_j| over the steps a run is alive.  A maximum
is exact (no rounding), so the running updates below give the same numbers bit for bit as
the maxima over the whole recording, whatever the recording keeps (issue 13 item 6).
"""

from __future__ import annotations

# Names read from the backend namespace: select, either, isnan, fabs.
# ruff: noqa: F821

__all__ = ["input_maxima", "running_nanmax", "tracking_errors"]


def running_nanmax(current, value):
    """max(current, value) ignoring NaN (``numpy.fmax``: NaN only when both are NaN).

    Parameters
    ----------
    current, value : scalar

    Returns
    -------
    scalar
    """
    return select(isnan(value), current, select(either(value > current, isnan(current)), value, current))


def tracking_errors(y, y_m, m, steady, errors, steady_errors):
    """The running max |y_i - y_m,i| per output (and over the steady window).

    Parameters
    ----------
    y, y_m : arrays, shape (m,)
        The plant's outputs and the references at this sample.
    m : int
    steady : bool
        Whether the sample is in the steady-state window.
    errors, steady_errors : arrays, shape (m,)
        Updated (NaN before the first sample).

    Returns
    -------
    None
    """
    for i in range(m):
        e = fabs(y[i] - y_m[i])
        errors[i] = running_nanmax(errors[i], e)
        steady_errors[i] = select(steady, running_nanmax(steady_errors[i], e), steady_errors[i])
    return None


def input_maxima(u, m, alive, maxima):
    """The running max |u_j| per input over the steps the run is alive (a stopped run's input is NaN).

    Parameters
    ----------
    u : array, shape (m,)
    m : int
    alive : bool
        Whether the run is alive after this step (its input counts).
    maxima : array, shape (m,)
        Updated (NaN before the first step).

    Returns
    -------
    None
    """
    for j in range(m):
        maxima[j] = select(alive, running_nanmax(maxima[j], fabs(u[j])), maxima[j])
    return None
