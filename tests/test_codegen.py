"""C code generation: the transpiler, the model functions printed as C, compilation with warnings as errors.

Each compiled library is built once per session (cached by content); the
comparisons are against independent Python evaluations of the same
functions (numpy's lambdified model, the Python bodies of the numba kernel's
estimators), bit for bit where the operations and their order are the same.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from dtctl.codegen.build import CompileError, compile_shared, compiler, install_numpy_hooks
from dtctl.codegen.cprint import model_functions
from dtctl.codegen.generate import _PRELUDE, _math_block
from dtctl.codegen.transpile import Scope, TranspileError, c_literal, transpile_function

CASES = Path(__file__).resolve().parents[1] / "cases"

pytestmark = pytest.mark.skipif(not __import__("shutil").which("cc"), reason="no C compiler")


def _unit(sources, dtype, wrappers=""):
    precision = "float32" if np.dtype(dtype) == np.float32 else "float64"
    header = ("#define DT_FLOAT32 1\n" if precision == "float32" else "") + _PRELUDE
    return "#include \"unit.h\"\n" + _math_block(precision) + "\n".join(sources) + "\n" + wrappers, header


def _pointer(array):
    return array.ctypes.data_as(ctypes.c_void_p)


# --- literals --------------------------------------------------------------------------------


def test_literals_are_the_values_numpy_rounds_to():
    # float32(0.1) is 0x1.99999ap-4; printed in hexadecimal the compiler cannot round it again
    assert c_literal(0.1, "real", np.float32) == "(0x1.99999a0000000p-4f)"
    assert float.fromhex(c_literal(0.1, "real", np.float32)[1:-2]) == float(np.float32(0.1))
    assert float.fromhex(c_literal(1 / 3, "double")) == 1 / 3
    assert c_literal(-2.5, "double") == "(-0x1.4000000000000p+1)"
    assert c_literal(3, "long") == "3L"


# --- the transpiler --------------------------------------------------------------------------


def _axpy_sum(a: "real[N]", b: "real[N]", c: "real") -> "real":
    """A small function in the step style (select, a loop, a local array)."""
    tmp = empty(cfg.N)  # noqa: F821 - the step language's allocator
    total = F(0.0)  # noqa: F821
    for i in range(cfg.N):
        tmp[i] = select(a[i] > F(0.0), a[i] * c + b[i], b[i] - tanh(a[i]))  # noqa: F821
        total = total + tmp[i]
    return total


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_transpiled_function_matches_python_arithmetic(dtype):
    scope = Scope(constants={"N": ("long", 5)}, dtype=dtype)
    fn = transpile_function(_axpy_sum, scope)
    wrapper = f"{'float' if dtype == np.float32 else 'double'} entry(const dt_real *a, const dt_real *b, dt_real c) {{ return {fn.c_name}(a, b, c); }}\n"
    source, header = _unit(["#define DT_N 5L", fn.source], dtype, wrapper)
    lib = ctypes.CDLL(str(compile_shared(source, header, "unit", defines=("DT_SIL_HOOKS",))))
    install_numpy_hooks(lib, dtype)
    real = ctypes.c_float if dtype == np.float32 else ctypes.c_double
    lib.entry.restype = real
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.standard_normal(5).astype(dtype)
        b = rng.standard_normal(5).astype(dtype)
        c = dtype(rng.standard_normal())
        # the same operations in numpy scalars of the dtype, in the same order
        expected = dtype(0.0)
        for i in range(5):
            expected = expected + (a[i] * c + b[i] if a[i] > 0 else b[i] - np.tanh(np.array([a[i]]))[0])
        got = lib.entry(_pointer(a), _pointer(b), real(c))
        assert np.asarray(got, dtype=dtype) == expected


def test_step_estimators_transpile_and_agree():
    """The one definition's rls_update and projection_update (dtctl.sim.step), in C and in plain Python scalars."""
    step = pytest.importorskip("dtctl.sim.step")
    from dtctl.codegen.generate import COMPONENTS
    from dtctl.sim.step import estimators
    from dtctl.sim.step.lang import bind, numba_namespace

    p, r = 3, 2
    scope = Scope(constants={"P": ("long", p), "R": ("long", r), "C1": ("long", 1 + p)}, dtype=np.float64)
    solve = transpile_function(estimators.spd_solve, scope, signature=COMPONENTS["spd_solve"])
    rls = transpile_function(estimators.rls_update, scope, signature=COMPONENTS["rls_update"])
    proj = transpile_function(estimators.projection_update, scope, signature=COMPONENTS["projection_update"])
    wrappers = (f"void rls(dt_real *t, dt_real *P, const dt_real *s, const dt_real *Y, const dt_real *R, dt_real *Pp, dt_real *S, dt_real *M) {{ {rls.c_name}(t, P, s, Y, R, {p}L, {r}L, Pp, S, M, 1L); }}\n"
                f"void proj(dt_real *t, const dt_real *s, dt_real y) {{ {proj.c_name}(t, s, y, 1.2, 0.5, {p}L, 1L); }}\n")
    source, header = _unit([solve.source, rls.source, proj.source], np.float64, wrappers)
    lib = ctypes.CDLL(str(compile_shared(source, header, "unit")))
    space = {k: v for k, v in numba_namespace().items() if k not in ("select", "both", "either", "negate")}
    space.update(select=lambda c, a, b: a if c else b, both=lambda a, b: a and b, either=lambda a, b: a or b, negate=lambda a: not a)
    python = bind(step.STEP_FUNCTIONS, space)
    rng = np.random.default_rng(4)
    for _ in range(10):
        theta = rng.standard_normal(p)
        A = rng.standard_normal((p, p))
        P = A @ A.T + np.eye(p)
        psi = rng.standard_normal(r * p)
        Y = rng.standard_normal(r)
        R = np.array([[1.0, 0.2], [0.2, 2.0]])
        t1, P1 = theta.copy(), P.copy()
        python.rls_update(t1, P1, psi, Y, R, p, r, np.zeros((p, r)), np.zeros((r, r)), np.zeros((r, 1 + p)), True)
        t2, P2 = theta.copy(), P.copy()
        lib.rls(_pointer(t2), _pointer(P2), _pointer(psi), _pointer(Y), _pointer(R), *(_pointer(np.zeros(k)) for k in (p * r, r * r, r * (1 + p))))
        np.testing.assert_array_equal(t2, t1)  # the same operations in the same order: bit for bit
        np.testing.assert_array_equal(P2, P1)
        t1, t2 = theta.copy(), theta.copy()
        python.projection_update(t1, psi, 0.3, 1.2, 0.5, p, True)
        lib.proj(_pointer(t2), _pointer(psi), ctypes.c_double(0.3))
        np.testing.assert_array_equal(t2, t1)


