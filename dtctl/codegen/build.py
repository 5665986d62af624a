"""Compiling generated C with the system compiler and loading it with ctypes.

``cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic`` (the flags of
:data:`CFLAGS`), ``-fPIC -shared`` for the library ctypes loads.  No new
dependency: ctypes is the standard library's.

SIL hooks
---------
numpy does not compute ``tanh``, ``exp``, ... with the C library's
algorithms (its SIMD loops differ from glibc in the last bit for about a
third of float32 arguments on this machine), so a controller calling
<math.h> cannot reproduce the numpy engine bit for bit through those calls.
Compiled with ``-DDT_SIL_HOOKS``, every transcendental ``DT_TANH``,
``DT_EXP``, ... of the generated code calls through a function pointer;
:func:`install_numpy_hooks` points them at numpy's own ufuncs (on one scalar
of the generated dtype), so that the software-in-the-loop run isolates
what the generated code computes from which library evaluates ``tanh``.
Without the define (the code a board runs) the calls are plain <math.h>.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["CFLAGS", "HOOKED", "CompileError", "compile_shared", "compiler", "compiler_identity", "install_numpy_hooks"]

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
"""The warnings-as-errors flags every generated file is compiled with (issue 16)."""

HOOKED = ("tanh", "sin", "cos", "tan", "exp", "log", "sinh", "cosh", "pow")
"""The <math.h> functions routed through hooks under ``-DDT_SIL_HOOKS`` (the correctly rounded sqrt, fabs are not)."""


class CompileError(RuntimeError):
    """The C compiler is missing or rejected the generated code (its diagnostics in the message)."""


def compiler() -> str:
    """The C compiler: ``$CC`` or ``cc``.

    Returns
    -------
    str

    Raises
    ------
    CompileError
        When none is on the PATH.
    """
    name = os.environ.get("CC", "cc")
    path = shutil.which(name)
    if path is None:
        raise CompileError(f"no C compiler {name!r} on the PATH (set CC)")
    return path


def compiler_identity(cc: str | None = None) -> str:
    """The compiler's resolved path, size and modification time, and the first line of its ``--version``.

    Part of every build's content hash (:func:`compile_shared`) and of the
    stack measurements' cache key (:mod:`dtctl.codegen.stack_cache`), so that
    another compiler, or the same one upgraded in place, builds again.  The file
    is looked at on each call; its ``--version`` is asked once per path, size and
    modification time (10-15 ms a call, and the C loop builds a library per run structure).

    Parameters
    ----------
    cc : str, optional
        The compiler's path (default :func:`compiler`).

    Returns
    -------
    str
        E.g. ``"/usr/bin/x86_64-linux-gnu-gcc-12 922328 1672345678000000000 cc (Debian 12.2.0-14+deb12u1) 12.2.0"``.

    Raises
    ------
    CompileError
        When no compiler is found.
    """
    path = os.path.realpath(cc or compiler())
    try:
        stat = os.stat(path)
    except OSError as exc:
        raise CompileError(f"cannot run the C compiler {path}: {exc}") from None
    return f"{path} {stat.st_size} {stat.st_mtime_ns} {_version(path, stat.st_size, stat.st_mtime_ns)}"


@functools.lru_cache(maxsize=16)
def _version(path: str, size: int, mtime_ns: int) -> str:
    """The first line of ``<path> --version``, asked once per compiler file (path, size and time: a compiler upgraded in place is asked again)."""
    try:
        done = subprocess.run([path, "--version"], capture_output=True, text=True, check=False, timeout=30)  # noqa: S603 - the compiler
        first = (done.stdout or done.stderr).strip().splitlines()
    except (OSError, subprocess.SubprocessError) as exc:
        raise CompileError(f"cannot run the C compiler {path}: {exc}") from None
    return first[0] if first else "unknown version"


def compile_shared(source: str, header: str, name: str, *, defines=(), directory=None, stack_usage: bool = False) -> Path:
    """Compile one generated translation unit into a shared library (cached by content).

    The build folder is named after the SHA-256 of the source, the header, the
    defines, :data:`CFLAGS` and :func:`compiler_identity`: a library is reused
    only for the same text built the same way by the same compiler.

    Parameters
    ----------
    source : str
        The ``.c`` text (it includes ``<name>.h``).
    header : str
        The ``.h`` text.
    name : str
        File stem (the ``--prefix``).
    defines : sequence of str
        ``-D`` macros (``DT_SIL_HOOKS``).
    directory : path, optional
        Where to build (default: a per-user cache under the temporary folder).
    stack_usage : bool
        Also write GCC's ``.su`` file (``-fstack-usage``).

    Returns
    -------
    pathlib.Path
        The ``.so``.

    Raises
    ------
    CompileError
    """
    cc = compiler()
    # the content, the flags and the compiler (path and version): any of them changed builds again
    digest = hashlib.sha256("\0".join([source, header, *defines, str(stack_usage), *CFLAGS, compiler_identity(cc)]).encode()).hexdigest()[:16]
    root = Path(directory) if directory is not None else Path(tempfile.gettempdir()) / f"dtctl-codegen-{os.getuid()}"
    build = root / digest
    library = build / f"lib{name}.so"
    if library.is_file():
        return library
    root.mkdir(parents=True, exist_ok=True)
    # built in a folder of its own, then moved into place: processes building the same text at once (report and
    # test workers) never read or load a half-written file; the first to finish provides the folder
    work = Path(tempfile.mkdtemp(prefix=f".{digest}-", dir=root))
    try:
        (work / f"{name}.c").write_text(source)
        (work / f"{name}.h").write_text(header)
        flags = [*CFLAGS, "-fPIC", "-shared", *(f"-D{d}" for d in defines)]
        if stack_usage:
            flags.append("-fstack-usage")
        command = [cc, *flags, "-o", f"lib{name}.so", f"{name}.c", "-lm"]
        done = subprocess.run(command, cwd=work, capture_output=True, text=True, check=False)  # noqa: S603 - our compiler, our files
        if done.returncode != 0:
            raise CompileError(f"{' '.join(command)} failed:\n{done.stderr.strip()}")
        try:
            work.rename(build)  # atomic; fails when another process (or an earlier, interrupted build) made the folder
        except OSError:
            build.mkdir(exist_ok=True)
            for item in work.iterdir():
                if item.name != library.name:
                    item.replace(build / item.name)
            (work / library.name).replace(library)  # the library last: its presence means the folder is complete
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return library


_KEEP = []  # ctypes callbacks must outlive the library that calls them


def install_numpy_hooks(lib: ctypes.CDLL, dtype) -> None:
    """Point the library's ``dt_hook_<fn>`` pointers at numpy's ufuncs on one scalar of ``dtype`` (``dt_hook64_<fn>``: of float64).

    Parameters
    ----------
    lib : ctypes.CDLL
        Compiled with ``-DDT_SIL_HOOKS``.
    dtype : numpy dtype
        float32 or float64 (``dt_real``).
    """
    for prefix, kind in (("dt_hook", np.dtype(dtype)), ("dt_hook64", np.dtype(np.float64))):  # dt_real's, and double's (DD_)
        ctype = ctypes.c_float if kind == np.float32 else ctypes.c_double
        one = ctypes.CFUNCTYPE(ctype, ctype)
        two = ctypes.CFUNCTYPE(ctype, ctype, ctype)
        cast = kind.type
        for name in HOOKED:
            ufunc = {"pow": np.power}.get(name, getattr(np, name))
            if name == "pow":
                callback = two(lambda a, b, f=ufunc, c=cast: float(f(np.array([c(a)]), c(b))[0]))
            else:
                callback = one(lambda a, f=ufunc, c=cast: float(f(np.array([c(a)]))[0]))
            _KEEP.append(callback)
            pointer = ctypes.c_void_p.in_dll(lib, f"{prefix}_{name}")
            pointer.value = ctypes.cast(callback, ctypes.c_void_p).value
