"""A module imported on its first attribute access: :func:`deferred_module` (docs/speed.md, "Start-up").

For a module-level name that only some functions use: ``np = deferred_module("numpy")`` binds a
stand-in whose first attribute access imports the module (:func:`importlib.import_module`, the
ordinary import: nothing in :data:`sys.modules` is replaced or patched) and hands on that
attribute; every later access goes straight to the module.  dtctl.sim.jitcache uses it so that
the analysis-result cache, which needs only its cache directory, does not import numpy.
"""

from __future__ import annotations

import importlib

__all__ = ["deferred_module"]


class _DeferredModule:
    """Stand-in for the module ``name``: imports it on first attribute access, then forwards every access to it."""

    __slots__ = ("_name", "_module")

    def __init__(self, name: str):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_module", None)

    def _load(self):
        module = object.__getattribute__(self, "_module")
        if module is None:
            module = importlib.import_module(object.__getattribute__(self, "_name"))
            object.__setattr__(self, "_module", module)
        return module

    def __getattr__(self, attr):  # called for every name but the two slots
        return getattr(self._load(), attr)

    def __setattr__(self, attr, value):
        raise AttributeError(f"cannot set {attr!r} on the deferred module {object.__getattribute__(self, '_name')!r}")

    def __dir__(self):
        return dir(self._load())

    def __repr__(self):
        loaded = object.__getattribute__(self, "_module") is not None
        return f"<deferred module {object.__getattribute__(self, '_name')!r} ({'imported' if loaded else 'not yet imported'})>"


def deferred_module(name: str):
    """A stand-in for the module ``name`` that imports it on the first attribute access.

    Parameters
    ----------
    name : str
        An absolute module name, e.g. ``"numpy"``.

    Returns
    -------
    object
        Attribute access (``np.float64``, ``getattr(np, "exp", None)``) behaves as on the module;
        it is not a :class:`types.ModuleType` (``is`` comparisons with the module are false).
    """
    return _DeferredModule(name)
