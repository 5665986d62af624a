"""Entry points the simulation layer calls: the ``c`` engine and the generated code's cost.

``dtctl simulate --engine c`` runs :func:`run_c`; the test-bed entry of
``simulate --json`` gets :func:`controller_cost` under ``c_code``.
"""

from __future__ import annotations

import re

import numpy as np

from dtctl.codegen.build import compile_shared
from dtctl.codegen.generate import generate_controller
from dtctl.codegen.sil import load_controller, run_batch_c

__all__ = ["NOT_ARITHMETIC", "controller_cost", "measure_stack_bytes", "run_c", "stack_bytes"]

NOT_ARITHMETIC = ("compare", "select")
"""Operation types counted apart from ``operations_per_sample``: comparisons and the selects (conditional moves) of the guards."""

BOARD_MFLOPS = 33.3
"""The TMS320C30's peak, the default budget (thesis Chapter 6)."""


def run_c(spec, analysis, compiled, reference_values, *, progress=None, hooks: bool = True, case=None):
    """Generate, compile and run the scenario's C controller against its plant (B = 1).

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    reference_values : callable
    progress : callable, optional
    hooks : bool
        numpy's elementary functions through the SIL hooks (bit for bit with the numpy engine).
    case : dtctl.case.loader.Case, optional
        Only for the generated comments.

    Returns
    -------
    dtctl.sim.engine.BatchResult
    """
    generated = generate_controller(case, analysis, compiled, spec)
    return run_batch_c(spec, compiled, reference_values, load_controller(generated, hooks=hooks), progress=progress)


def stack_bytes(generated) -> int:
    """Stack bytes of one ``step`` call (:func:`measure_stack_bytes`), measured once per C text and compiler.

    The measurement is kept in the disk cache of :mod:`dtctl.codegen.stack_cache`
    (keyed by the generated source and header, the flags and the compiler's
    identity), so a report made again does not compile the controllers again.

    Parameters
    ----------
    generated : dtctl.codegen.generate.GeneratedController

    Returns
    -------
    int
    """
    from dtctl.codegen.stack_cache import cached_stack_bytes

    return cached_stack_bytes(generated.source, generated.header, lambda: measure_stack_bytes(generated))


def measure_stack_bytes(generated, directory=None) -> int:
    """Stack bytes of one ``step`` call: the frames GCC reports (``-fstack-usage``) summed over the generated functions.

    An upper bound of the deepest call chain (there is no recursion, and
    functions GCC inlines into ``step`` are counted in its frame and again in
    their own).

    Parameters
    ----------
    generated : dtctl.codegen.generate.GeneratedController
    directory : path, optional
        Where to build (:func:`dtctl.codegen.build.compile_shared`'s default otherwise).

    Returns
    -------
    int
    """
    library = compile_shared(generated.source, generated.header, generated.prefix, stack_usage=True, directory=directory)
    reports = sorted(library.parent.glob("*.su"))  # GCC names it after the output or the source, by version
    if not reports:
        return 0
    total = 0
    for line in reports[0].read_text().splitlines():
        match = re.search(r"\t(\d+)\t", line)
        if match and "_init" not in line.split("\t")[0]:
            total += int(match.group(1))
    return total


def controller_cost(spec, analysis, compiled, *, case=None, mflops: float = BOARD_MFLOPS) -> dict:
    """Operation count per sample, memory and the fraction of a board's budget of the generated controller.

    Parameters
    ----------
    spec : dtctl.sim.engine.RunSpec
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel
    case : dtctl.case.loader.Case, optional
    mflops : float
        The budget's floating-point rate (the C30's 33.3 MFLOPS by default).

    Returns
    -------
    dict
        ``precision``, ``operations`` (by type), ``operations_per_sample``
        (every arithmetic operation and function call counted once; compares
        and selects apart), ``stack_bytes``, ``static_bytes``, ``state_bytes``,
        ``budget_mflops``, ``period``, ``utilization``.
    """
    generated = generate_controller(case, analysis, compiled, spec)
    operations = dict(generated.operations)
    total = sum(v for k, v in operations.items() if k not in NOT_ARITHMETIC)
    period = float(np.asarray(spec.period)[0])
    return {
        "precision": "float32" if generated.dtype == np.float32 else "float64",
        "operations": operations,
        "operations_per_sample": int(total),
        "stack_bytes": stack_bytes(generated),
        "static_bytes": int(generated.static_bytes),
        "state_bytes": int(generated.state_bytes),
        "budget_mflops": float(mflops),
        "period": period,
        "utilization": total / (mflops * 1e6 * period),
    }
