"""Fixed-point primitives of the firmware: saturation, wide multiply-accumulate, rounding shifts.

This is the only module that knows how to round, shift and saturate; the C port
(``firmware_model/c/``) mirrors it function for function with the same names. Integer
semantics are those of C99 on a two's-complement MCU compiled with GCC:

- ``int16``/``int32``/``int64`` ranges as in ``<stdint.h>``; every narrowing store goes
  through ``sat16``/``sat32``/``sat_abs`` and is counted in a ``SatCounter``.
- Products of two int32 values are formed in int64 (``(int64_t)a * b``; |a*b| <= 2**62, so
  they never overflow); accumulation uses ``mac64``/``add64_sat``, which saturate at the int64
  limits instead of wrapping.
- ``x >> s`` on a negative signed value is an arithmetic shift (floor division by 2**s),
  which is what GCC documents for signed ``>>`` and what ARM's ASR does. Python's ``>>``
  on ``int`` is floor division too, so the two agree bit for bit.
- Rounding right shifts are round-half-up: ``(x + 2**(s-1)) >> s`` (ties go towards +inf,
  so -2.5 -> -2 and 2.5 -> 3). ``rshift_round`` computes it without forming the sum.

Build-time helpers (``to_fixed``, ``make_gain``) turn config floats into integers with
range checks; they run in constructors, never in ``step()``. ``to_float`` is for telemetry.
"""

from __future__ import annotations

import math
from typing import NamedTuple

INT16_MIN = -(2**15)
INT16_MAX = 2**15 - 1
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
UINT32_MASK = 2**32 - 1

Q15_ONE = 2**15
"""1.0 in Q15: ``q15 = round(fraction * Q15_ONE)``; not representable in int16 (outputs clamp to 32767)."""

GAIN_MANTISSA_MAX = INT32_MAX
"""|mantissa| of a ``FixedGain``: it is an int32 in C."""

GAIN_PRODUCT_LOG2 = 62
"""|x * mantissa| < 2**62 for every input a gain is built for, so the product fits int64."""


class SatCounter:
    """Counts saturating stores (a C ``uint32_t`` passed by pointer); ``count`` saturates at 2**32 - 1."""

    __slots__ = ("count",)

    def __init__(self) -> None:
        self.count = 0

    def hit(self) -> None:
        """Count one saturation."""
        if self.count < UINT32_MASK:
            self.count += 1


def sat16(x: int, sat: SatCounter | None) -> int:
    """``x`` clamped to [-32768, 32767]; a clamp is counted in ``sat`` (None: not counted)."""
    if x > INT16_MAX:
        if sat is not None:
            sat.hit()
        return INT16_MAX
    if x < INT16_MIN:
        if sat is not None:
            sat.hit()
        return INT16_MIN
    return x


def sat32(x: int, sat: SatCounter | None) -> int:
    """``x`` clamped to [-2**31, 2**31 - 1]; a clamp is counted in ``sat`` (None: not counted)."""
    if x > INT32_MAX:
        if sat is not None:
            sat.hit()
        return INT32_MAX
    if x < INT32_MIN:
        if sat is not None:
            sat.hit()
        return INT32_MIN
    return x


def sat_abs(x: int, limit: int, sat: SatCounter | None) -> int:
    """``x`` clamped to [-limit, limit] (int64, ``0 < limit < 2**63``); a clamp is counted."""
    if x > limit:
        if sat is not None:
            sat.hit()
        return limit
    if x < -limit:
        if sat is not None:
            sat.hit()
        return -limit
    return x


def add64_sat(a: int, b: int, sat: SatCounter | None) -> int:
    """``a + b`` for int64 operands, saturated to the int64 range (C: ``__builtin_add_overflow``)."""
    r = a + b
    if r > INT64_MAX:
        if sat is not None:
            sat.hit()
        return INT64_MAX
    if r < INT64_MIN:
        if sat is not None:
            sat.hit()
        return INT64_MIN
    return r


def mac64(acc: int, a: int, b: int, sat: SatCounter | None) -> int:
    """``acc + a*b``: int32 x int32 product in int64 (exact), saturating int64 accumulate."""
    return add64_sat(acc, a * b, sat)


