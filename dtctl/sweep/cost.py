"""The engine and the batch size of a sweep, chosen from the cost of its cells.

Two choices made once, in the process that makes the plan:

* :func:`choose_engine`: the compiled kernel (``numba``) when the user asks for
  it, or (``auto``) when numba is installed, the kernel covers the scenario and
  the numpy engine's estimated time for the whole grid exceeds
  :data:`dtctl.sim.backend.AUTO_SECONDS` (the rule of ``dtctl simulate``);
  otherwise ``numpy``.
* :func:`threads_pay`: the kernel's loop on numba's threads when the time they
  save on the grid exceeds the JIT of the threaded loop (about
  :data:`PARALLEL_JIT_FACTOR` times the serial loop's, measured in this process).
* :func:`measured_batch`: the cells per batch from a measured pilot.  A batch
  costs a fixed part (building the runs, the loop verdicts' set-up, the
  numpy engine's per-step Python overhead) plus a part per cell.  Two timed
  pilot batches (1 cell, the better of two, and :data:`PILOT_CELLS` copies of it,
  the grid's middle cell, at most :data:`PILOT_STEPS` samples, after one warm-up call) give
  both parts; the batch is the smallest whose fixed part is at most
  :data:`OVERHEAD_SHARE` of its time, but no more than the grid over
  :data:`MIN_BATCHES` (progress, interrupts, several workers) unless that
  would make the fixed part more than :data:`MAX_OVERHEAD_SHARE`.

Neither choice changes a cell's result: each run's arithmetic is the same in
any batch and on any number of threads (``tests/test_sweep_engine.py``); the
engine is recorded in the manifest and the batch is reused on ``--resume``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

PILOT_MIN_CELLS = 256
"""Grids with fewer cells keep :func:`dtctl.sweep.plan.default_batch` (a pilot would cost a good part of the sweep)."""

PILOT_CELLS = 128
"""Cells of the larger pilot batch (enough that their cost stands out of the timing noise of the fixed part:
on the numpy engine a batch of 1 and one of 16 cells cost the same to within that noise)."""

PILOT_STEPS = 400
"""At most this many samples per pilot cell (the measured costs are scaled to the horizon)."""

OVERHEAD_SHARE = 0.05
"""The fixed cost of a batch should be at most this share of its time."""

MAX_OVERHEAD_SHARE = 0.10
"""... and never more than this share, even when it means fewer than :data:`MIN_BATCHES` batches."""

MIN_BATCHES = 4
"""A grid is cut into at least this many batches when the fixed cost allows it."""

PARALLEL_JIT_FACTOR = 1.35
"""The JIT of the threaded loop costs about this multiple of the serial loop's (measured: 33 s / 24.6 s on flexlink, load 8)."""

ENGINES = ("auto", "numpy", "numba")
"""The accepted ``engine`` values of a sweep (``c`` is not a sweep engine)."""


@dataclass(frozen=True)
class BatchCost:
    """What the pilot measured.

    Attributes
    ----------
    fixed_seconds : float
        Cost of a batch independent of its size (scaled to the horizon).
    cell_seconds : float
        Cost of one more cell (scaled to the horizon).
    batch : int
        The chosen cells per batch.
    """

    fixed_seconds: float
    cell_seconds: float
    batch: int


def numba_available() -> bool:
    """Whether numba can be imported (without importing it)."""
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def horizon_steps(plan, scenario_steps: int, period: float) -> float:
    """The mean horizon of a cell in samples (for the cost estimate).

    Parameters
    ----------
    plan : SweepPlan
    scenario_steps : int
    period : float
        The case's sampling period (used with ``duration`` when T is not an axis).
    """
    if plan.steps is not None:
        return float(plan.steps)
    if plan.duration is None:
        return float(scenario_steps)
    periods = [np.mean(axis.values) for target, axis in zip(plan.targets, plan.axes) if target.name == plan.period_symbol and target.kind == "design"]
    return plan.duration / float(periods[0] if periods else period)


