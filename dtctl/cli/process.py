"""Process-wide settings of the console command (:func:`dtctl.cli.main.main`), never of a library call.

* :func:`single_threaded_blas_default`: one BLAS/OpenMP thread unless the user chose;
* :func:`imports_without_collections`: a command's heavy imports without garbage collections.

docs/speed.md ("Start-up", session 6); tests/test_startup_threads.py.  Imports nothing heavy.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["THREAD_VARIABLES", "imports_without_collections", "single_threaded_blas_default"]


@contextlib.contextmanager
def imports_without_collections(console: bool):
    """In the console process: no garbage collection during the block's imports, then their objects frozen.

    Importing sympy, numpy and pydantic allocates objects by the hundred thousand, and the
    collector's passes over the growing heap during the imports cost about a tenth of a cold
    ``dtctl analyze`` (0.1 s; docs/speed.md).  Module objects are not garbage, so the block
    turns the collector off, and at its end moves every tracked object into the permanent
    generation (:func:`gc.freeze`: later passes skip them; what the imports left as cyclic
    garbage stays, a bounded one-time amount) and turns the collector back on for the
    command's own work.  Outside the console process (a call of :data:`dtctl.cli.main.cli` from Python,
    click's test runner) it does nothing: freezing another program's objects is not ours to do.
    """
    if not console:
        yield
        return
    import gc

    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()


THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""The BLAS/OpenMP thread-count variables :func:`dtctl.cli.main.main` sets to 1 when the user has not set them."""


def single_threaded_blas_default(environ=None) -> dict:
    """Set each of :data:`THREAD_VARIABLES` to ``"1"`` in ``environ`` (default ``os.environ``) unless already set.

    dtctl's matrices are tiny (a few states): OpenBLAS's thread pool costs more than it
    gives (starting it is half of ``import numpy``, 0.08 of 0.17 CPU s; on 5 x 5 matrices its
    threads cost several times the CPU of one), and the simulation kernels are numba
    (their threads, if any, follow ``NUMBA_NUM_THREADS``).  It must run before numpy is
    imported; the user's own value always wins.  Child processes (sweep and report
    workers) inherit the setting.

    Returns
    -------
    dict
        The variables set here (name -> value).
    """
    environ = os.environ if environ is None else environ
    added = {name: "1" for name in THREAD_VARIABLES if name not in environ}
    environ.update(added)
    return added
