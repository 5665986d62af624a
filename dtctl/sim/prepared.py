"""A prepared case: the case, its analysis and compiled functions, and what is built from them on first use.

The only cache of the simulation layer, owned by its caller::

    prepared = PreparedCase.from_case(load_case("cases/flexlink.yaml"))
    result = prepared.simulate("fig4.5", engine="numba")   # the kernel is compiled here, once
    again = prepared.simulate("fig4.4", engine="numba")    # and reused

The kernel and the plant models of ``plant_case`` scenarios are kept in the
compiled model (``compiled.built``), so they live exactly as long as the
prepared case; no module keeps any.  A process pool's workers each prepare
the cases they are given once.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PreparedCase"]


@dataclass(frozen=True)
class PreparedCase:
    """A case ready to simulate.

    Attributes
    ----------
    case : dtctl.case.loader.Case
    analysis : dtctl.analysis.AnalysisResult
    compiled : dtctl.numeric.compile.CompiledModel or None
        None when the case has no relative degree (nothing to simulate).
    """

    case: object
    analysis: object
    compiled: object

    @classmethod
    def from_case(cls, case) -> "PreparedCase":
        """Analyze and compile a loaded case (the symbolic work, once).

        Parameters
        ----------
        case : dtctl.case.loader.Case

        Returns
        -------
        PreparedCase
        """
        from dtctl.analysis import analyze
        from dtctl.numeric.compile import compile_model

        analysis = analyze(case)
        return cls(case, analysis, compile_model(analysis) if analysis.form is not None else None)

    @property
    def kernel_built(self) -> bool:
        """Whether the compiled kernel exists already (no JIT is started)."""
        return self.compiled is not None and "kernel" in self.compiled.built

    def kernel(self, parallel: bool = False):
        """The compiled (numba) kernel, built on first use.

        Parameters
        ----------
        parallel : bool
            Also compile the multi-threaded loop.

        Returns
        -------
        dtctl.sim.kernel.Kernel
        """
        from dtctl.sim.kernel import compile_kernel

        return compile_kernel(self.analysis, self.compiled, parallel=parallel)

    def simulate(self, name: str, **options):
        """Run scenario ``name`` once (:func:`dtctl.sim.scenario.simulate` with this case's compiled model).

        Parameters
        ----------
        name : str
        **options
            ``plant``, ``progress``, ``engine``.

        Returns
        -------
        dtctl.sim.scenario.ScenarioResult
        """
        from dtctl.sim.scenario import simulate

        return simulate(self.case, self.analysis, name, compiled=self.compiled, **options)
