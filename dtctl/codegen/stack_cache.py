"""The stack bytes of generated controllers, measured once per C text and compiler (a disk cache).

``-fstack-usage`` needs a compile (0.1-0.4 s of gcc per controller); the
report asks for the stack of every test-bed run's controller on every run of
``dtctl report``, and most of them are the same C.  An entry is a small JSON
file ``<cache>/cstack/<key>.json`` under dtctl's user cache directory
(:func:`dtctl.sim.jitcache.cache_dir`: ``$DTCTL_CACHE_DIR``, else
``$XDG_CACHE_HOME/dtctl``, else ``~/.cache/dtctl``), where ``key`` is the
SHA-256 of the generated source and header, the compile flags and the
compiler's identity (:func:`dtctl.codegen.build.compiler_identity`: its path
and ``--version``).  Another C text or another compiler is another key; an
entry that does not parse, names another key or holds no integer is ignored
and measured again.  Entries are written atomically (:mod:`dtctl.io`): a
concurrent reader sees a whole entry or none, and two writers of one key
write the same bytes.  ``DTCTL_NO_DISK_CACHE=1`` measures every time.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

__all__ = ["cached_stack_bytes", "clear", "entries_info", "stack_entry_path", "stack_key"]

_FOLDER = "cstack"


def stack_key(source: str, header: str) -> str:
    """The cache key of one translation unit's stack measurement.

    Parameters
    ----------
    source, header : str
        The generated ``.c`` and ``.h`` texts.

    Returns
    -------
    str
        64 hex digits.

    Raises
    ------
    dtctl.codegen.build.CompileError
        When no C compiler is found (there is nothing to measure with).
    """
    from dtctl.codegen.build import CFLAGS, compiler_identity

    text = "\0".join(["stack-usage v1", source, header, *CFLAGS, compiler_identity()])
    return hashlib.sha256(text.encode()).hexdigest()


def stack_entry_path(key: str) -> Path:
    """Where the entry of ``key`` lives (it may not exist)."""
    from dtctl.cache_paths import cache_dir

    return cache_dir() / _FOLDER / f"{key}.json"


def _read(path: Path, key: str) -> int | None:
    try:
        entry = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    value = entry.get("stack_bytes") if isinstance(entry, dict) and entry.get("key") == key else None
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def cached_stack_bytes(source: str, header: str, measure) -> int:
    """``measure()`` (the stack bytes of this C), from the disk cache when it holds them.

    Parameters
    ----------
    source, header : str
        The generated texts the measurement is of.
    measure : callable
        ``measure() -> int``: compiles with ``-fstack-usage`` and sums the
        frames (:func:`dtctl.codegen.engine.measure_stack_bytes`).

    Returns
    -------
    int

    Raises
    ------
    dtctl.codegen.build.CompileError
        From ``measure`` or when no compiler is found.
    """
    from dtctl.errors import OutputError
    from dtctl.io import atomic_write_text
    from dtctl.cache_paths import disk_cache_enabled

    if not disk_cache_enabled():
        return int(measure())
    key = stack_key(source, header)
    path = stack_entry_path(key)
    found = _read(path, key)
    if found is not None:
        return found
    value = int(measure())
    try:
        atomic_write_text(path, json.dumps({"key": key, "stack_bytes": value}, sort_keys=True) + "\n")
    except OutputError:  # an unwritable cache: the measurement stands, nothing is kept
        pass
    return value


def entries_info() -> dict:
    """``{"entries": count, "size_bytes": total, "path": folder}`` of the stack measurements kept (nothing is created)."""
    from dtctl.io import entry_files_info
    from dtctl.cache_paths import cache_dir

    return entry_files_info(cache_dir() / _FOLDER)


def clear() -> int:
    """Remove every kept stack measurement (safe when there is none); the number removed.

    For ``dtctl cache clear`` (``dtctl/cli/cache_cmd.py``).
    """
    from dtctl.io import clear_entry_files
    from dtctl.cache_paths import cache_dir

    return clear_entry_files(cache_dir() / _FOLDER)
