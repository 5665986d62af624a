"""Simulation results as data: a pandas DataFrame, a python-control TimeResponseData.

Both carry the signals of one run of a :class:`~dtctl.sim.scenario.ScenarioResult`
in the columns of the signal CSV (``dtctl simulate`` writes the same table):
``k`` (an integer), ``t`` = k T, ``y``, ``y_m``, ``e``, ``u``, the states,
``theta_hat_<name>``, the named outputs and their errors, ``eta1``... A value is
NaN once the run has diverged.

pandas is an optional dependency (``pip install "dtctl[dataframe]"``);
python-control is a dependency of dtctl.
"""

from __future__ import annotations

import numpy as np

__all__ = ["to_dataframe", "to_response", "signal_columns", "true_values"]


def signal_columns(result) -> list[str]:
    """The names of the signal columns of ``result`` (those of the CSV).

    Parameters
    ----------
    result : ScenarioResult

    Returns
    -------
    list of str
    """
    from dtctl.sim.output import csv_columns

    return csv_columns(result)


def _table(result, run: int) -> np.ndarray:
    from dtctl.sim.output import signal_table

    if result.batch.trajectories is None:
        raise ValueError(f"scenario '{result.name}' was run without recording its signals; run it with record=True")
    runs = result.batch.trajectories.y.shape[1]
    if not 0 <= run < runs:
        raise ValueError(f"run {run}: the result holds runs 0 to {runs - 1}")
    return signal_table(result, run)


def to_dataframe(result, run: int = 0):
    """The signals of one run as a ``pandas.DataFrame``, one row per sample.

    Parameters
    ----------
    result : ScenarioResult
        From :func:`dtctl.simulate`.
    run : int
        Which run of a batch (0 for ``dtctl simulate``).

    Returns
    -------
    pandas.DataFrame
        Columns of :func:`signal_columns`; ``k`` is ``int64``, the others
        ``float64``. ``attrs`` holds ``scenario``, ``engine`` and ``metrics``
        (the ``dtctl simulate --json`` entry of the run).

    Raises
    ------
    ImportError
        When pandas is not installed, naming the extra that installs it.
    """
    try:
        import pandas
    except ImportError:  # pragma: no cover - exercised only without pandas
        raise ImportError('to_dataframe needs pandas: pip install "dtctl[dataframe]" (or pip install pandas)') from None
    table = _table(result, run)
    columns = signal_columns(result)
    frame = pandas.DataFrame(table, columns=columns)
    frame["k"] = np.arange(table.shape[0], dtype=np.int64)
    frame.attrs.update({"scenario": result.name, "engine": result.engine, "metrics": result.run_dict(run)})
    return frame


def to_response(result, run: int = 0, case=None):
    """The signals of one run as a python-control ``TimeResponseData``.

    ``control.time_response_plot(to_response(result))`` draws them.

    Parameters
    ----------
    result : ScenarioResult
        From :func:`dtctl.simulate`.
    run : int
        Which run of a batch.
    case : Case, optional
        The case simulated: with it ``params`` holds the run's true values of
        the unknown parameters.

    Returns
    -------
    control.TimeResponseData
        ``time`` = k T; outputs ``y``, ``y_m``, ``e`` and the named outputs;
        input ``u``; the plant states; ``k`` (the integer sample indices) is an
        attribute of the response.
    """
    import control

    table = _table(result, run)
    columns = signal_columns(result)
    index = {name: i for i, name in enumerate(columns)}
    outputs = ["y", "y_m", "e", *result.output_names]
    states = list(result.state_names)
    response = control.TimeResponseData(
        table[:, index["t"]],
        table[:, [index[name] for name in outputs]].T,
        states=table[:, [index[name] for name in states]].T,
        inputs=table[:, [index["u"]]].T,
        output_labels=outputs,
        state_labels=states,
        input_labels=["u"],
        sysname=result.name,
        title=f"scenario {result.name}",
        params=true_values(result, case, run) if case is not None else {},
        plot_inputs=True,
    )
    response.k = np.arange(table.shape[0], dtype=np.int64)
    return response


def true_values(result, case, run: int = 0) -> dict:
    """Unknown parameter name -> its true value in a run (what the estimates aim at).

    Parameters
    ----------
    result : ScenarioResult
    case : Case
        The case the result was simulated from (its values fix the column
        order of ``result.spec.plant_values``).
    run : int

    Returns
    -------
    dict
        Name -> float, in the order of the estimated parameters.
    """
    symbols = tuple(case.model.values)
    row = np.asarray(result.spec.plant_values, dtype=float)[run]
    return {s.name: float(row[symbols.index(s)]) for s in case.model.unknown}
