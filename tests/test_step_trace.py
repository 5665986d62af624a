"""The traced numpy backend (dtctl.sim.step.trace) against the plain numpy binding: bit for bit.

Both run the one definition of each step function.  The traced program groups the
binding's scalar operations (same ufunc, same operand dtypes, same constants) into
stacked numpy calls, so every element must be the same IEEE result: the comparison
is on the bytes (``tobytes``), NaN payloads and signed zeros included, with no
tolerance.  The data are random draws (seeded), so a wrong index or operand shows
as a difference in most elements; the mutation tests show that one perturbed
emitted operation, or one wrong gather index, fails the comparison.
"""

from __future__ import annotations

import numpy as np
import pytest

from dtctl.sim.step import STEP_FUNCTIONS, estimators, law, numpy_backend, traced_numpy_backend
from dtctl.sim.step.trace import NotTraceable, TracedFunction, trace

SHAPES = [(4, 4), (1, 1), (1, 3), (3, 1), (2, 3)]
"""(p, r): the ch3 regressor (4, 4), the scalar RLS (1, 1), flexlink's r = 2-like tall and wide cases."""

DTYPES = [np.float64, np.float32]


def _same_bits(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _rls_args(p, r, batch, dtype, seed, nan=False):
    rng = np.random.default_rng(seed)
    theta = rng.normal(size=(p, batch))
    A = rng.normal(size=(p, p, batch))
    P = np.einsum("ikb,jkb->ijb", A, A) + np.eye(p)[:, :, None]
    psi = rng.normal(size=(r * p, batch))
    Y = rng.normal(size=(r, batch))
    W = rng.normal(size=(r, r))
    R = W @ W.T + np.eye(r)
    active = rng.random(batch) > 0.3
    active[0] = True
    if batch > 1:
        active[1] = False
    if nan and batch > 2:
        psi[:, 1] = np.nan  # an inactive run's data may be NaN
        Y[0, 2] = np.nan  # and an active run's NaN propagates alike
    cast = [np.asarray(a, dtype=dtype) for a in (theta, P, psi, Y, R)]
    work = [np.empty((p, r, batch), dtype), np.empty((r, r, batch), dtype), np.empty((r, 1 + p, batch), dtype)]
    return [*cast, p, r, *work, active]


def _copy(args):
    return [a.copy() if isinstance(a, np.ndarray) else a for a in args]


def _compare(name, args, dtype):
    """Run the plain binding and the traced program on copies; return both argument lists and results."""
    plain = getattr(numpy_backend(None, dtype), name)
    traced = getattr(traced_numpy_backend(None, dtype, names=(name,)), name)
    a, b = _copy(args), _copy(args)
    with np.errstate(all="ignore"):
        expected = plain(*a)
        got = traced(*b)
    assert traced.program(tuple(args)) is not None  # the traced program ran, not the fallback
    return a, b, expected, got, traced


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("p, r", SHAPES)
def test_rls_update_traced_equals_binding_bit_for_bit(p, r, dtype):
    for batch, nan in ((1, False), (5, True)):
        args = _rls_args(p, r, batch, dtype, seed=10 * p + r, nan=nan)
        a, b, _, _, traced = _compare("rls_update", args, dtype)
        assert traced.program(tuple(args)) is not None  # traced, not the fallback
        for x, y in zip(a, b):
            if isinstance(x, np.ndarray):
                assert _same_bits(x, y)
        if batch > 1:  # the inactive run kept theta and P bit for bit (its data were NaN)
            assert _same_bits(b[0][:, 1], args[0][:, 1]) and _same_bits(b[1][:, :, 1], args[1][:, :, 1])


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("r", [1, 2, 4])
def test_spd_solve_traced_equals_binding_and_solves(r, dtype):
    rng = np.random.default_rng(r)
    batch, c = 3, 5
    A = rng.normal(size=(r, r, batch))
    S = (np.einsum("ikb,jkb->ijb", A, A) + 2 * np.eye(r)[:, :, None]).astype(dtype)
    M = rng.normal(size=(r, c, batch)).astype(dtype)
    a, b, _, _, _ = _compare("spd_solve", [S, M, r, c], dtype)
    assert _same_bits(a[0], b[0]) and _same_bits(a[1], b[1])
    # and it is a solve (an independent check: numpy's LAPACK solve, to the dtype's rounding x cond)
    for k in range(batch):
        expected = np.linalg.solve(S[:, :, k].astype(float), M[:, :, k].astype(float))
        tolerance = 1e-3 if dtype == np.float32 else 1e-10  # cond(S) < 1e2 here; eps 1.2e-7 / 2.2e-16
        assert np.allclose(b[1][:, :, k], expected, rtol=tolerance, atol=tolerance)


@pytest.mark.parametrize("dtype", DTYPES)
def test_rls_options_and_projection_traced_equal_binding(dtype):
    F = np.dtype(dtype).type
    rng = np.random.default_rng(7)
    for p in (1, 3):
        batch = 4
        P = (rng.normal(size=(p, p, batch)) ** 2).astype(dtype)
        P0 = np.broadcast_to(np.eye(p, dtype=dtype)[:, :, None], (p, p, batch)).copy()
        active = np.array([True, False, True, True])
        for reset in (F(0.0), F(1e3)):  # never reset, and reset (trace below 1e3)
            args = [P, P0, F(0.97), reset, p, active]
            a, b, _, _, _ = _compare("rls_options", args, dtype)
            assert _same_bits(a[0], b[0])
        theta = rng.normal(size=(p, batch)).astype(dtype)
        psi = rng.normal(size=(p, batch)).astype(dtype)
        psi[:, 1] = np.nan
        y = rng.normal(size=batch).astype(dtype)
        for gain, offset in ((F(0.5), F(1.0)), (0.5, 1.0)):  # numpy scalars and Python floats (NEP 50 promotion)
            a, b, _, _, traced = _compare("projection_update", [theta, psi, y, gain, offset, p, active], dtype)
            assert traced.program((theta, psi, y, gain, offset, p, active)) is not None
            assert _same_bits(a[0], b[0])


@pytest.mark.parametrize("dtype", DTYPES)
def test_law_arithmetic_traced_equals_binding(dtype):
    """The law's model-free parts: v_hat (eq 2.14), the PD law, and the guards' metrics."""
    rng = np.random.default_rng(3)
    batch = 6
    for g in (1, 3):
        xi = rng.normal(size=(g, batch)).astype(dtype)
        ym = rng.normal(size=(g + 1, batch)).astype(dtype)
        alpha = rng.normal(size=g).astype(dtype)  # shared by the runs
        _, _, expected, got, _ = _compare("external_input", [xi, ym, alpha, g], dtype)
        assert _same_bits(np.asarray(expected), np.asarray(got))
    e, e_prev = rng.normal(size=batch).astype(dtype), rng.normal(size=batch).astype(dtype)
    kp, kd, period = (np.asarray(rng.uniform(0.5, 2.0, size=batch), dtype=dtype) for _ in range(3))
    _, _, expected, got, _ = _compare("pd_law", [e, e_prev, kp, kd, period], dtype)
    assert _same_bits(expected, got)
    x = rng.normal(size=(3, batch))
    x[1, 2], x[0, 4] = np.inf, 5.0
    u = rng.normal(size=batch)
    _, _, expected, got, _ = _compare("within_bound", [x, 3, u, 2.0], np.float64)
    assert _same_bits(expected, got) and not got[2] and not got[4]


def test_a_perturbed_emitted_operation_fails_the_comparison():
    """One multiply made an add, or two gather indices swapped: the traced RLS no longer equals the binding."""
    args = _rls_args(4, 4, 3, np.float64, seed=1)
    program, source = trace(estimators.rls_update, STEP_FUNCTIONS, tuple(args), np.float64)
    expected = _copy(args)
    numpy_backend(None).rls_update(*expected)

    def run(mutated_source):
        space = dict(program.__globals__)
        exec(compile(mutated_source, "<mutated>", "exec"), space)  # noqa: S102 - the test's own perturbation
        got = _copy(args)
        with np.errstate(all="ignore"):
            space["traced_rls_update"](*got)
        return got

    assert all(_same_bits(x, y) for x, y in zip(expected, run(source)) if isinstance(x, np.ndarray))
    assert "np.multiply(" in source
    mutated = run(source.replace("np.multiply(", "np.add(", 1))
    assert not _same_bits(expected[1], mutated[1])  # P differs
    index = next(name for name in program.__globals__ if name.startswith("_i") and len(program.__globals__[name]) > 2
                 and len(set(program.__globals__[name].tolist())) > 1 and f"[{name}]" in source)
    original = program.__globals__[index].copy()
    swapped = original.copy()
    first, second = 0, int(np.flatnonzero(original != original[0])[0])
    swapped[[first, second]] = swapped[[second, first]]
    program.__globals__[index][:] = swapped
    try:
        got = _copy(args)
        with np.errstate(all="ignore"):
            program(*got)
        assert not all(_same_bits(x, y) for x, y in zip(expected, got) if isinstance(x, np.ndarray))
    finally:
        program.__globals__[index][:] = original


def test_untraceable_and_aliased_calls_fall_back_to_the_binding():
    """A Python branch on a traced value, a model function, or aliased arguments: the plain binding runs."""
    def branchy(x, out):  # a step function that branches on data: not in the restricted style
        if x[0] > 0.0:
            out[0] = x[0]
        return None

    x = np.array([[1.0, -1.0]])
    with pytest.raises(NotTraceable):
        trace(branchy, [branchy], (x, np.empty((1, 2))), np.float64)
    backend = traced_numpy_backend(None, names=("rls_update", "projection_update"))
    function = TracedFunction(numpy_backend(None).linearizing_input, law.linearizing_input, STEP_FUNCTIONS, np.float64)
    args = (np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3)), np.zeros(2), np.zeros(3), 2, True,
            np.empty((2, 3)), np.empty((2, 3)), np.zeros((1, 3), bool))
    assert function.program(args) is None  # it calls model_xi: not traced
    theta = np.ones((2, 3))
    call = (theta, theta, np.zeros(3), np.float64(0.5), np.float64(1.0), 2, np.ones(3, bool))  # psi is theta
    assert backend.projection_update.specialize(*call) is backend.projection_update.plain
    expected = _copy(call)
    expected[1] = expected[0]
    numpy_backend(None).projection_update(*expected)
    backend.projection_update(*call)
    assert _same_bits(expected[0], theta)


