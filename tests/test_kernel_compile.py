"""What a kernel's loop compiles (issue 13 items 3 and 7; docs/speed.md, "What a loop's compilation costs").

A loop made without an observer model carries its observer's calls under a closure constant
that numba prunes before typing: none of the observer's step functions is compiled, while
everything the loop does run is; nor are the observer's per-run arrays (the compiled loop's
types; the test-bed loop's IR after numba's pruning).  An affine loop binds no Newton model
(``y_ahead``), and an observer loop only its model's tangent step.  Cost: one in-memory
compilation of a one-state loop (about 5 CPU s) and a stub; nothing is timed.
"""

from __future__ import annotations

import numpy as np
import pytest

from dtctl.testing.small_cases import TANH_ONE_STATE_TEMPLATE

ONE_STATE = TANH_ONE_STATE_TEMPLATE.format(gain=1, steps=60)
"""x(k+1) = theta1 tanh(x) + u with RLS: a one-state loop, cheap to compile."""

OBSERVER_CODE = ("observer_sample", "observer_update", "observer_correct", "kalman_update", "luenberger_update", "observer_predict",
                 "rk4_tangent_step", "map_tangent_step", "covariance_predict")
"""The observer's step functions (dtctl/sim/step/observers.py) the loop reaches only through an observer."""

LOOP_CODE = ("linearizing_input", "estimator_step", "rls_update", "spd_solve", "discrete_step", "output_metrics", "within_bound")
"""What every adaptive loop calls: compiled (the control that the check above can fail)."""


OBSERVER_ARRAYS = ("z_pred", "P_pred", "z_post", "P_post", "y_o", "innovation", "HP", "So", "Kt", "IKH", "Aw", "KR", "JP", "J",
                   "xo", "xo_next", "phi", "gam", "ps", "Dw", "gs", "Ew", "rows")
"""The observer's per-run state and workspaces in the loops (dtctl/sim/kernel.py, dtctl/sim/testbed_kernel.py)."""

LOOP_ARRAYS = ("xp", "x", "theta", "P", "seen", "seen_prev", "xl", "lp_first", "psi_flat", "named")
"""Per-run arrays every loop uses (the control: present in the compiled loop's types)."""


@pytest.fixture(scope="module")
def one_state(tmp_path_factory):
    """The one-state case's kernel compiled in memory (no disk cache) and one adaptive run on it."""
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model
    from dtctl.sim.kernel import compile_kernel, run_batch_compiled
    from dtctl.sim.scenario import build_run, reference_function

    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("DTCTL_NO_DISK_CACHE", "1")  # the in-memory dispatchers are the ones the loop calls (and keep their types)
        path = tmp_path_factory.mktemp("onestate") / "onestate.yaml"
        path.write_text(ONE_STATE)
        case = load_case(path)
        analysis = analyze(case)
        compiled = compile_model(analysis)
        kernel = compile_kernel(analysis, compiled)
        spec = build_run(case, analysis, compiled, "adaptive")
        result = run_batch_compiled(spec, kernel, reference_function(case, spec))
    return case, compiled, kernel, spec, result


def _variables(typemap) -> set:
    """The user-level variable names of a numba function's typemap (SSA versions ``x.1`` folded, temporaries dropped)."""
    return {name.split(".")[0] for name in typemap if not name.startswith("$")}


def test_a_loop_without_an_observer_compiles_none_of_its_code(one_state):
    from dtctl.sim.engine import run_batch
    from dtctl.sim.scenario import reference_function

    case, compiled, kernel, spec, result = one_state

    assert list(kernel._bindings) == [None]  # one binding: the loop without an observer model
    _, step = kernel._bindings[None]
    compiled_names = {name for name in OBSERVER_CODE + LOOP_CODE if getattr(step, name).signatures}
    assert compiled_names.isdisjoint(OBSERVER_CODE), sorted(compiled_names & set(OBSERVER_CODE))
    assert set(LOOP_CODE) <= compiled_names, sorted(set(LOOP_CODE) - compiled_names)

    # the run is the numpy engine's: same verdict, and the trajectories agree to the tanh ulps the
    # two engines may differ by (module docstring of dtctl.sim.kernel: about 1 ulp per evaluation,
    # amplified over 60 samples of a contracting loop; 1e-9 is far above that and far below any
    # real disagreement, the reference's amplitude being 0.5)
    reference = run_batch(spec, compiled, reference_function(case, spec))
    np.testing.assert_array_equal(result.stable, reference.stable)
    np.testing.assert_allclose(result.trajectories.u, reference.trajectories.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.trajectories.theta, reference.trajectories.theta, rtol=0, atol=1e-9)


