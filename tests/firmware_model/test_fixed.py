"""Fixed-point primitives against exact integer expectations (hand-worked and Fraction references)."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.fixed import (
    INT16_MAX,
    INT16_MIN,
    INT32_MAX,
    INT32_MIN,
    INT64_MAX,
    INT64_MIN,
    UINT32_MASK,
    FixedGain,
    SatCounter,
    add64_sat,
    mac64,
    make_gain,
    mod_floor,
    mul_gain,
    rshift_round,
    sat16,
    sat32,
    sat_abs,
    to_fixed,
    to_float,
    wrap_signed,
)

int64s = st.integers(INT64_MIN, INT64_MAX)


def round_half_up(x: Fraction) -> int:
    """Independent reference: floor(x + 1/2) on exact rationals."""
    return math.floor(x + Fraction(1, 2))


@pytest.mark.parametrize(
    ("x", "shift", "expected"),
    [
        (5, 1, 3),     # 2.5 -> 3 (tie up)
        (-5, 1, -2),   # -2.5 -> -2 (tie towards +inf)
        (-6, 1, -3),
        (-7, 1, -3),   # -3.5 -> -3
        (7, 2, 2),     # 1.75 -> 2
        (-7, 2, -2),   # -1.75 -> -2
        (6, 2, 2),     # 1.5 -> 2
        (-6, 2, -1),   # -1.5 -> -1
        (-1, 1, 0),    # -0.5 -> 0
        (-1, 2, 0),    # -0.25 -> 0
        (-3, 2, -1),   # -0.75 -> -1
        (12345, 0, 12345),
        (INT64_MAX, 1, 2**62),  # (x + 1) would overflow int64; the result does not
        (INT64_MIN, 1, -(2**62)),
        (INT64_MAX, 62, 2),     # 1.99999... -> 2
    ],
)
def test_rshift_round_hand_worked(x: int, shift: int, expected: int) -> None:
    assert rshift_round(x, shift) == expected


@given(int64s, st.integers(1, 62))
def test_rshift_round_is_add_half_then_arithmetic_shift(x: int, shift: int) -> None:
    assert rshift_round(x, shift) == round_half_up(Fraction(x, 2**shift))
    assert rshift_round(x, shift) == (x + (1 << (shift - 1))) >> shift


def test_python_shift_is_arithmetic_like_gcc_signed() -> None:
    # GCC/ARM ASR: -1 >> 1 == -1, -3 >> 1 == -2 (floor, not truncation towards zero)
    assert (-1 >> 1, -3 >> 1, -(2**31) >> 31) == (-1, -2, -1)


def test_sat16_both_ends_and_counts() -> None:
    sat = SatCounter()
    assert [sat16(v, sat) for v in (32767, 32768, -32768, -32769, 0, 10**12, -(10**12))] == [
        INT16_MAX, INT16_MAX, INT16_MIN, INT16_MIN, 0, INT16_MAX, INT16_MIN,
    ]
    assert sat.count == 4
    assert sat16(40000, None) == INT16_MAX


def test_sat32_both_ends_and_counts() -> None:
    sat = SatCounter()
    assert [sat32(v, sat) for v in (2**31 - 1, 2**31, -(2**31), -(2**31) - 1)] == [INT32_MAX, INT32_MAX, INT32_MIN, INT32_MIN]
    assert sat.count == 2


def test_sat_abs_symmetric_limit() -> None:
    sat = SatCounter()
    assert [sat_abs(v, 100, sat) for v in (100, 101, -100, -101)] == [100, 100, -100, -100]
    assert sat.count == 2


def test_add64_and_mac64_saturate_instead_of_wrapping() -> None:
    sat = SatCounter()
    assert add64_sat(INT64_MAX - 1, 1, sat) == INT64_MAX and sat.count == 0
    assert add64_sat(INT64_MAX - 1, 2, sat) == INT64_MAX and sat.count == 1
    assert mac64(INT64_MAX - 6, 2, 3, sat) == INT64_MAX  # exactly reaches the limit, no clamp
    count = sat.count
    assert mac64(INT64_MAX - 5, 2, 3, sat) == INT64_MAX and sat.count == count + 1
    assert mac64(INT64_MIN + 5, -2, 3, sat) == INT64_MIN and sat.count == count + 2
    # the worst int32 x int32 product is exact
    assert mac64(0, INT32_MIN, INT32_MIN, sat) == 2**62


def test_sat_counter_saturates_at_uint32_max() -> None:
    sat = SatCounter()
    sat.count = UINT32_MASK - 1
    sat.hit()
    sat.hit()
    assert sat.count == UINT32_MASK


def test_to_fixed_rounds_half_up_and_checks_range() -> None:
    assert to_fixed(2.5, 0, -10, 10, "v") == 3
    assert to_fixed(-2.5, 0, -10, 10, "v") == -2
    assert to_fixed(0.1, 15, -32768, 32767, "v") == 3277  # 3276.8 -> 3277
    assert to_fixed(-1.0, 15, -32768, 32767, "v") == -32768
    with pytest.raises(ValueError, match="gain_x"):
        to_fixed(1.0, 15, -32768, 32767, "gain_x")
    with pytest.raises(ValueError, match="not finite"):
        to_fixed(math.nan, 15, -32768, 32767, "v")
    assert to_float(-3, 1) == -1.5


def test_make_gain_power_of_two_is_exact() -> None:
    g = make_gain(2.0**-10, 20, 40, 2**31, "lr")
    # y = x * 2**-10 moved from Q20 to Q40: exactly x * 2**10
    for x in (1, -1, 12345, INT32_MIN):
        assert mul_gain(x, g) == x * 2**10


@given(st.floats(1e-9, 1e6), st.integers(0, 24), st.integers(0, 40))
def test_make_gain_precision_and_product_bound(value: float, fin: int, fout: int) -> None:
    try:
        g = make_gain(value, fin, fout, 2**31, "c")
    except ValueError:
        # only a constant whose smallest allowed mantissa (shift 0) overflows int32 is refused
        assert value * 2.0 ** (fout - fin) > 2**30
        return
    assert abs(g.mant) <= INT32_MAX and abs(g.mant) * 2**31 <= 2**62 and 0 <= g.shift <= 62
    represented = Fraction(g.mant, 2**g.shift) * 2**fin / 2**fout
    # relative error of the constant: half an LSB of a mantissa of at least 2**29 unless the shift cap binds
    assert abs(represented - Fraction(value)) <= Fraction(value) * Fraction(1, 2**28) or g.shift == 62


def test_make_gain_rejects_unrepresentable_constants() -> None:
    with pytest.raises(ValueError, match="q . c2b"):
        make_gain(1e12, 20, 20, 2**31, "q * c2b")
    with pytest.raises(ValueError, match="tiny"):
        make_gain(1e-30, 0, 0, 2**31, "tiny")


@given(st.integers(INT32_MIN, INT32_MAX), st.floats(-1e3, 1e3).filter(lambda v: abs(v) > 1e-6))
def test_mul_gain_rounds_like_the_exact_product(x: int, value: float) -> None:
    g = make_gain(value, 20, 15, 2**31, "c")
    assert mul_gain(x, g) == round_half_up(Fraction(x * g.mant, 2**g.shift))
    exact = Fraction(x) * Fraction(value) / 2**5
    assert abs(mul_gain(x, g) - exact) <= Fraction(1, 2) + abs(exact) * Fraction(1, 2**28)


def test_mod_floor_is_c_mod_with_fixup() -> None:
    assert [mod_floor(a, 16384) for a in (0, 1, -1, 16384, -16385, 2**31 - 1)] == [0, 1, 16383, 0, 16383, (2**31 - 1) % 16384]
    assert isinstance(FixedGain(1, 2), tuple)


def test_wrap_signed_is_twos_complement_wrapping() -> None:
    assert [wrap_signed(x, 8) for x in (0, 127, 128, -128, -129, 255, 256, -1)] == [0, 127, -128, -128, 127, -1, 0, -1]
    top = 2**47
    assert wrap_signed(top, 48) == -top and wrap_signed(-top - 1, 48) == top - 1
    # an int32 encoder count in Q16 that runs over INT32_MAX: the difference stays the true +5 counts
    assert wrap_signed((-(2**31) + 2) * 2**16 - (2**31 - 3) * 2**16, 48) == 5 * 2**16
