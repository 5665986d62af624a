"""Shared test material: generated case families, independent oracles, machine-independent comparisons.

Importable by the tests and by the benchmarks (``benchmarks/``); nothing here
is used by dtctl itself.  ``families`` needs ``hypothesis`` (the ``dev`` extra)
for its strategies; its plain builders do not.
"""

from dtctl.testing.spectra import assert_same_spectrum

__all__ = ["assert_same_spectrum"]