def test_kernel_estimators_transpile_and_agree():
    """The numba kernel's _projection_in_place and _rls_in_place (stand-ins of the step functions) in C."""
    from dtctl.sim import kernel

    if not hasattr(kernel, "_rls_in_place"):
        pytest.skip("the kernel calls the one definition (test_step_estimators_transpile_and_agree)")

    p, r = 3, 2
    scope = Scope(constants={}, dtype=np.float64)
    proj = transpile_function(kernel._projection_in_place, scope, signature={"theta": f"real[{p}]", "psi": f"real[{p}]", "y": "real", "a": "real", "c": "real"})
    solve = transpile_function(kernel._solve_in_place, scope, signature={"S": f"real[{r},{r}]", "M": f"real[{r},{1 + p}]"})
    rls = transpile_function(kernel._rls_in_place, scope, signature={
        "theta": f"real[{p}]", "P": f"real[{p},{p}]", "psi": f"real[{r},{p}]", "Y": f"real[{r}]", "R": f"real[{r},{r}]",
        "P_psi": f"real[{p},{r}]", "S": f"real[{r},{r}]", "M": f"real[{r},{1 + p}]"})
    assert "_solve_in_place" in rls.calls
    wrappers = (f"void proj(dt_real *t, const dt_real *s, dt_real y, dt_real a, dt_real c) {{ {proj.c_name}(t, s, y, a, c); }}\n"
                f"void rls(dt_real *t, dt_real *P, const dt_real *s, const dt_real *Y, const dt_real *R, dt_real *Pp, dt_real *S, dt_real *M) {{ {rls.c_name}(t, P, s, Y, R, Pp, S, M); }}\n")
    source, header = _unit([proj.source, solve.source, rls.source], np.float64, wrappers)
    lib = ctypes.CDLL(str(compile_shared(source, header, "unit")))
    rng = np.random.default_rng(4)
    for _ in range(10):
        theta = rng.standard_normal(p)
        psi = rng.standard_normal(p)
        expected = theta.copy()
        kernel._projection_in_place.py_func(expected, psi, 0.3, 1.2, 0.5)
        got = theta.copy()
        lib.proj(_pointer(got), _pointer(psi), ctypes.c_double(0.3), ctypes.c_double(1.2), ctypes.c_double(0.5))
        np.testing.assert_array_equal(got, expected)  # same operations, same order: bit for bit
        A = rng.standard_normal((p, p))
        P = A @ A.T + np.eye(p)
        psi2 = rng.standard_normal((r, p))
        Y = rng.standard_normal(r)
        R = np.eye(r)
        work = [np.zeros((p, r)), np.zeros((r, r)), np.zeros((r, 1 + p))]
        t1, P1 = theta.copy(), P.copy()
        kernel._rls_in_place.py_func(t1, P1, psi2, Y, R, *work)
        t2, P2 = theta.copy(), P.copy()
        work2 = [np.zeros((p, r)), np.zeros((r, r)), np.zeros((r, 1 + p))]
        lib.rls(_pointer(t2), _pointer(P2), _pointer(psi2), _pointer(Y), _pointer(R), *(_pointer(w) for w in work2))
        np.testing.assert_array_equal(t2, t1)
        np.testing.assert_array_equal(P2, P1)


