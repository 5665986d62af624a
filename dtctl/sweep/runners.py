"""Where the batches of a sweep run: in this process, local processes, or a dask cluster.

Every runner has the same small interface: a context manager whose
``map(fn, shared, items)`` calls ``fn(shared, *item)`` for each item and
yields the results as they complete (in any order: results carry their own
batch number).  Closing the generator early (an interrupt) cancels what has
not started; leaving the context with an exception stops the workers
without waiting for the batches in flight.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import signal


def _ignore_interrupts() -> None:
    """Worker-process initializer: Ctrl-C is the parent's to handle (it stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class SerialRunner:
    """Run every batch in this process, in order."""

    description = "1 process"

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    def map(self, fn, shared, items):
        """Yield ``fn(shared, *item)`` for each item, in order.

        Parameters
        ----------
        fn : callable
        shared : object
            The first argument of every call (the plan).
        items : iterable of tuple
        """
        for item in items:
            yield fn(shared, *item)


class ProcessRunner:
    """Run batches on N local processes (``concurrent.futures``, spawn start method).

    Parameters
    ----------
    workers : int
        Number of processes; each loads and compiles the case once (cached).
    """

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, found {workers}")
        self.workers = int(workers)
        self.description = f"{self.workers} processes"
        self._pool = None

    def __enter__(self):
        # spawn: no fork of a process holding threads (rich, dask) or sympy caches
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=_ignore_interrupts
        )
        return self

    def __exit__(self, exc_type, exc, traceback) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if exc_type is None:
            pool.shutdown(wait=True)
            return
        # interrupted or failed: do not wait for the batches in flight.  Python 3.11 has no
        # public way to stop the workers (terminate_workers() is 3.14), hence _processes.
        known = getattr(pool, "_processes", None)
        processes = list(known.values()) if isinstance(known, dict) else []
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=10)

    def map(self, fn, shared, items):
        """Yield ``fn(shared, *item)`` for each item as the processes finish them.

        Parameters
        ----------
        fn : callable
            A module-level function (pickled by reference).
        shared : object
            Picklable.
        items : iterable of tuple
        """
        futures = [self._pool.submit(fn, shared, *item) for item in items]
        try:
            for future in concurrent.futures.as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


class DaskRunner:
    """Run batches on a dask.distributed cluster.

    Parameters
    ----------
    scheduler : str or distributed.Client
        The scheduler's address (``tcp://host:8786``) or an open client.
        Every worker needs dtctl importable; the case travels as text.
    """

    def __init__(self, scheduler, timeout: float | None = None):
        self.scheduler = scheduler
        self.timeout = connect_timeout() if timeout is None else float(timeout)
        self._client = None
        self._own_client = False
        self._scattered = {}  # id(shared) -> (shared, future): sent once, kept until the runner closes
        self.description = "dask"

    def __enter__(self):
        from distributed import Client

        if isinstance(self.scheduler, str):
            self._client = _connect(Client, self.scheduler, self.timeout)
            self._own_client = True
        else:
            self._client = self.scheduler
        workers = len(self._client.scheduler_info().get("workers", {}))
        self.description = f"dask, {workers} workers at {self._client.scheduler.address}"
        return self

    def __exit__(self, *exc) -> None:
        client, self._client = self._client, None
        self._scattered = {}
        if client is not None and self._own_client:
            client.close()

    def map(self, fn, shared, items):
        """Yield ``fn(shared, *item)`` for each item as the cluster finishes them.

        Parameters
        ----------
        fn : callable
            A module-level function (pickled by reference: dtctl must be installed on the workers).
        shared : object
            Sent once to every worker (``scatter(broadcast=True)``) and kept there while the runner is open.
        items : iterable of tuple
        """
        from distributed import as_completed

        client = self._client
        if id(shared) not in self._scattered:
            # hash=False: a fresh key, so that releasing it can never cancel another map's tasks
            self._scattered[id(shared)] = (shared, client.scatter(shared, broadcast=True, hash=False))
        shared_future = self._scattered[id(shared)][1]
        futures = [client.submit(fn, shared_future, *item, pure=False) for item in items]
        try:
            for future in as_completed(futures, loop=client.loop):  # not the default client: there may be none
                yield future.result()
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                client.cancel(pending)


SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "inproc", "ucx")
"""Address schemes of dask.distributed."""

CONNECT_TIMEOUT_ENV = "DTCTL_SCHEDULER_TIMEOUT"
"""Seconds to wait for a dask scheduler to answer (default :data:`CONNECT_TIMEOUT`)."""

CONNECT_TIMEOUT = 10.0
"""Default seconds to wait for a dask scheduler to answer."""


def connect_timeout() -> float:
    """The scheduler connect timeout: ``DTCTL_SCHEDULER_TIMEOUT`` seconds, or :data:`CONNECT_TIMEOUT`."""
    import math
    import os

    try:
        value = float(os.environ.get(CONNECT_TIMEOUT_ENV, CONNECT_TIMEOUT))
    except ValueError:
        return CONNECT_TIMEOUT
    return value if math.isfinite(value) and value > 0 else CONNECT_TIMEOUT


def scheduler_address_problem(address: str) -> str | None:
    """Why ``address`` is not a dask scheduler address (None when it parses).

    Parameters
    ----------
    address : str
        ``tcp://host:port`` (tls, ws, wss, ucx too) or ``host:port``.

    Returns
    -------
    str or None
    """
    from urllib.parse import urlsplit

    text = address.strip()
    if not text or any(c.isspace() for c in text) or len(text) > 1000:
        return "expected an address such as tcp://127.0.0.1:8786"
    if "://" not in text:
        text = "tcp://" + text
    try:
        parts = urlsplit(text)
        port = parts.port
    except ValueError as exc:
        return f"expected SCHEME://HOST:PORT with a port in 1..65535 ({exc})"
    if parts.scheme not in SCHEDULER_SCHEMES:
        return f"unknown scheme '{parts.scheme}'; expected one of {', '.join(SCHEDULER_SCHEMES)}"
    if parts.scheme == "inproc":
        return None
    if not parts.hostname:
        return "no host; expected SCHEME://HOST:PORT, e.g. tcp://127.0.0.1:8786"
    if port is None or not 0 < port < 65536:
        return "no port; expected SCHEME://HOST:PORT with a port in 1..65535"
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        return "unexpected path or query after the port; expected SCHEME://HOST:PORT"
    return None


def _connect(client_class, address: str, timeout: float):
    """A dask client of ``address``, or SchedulerError naming the address and the time waited."""
    import logging
    import time

    from dtctl.errors import SchedulerError

    started = time.monotonic()
    quiet = [logging.getLogger(name) for name in ("distributed", "distributed.client", "distributed.comm", "tornado", "asyncio")]
    levels = [logger.level for logger in quiet]
    for logger in quiet:
        logger.setLevel(logging.CRITICAL)  # dtctl's message is the one the user sees
    client = None
    try:
        client = client_class(address, set_as_default=False, timeout=timeout)
        return client
    except (OSError, TimeoutError, ValueError) as exc:
        waited = time.monotonic() - started
        raise SchedulerError(
            f"no dask scheduler answered at {address} within {waited:.1f} s (timeout {timeout:g} s, {CONNECT_TIMEOUT_ENV}): "
            f"{type(exc).__name__}"
        ) from None
    finally:
        for logger, level in zip(quiet, levels):
            logger.setLevel(level)


def make_runner(workers: int | None = None, scheduler=None):
    """The runner for ``--workers`` / ``--scheduler``.

    Parameters
    ----------
    workers : int, optional
        More than 1: local processes.
    scheduler : str or distributed.Client, optional
        A dask scheduler (exclusive with ``workers``).

    Returns
    -------
    SerialRunner, ProcessRunner or DaskRunner
    """
    if scheduler is not None and workers not in (None, 1):
        raise ValueError("give --workers or --scheduler, not both")
    if scheduler is not None:
        return DaskRunner(scheduler)
    if workers is not None and workers > 1:
        return ProcessRunner(workers)
    return SerialRunner()
