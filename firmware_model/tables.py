"""Lookup tables of the firmware, built once from the configuration: tanh, sine/cosine, CRC-32.

All tables are plain lists of ints (``const int32_t[]`` / ``uint32_t[]`` in C), filled in
the constructor; the lookups use only ``firmware_model.fixed`` integer arithmetic.

- ``TanhTable``: tanh on [0, 8) in 1024 segments of 2**-7, entries Q1.30, linear
  interpolation, odd symmetry, constant beyond |x| >= 8; input Q(31-P).P (P =
  ``preact_frac_bits``), output Q30 or Q15 (round half up, +1.0 clamps to 32767).
- ``dtanh_q15``: tanh' from the output, ``1 - y**2``, computed (not tabled).
- ``TrigTable``: sine over one revolution in 1024 segments, entries Q1.30 plus a guard
  entry, indexed by a 32-bit phase (Q32 revolutions) computed from encoder counts.
- ``Crc32``: the reflected CRC-32 of zlib/Ethernet (poly 0xEDB88320) with a 256-entry table.
``tanh_error_lsb``/``trig_error_lsb`` measure the tables against float math for the report.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from firmware_model.fixed import (
    Q15_ONE,
    FixedGain,
    UINT32_MASK,
    make_gain,
    mod_floor,
    mul_gain,
    rshift_round,
    sat16,
)

TABLE_FRAC_BITS = 30
"""Fractional bits of the tanh and sine table entries (Q1.30 in int32)."""

TANH_SEGMENT_LOG2 = 7
"""tanh segments are 2**-7 wide (interpolation error <= max|tanh''| h**2 / 8 = 0.19 LSB Q15)."""

TANH_SEGMENTS = 1024
"""Segments covering [0, 8); |x| >= 8 returns tanh(8), which rounds to 1.0 in Q15."""

SINE_SEGMENTS_LOG2 = 10
"""The sine table has 2**10 segments per revolution (interpolation error 0.15 LSB Q15)."""

PHASE_BITS = 32
"""Phase is an unsigned 32-bit fraction of a revolution."""


class TableError(NamedTuple):
    """Error of a table against float math over every input tested, in LSB of Q15.

    max_lsb, rms_lsb: against the real value ``f * 32768`` (includes the 0.5 LSB of any
    Q15 rounding and the 1 LSB of +1.0 clamped to 32767).
    max_vs_rounded_lsb: against the best Q15 value ``clip(floor(f * 32768 + 0.5))``.
    """

    max_lsb: float
    rms_lsb: float
    max_vs_rounded_lsb: int
    inputs: int


class TanhTable:
    """tanh(x) for x in Q(31-P).P; ``values_q30[i] = round(tanh(i / 128) * 2**30)``, i = 0..1024."""

    __slots__ = ("preact_frac_bits", "frac_shift", "frac_mask", "limit", "values_q30")

    def __init__(self, preact_frac_bits: int) -> None:
        if not TANH_SEGMENT_LOG2 + 1 <= preact_frac_bits <= 27:
            raise ValueError(
                f"preact_frac_bits = {preact_frac_bits} is out of range; allowed {TANH_SEGMENT_LOG2 + 1} <= preact_frac_bits <= 27"
            )
        self.preact_frac_bits = preact_frac_bits
        self.frac_shift = preact_frac_bits - TANH_SEGMENT_LOG2
        self.frac_mask = (1 << self.frac_shift) - 1
        self.limit = TANH_SEGMENTS << self.frac_shift
        scale = 2.0**TABLE_FRAC_BITS
        self.values_q30 = [math.floor(math.tanh(i / 2.0**TANH_SEGMENT_LOG2) * scale + 0.5) for i in range(TANH_SEGMENTS + 1)]

    def q30(self, x: int) -> int:
        """tanh of the int32 pre-activation ``x`` (Q.P) in Q1.30, in [-tanh(8), tanh(8)] * 2**30."""
        t = self.values_q30
        if x >= self.limit:
            return t[TANH_SEGMENTS]
        if x <= -self.limit:
            return -t[TANH_SEGMENTS]
        ax = -x if x < 0 else x
        i = ax >> self.frac_shift
        y = t[i] + rshift_round((t[i + 1] - t[i]) * (ax & self.frac_mask), self.frac_shift)
        return -y if x < 0 else y

    def q15(self, x: int) -> int:
        """tanh of ``x`` (Q.P) in Q15: ``floor(tanh_q30 / 2**15 + 0.5)``, +1.0 clamped to 32767."""
        return sat16(rshift_round(self.q30(x), TABLE_FRAC_BITS - 15), None)


def dtanh_q15(y_q15: int) -> int:
    """tanh' from the output: ``1 - y**2`` rounded to Q1.15, in [0, 32768] (int32 in C: 1.0 fits)."""
    return rshift_round((1 << 30) - y_q15 * y_q15, 15)


