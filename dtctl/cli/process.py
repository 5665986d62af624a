"""Process-wide settings of the console command (:func:`dtctl.cli.main.main`), never of a library call.

* :func:`single_threaded_blas_default`: one BLAS/OpenMP thread unless the user chose;
* :func:`imports_without_collections`: a command's heavy imports without garbage collections;
* :func:`import_command_modules`: those imports, on a frame stack of their own (a short-lived thread);
* :func:`lazy_numpy_submodules`: numpy submodules a command does not use are bound, not executed.

docs/speed.md ("Start-up", sessions 6 and 7); tests/test_startup_threads.py, tests/test_startup_lazy.py.
Imports nothing heavy.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["EAGER_VARIABLE", "JOIN_POLL_S", "LAZY_NUMPY_SUBMODULES", "THREAD_VARIABLES", "LazySubmoduleFinder", "import_command_modules",
           "imports_without_collections", "lazy_numpy_submodules", "single_threaded_blas_default"]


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


JOIN_POLL_S = 0.05
"""Seconds between two checks, by the command's thread, that the import thread is done (:func:`import_command_modules`)."""


def import_command_modules(names, console: bool) -> None:
    """Import a command's modules ``names``: in the console process without collections and on a fresh frame stack.

    CPython 3.11 keeps a thread's Python frames in 16 KiB chunks and frees a chunk as soon as
    the frame at its base returns, so a loop whose calls land just past a chunk's end maps
    and unmaps a chunk on every call (https://github.com/python/cpython/issues/142183; 3.13
    and 3.14 keep one chunk cached).  Imported from a click command, a dozen frames deep,
    sympy's import runs such a loop: ``dtctl analyze`` mapped about 2,950 chunks (an ``mmap``,
    a ``munmap`` and a page fault each), 0.03 CPU s of system time, 6% of a cold call
    (docs/speed.md, "Session 12").  In the console process the imports therefore run in a
    short-lived thread, whose frame stack starts empty (a few chunks in all), while the
    command's thread waits for it; inside :func:`imports_without_collections`.  An exception
    of the imports is raised again in the caller; Ctrl-C during them ends the command at once
    (the wait wakes every :data:`JOIN_POLL_S` s, wherever the kernel delivers the signal).  Outside the console (a library call,
    click's test runner) the modules are imported in the calling thread, as by ``import``.

    Parameters
    ----------
    names : iterable of str
        Module names, imported in this order.
    console : bool
        True in the console process (:func:`dtctl.cli.main.main`).
    """
    import importlib

    names = tuple(names)
    if not console:
        for name in names:
            importlib.import_module(name)
        return
    import threading

    failures = []

    def run():
        try:
            for name in names:
                importlib.import_module(name)
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread, raised there
            failures.append(exc)

    with imports_without_collections(console):
        worker = threading.Thread(target=run, name="dtctl-imports", daemon=True)  # daemon: the process does not wait for it at exit
        worker.start()
        # a timed wait, so that Ctrl-C is raised here at once even when the kernel hands SIGINT to
        # the import thread (Python runs signal handlers in the main thread only, and a wait without
        # a timeout is woken only by a signal delivered to this thread)
        while worker.is_alive():
            worker.join(JOIN_POLL_S)
    if failures:
        raise failures[0]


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


LAZY_NUMPY_SUBMODULES = ("numpy.f2py", "numpy.testing", "numpy.polynomial", "numpy.ctypeslib", "numpy.char", "numpy.strings",
                         "numpy.rec")
"""numpy's submodules the console command imports lazily (:func:`lazy_numpy_submodules`).

numpy lists them in ``numpy.__all__`` but loads them on first attribute access; scipy's
array-API layer (``scipy._lib.array_api_compat.numpy``, imported by ``scipy.linalg``) does
``from numpy import *``, which touches every name of ``__all__`` and so executes all of them:
numpy.f2py alone pulls in charset_normalizer, logging and its Fortran parser.  No dtctl command
uses them in the process that runs it.  numpy.random (the analysis's probe points) and numpy.ma
(``scipy.linalg.solve`` checks ``np.ma.isMaskedArray``) are used by every analysis, so they are
not here: deferring them saves nothing."""

EAGER_VARIABLE = "DTCTL_EAGER_IMPORTS"
"""Set to ``1`` to turn :func:`lazy_numpy_submodules` off (every module executed when imported, as in a library call)."""


class LazySubmoduleFinder:
    """A :data:`sys.meta_path` finder that gives the first import of each of ``names`` a lazy module.

    It asks the finders after it for the real spec and wraps its loader in
    :class:`importlib.util.LazyLoader` (the standard library's lazy import,
    https://docs.python.org/3/library/importlib.html#implementing-lazy-imports): the import
    creates the module object, puts it in :data:`sys.modules` and binds it on its parent
    package, and the module's code runs on the first access of one of its attributes (or when
    it is imported again by name).  Other names, and a name whose loader cannot be deferred,
    are left to the other finders unchanged.
    """

    def __init__(self, names):
        import importlib.machinery
        import importlib.util

        self.names = frozenset(names)
        self._lazy_loader = importlib.util.LazyLoader
        self._extension_loader = importlib.machinery.ExtensionFileLoader  # imported now: find_spec imports nothing

    def find_spec(self, name, path=None, target=None):
        if name not in self.names:
            return None
        import sys

        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None:
                break
        else:
            return None
        if not hasattr(spec.loader, "exec_module") or isinstance(spec.loader, self._extension_loader):
            return spec  # only source/bytecode modules can be deferred
        spec.loader = self._lazy_loader(spec.loader)
        return spec


def lazy_numpy_submodules(environ=None):
    """In the console process: import :data:`LAZY_NUMPY_SUBMODULES` lazily (a :class:`LazySubmoduleFinder` first on :data:`sys.meta_path`).

    Saves their execution when scipy's ``from numpy import *`` binds them (0.05-0.1 CPU s of a
    cold ``dtctl analyze``, docs/speed.md); a command that uses one still gets it whole, on
    first use.  It must run before those modules are imported (nothing is imported here: not
    even numpy).  ``DTCTL_EAGER_IMPORTS=1`` in ``environ`` (default ``os.environ``) turns it
    off.  Only :func:`dtctl.cli.main.main` calls it, never ``import dtctl``.

    Returns
    -------
    LazySubmoduleFinder or None
        The finder installed, or None (opted out, or already installed).
    """
    import sys

    environ = os.environ if environ is None else environ
    if environ.get(EAGER_VARIABLE, "") not in ("", "0"):
        return None
    if any(isinstance(finder, LazySubmoduleFinder) for finder in sys.meta_path):
        return None
    finder = LazySubmoduleFinder(name for name in LAZY_NUMPY_SUBMODULES if name not in sys.modules)
    sys.meta_path.insert(0, finder)
    return finder
