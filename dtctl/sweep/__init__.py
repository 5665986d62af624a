"""Sweeps: stability maps of a scenario over grids of values (``dtctl sweep``).

Layers, each a small module:

* :mod:`dtctl.sweep.grid` - grid axes (``start:stop:count`` or lists) and cells;
* :mod:`dtctl.sweep.axes` - what an axis name means (design symbol, truth,
  initial estimate, initial state, gain, reference scale) and its substitution
  into a :class:`dtctl.sim.engine.RunSpec`;
* :mod:`dtctl.sweep.plan` - the plain-data sweep definition sent to workers;
* :mod:`dtctl.sweep.spec` - sweep definition files (``sweeps/*.yaml``);
* :mod:`dtctl.sweep.worker` - the spawn-safe worker that runs a block of cells;
* :mod:`dtctl.sweep.runners` - serial, local processes, dask.distributed;
* :mod:`dtctl.sweep.store` - chunk files, the manifest and the result table;
* :mod:`dtctl.sweep.execute` - the sweep loop (resume, interrupt);
* :mod:`dtctl.sweep.boundary` - bisection refinement of stability frontiers;
* :mod:`dtctl.sweep.figures`, :mod:`dtctl.sweep.page` - heatmap SVG and HTML page;
* :mod:`dtctl.sweep.api` - the library entry point used by the CLI.
"""

# --- interop: `from dtctl import sweep` names both this package and the function
# dtctl.api.sweep; importing any dtctl.sweep.* module binds dtctl.sweep to this
# package, so the package itself is made callable and forwards to the function.
import sys as _sys
import types as _types


class _CallableSweepPackage(_types.ModuleType):
    """This package, callable as :func:`dtctl.api.sweep`."""

    def __call__(self, *args, **kwargs):
        from dtctl.api import sweep

        return sweep(*args, **kwargs)


_sys.modules[__name__].__class__ = _CallableSweepPackage
