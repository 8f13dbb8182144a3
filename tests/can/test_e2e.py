"""CRC-8 SAE J1850 against published check values, and the E2E checker's classification."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.can.e2e import E2EChecker, E2EStatus, crc8_j1850, frame_crc, protect

# AUTOSAR SWS CRC Library, Crc_CalculateCRC8 (SAE J1850) examples, plus the catalogue check value.
PUBLISHED = [
    (b"123456789", 0x4B),
    (bytes.fromhex("00000000"), 0x59),
    (bytes.fromhex("F20183"), 0x37),
    (bytes.fromhex("0FAA0055"), 0x79),
    (bytes.fromhex("00FF5511"), 0xB8),
    (bytes.fromhex("332255AABBCCDDEEFF"), 0xCB),
    (bytes.fromhex("926B55"), 0x8C),
    (bytes.fromhex("FFFFFFFF"), 0x74),
]


def bitwise_crc8(data: bytes) -> int:
    """Independent bit-at-a-time CRC-8, poly 0x1D, init 0xFF, xorout 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


@pytest.mark.parametrize(("data", "expected"), PUBLISHED)
def test_crc8_matches_published_values(data: bytes, expected: int) -> None:
    assert crc8_j1850(data) == expected


@given(st.binary(max_size=64))
def test_table_crc_equals_bitwise_crc(data: bytes) -> None:
    assert crc8_j1850(data) == bitwise_crc8(data)


@given(st.binary(max_size=16), st.binary(max_size=16))
def test_crc_can_be_continued(a: bytes, b: bytes) -> None:
    assert crc8_j1850(b, crc8_j1850(a) ^ 0xFF) == crc8_j1850(a + b)


def test_frame_crc_covers_data_id_then_bytes_1_to_7() -> None:
    data = bytes([0x00, 0x05, 1, 2, 3, 4, 5, 6])
    assert frame_crc(0x112, data) == bitwise_crc8(bytes([0x12, 0x01, 0x05, 1, 2, 3, 4, 5, 6]))
    assert frame_crc(0x112, data) != frame_crc(0x113, data)


@given(st.integers(0, 0xFFFF), st.binary(min_size=8, max_size=8))
def test_frame_crc_equals_the_bitwise_crc_of_the_data_id_and_bytes_1_to_7(data_id: int, data: bytes) -> None:
    assert frame_crc(data_id, data) == bitwise_crc8(data_id.to_bytes(2, "little") + data[1:])


def test_protect_sets_counter_keeps_high_nibble_and_crc() -> None:
    frame = protect(0x100, bytes([0, 0xA0, 9, 9, 9, 9, 9, 9]), 7)
    assert frame[1] == 0xA7
    assert frame[0] == bitwise_crc8(bytes([0x00, 0x01]) + frame[1:])


@pytest.mark.parametrize(("data", "counter"), [(bytes(7), 0), (bytes(8), 16), (bytes(8), -1)])
def test_protect_rejects_bad_input(data: bytes, counter: int) -> None:
    with pytest.raises(ValueError):
        protect(0x100, data, counter)


def frames(counters: list[int], data_id: int = 0x110) -> list[bytes]:
    return [protect(data_id, bytes([0, 0, c, 0, 0, 0, 0, 0]), c) for c in counters]


def classify(checker: E2EChecker, counters: list[int]) -> list[str]:
    return [checker.check(f).value for f in frames(counters)]


def test_in_sequence_frames_are_ok_across_wrap() -> None:
    checker = E2EChecker(0x110)
    assert classify(checker, [14, 15, 0, 1]) == ["ok"] * 4
    assert checker.lost == 0


def test_gap_within_max_delta_is_ok_and_counts_lost() -> None:
    checker = E2EChecker(0x110, max_delta=3)
    assert classify(checker, [0, 3, 4]) == ["ok", "ok", "ok"]
    assert checker.lost == 2


def test_repeated_out_of_order_and_resync() -> None:
    checker = E2EChecker(0x110, max_delta=2)
    # 4 is out of order and does not move the sequence: 5 again is a repeat; 9, 10 follow each other: resync
    assert classify(checker, [5, 5, 4, 5, 6, 9, 10, 11]) == ["ok", "repeated", "out_of_order", "repeated", "ok",
                                                               "out_of_order", "ok", "ok"]
    assert checker.counts[E2EStatus.OK] == 4
    assert checker.counts[E2EStatus.OUT_OF_ORDER] == 2


def test_one_forged_out_of_order_frame_does_not_drop_the_next_genuine_one() -> None:
    """On main the checker resynchronised on any out-of-order frame, so the sender's next frame was dropped."""
    checker = E2EChecker(0x110)
    genuine = frames([3, 4, 5])
    forged = frames([12])[0]
    assert checker.check(genuine[0]) is E2EStatus.OK
    assert checker.check(forged) is E2EStatus.OUT_OF_ORDER
    assert checker.check(genuine[1]) is E2EStatus.OK
    assert checker.check(genuine[2]) is E2EStatus.OK


def test_same_counter_with_other_bytes_is_conflicting() -> None:
    checker = E2EChecker(0x110)
    first = protect(0x110, bytes([0, 0, 1, 0, 0, 0, 0, 0]), 7)
    second = protect(0x110, bytes([0, 0, 2, 0, 0, 0, 0, 0]), 7)
    assert [checker.check(f) for f in (first, first, second)] == [E2EStatus.OK, E2EStatus.REPEATED,
                                                                  E2EStatus.CONFLICTING]


def test_an_unsequenced_checker_checks_length_and_crc_only() -> None:
    checker = E2EChecker(0x110, sequence=False)
    assert classify(checker, [5, 5, 4, 12]) == ["ok"] * 4
    assert checker.check(frames([1])[0][:7]) is E2EStatus.WRONG_LENGTH


def test_bad_crc_and_wrong_length_leave_sequence_state() -> None:
    checker = E2EChecker(0x110)
    good = frames([0, 1])
    corrupted = bytearray(good[1])
    corrupted[5] ^= 0x01
    assert checker.check(good[0]) is E2EStatus.OK
    assert checker.check(bytes(corrupted)) is E2EStatus.BAD_CRC
    assert checker.check(good[1][:7]) is E2EStatus.WRONG_LENGTH
    assert checker.check(good[1]) is E2EStatus.OK


def test_frame_for_other_data_id_is_bad_crc() -> None:
    checker = E2EChecker(0x111)
    assert checker.check(frames([0], data_id=0x110)[0]) is E2EStatus.BAD_CRC


def test_stale_frames_are_dropped_but_advance_sequence() -> None:
    checker = E2EChecker(0x110, max_age_s=0.01)
    f0, f1, f2 = frames([0, 1, 2])
    assert checker.check(f0, timestamp_s=1.0, now_s=1.005) is E2EStatus.OK
    assert checker.check(f1, timestamp_s=1.0, now_s=1.02) is E2EStatus.STALE
    assert checker.check(f2, timestamp_s=1.02, now_s=1.021) is E2EStatus.OK
    assert checker.lost == 0


@pytest.mark.parametrize("kwargs", [{"max_delta": 0}, {"max_delta": 8}, {"max_age_s": 0.0}])
def test_checker_rejects_bad_settings(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        E2EChecker(0x110, **kwargs)
