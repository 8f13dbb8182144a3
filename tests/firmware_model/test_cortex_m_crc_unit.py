"""The emulated CRC unit (firmware_model.cortex_m.crc_unit): zlib's CRC-32 word by word, and its bus wait."""

from __future__ import annotations

import struct
import zlib

from firmware_model.cortex_m.crc_unit import CYCLES_PER_WORD, CrcUnit


def _crc(unit: CrcUnit, words: list[int], init: int = 0xFFFF_FFFF) -> int:
    unit.write(0x10, 4, init)
    unit.write(0x8, 4, 1)
    for w in words:
        unit.write(0x0, 4, w)
    return unit.read(0x0, 4)


def test_crc_unit_is_zlib_crc32() -> None:
    words = [0x0123_4567, 0x89AB_CDEF, 0xFFFF_FFFF, 0, 0x8000_0001]
    unit = CrcUnit()
    assert _crc(unit, words) ^ 0xFFFF_FFFF == zlib.crc32(struct.pack(f"<{len(words)}I", *words))
    assert unit.read(0x10, 4) == 0xFFFF_FFFF


def test_crc_unit_continues_from_init() -> None:
    unit = CrcUnit()
    first = _crc(unit, [1, 2])
    assert _crc(unit, [3], init=first) == _crc(unit, [1, 2, 3])


def test_wait_cycles_are_taken_once() -> None:
    unit = CrcUnit()
    _crc(unit, [1, 2, 3])
    assert unit.take_wait_cycles() == 3 * (CYCLES_PER_WORD - 1)
    assert unit.take_wait_cycles() == 0
