"""The kernel's reference table filled in chunks equals one evaluation over the whole horizon, bit for bit.

``dtctl.sim.kernel._reference_table`` calls ``reference_values`` on ``REFERENCE_CHUNK`` samples at a
time (issue 13 item 6: a 10,000,000-step run no longer builds 610 MB of temporaries).  The loop reads
the table, so any change of a bit would change a trajectory: the comparison is on the bit patterns
(``view(np.int64)``), not with a tolerance.  No kernel is compiled here.
"""

from __future__ import annotations

import numpy as np
import pytest

from dtctl.sim import kernel as K
from dtctl.sim.reference import CombinedReference, Reference, Segment, SineComponent

# the shipped families: ch3-partial's two sines, a quintic move with holds (ch2, flexlink), steps, and the
# flexlink quintic + steps combination with a scale (Figures 4.10-4.13)
SINES = Reference("sines", 0.01, terms=(SineComponent(0.3, 2 * np.pi / 0.3), SineComponent(0.3, 2 * np.pi / 0.05, 0.25)))
QUINTIC = Reference("quintic", 0.01, segments=(Segment(0.5), Segment(2.0, 1.0), Segment(1.0), Segment(1.5, -0.4)))
STEPS = Reference("steps", 0.01, segments=(Segment(0.3, 0.03), Segment(0.3, -0.03), Segment(0.4)))
COMBINED = CombinedReference(QUINTIC, (STEPS,), 1.8)
LENGTH = 1003  # a prime horizon: no chunk size below divides it


def _one_shot(reference_values, B, length):
    """The former table: one call over every sample (what the chunks must reproduce)."""
    values = np.asarray(reference_values(np.arange(length)), dtype=np.float64)
    return np.array(values[:1] if B > 1 and values.strides[0] == 0 else values, order="C")


def _shared(reference, B):
    """What ``reference_function`` returns when the runs share a period: one row, broadcast."""
    return lambda k: np.broadcast_to(reference.values(np.asarray(k)), (B, len(k)))


def _per_run(references):
    """What ``reference_function`` returns for runs with different periods: one row each."""
    return lambda k: np.stack([r.values(np.asarray(k)) for r in references])


def _same_bits(a, b):
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


@pytest.mark.parametrize("reference", [SINES, QUINTIC, STEPS, COMBINED], ids=["sines", "quintic", "steps", "combined"])
@pytest.mark.parametrize("chunk", [1, 7, 64, 1000, LENGTH - 1, LENGTH, 4096])
def test_chunked_table_is_the_one_shot_table_bit_for_bit(reference, chunk):
    for B in (1, 3):
        values = _shared(reference, B)
        table, rows = K._reference_table(values, B, LENGTH, chunk)
        expected = _one_shot(values, B, LENGTH)
        assert _same_bits(table, expected)
        # a shared reference is stored once, every run reads row 0
        assert table.shape == (1, LENGTH) and rows.tolist() == [0] * B
        assert table.flags.c_contiguous and table.flags.writeable


@pytest.mark.parametrize("chunk", [1, 10, 333, LENGTH, 1 << 16])
def test_per_run_references_keep_one_row_each(chunk):
    # three runs at three sampling periods (a T sweep): the quintic's breakpoints fall at other samples
    references = [Reference("quintic", T, segments=QUINTIC.segments) for T in (0.01, 0.0075, 0.013)]
    values = _per_run(references)
    table, rows = K._reference_table(values, 3, LENGTH, chunk)
    assert _same_bits(table, _one_shot(values, 3, LENGTH))
    assert rows.tolist() == [0, 1, 2]
    # the rows differ (else the test would not tell a shared table from a per-run one)
    assert not np.array_equal(table[0], table[1])


def test_default_chunk_and_a_horizon_over_several_chunks(monkeypatch):
    monkeypatch.setattr(K, "REFERENCE_CHUNK", 100)
    calls = []

    def values(k):
        calls.append(len(k))
        return _shared(SINES, 2)(k)

    table, _ = K._reference_table(values, 2, LENGTH)
    assert calls == [100] * 10 + [3]  # bounded calls: the temporaries never span the horizon
    assert _same_bits(table, _one_shot(_shared(SINES, 2), 2, LENGTH))


def test_a_later_chunk_with_rows_per_run_expands_the_shared_table():
    # a reference_values that broadcasts its first chunk only (not what dtctl builds, but allowed)
    def values(k):
        row = QUINTIC.values(np.asarray(k))
        if k[0] == 0:
            return np.broadcast_to(row, (2, len(k)))
        return np.stack([row, 2.0 * row])

    table, rows = K._reference_table(values, 2, LENGTH, 100)
    row = QUINTIC.values(np.arange(LENGTH))
    assert rows.tolist() == [0, 1]
    assert _same_bits(table[0], row)
    assert _same_bits(table[1, :100], row[:100]) and _same_bits(table[1, 100:], 2.0 * row[100:])


def test_wrong_shape_and_chunk_are_errors():
    with pytest.raises(ValueError, match=r"shape \(2, 100\) for samples 0..99"):
        K._reference_table(lambda k: np.zeros((1, len(k))), 2, LENGTH, 100)
    with pytest.raises(ValueError, match="chunk must be >= 1"):
        K._reference_table(_shared(SINES, 1), 1, LENGTH, 0)
