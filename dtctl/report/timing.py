"""Where a report's CPU goes: CPU seconds per named phase, per task (for ``benchmarks/bench_report.py``).

A :class:`PhaseClock` adds up :func:`time.process_time` (this process's CPU,
all its threads) over named phases.  The report's worker tasks carry one
back with their runs (:func:`dtctl.report.collect.collect_many`'s
``timings``), so one profile of a cold report gives the CPU per task and per
phase: imports, preparing the case, the first run on each compiled loop (its
JIT, or its load from the disk cache), the other runs, the C controller's
cost, the figures.  Nothing here changes what a report shows.
"""

from __future__ import annotations

import contextlib
import time

__all__ = ["PhaseClock"]


class PhaseClock:
    """CPU seconds (:func:`time.process_time`) and wall seconds added up per phase name.

    Examples
    --------
    >>> clock = PhaseClock()
    >>> with clock.phase("figures"):
    ...     pass
    >>> sorted(clock.as_dict())
    ['figures']
    """

    def __init__(self):
        self.cpu: dict[str, float] = {}
        self.wall: dict[str, float] = {}

    def add(self, name: str, cpu: float, wall: float = 0.0) -> None:
        """Add ``cpu`` (and ``wall``) seconds to phase ``name``."""
        self.cpu[name] = self.cpu.get(name, 0.0) + cpu
        self.wall[name] = self.wall.get(name, 0.0) + wall

    @contextlib.contextmanager
    def phase(self, name: str):
        """Count the CPU and wall time of the ``with`` block in phase ``name`` (also when it raises)."""
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.process_time() - cpu, time.perf_counter() - wall)

    def as_dict(self) -> dict:
        """``{phase: {"cpu": seconds, "wall": seconds}}`` (plain data: it crosses process boundaries)."""
        return {name: {"cpu": self.cpu[name], "wall": self.wall[name]} for name in self.cpu}