def choose_engine(requested: str, base, plan, horizon: float, kernel_of) -> tuple[str, str]:
    """The engine of a sweep and why.

    Parameters
    ----------
    requested : {"auto", "numpy", "numba"}
    base : dtctl.sim.engine.RunSpec
        One cell's run (with the sweep's plant).
    plan : SweepPlan
    horizon : float
        Mean samples per cell.
    kernel_of : callable
        ``kernel_of()`` compiles the case's kernel (raises NotImplementedError
        when numba cannot compile its functions).

    Returns
    -------
    (str, str)
        ``numpy`` or ``numba``, and the reason (for messages).

    Raises
    ------
    ValueError
        ``numba`` asked for and not possible (the message says why).
    """
    from dtctl.sim.backend import AUTO_SECONDS, estimated_numpy_seconds, kernel_supports

    if requested not in ENGINES:
        raise ValueError(f"unknown engine '{requested}'; expected one of {', '.join(ENGINES)}")
    if requested == "numpy":
        return "numpy", "asked for"
    reasons = []
    if not numba_available():
        reasons.append("numba is not installed")
    elif not kernel_supports(base):
        reasons.append(f"the kernel does not run plant '{base.plant}'")
    if not reasons and requested == "auto":
        batch = min(plan.cells, 1000)
        one = estimated_numpy_seconds(replace(base, steps=int(round(horizon)))) / (1.0 + base.batch / 100.0)  # its B = 1 cost
        estimate = one * (1.0 + batch / 100.0) * math.ceil(plan.cells / batch)
        if estimate <= AUTO_SECONDS:
            return "numpy", f"the numpy engine's estimate ({estimate:.1f} s) is below {AUTO_SECONDS:g} s"
    if not reasons:
        try:
            kernel_of()
        except NotImplementedError as exc:
            reasons.append(str(exc))
    if reasons:
        if requested == "numba":
            raise ValueError(f"the numba engine cannot run this sweep: {'; '.join(reasons)}; use --engine numpy")
        return "numpy", reasons[0]
    return "numba", "asked for" if requested == "numba" else "the compiled kernel (estimated numpy time above the auto threshold)"


def measured_batch(plan, horizon: float, run_points) -> BatchCost:
    """Cells per batch from two timed pilot batches (see the module docstring).

    Parameters
    ----------
    plan : SweepPlan
        With its engine set.
    horizon : float
        Mean samples per cell.
    run_points : callable
        :func:`dtctl.sweep.worker.run_points`.

    Returns
    -------
    BatchCost
    """
    from dtctl.sweep.grid import cell_values

    steps = int(max(1, min(PILOT_STEPS, round(horizon))))
    pilot = replace(plan, steps=steps, duration=None)
    # copies of one cell (the grid's middle one): consecutive cells of a grid differ in the last
    # axis, and when that is T each distinct period costs the numpy engine a reference per step;
    # 16 periods in 16 cells would be read as a cost per cell (a batch of 1000 has only the grid's)
    cells = PILOT_CELLS
    values = np.repeat(cell_values(plan.axes, [plan.cells // 2]), cells, axis=0)
    run_points(pilot, values[:1])  # warm-up: lazily built functions, the first kernel call
    one = float("inf")
    for _ in range(2):  # the fixed part: the better of two (noise only adds)
        start = time.process_time()
        run_points(pilot, values[:1])
        one = min(one, time.process_time() - start)
    start = time.process_time()
    run_points(pilot, values)
    many = time.process_time() - start
    scale = horizon / steps
    cell = max((many - one) / max(cells - 1, 1), 1e-9) * scale
    fixed = max(one * scale - cell, 0.0)
    return BatchCost(fixed, cell, batch_for(fixed, cell, plan.cells))


def batch_for(fixed_seconds: float, cell_seconds: float, cells: int) -> int:
    """The batch size for a fixed cost and a cost per cell (the rule of the module docstring).

    Parameters
    ----------
    fixed_seconds, cell_seconds : float
    cells : int

    Returns
    -------
    int
        In 1 .. min(cells, MAX_BATCH).
    """
    from dtctl.sweep.plan import MAX_BATCH

    ratio = fixed_seconds / max(cell_seconds, 1e-12)
    wanted = math.ceil(ratio * (1 - OVERHEAD_SHARE) / OVERHEAD_SHARE)  # fixed / (fixed + B cell) <= share
    floor = math.ceil(ratio * (1 - MAX_OVERHEAD_SHARE) / MAX_OVERHEAD_SHARE)
    batch = max(min(wanted, math.ceil(cells / MIN_BATCHES)), floor, 1)
    return int(min(batch, cells, MAX_BATCH))


def threads_pay(cells: int, cell_seconds: float | None, kernel, threads: int) -> bool:
    """Whether running the kernel on ``threads`` threads saves more than compiling the threaded loop costs.

    Parameters
    ----------
    cells : int
        Cells still to run.
    cell_seconds : float or None
        Measured cost of a cell on one thread (None: not measured, no threads).
    kernel : dtctl.sim.kernel.Kernel
        The compiled kernel (its ``jit_seconds``).
    threads : int

    Returns
    -------
    bool
    """
    if threads <= 1 or not cell_seconds:
        return False
    jit = kernel.jit_seconds
    cost = 0.0 if "parallel" in jit else PARALLEL_JIT_FACTOR * jit.get("serial", 0.0)
    return cells * cell_seconds * (1.0 - 1.0 / threads) > cost