def test_a_loop_without_an_observer_allocates_none_of_its_arrays(one_state):
    # the observer's ~25 arrays per run (np.empty / np.zeros / np.eye of each shape) sit under the
    # pruned `if observed:` too: the compiled loop's types name none of them, and the arrays the
    # loop does use are there
    _case, _compiled, kernel, _spec, _result = one_state
    loop = kernel._loops["serial"]
    (signature,) = loop.signatures
    variables = _variables(loop.overloads[signature].type_annotation.typemap)
    assert variables.isdisjoint(OBSERVER_ARRAYS), sorted(variables & set(OBSERVER_ARRAYS))
    assert set(LOOP_ARRAYS) <= variables, sorted(set(LOOP_ARRAYS) - variables)


def test_an_affine_loop_binds_no_newton_model(one_state):
    # linearizing_input compiles both of its branches; with an affine law (the loop's closure
    # constant) the Newton branch's model_y_ahead is bound to the NaN filler, not the printed
    # y(k+g): the case's y_ahead is not compiled, its law (A, B) is
    _case, _compiled, kernel, _spec, _result = one_state
    assert kernel.affine
    functions, _ = kernel._bindings[None]
    bound = functions["y_ahead"].py_func.dtctl_source
    assert "np.nan" in bound and "_dtx[" not in bound and bound != kernel.sources["y_ahead"]
    assert "_dtx[" in kernel.sources["y_ahead"]  # the printed function is still there (Kernel.sources)
    assert functions["law"].signatures and functions["law"].py_func.dtctl_source == kernel.sources["law"]


def _pruned_names(loop) -> set:
    """The variable and attribute names left in a loop's numba IR after numba's dead-branch pruning (no typing, no LLVM)."""
    from numba.core import compiler, ir, types
    from numba.core.analysis import dead_branch_prune

    function_ir = compiler.run_frontend(loop.py_func)
    dead_branch_prune(function_ir, [types.unknown] * function_ir.arg_count)  # the closure constant `observed` prunes
    names = set()
    for block in function_ir.blocks.values():
        for statement in block.body:
            if isinstance(statement, ir.Assign):
                names.add(statement.target.name.split(".")[0])
                if isinstance(statement.value, ir.Expr) and statement.value.op == "getattr":
                    names.add("." + statement.value.attr)
    return names


def test_the_testbed_loop_without_an_observer_allocates_none_of_its_arrays(one_state, monkeypatch):
    # The test-bed's loop (float32 board) as numba's untyped pipeline leaves it: without an observer
    # none of the observer's arrays nor np.eye(...).astype(F); with one, all of them (the control).
    # Checked on the IR: compiling the test-bed loop in memory would cost 8-10 CPU s.
    import numba

    from dtctl.sim import testbed_kernel
    from dtctl.sim.codegen import generate_functions

    monkeypatch.setenv("DTCTL_NO_DISK_CACHE", "1")  # the loop is made, never called: nothing is compiled
    case, compiled, kernel, _spec, _result = one_state
    from dtctl.analysis import analyze

    functions = {name: numba.njit(f.function) for name, f in generate_functions(analyze(case), compiled, np.float32).items()}
    shape = (kernel.n, kernel.g, kernel.p, kernel.r, kernel.q, kernel.affine, np.float32)
    plain = _pruned_names(testbed_kernel._make_loop(functions, functions, *shape, observed=False))
    observed = _pruned_names(testbed_kernel._make_loop(functions, functions, *shape, observed=True))
    assert plain.isdisjoint(OBSERVER_ARRAYS + (".eye", ".astype")), sorted(plain & set(OBSERVER_ARRAYS + (".eye", ".astype")))
    assert set(OBSERVER_ARRAYS + (".eye", ".astype")) <= observed
    assert {"x", "seen", "seen_prev", "xl", "theta", "P", "lp_first"} <= plain


def test_an_observer_loop_binds_only_its_models_tangent_step():
    # observer_predict calls rk4_tangent_step (zoh model) or map_tangent_step (map model); the model
    # is part of the loop's key, so the other is bound to a stub that raises: a map model's loop
    # never compiles the RK4 tangent recursion, and a stub reached by mistake fails loudly
    import inspect

    from dtctl.sim.kernel import unused_prediction
    from dtctl.sim.step import numba_backend, observers

    assert unused_prediction("map") == ("rk4_tangent_step", "tangent_stage")
    assert unused_prediction("zoh") == ("map_tangent_step",)
    step = numba_backend({}, {"error_model": "numpy"}, absent=unused_prediction("map"))
    assert step.observer_predict.py_func.__globals__["rk4_tangent_step"] is step.rk4_tangent_step  # what the prediction calls
    assert "model_tangent" in inspect.getsource(step.map_tangent_step.py_func)  # the taken branch: the one definition
    assert "raise ValueError" in step.rk4_tangent_step.py_func.dtctl_source
    parameters = len(inspect.signature(observers.rk4_tangent_step).parameters)
    with pytest.raises(ValueError, match="rk4_tangent_step is not bound in this loop"):
        step.rk4_tangent_step(*[0] * parameters)
