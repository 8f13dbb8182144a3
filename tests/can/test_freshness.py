"""SecOC freshness values (``hil.can.freshness``): truncation, reconstruction on receipt, the sender's counter.

The reconstruction is checked against a brute-force search over the candidates (the smallest FV above
the last authenticated one whose low bits match), not against values written down by hand.
"""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.can.freshness import FV_MAX, WIRE_BITS, FreshnessCounter, check_fv, reconstruct, truncate


def _smallest_above(last: int | None, lsb: int, bits: int) -> int:
    """Independent reference: walk up from ``last + 1`` (or 0) to the first value with those low bits."""
    value = 0 if last is None else last + 1
    while value & ((1 << bits) - 1) != lsb:
        value += 1
    return value


@given(last=st.one_of(st.none(), st.integers(0, 1 << 40)), lsb=st.integers(0, (1 << 6) - 1))
def test_reconstruct_is_the_smallest_matching_value_above_the_last(last, lsb):
    assert reconstruct(last, lsb, bits=6) == _smallest_above(last, lsb, 6)


@given(last=st.integers(0, 1 << 48), lost=st.integers(0, (1 << WIRE_BITS) - 2))
def test_a_sender_ahead_by_fewer_than_the_wire_modulus_is_rebuilt_exactly(last, lost):
    sent = last + 1 + lost
    assert reconstruct(last, truncate(sent)) == sent


def test_a_replayed_value_rebuilds_above_the_one_it_was_made_with():
    original = 1000
    rebuilt = reconstruct(original, truncate(original))
    assert rebuilt == original + (1 << WIRE_BITS)


def test_truncate_keeps_the_low_bits():
    assert truncate(0x1234_5678_9ABC) == 0x9ABC
    assert truncate(0xFF, bits=4) == 0xF


@pytest.mark.parametrize("bad", [-1, FV_MAX + 1, 1.0, True, "1"])
def test_check_fv_refuses_values_outside_64_bits_naming_the_range(bad):
    with pytest.raises(ValueError, match=r"out of range; allowed 0 <= freshness value <= 2\*\*64 - 1"):
        check_fv(bad)


def test_reconstruct_refuses_wire_bits_out_of_range():
    with pytest.raises(ValueError, match="lsb"):
        reconstruct(0, 1 << WIRE_BITS)


def test_counter_counts_from_one_and_refuses_to_wrap():
    counter = FreshnessCounter()
    assert [counter.next() for _ in range(3)] == [1, 2, 3]
    last = FreshnessCounter(FV_MAX - 1)
    assert last.next() == FV_MAX
    with pytest.raises(OverflowError, match="new key"):
        last.next()
