"""Every file dtctl writes goes through here: atomic writes, output-folder checks, stale temporaries.

A file is written under a temporary name in its final folder, flushed,
fsync'ed and renamed over the final name, so a reader (or a crash) never sees
half a file under a final name.  Temporary names follow one pattern,
``.<stem>.<pid>.<random>.dtctl-tmp``, at most :data:`MAX_NAME_BYTES` bytes
(a long final name is replaced by its hash in the temporary name), so that
the temporaries a killed writer left behind (``kill -9``) can be recognised and
removed on the next write into the folder: only names matching the pattern,
and only when their writer's pid is gone or they are older than
:data:`STALE_SECONDS`.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import secrets
import time
from pathlib import Path

from dtctl.errors import OutputError

MAX_NAME_BYTES = 255
"""Longest file name (bytes) on the common file systems (ext4, APFS, NTFS)."""

STALE_SECONDS = 600.0
"""A dtctl temporary file older than this (seconds) is stale even if its pid is alive (pid reuse)."""

_TEMP_SUFFIX = ".dtctl-tmp"
_TEMP_PATTERN = re.compile(r"^\.(?P<stem>.+)\.(?P<pid>\d+)\.(?P<token>[0-9a-f]{8})" + re.escape(_TEMP_SUFFIX) + r"$")
_STEM_BYTES = 64  # longest stem kept readable in a temporary name; longer ones are hashed


def temporary_name(final_name: str, pid: int | None = None) -> str:
    """The temporary file name used while writing ``final_name`` (always within 255 bytes).

    Parameters
    ----------
    final_name : str
        The final file name (no folder).
    pid : int, optional
        The writer's process id (default: this process).

    Returns
    -------
    str
        ``.<stem>.<pid>.<8 hex>.dtctl-tmp`` where ``stem`` is the final name, or
        ``h<sha256 prefix>`` when the name is longer than 64 bytes.
    """
    pid = os.getpid() if pid is None else int(pid)
    stem = final_name
    if len(stem.encode("utf-8")) > _STEM_BYTES:
        stem = "h" + hashlib.sha256(final_name.encode("utf-8", "surrogatepass")).hexdigest()[:32]
    return f".{stem}.{pid}.{secrets.token_hex(4)}{_TEMP_SUFFIX}"


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a process of another user: alive
        return True
    except OSError:
        return False
    return True


def clean_stale_temporaries(folder: str | Path, now: float | None = None) -> list[Path]:
    """Remove the temporary files a killed dtctl writer left in ``folder``.

    Only names matching dtctl's own pattern are considered, and only those
    whose writer pid no longer exists or that are older than
    :data:`STALE_SECONDS`; anything else is left alone.

    Parameters
    ----------
    folder : str or Path
    now : float, optional
        The current time (seconds since the epoch; for tests).

    Returns
    -------
    list of Path
        The files removed.
    """
    folder = Path(folder)
    now = time.time() if now is None else now
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _TEMP_PATTERN.match(entry.name)
        if match is None:
            continue
        try:
            if not entry.is_file(follow_symlinks=False):
                continue
            age = now - entry.stat(follow_symlinks=False).st_mtime
            pid = int(match.group("pid"))
            if pid == os.getpid() and age < STALE_SECONDS:
                continue  # one of ours, being written by another thread
            if _pid_alive(pid) and age < STALE_SECONDS:
                continue
            os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def _describe_os_error(exc: OSError) -> str:
    reasons = {
        errno.EACCES: "permission denied",
        errno.EPERM: "operation not permitted",
        errno.EROFS: "read-only file system",
        errno.ENOTDIR: "a path component is a file, not a folder",
        errno.ENAMETOOLONG: "name too long for the file system",
        errno.ENOSPC: "no space left on the device",
        errno.EDQUOT: "disk quota exceeded",
        errno.EEXIST: "exists and is not a folder",
        errno.EISDIR: "is a folder",
    }
    return reasons.get(exc.errno, exc.strerror or type(exc).__name__)


def _check_name_lengths(path: Path, option: str) -> None:
    for part in path.parts:
        if len(part.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
            raise OutputError(option, f"{_short(path)}: the name {_short(Path(part))} is longer than {MAX_NAME_BYTES} bytes")


def _short(path: Path, limit: int = 120) -> str:
    text = str(path)
    return text if len(text) <= limit else text[: limit // 2] + "..." + text[-limit // 2 :]


def prepare_output_folder(folder: str | Path, option: str = "--out", create: bool = True) -> Path:
    """Create ``folder`` if needed and check that dtctl can write files into it.

    Parameters
    ----------
    folder : str or Path
        The output folder given by the user.
    option : str
        The option it came from, for messages.
    create : bool
        False: create nothing (a command that may still refuse its input
        leaves no folder behind); an absent folder is checked through its
        nearest existing parent, which must be a writable folder.

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    OutputError
        When the folder cannot be created or written into: a path component is
        a file, the folder is ``/dev/null`` or another non-folder, is
        read-only or not permitted, or a name is too long.
    """
    folder = Path(folder)
    _check_name_lengths(folder, option)
    if folder.exists() and not folder.is_dir():
        raise OutputError(option, f"{_short(folder)} exists and is not a folder (expected a folder for the output files)")
    if not create and not folder.exists():
        parent = folder.absolute().parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise OutputError(option, f"cannot create the folder {_short(folder)}: a path component is a file, not a folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise OutputError(option, f"cannot create the folder {_short(folder)}: {_short(parent)} is not writable (permission denied or read-only)")
        return folder
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(option, f"{_short(folder)} exists and is not a folder (expected a folder for the output files)") from None
    except OSError as exc:
        raise OutputError(option, f"cannot create the folder {_short(folder)}: {_describe_os_error(exc)}") from None
    probe = folder / temporary_name("write-probe")
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(option, f"cannot write into the folder {_short(folder)}: {_describe_os_error(exc)}") from None
    return folder


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file, fsync and a rename: never a half file.

    Stale dtctl temporaries in the folder are removed first
    (:func:`clean_stale_temporaries`).

    Parameters
    ----------
    path : str or Path
    data : bytes

    Raises
    ------
    OutputError
        When the folder or the file cannot be written (permission, read-only,
        a file in the way, a name over 255 bytes, a full disk).
    """
    atomic_write_chunks(path, (data,))


