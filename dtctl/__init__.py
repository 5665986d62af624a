"""dtctl: analysis and adaptive control of nonlinear discrete-time systems.

The library is usable without the command line::

    from dtctl import load_case, analyze, simulate
    case = load_case("cases/ch3-partial.yaml")
    result = analyze(case)
    print(result.to_dict()["relative_degree"])
    run = simulate(case, "adaptive", analysis=result)
    print(run.run_dict()["max_error"])

Every name below is imported on first use (module ``__getattr__``), so that
``import dtctl`` and ``dtctl --help`` stay cheap.
"""

__version__ = "0.1.0"

_LAZY = {
    "load_case": ("dtctl.case.loader", "load_case"),
    "analyze": ("dtctl.analysis", "analyze"),
    "simulate": ("dtctl.api", "simulate"),
    "sweep": ("dtctl.sweep", None),  # the package, callable as dtctl.api.sweep
    "to_dataframe": ("dtctl.results", "to_dataframe"),
    "to_response": ("dtctl.results", "to_response"),
    "linearize": ("dtctl.control", "linearize"),
    "nlsys": ("dtctl.control", "nlsys"),
    "from_control": ("dtctl.control", "from_control"),
    "CaseError": ("dtctl.errors", "CaseError"),
    "AnalysisError": ("dtctl.errors", "AnalysisError"),
}
"""Public name -> (module, attribute), imported when first asked for."""

__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    # PEP 562: resolve the public names lazily and cache them in the module.
    try:
        module_name, attribute = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'dtctl' has no attribute {name!r}") from None
    import importlib

    module = importlib.import_module(module_name)
    value = module if attribute is None else getattr(module, attribute)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
