"""The analysis-result cache of ``dtctl analyze``: an unchanged case with unchanged options prints its stored output.

``dtctl analyze`` spends nearly all of its time importing sympy, scipy and pydantic
(docs/speed.md, "Start-up"); the analysis of a small case itself takes milliseconds.
So the console command stores what it printed (stdout and stderr, in order, as text)
and prints it again on the next call whose key is the same, without importing any of them.

The key is the SHA-256 of everything the printed text can depend on:

* each case file: the path as given, its absolute path, the SHA-256 of its bytes;
* every option of the command (``--free`` in order, ``--attraction``, ``--attraction-map``,
  ``--frozen``, ``--mu``) and the output mode (``--json`` or the tables);
* for the tables, what rich decides from the terminal: width, colour system, ``NO_COLOR``,
  whether stdout is a terminal, its encoding;
* dtctl's version and the SHA-256 of every file of the dtctl package that is imported
  (its ``*.py`` files: an edit of the source invalidates every entry);
* the Python version, the machine, and the name of every installed distribution with its
  version (the ``*.dist-info`` folders of the site-packages on ``sys.path``: an upgrade of
  sympy, numpy, scipy, pydantic, rich, cvxpy ... invalidates every entry), and the path, time
  and size of the ``__init__`` of each package the output depends on (:data:`LIBRARIES`,
  found without importing them: a copy on ``PYTHONPATH`` or replaced in place counts too);
* every ``DTCTL_*`` environment variable (the symbolic budgets, ``DTCTL_ALLOW_OUTSIDE``).

A case that names another file (``plant_case``) is never cached: the analysis checks
that file too, and the key does not cover it.  A failed command (any exit status
but 0) is never stored, nor one that wrote to a stream's binary buffer.  What a C library
would print straight to the file descriptors is not recorded (dtctl's solvers run quiet).

The entries are JSON files ``<cache>/analysis/<key>.json``, with ``<cache>`` the
directory of the kernel cache (:func:`dtctl.sim.jitcache.cache_dir`: ``$DTCTL_CACHE_DIR``,
else ``$XDG_CACHE_HOME/dtctl``, else ``~/.cache/dtctl``), written atomically
(:func:`dtctl.io.atomic_write_text`; two processes storing the same key write the
same bytes, the last rename wins).  An entry that cannot be read, does not parse, has
another key or fails its checksum is ignored, and the fresh output replaces it: the cache
never makes a run fail.  ``dtctl analyze --no-cache`` skips it, ``DTCTL_NO_DISK_CACHE=1``
turns it off with the kernel cache, ``dtctl cache info|clear`` show and clear it.

Only the console entry point (:func:`dtctl.cli.main.main`, ``python -m dtctl``) uses the
cache; a call of :data:`dtctl.cli.main.cli` from Python (click's test runner) and the
library (:func:`dtctl.analyze`) always compute.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from pathlib import Path

FORMAT = 1
"""Version of the entry layout and of the key's contents (part of the key)."""

FOLDER = "analysis"
"""Sub-folder of the dtctl cache directory that holds the entries."""

MAX_ENTRY_CHARS = 20_000_000
"""Outputs longer than this are not stored (a huge symbolic print is cheaper to recompute than to keep)."""

_SOURCE_HASH: str | None = None


def cache_root() -> Path:
    """The folder of the analysis entries: ``<dtctl cache directory>/analysis``."""
    from dtctl.cache_paths import cache_dir

    return cache_dir() / FOLDER


def cache_enabled() -> bool:
    """False when ``DTCTL_NO_DISK_CACHE`` is set to a true value (the switch of the kernel cache, too)."""
    from dtctl.cache_paths import disk_cache_enabled

    return disk_cache_enabled()


