"""Is a loop's machine code on disk?  A probe of the kernel cache that neither imports numba nor compiles.

``engine="auto"`` (:mod:`dtctl.sim.backend`) counts a loop whose machine code the disk cache
(:mod:`dtctl.sim.jitcache`) already holds at its load cost instead of its JIT.  Finding the
kernel directory itself would need the loop's generated source (the scalar code printing and
numba, 0.6-0.8 s): too dear for a question whose answer is often "no".  So a loop is known by
an *alias* (:func:`loop_alias`: what its source is made from, and everything its machine code
depends on), :func:`remember_cached` records alias -> kernel directory after the loop's first
call, and :func:`is_cached` checks that directory as numba will when loading (its index read
with :mod:`pickletools`: nothing is unpickled).  The entries are
``<cache>/kernels/.probes/<alias>.json``: ``dtctl cache clear`` removes them with the kernels.
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import os
import pickletools
import sys
from pathlib import Path

from dtctl.deferred import deferred_module
from dtctl.sim.jitcache import _KERNELS, cache_dir, disk_cache_enabled

np = deferred_module("numpy")

__all__ = ["PROBE_FORMAT", "is_cached", "loop_alias", "remember_cached"]

_PROBES = ".probes"  # <cache>/kernels/.probes/<alias>.json: which kernel directory a loop's alias names (is_cached)
PROBE_FORMAT = 1
"""Version of the probe entries' layout and of what :func:`loop_alias` hashes."""


def _numba_stamp() -> str | None:
    """SHA-256 of numba's ``_version.py`` (or the path, size and time of its ``__init__``), found without importing numba; None without numba."""
    try:
        found = importlib.util.find_spec("numba")  # the same answer whether numba is imported or not
    except (ImportError, ValueError):
        return None
    if found is None or not found.origin:
        return None
    origin = Path(found.origin)
    try:
        return "numba-file " + hashlib.sha256((origin.parent / "_version.py").read_bytes()).hexdigest()
    except OSError:
        try:
            stat = origin.stat()
        except OSError:
            return None
        return f"numba-init {origin} {stat.st_size} {stat.st_mtime_ns}"


def _dtctl_stamp() -> str:
    """dtctl's version and the relative path, size and time of each ``*.py`` file of the package (an edit changes it; about 4 ms)."""
    from dtctl import __version__

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(__version__.encode())
    for folder, names, files in os.walk(root):
        names.sort()
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                stat = os.stat(path)
                h.update(f"{os.path.relpath(path, root)} {stat.st_size} {stat.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _cpu_stamp() -> str:
    """The processor: vendor, model and flags from ``/proc/cpuinfo`` (Linux), else :mod:`platform`'s machine and processor."""
    import platform

    fields = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as handle:
            for line in handle:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("vendor_id", "model name", "flags", "Features", "CPU implementer", "CPU part") and key not in fields:
                    fields[key] = value.strip()
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()} {sorted(fields.items())}"


def loop_alias(identity: str) -> str | None:
    """The name under which :func:`remember_cached` records a loop and :func:`is_cached` looks it up.

    It is the SHA-256 of ``identity`` (the caller's description of the loop: what its
    generated source is made from, e.g. :func:`dtctl.sim.backend.loop_identity`) and of
    everything else the machine code depends on: numba's version (its ``_version.py``,
    read without importing numba), numpy's, Python's, dtctl's version and source files
    (:func:`_dtctl_stamp`), the processor and numba's ``NUMBA_CPU_NAME`` /
    ``NUMBA_CPU_FEATURES``.  About 5 ms; no numba, no code generation.

    Parameters
    ----------
    identity : str

    Returns
    -------
    str or None
        64 hex digits; None without numba (nothing can be cached).
    """
    numba_stamp = _numba_stamp()
    if numba_stamp is None:
        return None
    environment = [PROBE_FORMAT, numba_stamp, np.__version__, sys.version, _dtctl_stamp(), _cpu_stamp(),
                   os.environ.get("NUMBA_CPU_NAME", ""), os.environ.get("NUMBA_CPU_FEATURES", "")]
    return hashlib.sha256(f"{identity}\0{environment!r}".encode()).hexdigest()


def _probe_path(alias: str) -> Path:
    if len(alias) != 64 or not all(c in "0123456789abcdef" for c in alias):
        raise ValueError(f"a loop alias is 64 hex digits, got {alias!r}")
    return cache_dir() / _KERNELS / _PROBES / f"{alias}.json"