class TrigTable:
    """sin/cos of an encoder angle; ``values_q30[i] = round(sin(2 pi i / 1024) * 2**30)``, i = 0..1024.

    counts_per_rev: encoder counts per revolution N. The phase of ``counts`` is
    ``mul_gain(counts mod N, phase_gain)`` = round((counts mod N) * 2**32 / N), exact
    when N is a power of two.
    """

    __slots__ = ("counts_per_rev", "phase_gain", "frac_shift", "frac_mask", "values_q30")

    def __init__(self, counts_per_rev: int) -> None:
        if not 4 <= counts_per_rev <= 2**24:
            raise ValueError(f"counts_per_rev = {counts_per_rev} is out of range; allowed 4 <= counts_per_rev <= {2**24}")
        self.counts_per_rev = counts_per_rev
        self.phase_gain: FixedGain = make_gain(2.0**PHASE_BITS / counts_per_rev, 0, 0, counts_per_rev, "phase per count")
        self.frac_shift = PHASE_BITS - SINE_SEGMENTS_LOG2
        self.frac_mask = (1 << self.frac_shift) - 1
        n = 1 << SINE_SEGMENTS_LOG2
        scale = 2.0**TABLE_FRAC_BITS
        self.values_q30 = [math.floor(math.sin(2.0 * math.pi * i / n) * scale + 0.5) for i in range(n + 1)]

    def phase(self, counts: int) -> int:
        """Unsigned 32-bit phase (Q32 revolutions) of an encoder position in counts."""
        return mul_gain(mod_floor(counts, self.counts_per_rev), self.phase_gain) & UINT32_MASK

    def sin_phase_q30(self, phase: int) -> int:
        """sin(2 pi phase / 2**32) in Q1.30 by linear interpolation."""
        t = self.values_q30
        i = phase >> self.frac_shift
        return t[i] + rshift_round((t[i + 1] - t[i]) * (phase & self.frac_mask), self.frac_shift)

    def sin_q15(self, counts: int) -> int:
        """sin of the encoder angle in Q15 (+1.0 clamped to 32767)."""
        return sat16(rshift_round(self.sin_phase_q30(self.phase(counts)), TABLE_FRAC_BITS - 15), None)

    def cos_q15(self, counts: int) -> int:
        """cos of the encoder angle in Q15 (+1.0 clamped to 32767): sine a quarter turn ahead."""
        phase = (self.phase(counts) + (1 << (PHASE_BITS - 2))) & UINT32_MASK
        return sat16(rshift_round(self.sin_phase_q30(phase), TABLE_FRAC_BITS - 15), None)


class Crc32:
    """CRC-32 (reflected, poly 0xEDB88320, init and final xor 0xFFFFFFFF — as zlib) with a 256-entry table."""

    POLY = 0xEDB88320
    __slots__ = ("table",)

    def __init__(self) -> None:
        table = []
        for n in range(256):
            c = n
            for _ in range(8):
                c = (c >> 1) ^ self.POLY if c & 1 else c >> 1
            table.append(c)
        self.table = table

    def update_u32(self, crc: int, word: int) -> int:
        """Feed the low 32 bits of ``word`` as 4 little-endian bytes (xor in, then 4 table steps)."""
        t = self.table
        crc ^= word & UINT32_MASK
        crc = t[crc & 0xFF] ^ (crc >> 8)
        crc = t[crc & 0xFF] ^ (crc >> 8)
        crc = t[crc & 0xFF] ^ (crc >> 8)
        return t[crc & 0xFF] ^ (crc >> 8)

    def update_words32(self, crc: int, words: list[int]) -> int:
        """Feed each int32 of ``words`` as 4 little-endian two's-complement bytes."""
        for w in words:
            crc = self.update_u32(crc, w)
        return crc

    def update_words64(self, crc: int, words: list[int]) -> int:
        """Feed each int64 of ``words`` as 8 little-endian two's-complement bytes (low word first)."""
        for w in words:
            crc = self.update_u32(self.update_u32(crc, w), w >> 32)
        return crc


CRC32_INIT = 0xFFFFFFFF
"""Start value of a CRC-32; the finished CRC is ``crc ^ CRC32_INIT``."""


def _error(got_q15: list[int], exact: list[float]) -> TableError:
    errors = [g - f * Q15_ONE for g, f in zip(got_q15, exact)]
    rounded = [sat16(math.floor(f * Q15_ONE + 0.5), None) for f in exact]
    return TableError(
        max(abs(e) for e in errors),
        math.sqrt(sum(e * e for e in errors) / len(errors)),
        max(abs(g - r) for g, r in zip(got_q15, rounded)),
        len(errors),
    )


def tanh_error_lsb(table: TanhTable) -> TableError:
    """``TanhTable.q15`` against ``math.tanh`` over every representable input in [-8, 8] (Q.P).

    Outside that range the output is constant and tanh moves towards it, so the error there
    is below the error at |x| = 8. Takes about a second for P = 16 (2**20 inputs).
    """
    scale = 2.0**table.preact_frac_bits
    inputs = range(-table.limit, table.limit + 1)
    return _error([table.q15(x) for x in inputs], [math.tanh(x / scale) for x in inputs])


def trig_error_lsb(table: TrigTable) -> tuple[TableError, TableError]:
    """(sin, cos) of ``TrigTable`` against ``math.sin``/``math.cos`` over every count of one revolution."""
    n = table.counts_per_rev
    angles = [2.0 * math.pi * m / n for m in range(n)]
    return (
        _error([table.sin_q15(m) for m in range(n)], [math.sin(a) for a in angles]),
        _error([table.cos_q15(m) for m in range(n)], [math.cos(a) for a in angles]),
    )
