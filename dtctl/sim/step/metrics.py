"""The guards and metric updates, written once (restricted scalar style, docs/architecture.md)."""

from __future__ import annotations

# Names read from the backend namespace: F, select, both, either, isnan, isfinite, fabs, model_output, model_outputs.
# ruff: noqa: F821

__all__ = ["output_metrics", "record_sample", "running_max", "within_bound"]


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


def output_metrics(x, v, y_m, steady, q, y, named, errors, out_max, out_steady):
    """The output y = h(x) and the named outputs against y_m: the running max |e| (and over the steady window).

    The compiled kernels' per-sample metrics (the numpy engine makes the same updates on a batch).

    Parameters
    ----------
    x : array, shape (n,)
        The plant's state.
    v : array, shape (V,)
        The plant's values.
    y_m : scalar
        The reference at this sample.
    steady : bool
        Whether the sample is in the steady-state window.
    q : int
        Named outputs.
    y, named : arrays, shapes (1,), (q,)
        Written: the output, the named outputs.
    errors : array, shape (2,)
        Updated: max |e|, and its steady-window max.
    out_max, out_steady : arrays, shape (q,)
        Updated: the same per named output.

    Returns
    -------
    None
    """
    model_output(x, F(0.0), x, v, y)
    e = fabs(y[0] - y_m)
    errors[0] = running_max(errors[0], e)
    errors[1] = select(steady, running_max(errors[1], e), errors[1])
    if q > 0:
        model_outputs(x, F(0.0), x, v, named)
        for i in range(q):
            d = fabs(named[i] - y_m)
            out_max[i] = running_max(out_max[i], d)
            out_steady[i] = select(steady, running_max(out_steady[i], d), out_steady[i])
    return None


def record_sample(b, x, n, y, theta, p, named, q, x_hat, with_x_hat, tr_x, tr_y, tr_theta, tr_out, tr_x_hat):
    """Run b's recorded row of a sample: the state, the output, theta-hat, the named outputs (and the estimate).

    Parameters
    ----------
    b : int
        The run (the column of ``tr_y``).
    x : array, shape (n,)
    n : int
    y : scalar
    theta : array, shape (p,)
    p : int
    named : array, shape (q,)
    q : int
    x_hat : array, shape (n,)
        The state the law read (with an observer).
    with_x_hat : bool
    tr_x, tr_theta, tr_out, tr_x_hat : arrays, shapes (n,), (p,), (q,), (n,)
        Run b's row of each trajectory (written).
    tr_y : array, shape (B,)
        The sample's row of the output trajectory (entry b written).

    Returns
    -------
    None
    """
    for i in range(n):
        tr_x[i] = x[i]
    tr_y[b] = y
    for j in range(p):
        tr_theta[j] = theta[j]
    for i in range(q):
        tr_out[i] = named[i]
    if with_x_hat:
        for i in range(n):
            tr_x_hat[i] = x_hat[i]
    return None
