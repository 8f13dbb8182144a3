"""Tables against numpy float math within their stated error; CRC-32 against zlib."""

from __future__ import annotations

import random
import struct
import zlib

import numpy as np
import pytest

from firmware_model.tables import (
    CRC32_INIT,
    Crc32,
    TanhTable,
    TrigTable,
    dtanh_q15,
    tanh_error_lsb,
    trig_error_lsb,
)


def test_tanh_exhaustive_error_within_one_lsb() -> None:
    err = tanh_error_lsb(TanhTable(16))
    assert err.inputs == 2 * (8 << 16) + 1
    assert err.max_lsb <= 1.0   # the 1 LSB is +1.0 clamped to 32767 near |x| = 8
    assert err.rms_lsb <= 0.45
    assert err.max_vs_rounded_lsb <= 1


def test_tanh_random_inputs_against_numpy() -> None:
    table = TanhTable(20)
    rng = np.random.default_rng(3)
    xs = rng.integers(-(12 << 20), 12 << 20, size=3000)
    got = np.array([table.q15(int(x)) for x in xs])
    ref = np.tanh(xs / 2.0**20) * 32768
    assert np.max(np.abs(got - ref)) <= 1.0
    got30 = np.array([table.q30(int(x)) for x in xs])
    assert np.max(np.abs(got30 / 2.0**30 - np.tanh(np.clip(xs / 2.0**20, -8, 8)))) <= 6e-6  # h^2/8 max|tanh''| = 5.9e-6


def test_tanh_odd_in_q30_and_round_half_up_in_q15() -> None:
    table = TanhTable(16)
    for x in (1, 1000, 65536, 300000, 8 << 16, 2**31 - 1):
        assert table.q30(-x) == -table.q30(x)
    assert table.q30(-(2**31)) == -table.q30(2**31 - 1)
    assert table.q15(0) == 0
    # tanh(8) * 32768 = 32767.99...: rounds to 32768, clamped to 32767; -32767.99 rounds to -32768
    assert table.q15(10 << 16) == 32767
    assert table.q15(-(10 << 16)) == -32768


def test_tanh_rejects_bad_format() -> None:
    with pytest.raises(ValueError, match="preact_frac_bits"):
        TanhTable(4)


@pytest.mark.parametrize(
    ("y", "expected"),
    [
        (0, 32768),            # 1 - 0
        (16384, 24576),        # 1 - 0.25
        (-16384, 24576),
        (32767, 2),            # (2**30 - 32767**2) / 2**15 = 65535 / 32768 = 1.99997 -> 2
        (-32768, 0),           # 1 - 1
        (23170, 16385),        # 23170**2 = 536848900; (2**30 - 536848900) / 32768 = 16384.67 -> 16385
    ],
)
def test_dtanh_hand_worked(y: int, expected: int) -> None:
    assert dtanh_q15(y) == expected


@pytest.mark.parametrize("counts_per_rev", [16384, 10000, 4096])
def test_trig_every_count_within_one_lsb(counts_per_rev: int) -> None:
    sin_err, cos_err = trig_error_lsb(TrigTable(counts_per_rev))
    for err in (sin_err, cos_err):
        assert err.inputs == counts_per_rev
        assert err.max_lsb <= 1.0   # 1.0 itself clamps to 32767
        assert err.rms_lsb <= 0.35
        assert err.max_vs_rounded_lsb <= 1


def test_trig_phase_exact_for_power_of_two_and_wraps() -> None:
    table = TrigTable(16384)
    assert [table.phase(m) for m in (0, 1, 4096, 16383, -1, 16384 * 7 + 5)] == [0, 1 << 18, 1 << 30, 16383 << 18, 16383 << 18, 5 << 18]
    rng = random.Random(4)
    for _ in range(200):
        c = rng.randint(-(2**31), 2**31 - 16385)
        assert table.sin_q15(c) == table.sin_q15(c + 16384)
        ref = np.array([np.sin(2 * np.pi * c / 16384), np.cos(2 * np.pi * c / 16384)]) * 32768
        assert np.all(np.abs(np.array([table.sin_q15(c), table.cos_q15(c)]) - ref) <= 1.0)


def test_crc32_matches_zlib_on_little_endian_words() -> None:
    crc = Crc32()
    rng = random.Random(5)
    w32 = [rng.randint(-(2**31), 2**31 - 1) for _ in range(50)] + [-(2**31), 2**31 - 1, -1, 0]
    w64 = [rng.randint(-(2**63), 2**63 - 1) for _ in range(50)] + [-(2**63), 2**63 - 1, -1]
    got = crc.update_words64(crc.update_words32(CRC32_INIT, w32), w64) ^ CRC32_INIT
    ref = zlib.crc32(struct.pack(f"<{len(w32)}i{len(w64)}q", *w32, *w64))
    assert got == ref
    assert crc.table[1] == 0x77073096 and crc.table[255] == 0x2D02EF8D