def rshift_round(x: int, shift: int) -> int:
    """Round-half-up arithmetic right shift: ``floor((x + 2**(shift-1)) / 2**shift)`` (int64).

    Computed as ``(x >> shift) + ((x >> (shift - 1)) & 1)`` — the same value, but the
    rounding constant is never added, so it cannot overflow near the int64 limits.
    shift: 0..62; 0 returns ``x`` unchanged.
    """
    if shift == 0:
        return x
    return (x >> shift) + ((x >> (shift - 1)) & 1)


class FixedGain(NamedTuple):
    """A constant multiplier: ``y = rshift_round(x * mant, shift)`` (C: ``{int32_t mant; uint8_t shift;}``).

    Built by ``make_gain`` for one input format, output format and input bound.
    """

    mant: int
    shift: int


def mul_gain(x: int, gain: FixedGain) -> int:
    """``x`` times a build-time constant, rounded half up; int64 result (saturate before storing)."""
    return rshift_round(x * gain.mant, gain.shift)


def wrap_signed(x: int, bits: int) -> int:
    """``x`` wrapped into the two's-complement range of ``bits`` bits, [-2**(bits-1), 2**(bits-1)).

    ``((x + 2**(bits-1)) mod 2**bits) - 2**(bits-1)`` for an int64 ``x``, ``bits`` 2..62 (C: in
    uint64 arithmetic, where wrapping is defined). Used where a quantity lives on a circle of
    2**bits LSB (the observer's position in int32 encoder counts), never as a silent saturation.
    """
    half = 1 << (bits - 1)
    return ((x + half) & ((1 << bits) - 1)) - half


def mod_floor(a: int, n: int) -> int:
    """``a mod n`` in [0, n) for ``n > 0`` (C: ``r = a % n; if (r < 0) r += n;``)."""
    return a % n


def to_fixed(value: float, frac_bits: int, low: int, high: int, name: str) -> int:
    """Build time: ``floor(value * 2**frac_bits + 0.5)``; ``ValueError`` unless in [low, high]."""
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is not finite")
    q = math.floor(value * 2.0**frac_bits + 0.5)
    if not low <= q <= high:
        raise ValueError(
            f"{name} = {value!r} is out of range for Q.{frac_bits}; allowed "
            f"{low / 2.0**frac_bits} <= {name} <= {high / 2.0**frac_bits}"
        )
    return q


def to_float(x: int, frac_bits: int) -> float:
    """Telemetry only: the real value of ``x`` with ``frac_bits`` fractional bits."""
    return x / 2.0**frac_bits


def make_gain(value: float, in_frac_bits: int, out_frac_bits: int, in_abs_max: int, name: str) -> FixedGain:
    """Build time: the most precise ``FixedGain`` for ``value`` on inputs with ``|x| <= in_abs_max``.

    The mantissa carries k fractional bits, k as large as allowed by |mant| <= 2**31 - 1,
    |mant| * in_abs_max <= 2**62 and shift = in_frac_bits + k - out_frac_bits <= 62; the
    relative error of the constant is then at most 2**-(bits of mant). ``ValueError``
    (naming ``name``) if the constant is too large for the formats (shift would be < 0).
    """
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is not finite")
    if value == 0.0:
        return FixedGain(0, 0)
    k = min(62 - in_frac_bits + out_frac_bits, 62)
    while k >= out_frac_bits - in_frac_bits:
        mant = math.floor(value * 2.0**k + 0.5)
        if mant == 0:
            raise ValueError(f"{name} = {value!r} is too small to represent as a gain from Q.{in_frac_bits} to Q.{out_frac_bits}")
        if abs(mant) <= GAIN_MANTISSA_MAX and abs(mant) * in_abs_max <= 2**GAIN_PRODUCT_LOG2:
            return FixedGain(mant, in_frac_bits + k - out_frac_bits)
        k -= 1
    raise ValueError(
        f"{name} = {value!r} is too large for a gain from Q.{in_frac_bits} to Q.{out_frac_bits} "
        f"on inputs up to {in_abs_max}"
    )