def test_programs_are_kept_per_signature_in_the_callers_dict():
    programs = {}
    backend = traced_numpy_backend(None, np.float64, programs, names=("rls_update",))
    for batch in (1, 1, 4):
        args = _rls_args(2, 2, batch, np.float64, seed=batch)
        backend.rls_update(*args)
    store = programs[("rls_update", "float64")]
    assert len(store) == 2  # B = 1 and B = 4: one trace each, the repeat reused
    import threading

    worker = threading.Thread(target=backend.rls_update, args=_rls_args(2, 2, 4, np.float64, seed=4))
    worker.start()
    worker.join()
    assert len(store) == 3  # another thread gets its own program (its own buffers)
    again = traced_numpy_backend(None, np.float64, programs, names=("rls_update",))
    assert again.rls_update.programs is store


@pytest.mark.parametrize("dtype", DTYPES)
def test_regressor_lowpass_traced_equals_binding(dtype):
    rng = np.random.default_rng(11)
    r, p, batch = 2, 3, 4
    Y, psi = rng.normal(size=(r, batch)).astype(dtype), rng.normal(size=(r * p, batch)).astype(dtype)
    first, second = (rng.normal(size=(r + r * p, batch)).astype(dtype) for _ in range(2))
    args = [Y, psi, first, second, np.dtype(dtype).type(np.exp(-0.3)), r, r * p]
    a, b, _, _, _ = _compare("regressor_lowpass", args, dtype)
    assert all(_same_bits(x, y) for x, y in zip(a[:4], b[:4]))
    assert not _same_bits(b[0], Y)  # it did filter