def _index_contents(data: bytes) -> tuple[str, set, set]:
    """(numba version, strings, byte strings) of a numba cache index (``*.nbi``), read with :mod:`pickletools` (nothing is unpickled).

    The index is two pickles: numba's version, then (the source stamp: the SHA-256 of the
    source file, the overloads: ``(signature, (target triple, CPU name, CPU features), hashes)``
    -> data file name).

    Raises
    ------
    ValueError
        When ``data`` is not two complete pickles.
    """
    stream = io.BytesIO(data)
    found = []
    for _ in range(2):
        strings, blobs = set(), set()
        opcode = None
        for opcode, arg, _pos in pickletools.genops(stream):
            if isinstance(arg, str):
                strings.add(arg)
            elif isinstance(arg, bytes):
                blobs.add(arg)
        if opcode is None or opcode.name != "STOP":
            raise ValueError("truncated pickle")
        found.append((strings, blobs))
    versions = sorted(found[0][0])
    if len(versions) != 1 or stream.read():
        raise ValueError("not a numba cache index")
    return versions[0], found[1][0], found[1][1]


def _machine_code_on_disk(folder: Path, entry: dict) -> bool:
    """Whether ``folder`` (a kernel directory) holds the loop's machine code as ``entry`` describes it.

    numba loads a cached overload when its index (``__pycache__/loop.loop-<line>.py<ver>.nbi``)
    was written by this numba version for the source file as it is now (the SHA-256 of
    ``loop.py``), has an entry for this processor (the target triple, CPU name and features
    numba recorded, :func:`remember_cached`), and the data files it names exist.
    """
    index_name = str(entry["index"])
    if "/" in index_name or "\\" in index_name or not index_name.startswith("loop.") or not index_name.endswith(".nbi"):
        return False
    source = (folder / "loop.py").read_bytes()
    version, strings, blobs = _index_contents((folder / "__pycache__" / index_name).read_bytes())
    data_files = [name for name in strings if name.endswith(".nbc") and "/" not in name]
    return (version == entry["numba"] and hashlib.sha256(source).digest() in blobs and all(str(part) in strings for part in entry["magic"])
            and bool(data_files) and all((folder / "__pycache__" / name).is_file() for name in data_files))


def is_cached(alias: str | None) -> bool:
    """Whether the loop recorded under ``alias`` has its machine code in the disk cache, for this numba and this processor.

    A probe for ``engine="auto"`` (:mod:`dtctl.sim.backend`): it reads the entry
    ``<cache>/kernels/.probes/<alias>.json`` (written by :func:`remember_cached` after the
    loop's first call), then checks the kernel directory it names as numba will when
    loading: ``loop.py``, numba's index for it (its version, the source's SHA-256, an
    entry for this processor) and the data files.  Nothing is imported, generated or
    compiled (about 1 ms).  False with ``DTCTL_NO_DISK_CACHE``, without an entry (the loop
    was never run by this cache's users, or ``dtctl cache clear`` removed it) or with any
    damage.

    Parameters
    ----------
    alias : str or None
        From :func:`loop_alias`; None: False.

    Returns
    -------
    bool
    """
    if alias is None or not disk_cache_enabled() or os.environ.get("NUMBA_DISABLE_JIT", "0").strip() not in ("", "0"):
        return False
    try:
        import json

        entry = json.loads(_probe_path(alias).read_text(encoding="utf-8"))
        if entry.get("format") != PROBE_FORMAT:
            return False
        folder = str(entry["folder"])
        if len(folder) != 64 or not all(c in "0123456789abcdef" for c in folder):
            return False
        return _machine_code_on_disk(cache_dir() / _KERNELS / folder, entry)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def remember_cached(alias: str | None, dispatcher) -> bool:
    """Record that ``dispatcher`` (a disk-cached loop, already called once) is the loop ``alias`` names.

    Called after the loop's first call (its machine code is then on disk, compiled or
    loaded); writes ``<cache>/kernels/.probes/<alias>.json`` (atomically) with the kernel
    directory, numba's index file of the loop, numba's version and its target triple,
    CPU name and features, when :func:`is_cached` would then be true.  Never fails a run.

    Parameters
    ----------
    alias : str or None
        From :func:`loop_alias`.
    dispatcher : numba dispatcher
        From :func:`disk_cached` (an in-memory one, without ``dtctl_cache_path``, is not recorded).

    Returns
    -------
    bool
        Whether the entry exists now.
    """
    path = getattr(dispatcher, "dtctl_cache_path", None)
    if alias is None or path is None or not disk_cache_enabled():
        return False
    try:
        import json

        import numba
        from numba.core.registry import cpu_target

        from dtctl.io import atomic_write_text

        folder = Path(path)
        indexes = sorted(p.name for p in (folder / "__pycache__").glob("loop.*.nbi"))
        if len(indexes) != 1:
            return False
        entry = {"format": PROBE_FORMAT, "folder": folder.name, "index": indexes[0], "numba": numba.__version__,
                 "magic": [str(part) for part in cpu_target.target_context.codegen().magic_tuple()]}
        if folder.parent != cache_dir() / _KERNELS or not _machine_code_on_disk(folder, entry):
            return False
        target = _probe_path(alias)
        text = json.dumps(entry, sort_keys=True)
        try:
            if target.read_text(encoding="utf-8") == text:
                return True
        except OSError:
            pass
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(target, text)
        return True
    except Exception:  # noqa: BLE001 - the cache must never make a run fail
        return False
