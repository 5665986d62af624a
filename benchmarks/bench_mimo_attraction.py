"""``analyze --attraction`` of the flexible two-link arm, against its analysis without it, in one run (issue 17).

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_mimo_attraction.py   # ~2 min on 2 loaded cores

* ``cases/mimo/arm2-flexible.yaml`` as shipped (T = 10 ms, outside its zero-dynamics frontier):
  ``analyze_mimo(case)`` (the baseline: relative degrees, decoupling, internal coordinates,
  symbolic zero dynamics) against ``analyze_mimo(case, attraction=True)`` for each map, which
  must be refused with the radius before the symbolic work (the ratio is the point: well below 1).
* The same case at T = 0.5 ms (inside): the map in (e, eta) (``mimo_loop_map``) and its certificate
  (``certify_mimo_loop``) for ``zero-dynamics`` and ``tracking``, against the baseline analysis
  (``zero_dynamics=False``, what the map needs).  Check: certified, no inside start whose W failed
  to decrease (printed with the extents).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

CASE = Path(__file__).resolve().parents[1] / "cases" / "mimo" / "arm2-flexible.yaml"


def _timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def main() -> None:
    from dtctl.case.loader import load_case
    from dtctl.errors import CaseError
    from dtctl.mimo_analysis import analyze_mimo
    from dtctl.numeric.attraction.mimo_certify import certify_mimo_loop
    from dtctl.numeric.attraction.mimo_loop import mimo_loop_map

    case = load_case(CASE)
    _, baseline = _timed(lambda: analyze_mimo(case))
    print(f"shipped (T = 10 ms): analyze {baseline:.2f} s")
    for kind in ("zero-dynamics", "tracking"):
        def refused(kind=kind):
            try:
                analyze_mimo(case, attraction=True, attraction_map=kind)
            except CaseError as exc:
                return str(exc)
            raise AssertionError(f"{kind}: not refused")

        message, seconds = _timed(refused)
        assert "spectral radius" in message, message
        print(f"  --attraction-map {kind}: refused in {seconds:.2f} s (ratio {seconds / baseline:.3f}): {message.splitlines()[-1][:90]}...")
    T = case.model.symbol("T")
    inside = dataclasses.replace(case, model=dataclasses.replace(case.model, values={**case.model.values, T: 0.0005}))
    analysis, base = _timed(lambda: analyze_mimo(inside, zero_dynamics=False))
    print(f"T = 0.5 ms: analyze (zero_dynamics=False) {base:.2f} s")
    for kind in ("zero-dynamics", "tracking"):
        loop, build = _timed(lambda kind=kind: mimo_loop_map(analysis.model, analysis.degree, analysis.decoupling, analysis.internal.eta,
                                                             analysis.tracking, kind))
        result, certify = _timed(lambda loop=loop: certify_mimo_loop(loop))
        assert result.certified and result.validation["inside_diverged"] == 0, result.solver_status
        extents = ", ".join(f"{name} {value:.2e}" for name, value in zip(result.coordinates, result.extent))
        print(f"  {kind}: map {build:.2f} s, certificate {certify:.2f} s (ratio {(build + certify) / base:.1f} to the analysis); {extents}")


if __name__ == "__main__":
    main()
