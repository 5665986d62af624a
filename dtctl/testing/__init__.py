"""Shared test material: generated case families, independent oracles, machine-independent comparisons.

Importable by the tests and by the benchmarks (``benchmarks/``); nothing here
is used by dtctl itself.  ``families`` needs ``hypothesis`` (the ``dev`` extra)
for its strategies; its plain builders do not.
"""