def _bad_tuple(x: "real[2]"):
    a, b = x[0], x[1]  # not a swap
    return a + b


def test_constructs_outside_the_step_language_are_refused():
    with pytest.raises(TranspileError, match="line"):
        transpile_function(_bad_tuple, Scope())


# --- model functions ---------------------------------------------------------------------------


@pytest.fixture(scope="session")
def analyzed():
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    out = {}
    for name in ("ch2-full", "ch3-partial", "ch5-io", "flexlink-testbed"):
        case = load_case(CASES / f"{name}.yaml")
        analysis = analyze(case)
        out[name] = (case, analysis, compile_model(analysis))
    return out


@pytest.mark.parametrize("name", ["ch2-full", "ch3-partial", "ch5-io", "flexlink-testbed"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_model_functions_equal_the_lambdified_ones_bit_for_bit(analyzed, name, dtype):
    """With numpy's elementary functions hooked in, the printed C computes what lambdify computes."""
    case, analysis, compiled = analyzed[name]
    functions = model_functions(analysis, compiled, dtype)
    wrappers = "".join(
        f"void call_{key}(const dt_real *x, dt_real u, const dt_real *xn, const dt_real *v, dt_real *out) {{ dt_model_{key}(x, u, xn, v, out); }}\n"
        for key in functions)
    source, header = _unit([f.source for f in functions.values()], dtype, wrappers)
    lib = ctypes.CDLL(str(compile_shared(source, header, "unit", defines=("DT_SIL_HOOKS",))))
    install_numpy_hooks(lib, dtype)
    real = ctypes.c_float if np.dtype(dtype) == np.float32 else ctypes.c_double
    rng = np.random.default_rng(5)
    n = compiled.n
    for _ in range(5):
        x = (0.5 * rng.standard_normal((1, n))).astype(dtype)
        xn = (0.5 * rng.standard_normal((1, n))).astype(dtype)
        u = (rng.standard_normal(1)).astype(dtype)
        values = (compiled.nominal_values[None, :] * (1 + 0.1 * rng.standard_normal(compiled.nominal_values.size))).astype(dtype)
        expected = {
            "output": compiled.functions["output"](*x.T, *values.T),
            "xi": compiled.functions["xi"](*x.T, *values.T),
            "y_ahead": compiled.functions["y_ahead"](*x.T, u, *values.T),
        }
        if "law" in functions:
            expected["law"] = compiled.functions["law"](*x.T, *values.T)
        if "map" in functions:
            expected["map"] = compiled.functions["map"](*x.T, u, *values.T)
        if "observation" in functions:
            expected["observation"] = compiled.functions["observation"](*x.T, u, *xn.T, *values.T)
            expected["regressor"] = compiled.functions["regressor"](*x.T, u, *xn.T, *values.T)
        for key, want in expected.items():
            got = np.zeros(functions[key].rows, dtype=dtype)
            getattr(lib, f"call_{key}")(_pointer(x[0].copy()), real(u[0]), _pointer(xn[0].copy()), _pointer(values[0].copy()), _pointer(got))
            np.testing.assert_array_equal(got, np.asarray(want[0], dtype=dtype), err_msg=f"{name} {key}")


def test_compile_errors_are_reported():
    compiler()
    with pytest.raises(CompileError, match="error"):
        compile_shared("int f(void) { return x; }\n", "", "broken")


def test_operation_counts_follow_the_printed_expressions(analyzed):
    _case, analysis, compiled = analyzed["flexlink-testbed"]
    law = model_functions(analysis, compiled, np.float64)["law"]
    # the law of the flexible link calls tanh once (the friction's tanh(50 x2) is one CSE temporary)
    assert law.operations["tanh"] == 1
    assert law.operations["div"] >= 1 and law.operations["mul"] > law.operations["div"]


def _shipped_configurations():
    """(case file, scenario) for each distinct controller/plant/estimator/board configuration of the shipped cases."""
    import yaml

    out = []
    for path in sorted(CASES.glob("*.yaml")):
        data = yaml.safe_load(path.read_text())
        if data.get("inputs"):  # several inputs: codegen refuses them (tests/test_codegen_sil.py)
            continue
        seen = set()
        for name, scenario in (data.get("scenarios") or {}).items():
            key = (scenario.get("controller"), scenario.get("plant"), json_key(scenario.get("testbed")), scenario.get("plant_case"), json_key(scenario.get("observer")))
            if key not in seen:
                seen.add(key)
                out.append((path, name))
    return out


def json_key(value):
    """A hashable form of a YAML value."""
    return __import__("json").dumps(value, sort_keys=True)


@pytest.fixture(scope="session")
def shipped():
    """path -> (case, analysis, compiled), analyzed once per session."""
    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case
    from dtctl.numeric.compile import compile_model

    cache = {}

    def get(path):
        if path not in cache:
            case = load_case(path)
            analysis = analyze(case)
            cache[path] = (case, analysis, compile_model(analysis))
        return cache[path]

    return get


@pytest.mark.parametrize(("path", "name"), _shipped_configurations(), ids=lambda v: getattr(v, "stem", v))
def test_every_shipped_configuration_compiles_with_warnings_as_errors(shipped, path, name):
    from dtctl.codegen.generate import generate_controller
    from dtctl.sim.scenario import build_run

    case, analysis, compiled = shipped(path)
    generated = generate_controller(case, analysis, compiled, build_run(case, analysis, compiled, name, record=False))
    library = compile_shared(generated.source, generated.header, generated.prefix)  # CFLAGS: -Werror -pedantic
    assert library.is_file()
    # no allocation, no library beyond <math.h>: the only include of the source is its header, the header's <math.h>
    includes = [line for line in (generated.source + generated.header).splitlines() if line.startswith("#include")]
    assert includes == [f'#include "{generated.prefix}.h"', "#include <math.h>"]
    assert "malloc" not in generated.source
    # every field of the structs documents its unit: /**< text [unit] */
    fields = [line for line in generated.header.splitlines() if line.startswith("    ") and line.rstrip().endswith(";  /**<") is False and "/**<" in line]
    assert fields and all(line.rstrip().endswith("] */") for line in fields)
