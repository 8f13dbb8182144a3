"""End-to-end protection of CAN frames: CRC-8 SAE J1850, a 4-bit rolling counter, a checker.

The scheme follows AUTOSAR E2E profile 1 (data id mode "both bytes"): the sender puts a
CRC-8 in byte 0 and a 4-bit rolling counter in the low nibble of byte 1 of every 8-byte
frame. The CRC covers the 16-bit data id (low byte, then high byte) followed by the payload
bytes 1..7 — everything but the CRC byte itself. flexlink uses the frame's arbitration id as
the data id, so a frame that reaches the wrong node id fails its CRC.

CRC-8 SAE J1850: width 8, polynomial 0x1D, init 0xFF, no reflection, xorout 0xFF; its check
value (the CRC of ASCII "123456789") is 0x4B.

The receiver-side ``E2EChecker`` classifies every frame of one stream (see ``E2EStatus``,
checked in this order):

wrong_length  the frame is not ``length`` bytes long. Dropped; sequence state unchanged.
bad_crc       the CRC byte does not match. Dropped; sequence state unchanged.
repeated      the counter equals that of the last frame in sequence (delta 0) and so do the
              bytes: the same frame again. Dropped.
conflicting   delta 0 but different bytes: two different frames for one counter value, i.e. a
              second sender on this id. Dropped; the receiver treats it as a fault.
out_of_order  delta = (counter - last) mod 16 is larger than ``max_delta``: the frame is older
              than the last one, or too many frames were lost to trust the stream. Dropped.
              One such frame never moves the sequence: it becomes the *candidate*, and only a
              next frame in sequence with the candidate (not with the last frame) resynchronises
              the checker (``RESYNC_FRAMES`` consecutive frames), so a single forged out-of-order
              frame cannot make the sender's next genuine frame look out of order.
stale         in sequence, but the frame waited longer than ``max_age_s`` between its
              reception timestamp and the check. Dropped (too old to act on); the sequence
              state advances.
ok            the first frame seen, or delta in 1..max_delta; delta - 1 frames were lost
              (added to ``lost``).

A checker built with ``sequence=False`` checks length, CRC and age only: the streams authenticated
by SecOC (``hil.can.secoc``) take their order from the authenticated freshness value instead
of the 4-bit counter, which anyone can forge.
"""

from __future__ import annotations

from collections import Counter
from enum import Enum

import numpy as np

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOROUT = 0xFF
COUNTER_MODULUS = 16
CRC_BYTE = 0
COUNTER_BYTE = 1
FRAME_LENGTH = 8
RESYNC_FRAMES = 2
"""Consecutive frames, the first of them out of order, after which the checker follows them."""


def _build_crc8_table(poly: int) -> tuple[int, ...]:
    """The 256-entry lookup table of a non-reflected CRC-8 with polynomial ``poly``."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _build_crc8_table(CRC8_POLY)
_CRC8_ARRAY = np.array(_CRC8_TABLE, dtype=np.uint8)


def crc8_j1850(data: bytes | bytearray | memoryview, crc: int = CRC8_INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` (init 0xFF, xorout 0xFF); ``crc8_j1850(b"123456789") == 0x4B``.

    ``crc`` is the register value to start from (the init value by default), so that a CRC
    can be run over several pieces: ``crc8_j1850(b, crc8_j1850(a) ^ 0xFF) == crc8_j1850(a + b)``.
    """
    table = _CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOROUT


