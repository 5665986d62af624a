"""dtctl: analysis and adaptive control of nonlinear discrete-time systems.

The library is usable without the command line::

    from dtctl import load_case, analyze
    case = load_case("cases/ch3-partial.yaml")
    result = analyze(case)
    print(result.to_dict()["relative_degree"])
"""

__version__ = "0.1.0"

__all__ = ["__version__", "load_case", "analyze"]


def __getattr__(name):
    # Lazy imports keep `import dtctl` cheap (sympy is loaded only when used).
    if name == "load_case":
        from dtctl.case.loader import load_case

        return load_case
    if name == "analyze":
        from dtctl.analysis import analyze

        return analyze
    raise AttributeError(f"module 'dtctl' has no attribute {name!r}")