def source_hash() -> str:
    """SHA-256 of the relative paths and bytes of every ``*.py`` file of the imported dtctl package (computed once per process)."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        import dtctl

        package = Path(dtctl.__file__).resolve().parent
        h = hashlib.sha256()
        for path in sorted(package.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            h.update(str(path.relative_to(package)).encode() + b"\0")
            h.update(path.read_bytes() + b"\0")
        _SOURCE_HASH = h.hexdigest()
    return _SOURCE_HASH


def installed_distributions() -> list[str]:
    """Sorted names of the ``*.dist-info`` / ``*.egg-info`` entries (name and version) of the site-packages on ``sys.path``."""
    names = set()
    for entry in sys.path:
        if os.path.basename(entry) not in ("site-packages", "dist-packages"):
            continue
        with contextlib.suppress(OSError):
            names.update(f"{entry}:{name}" for name in os.listdir(entry) if name.endswith((".dist-info", ".egg-info")))
    return sorted(names)


LIBRARIES = ("sympy", "mpmath", "numpy", "scipy", "pydantic", "pydantic_core", "yaml", "rich", "click", "cvxpy", "control")
"""The packages ``analyze``'s output depends on, located without importing them for :func:`library_files`."""


def library_files() -> list:
    """``[name, path of its __init__, mtime_ns, size]`` of each of :data:`LIBRARIES` that is found (``importlib.util.find_spec``, no import).

    Beside the distribution names of :func:`installed_distributions`, this covers a package
    found outside the site-packages (``PYTHONPATH``) or replaced in place.
    """
    import importlib.util

    found = []
    for name in LIBRARIES:
        try:
            spec = importlib.util.find_spec(name)
            stat = os.stat(spec.origin) if spec is not None and spec.origin else None
        except (ImportError, ValueError, OSError):
            spec = stat = None
        found.append([name, None if stat is None else spec.origin, None if stat is None else stat.st_mtime_ns,
                      None if stat is None else stat.st_size])
    return found


def terminal_traits() -> dict:
    """What rich decides from the environment for a default ``Console()`` on stdout (the tables' width, colours, encoding)."""
    from rich.console import Console

    console = Console()
    return {
        "width": console.width,
        "color_system": console.color_system,
        "no_color": console.no_color,
        "is_terminal": console.is_terminal,
        "is_dumb_terminal": console.is_dumb_terminal,
        "encoding": console.encoding,
        "legacy_windows": console.legacy_windows,
        "is_jupyter": console.is_jupyter,
    }


def analysis_key(cases, options: dict, as_json: bool) -> str | None:
    """The cache key of ``dtctl analyze CASES <options>``, or None when the command must not be cached.

    Parameters
    ----------
    cases : sequence of str
        The case paths as given on the command line.
    options : dict
        Every option of the command but ``--json`` (JSON-serializable values).
    as_json : bool
        ``--json``: no terminal traits in the key.

    Returns
    -------
    str or None
        A hex SHA-256; None when a case cannot be read (the fresh run reports it) or
        names another file (``plant_case``).
    """
    from dtctl import __version__

    files = []
    for given in cases:
        try:
            data = Path(given).read_bytes()
        except OSError:
            return None
        if b"plant_case" in data:
            return None
        files.append([str(given), os.path.abspath(given), hashlib.sha256(data).hexdigest()])
    stdout_encoding = getattr(sys.stdout, "encoding", None)
    stderr_encoding = getattr(sys.stderr, "encoding", None)
    content = {
        "format": FORMAT,
        "command": "analyze",
        "cases": files,
        "options": options,
        "mode": "json" if as_json else {"tables": terminal_traits()},
        "streams": [stdout_encoding, stderr_encoding],
        "dtctl": [__version__, source_hash()],
        "python": [sys.version, sys.implementation.cache_tag, os.uname().machine if hasattr(os, "uname") else sys.platform],
        "distributions": installed_distributions(),
        "libraries": library_files(),
        "environment": sorted((k, v) for k, v in os.environ.items() if k.startswith("DTCTL_")),
    }
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def _entry_path(key: str) -> Path:
    return cache_root() / f"{key}.json"


def _checksum(chunks) -> str:
    return hashlib.sha256(json.dumps(chunks).encode()).hexdigest()