def atomic_write_chunks(path: str | Path, chunks) -> None:
    """Write the byte strings of ``chunks`` to ``path`` atomically, one after the other (bounded memory).

    The streaming form of :func:`atomic_write_bytes`, with the same
    temporary-file rules.

    Parameters
    ----------
    path : str or Path
    chunks : iterable of bytes

    Raises
    ------
    OutputError
    """

    def write(stream):
        for chunk in chunks:
            stream.write(chunk)

    atomic_write_with(path, write)


def atomic_write_with(path: str | Path, write) -> None:
    """Call ``write(stream)`` on a binary file that becomes ``path`` only once complete (fsync, rename).

    For writers that stream into a file themselves (pyarrow's Parquet writer), so that no
    copy of the whole content is held in memory.  The temporary-file rules are those of
    :func:`atomic_write_bytes`; when ``write`` raises, the temporary is removed and
    ``path`` is untouched.

    Parameters
    ----------
    path : str or Path
    write : callable
        ``write(stream)`` with ``stream`` a binary file object open for writing.

    Raises
    ------
    OutputError
    """
    path = Path(path)
    _check_name_lengths(path, str(path.parent))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(str(path.parent), f"cannot create the folder: {_describe_os_error(exc)}") from None
    clean_stale_temporaries(path.parent)
    temporary = path.parent / temporary_name(path.name)
    try:
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise OutputError(str(path.parent), f"cannot write {_short(path)}: {_describe_os_error(exc)}") from None
    try:
        with os.fdopen(fd, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # os.open made 0600; results are ordinary files
        os.replace(temporary, path)
    except OSError as exc:
        temporary.unlink(missing_ok=True)
        raise OutputError(str(path.parent), f"cannot write {_short(path)}: {_describe_os_error(exc)}") from None
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically (see :func:`atomic_write_bytes`).

    Parameters
    ----------
    path : str or Path
    text : str
    """
    atomic_write_bytes(path, text.encode("utf-8"))


def entry_files_info(folder: str | Path, suffix: str = ".json") -> dict:
    """``{"path": folder, "entries": count, "size_bytes": total}`` of the ``*suffix`` files of a cache folder (nothing is created).

    For ``dtctl cache info``: a file removed by another process meanwhile is not counted.
    """
    folder = Path(folder)
    entries = size = 0
    if folder.is_dir():
        for path in folder.glob(f"*{suffix}"):
            try:
                if path.is_file():
                    size += path.stat().st_size
                    entries += 1
            except OSError:
                continue
    return {"path": str(folder), "entries": entries, "size_bytes": size}


def clear_entry_files(folder: str | Path, suffix: str = ".json") -> int:
    """Remove every file of a cache folder (entries and stray temporaries); the number of ``*suffix`` entries removed.

    For ``dtctl cache clear``: safe when the folder is absent, or when another process removes a file meanwhile.
    """
    folder = Path(folder)
    removed = 0
    if folder.is_dir():
        for path in folder.iterdir():
            try:
                if path.is_file():
                    path.unlink()
                    removed += path.suffix == suffix
            except OSError:
                continue
    return removed
