"""Engine choice (dtctl.sim.backend): numpy or the compiled kernel, and that both agree."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import analysis, loaded

from dtctl.numeric.compile import compile_model
from dtctl.sim import backend
from dtctl.sim.scenario import build_run, reference_function


@pytest.fixture(scope="module")
def ch3():
    case, result = loaded("ch3-partial"), analysis("ch3-partial")
    compiled = compile_model(result)
    return case, result, compiled


def test_choice_rules(ch3, monkeypatch):
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    case, result, compiled = ch3
    short = build_run(case, result, compiled, "adaptive", record=False)
    assert backend.choose_engine(short, compiled, "numpy") == "numpy"
    assert backend.choose_engine(short, compiled, "numba") == "numba"
    # a short discrete run is cheaper on numpy than the JIT (nothing compiled yet for this model)
    assert backend.estimated_numpy_seconds(short) < backend.AUTO_SECONDS
    assert backend.choose_engine(short, compiled, "auto") == "numpy"
    long = replace(short, steps=100_000)
    assert backend.choose_engine(long, compiled, "auto") == "numba"
    # plants the kernel does not cover fall back under auto and are refused under numba
    reference = replace(short, plant="zoh-reference")
    assert backend.choose_engine(reference, compiled, "auto") == "numpy"
    with pytest.raises(ValueError, match="numba engine covers"):
        backend.choose_engine(reference, compiled, "numba")
    with pytest.raises(ValueError, match="unknown engine"):
        backend.choose_engine(short, compiled, "fortran")


def test_both_engines_give_the_same_batch(ch3):
    case, result, compiled = ch3
    spec = build_run(case, result, compiled, "adaptive-30", batch=3, record=True)
    rng = np.random.default_rng(7)
    spec = replace(spec, x0=spec.x0 + rng.normal(scale=0.05, size=spec.x0.shape))
    ref = reference_function(case, spec)
    slow, used_slow = backend.run(spec, result, compiled, ref, engine="numpy")
    fast, used_fast = backend.run(spec, result, compiled, ref, engine="numba")
    assert (used_slow, used_fast) == ("numpy", "numba")
    # ch3 is polynomial: the same printed expressions give the same floating-point results
    # (tests/test_kernel.py); 1e-9 relative leaves room for a different RLS summation order.
    np.testing.assert_array_equal(slow.stable, fast.stable)
    np.testing.assert_allclose(fast.trajectories.x, slow.trajectories.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.estimation_error, slow.estimation_error, rtol=1e-9)
    # once the kernel exists for this model, auto uses it even for short runs
    assert backend.choose_engine(spec, compiled, "auto") == "numba"


def test_an_observer_run_is_judged_by_its_own_numpy_cost_and_jit(monkeypatch):
    """The numpy engine's estimate counts the observer's prediction (OBSERVER_COST), and ``auto`` compiles an
    observer loop (about twice a plain loop's JIT) only above OBSERVER_AUTO_SECONDS, nothing being cached."""
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    monkeypatch.setattr(backend, "loop_cached", lambda spec, compiled: False)  # other tests may have filled the cache
    case, result = loaded("ch3-output"), analysis("ch3-output")
    compiled = compile_model(result)
    ekf = build_run(case, result, compiled, "nominal-ekf", record=False)
    plain = build_run(case, result, compiled, "nominal", record=False)
    assert ekf.observer.observer.type == "ekf" and getattr(plain, "observer", None) is None
    ratio = backend.estimated_numpy_seconds(ekf) / backend.estimated_numpy_seconds(replace(ekf, observer=None))
    assert ratio == pytest.approx(backend.OBSERVER_COST["ekf"], rel=1e-12)
    assert backend.jit_bound(ekf) == backend.OBSERVER_AUTO_SECONDS > backend.jit_bound(plain) == backend.AUTO_SECONDS
    # horizons whose estimate lies between the two bounds: the plain run compiles, the EKF run stays on numpy ...
    middle = (backend.AUTO_SECONDS + backend.OBSERVER_AUTO_SECONDS) / 2
    steps_ekf = int(middle / backend.estimated_numpy_seconds(ekf) * ekf.steps)
    steps_plain = int(middle / backend.estimated_numpy_seconds(plain) * plain.steps)
    assert backend.choose_engine(replace(ekf, steps=steps_ekf), compiled, "auto") == "numpy"
    assert backend.choose_engine(replace(plain, steps=steps_plain), compiled, "auto") == "numba"
    # ... and twice as long, the EKF run compiles too; with its loop on disk a run over CACHED_LOAD_SECONDS takes it
    assert backend.choose_engine(replace(ekf, steps=2 * steps_ekf), compiled, "auto") == "numba"
    monkeypatch.setattr(backend, "loop_cached", lambda spec, compiled: True)
    assert backend.choose_engine(replace(ekf, steps=steps_ekf), compiled, "auto") == "numba"


def test_auto_counts_only_the_spec_s_own_loop_as_built(monkeypatch):
    """A case's kernel holds one loop per plant_case plant and observer model: once the plain loop is built, a
    short run of the plain loop takes it (nothing to compile), but a short observer run does not (its loop would
    be one more JIT of 20-40 s). No numba compilation here: the kernel's loops are placeholders."""
    monkeypatch.setenv("DTCTL_NO_C_LOOP", "1")  # the choice between numpy and numba; with the C loop: tests/test_codegen_loop.py
    import dtctl.sim.kernel as kernel_module

    case, result = loaded("ch3-output"), analysis("ch3-output")
    compiled = compile_model(result)
    plain = build_run(case, result, compiled, "nominal", record=False)
    observed = build_run(case, result, compiled, "adaptive-joint", record=False)
    model = observed.observer.model
    assert model is not None and backend.estimated_numpy_seconds(observed) < backend.OBSERVER_AUTO_SECONDS
    kernel = kernel_module.Kernel(n=compiled.n, g=compiled.g, p=len(compiled.unknown_index), r=compiled.regressor_rows,
                                  q=len(compiled.output_names), unknown_index=np.array(compiled.unknown_index), affine=True,
                                  has_rhs=False, sources={})
    compiled.built["kernel"] = kernel
    assert backend.choose_engine(plain, compiled, "auto") == "numpy"  # the kernel exists, its plain loop does not yet
    kernel._loops[kernel._key(False, None, None)] = object()
    assert kernel.has_loop() and not kernel.has_loop(observer_model=model)
    assert backend.choose_engine(plain, compiled, "auto") == "numba"
    assert backend.choose_engine(observed, compiled, "auto") == "numpy"  # its own loop is not built
    kernel._loops[kernel._key(False, None, model)] = object()
    assert backend.choose_engine(observed, compiled, "auto") == "numba"