def load(key: str) -> list[tuple[str, str]] | None:
    """The stored chunks ``[(stream, text), ...]`` of ``key`` (stream "out" or "err"), or None when absent or unusable."""
    try:
        entry = json.loads(_entry_path(key).read_text(encoding="utf-8"))
        chunks = entry["chunks"]
        ok = (entry.get("format") == FORMAT and entry.get("key") == key and isinstance(chunks, list)
              and all(isinstance(c, list) and len(c) == 2 and c[0] in ("out", "err") and isinstance(c[1], str) for c in chunks)
              and entry.get("sha256") == _checksum(chunks))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return [(stream, text) for stream, text in chunks] if ok else None


def store(key: str, chunks) -> bool:
    """Store the chunks of ``key`` atomically; False (nothing written) when too large or the folder is not writable."""
    chunks = [[stream, text] for stream, text in chunks]
    if sum(len(text) for _, text in chunks) > MAX_ENTRY_CHARS:
        return False
    from dtctl.errors import DtctlError
    from dtctl.io import atomic_write_text

    entry = {"format": FORMAT, "key": key, "chunks": chunks, "sha256": _checksum(chunks)}
    try:
        atomic_write_text(_entry_path(key), json.dumps(entry))
    except (OSError, DtctlError):
        return False
    return True


def replay(chunks) -> None:
    """Write the stored chunks to stdout and stderr, in their order."""
    for stream, text in chunks:
        target = sys.stdout if stream == "out" else sys.stderr
        target.write(text)
        target.flush()


class _Tee:
    """A text stream that writes through to ``stream`` and records what it wrote (every other attribute is ``stream``'s).

    Asking for the binary ``buffer`` (bytes written below the text layer are not
    recorded) marks the record incomplete: :func:`run_cached` then stores nothing.
    """

    def __init__(self, stream, name: str, record: "_Record"):
        self._stream = stream
        self._name = name
        self._record = record

    def write(self, text):
        written = self._stream.write(text)
        self._record.append((self._name, text))
        return written

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def __getattr__(self, attribute):
        if attribute == "buffer":
            self._record.complete = False
        return getattr(self._stream, attribute)


class _Record(list):
    """The ``(stream, text)`` chunks written, and whether they are all of it (``complete``)."""

    complete = True


@contextlib.contextmanager
def recording():
    """Within the block, ``sys.stdout`` and ``sys.stderr`` also record what is written; yields the list of ``(stream, text)``
    (a :class:`_Record`: ``complete`` is False when something asked for a stream's binary buffer).

    Consecutive writes to the same stream are merged when the block ends.
    """
    record = _Record()
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _Tee(saved[0], "out", record), _Tee(saved[1], "err", record)
    try:
        yield record
    finally:
        sys.stdout, sys.stderr = saved
        merged: list = []
        for stream, text in record:
            if merged and merged[-1][0] == stream:
                merged[-1] = (stream, merged[-1][1] + text)
            else:
                merged.append((stream, text))
        record[:] = merged


def run_cached(cases, options: dict, as_json: bool, run) -> None:
    """Print the stored output of ``dtctl analyze CASES <options>``, or call ``run()`` and store what it printed.

    Parameters
    ----------
    cases, options, as_json
        As for :func:`analysis_key`.
    run : callable
        The command itself (printing to ``sys.stdout`` / ``sys.stderr``); a failure
        leaves by ``SystemExit`` and stores nothing.
    """
    key = analysis_key(cases, options, as_json) if cache_enabled() else None
    if key is None:
        run()
        return
    stored = load(key)
    if stored is not None:
        replay(stored)
        return
    with recording() as printed:
        run()
    if printed.complete and analysis_key(cases, options, as_json) == key:  # a case edited during the run is not stored under the old key
        store(key, printed)


def entries_info() -> dict:
    """``path``, ``entries`` and ``size_bytes`` of the analysis cache (nothing is created)."""
    from dtctl.io import entry_files_info

    return entry_files_info(cache_root())


def clear() -> int:
    """Remove every analysis entry (and stray temporaries); the number of entries removed."""
    from dtctl.io import clear_entry_files

    root = cache_root()
    removed = clear_entry_files(root)
    with contextlib.suppress(OSError):
        root.rmdir()
    return removed
