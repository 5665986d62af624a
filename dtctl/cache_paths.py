"""Where dtctl's disk caches live and whether they are on: two functions every cache reads, importing nothing heavy.

The kernel cache (:mod:`dtctl.sim.jitcache`), the ``analyze`` outputs (:mod:`dtctl.cli.analysis_cache`),
the C stack measurements (:mod:`dtctl.codegen.stack_cache`) and the C loops (:mod:`dtctl.codegen.cloop`)
are folders of :func:`cache_dir`; :func:`disk_cache_enabled` is their common switch.  Kept apart from
``jitcache`` (which imports ``inspect``, ``ast`` and the code-generation helpers) so that a cached or
uncached ``dtctl analyze`` asks them without that import (docs/speed.md, "Session 11").
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir", "disk_cache_enabled"]


def cache_dir() -> Path:
    """The user cache directory of dtctl: ``$DTCTL_CACHE_DIR``, else ``$XDG_CACHE_HOME/dtctl``, else ``~/.cache/dtctl``."""
    if os.environ.get("DTCTL_CACHE_DIR"):
        return Path(os.environ["DTCTL_CACHE_DIR"])
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]) / "dtctl"
    return Path.home() / ".cache" / "dtctl"


def disk_cache_enabled() -> bool:
    """False when ``DTCTL_NO_DISK_CACHE`` is set to a true value (1, yes, true)."""
    return os.environ.get("DTCTL_NO_DISK_CACHE", "").strip().lower() not in ("1", "yes", "true", "on")
