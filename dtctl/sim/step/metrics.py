"""The guards and metric updates, written once (restricted scalar style, docs/architecture.md)."""

from __future__ import annotations

# Names read from the backend namespace: select, both, either, isnan, isfinite, fabs.
# ruff: noqa: F821

__all__ = ["running_max", "within_bound"]


def running_max(current, value):
    """max(current, value) with NaN winning (numpy's ``maximum``).

    Parameters
    ----------
    current, value : scalar

    Returns
    -------
    scalar
    """
    return select(either(value > current, isnan(value)), value, current)


def within_bound(x, m, u, bound):
    """Whether u and x[0..m-1] are finite and at most ``bound`` in absolute value (the divergence guard).

    Parameters
    ----------
    x : array, shape (m,) or longer
    m : int
    u : scalar
    bound : scalar

    Returns
    -------
    bool
    """
    ok = both(isfinite(u), fabs(u) <= bound)
    for i in range(m):
        ok = both(ok, both(isfinite(x[i]), fabs(x[i]) <= bound))
    return ok