def frame_crc(data_id: int, data: bytes | bytearray) -> int:
    """The E2E CRC of an 8-byte frame: CRC-8 over data id (LE, 2 bytes) + ``data[1:]``."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"data_id = {data_id!r} must be in 0..0xFFFF")
    table = _CRC8_TABLE
    crc = table[table[CRC8_INIT ^ (data_id & 0xFF)] ^ (data_id >> 8)]  # the data id's two bytes, no copy of the frame
    for byte in data[CRC_BYTE + 1 :]:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOROUT


def protect(data_id: int, data: bytes | bytearray, counter: int) -> bytes:
    """Return ``data`` with the rolling ``counter`` (0..15) and the CRC filled in."""
    if len(data) != FRAME_LENGTH:
        raise ValueError(f"E2E frames are {FRAME_LENGTH} bytes, got {len(data)}")
    if not 0 <= counter < COUNTER_MODULUS:
        raise ValueError(f"counter = {counter!r} must be in 0..{COUNTER_MODULUS - 1}")
    frame = bytearray(data)
    frame[COUNTER_BYTE] = (frame[COUNTER_BYTE] & 0xF0) | counter
    frame[CRC_BYTE] = frame_crc(data_id, frame)
    return bytes(frame)


class E2EStatus(str, Enum):
    """Classification of one received frame (definitions in the module docstring)."""

    OK = "ok"
    WRONG_LENGTH = "wrong_length"
    BAD_CRC = "bad_crc"
    REPEATED = "repeated"
    CONFLICTING = "conflicting"
    OUT_OF_ORDER = "out_of_order"
    STALE = "stale"


class E2EChecker:
    """Receiver-side check of one E2E-protected stream (one arbitration id).

    data_id: the data id the sender used (flexlink: the arbitration id).
    max_delta: largest counter step still ``ok`` (1 = no frame may be lost).
    max_age_s: frames older than this at check time are ``stale``; ``None`` disables it.
    sequence: False checks length and CRC only (a SecOC-authenticated stream).
    ``counts`` holds one count per ``E2EStatus``; ``lost`` the frames skipped by ok steps.
    """

    def __init__(self, data_id: int, *, length: int = FRAME_LENGTH, max_delta: int = 3,
                 max_age_s: float | None = None, sequence: bool = True) -> None:
        if not 1 <= max_delta < COUNTER_MODULUS // 2:
            raise ValueError(f"max_delta = {max_delta!r} must be in 1..{COUNTER_MODULUS // 2 - 1}")
        if max_age_s is not None and not max_age_s > 0:
            raise ValueError(f"max_age_s = {max_age_s!r} must be positive or None")
        self.data_id = data_id
        self.length = length
        self.max_delta = max_delta
        self.max_age_s = max_age_s
        self.sequence = sequence
        self.last_counter: int | None = None
        self.last_data: bytes | None = None
        self._candidate: tuple[int, int] | None = None  # (counter, consecutive frames) of an out-of-order run
        self.counts: Counter[E2EStatus] = Counter()
        self.lost = 0

    def check(self, data: bytes | bytearray, timestamp_s: float = 0.0, now_s: float | None = None) -> E2EStatus:
        """Classify one frame's ``data`` received at ``timestamp_s``, checked at ``now_s``."""
        status = self._classify(data, timestamp_s, now_s)
        self.counts[status] += 1
        return status

    def _classify(self, data: bytes | bytearray, timestamp_s: float, now_s: float | None) -> E2EStatus:
        if len(data) != self.length:
            return E2EStatus.WRONG_LENGTH
        if data[CRC_BYTE] != frame_crc(self.data_id, data):
            return E2EStatus.BAD_CRC
        if not self.sequence:
            return self._age(timestamp_s, now_s)
        counter = data[COUNTER_BYTE] & 0x0F
        last = self.last_counter
        delta = 1 if last is None else (counter - last) % COUNTER_MODULUS
        if delta == 0:
            return E2EStatus.REPEATED if bytes(data) == self.last_data else E2EStatus.CONFLICTING
        if delta > self.max_delta and not self._follows_candidate(counter):
            return E2EStatus.OUT_OF_ORDER
        self._candidate = None
        self.last_counter, self.last_data = counter, bytes(data)
        if self._age(timestamp_s, now_s) is E2EStatus.STALE:
            return E2EStatus.STALE
        self.lost += delta - 1 if delta <= self.max_delta else 0
        return E2EStatus.OK

    def accept_block(self, frames: np.ndarray) -> bool:
        """Check the frames ``frames`` (n x 8 uint8, in order, checked without an age: ``now_s`` None) at once:
        when every one would be ``ok``, count and follow them as ``check`` of each would and return True;
        else change nothing and return False (check them one by one)."""
        if self.length != FRAME_LENGTH or not len(frames):
            return self.length == FRAME_LENGTH
        table = _CRC8_ARRAY
        crc = np.full(len(frames), table[table[CRC8_INIT ^ (self.data_id & 0xFF)] ^ (self.data_id >> 8)], np.uint8)
        for byte in range(CRC_BYTE + 1, FRAME_LENGTH):
            crc = table[crc ^ frames[:, byte]]
        if not np.array_equal(crc ^ CRC8_XOROUT, frames[:, CRC_BYTE]):
            return False
        if self.sequence:
            counters = (frames[:, COUNTER_BYTE] & 0x0F).astype(np.int64)
            previous = np.concatenate(([counters[0] - 1 if self.last_counter is None else self.last_counter],
                                       counters[:-1]))
            delta = (counters - previous) % COUNTER_MODULUS
            if not ((delta >= 1) & (delta <= self.max_delta)).all():
                return False
            self._candidate = None
            self.last_counter, self.last_data = int(counters[-1]), frames[-1].tobytes()
            self.lost += int((delta - 1).sum())
        self.counts[E2EStatus.OK] += len(frames)
        return True

    def _age(self, timestamp_s: float, now_s: float | None) -> E2EStatus:
        if self.max_age_s is not None and now_s is not None and now_s - timestamp_s > self.max_age_s:
            return E2EStatus.STALE
        return E2EStatus.OK

    def _follows_candidate(self, counter: int) -> bool:
        """Note an out-of-order ``counter``; True once ``RESYNC_FRAMES`` of them follow each other."""
        candidate = self._candidate
        run = 1
        if candidate is not None and 1 <= (counter - candidate[0]) % COUNTER_MODULUS <= self.max_delta:
            run = candidate[1] + 1
        self._candidate = (counter, run)
        return run >= RESYNC_FRAMES

    def forget(self) -> None:
        """Forget the sequence: the next frame starts it afresh."""
        self.last_counter = self.last_data = self._candidate = None
