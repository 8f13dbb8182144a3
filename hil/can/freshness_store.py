"""Freshness that survives a reset: a trip counter in an NVM (flash) page, written as a log of increments.

AUTOSAR SecOC's answer to cross-session replay with a persistent key: every freshness value (FV) carries
the *trip counter* of the freshness master (the controller: it keeps the counter in its flash page and
advances it once per power-up, before it accepts anything) in its upper bits,
``FV = trip << TRIP_SHIFT | message counter`` (``hil.can.freshness.trip_fv``). The master announces the trip
in an authenticated sync (its HeartbeatController followed by a SecOcAuth, ``docs/security.md``); the other
senders (host, plant) build their FVs in that trip, the receivers refuse any FV of another trip. A frame
recorded before a power cycle carries the old trip: refused after it.

``NvmPage`` emulates the board's NVM page (``EMU_BOARD.md``: 2 KiB, erased to 0xFF, programmed one
8-byte double-word at a time, only an erased double-word can be programmed; every erase counted: wear),
backed by a file of exactly ``PAGE_BYTES`` bytes (the emulated board's runner persists the same image).

``NvmCounter`` is the log over that page: each double-word holds one value (low word) and its complement
(high word); the counter is the largest valid entry; an increment programs the next erased double-word, and
only a full page is erased (one erase per ``ENTRIES`` increments instead of one per increment). A torn
write (power lost while programming) leaves an entry that fails its complement check: skipped, never
programmed again, and never used (the value is programmed and read back *before* it is used). A page
with no valid entry is *unprovisioned* (``commission`` writes entry 0 at commissioning, as the key is
written): a blank page after that means the count was lost (power lost between the erase of a full page
and its first program), and ``NvmCounter`` refuses it (``FreshnessStoreError``) instead of starting over
at 0, which would reopen the replay window.
"""

from __future__ import annotations

import os
from pathlib import Path

PAGE_BYTES = 2048
DOUBLE_WORD_BYTES = 8
ENTRIES = PAGE_BYTES // DOUBLE_WORD_BYTES
"""Increments per erase."""
ERASED = b"\xff" * DOUBLE_WORD_BYTES
WORD_MASK = 0xFFFFFFFF
TRIP_MAX = 0xFFFF
"""The trip counter travels whole in the sync's 16-bit ``freshness`` signal: 65,535 power cycles per key."""


class FreshnessStoreError(ValueError):
    """An NVM page that cannot give a trustworthy counter (message names why)."""


class NvmPage:
    """One emulated flash page backed by ``path`` (``PAGE_BYTES`` bytes; module docstring).

    ``erases`` and ``programs`` count this object's operations (wear) [count].
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.erases = 0
        self.programs = 0
        if not self.path.exists():
            self._write(b"\xff" * PAGE_BYTES)
        data = self.path.read_bytes()
        if len(data) != PAGE_BYTES:
            raise FreshnessStoreError(f"NVM page file {str(self.path)!r} holds {len(data)} bytes; "
                                      f"allowed exactly {PAGE_BYTES}")
        self._data = bytearray(data)

    def read(self, offset: int, length: int = DOUBLE_WORD_BYTES) -> bytes:
        """``length`` bytes at ``offset`` (memory-mapped read)."""
        return bytes(self._data[offset:offset + length])

    def erase(self) -> None:
        """Erase the whole page to 0xFF (counted in ``erases``)."""
        self._data[:] = b"\xff" * PAGE_BYTES
        self.erases += 1
        self._write(bytes(self._data))

    def program(self, offset: int, double_word: bytes) -> None:
        """Program the erased double-word at ``offset`` (8-byte aligned) with ``double_word`` (8 bytes)."""
        if offset % DOUBLE_WORD_BYTES or not 0 <= offset < PAGE_BYTES or len(double_word) != DOUBLE_WORD_BYTES:
            raise ValueError(f"NVM program: offset = {offset!r} must be 8-byte aligned in 0..{PAGE_BYTES - 8}, "
                             f"data 8 bytes (got {len(double_word)})")
        if self.read(offset) != ERASED:
            raise ValueError(f"NVM program: the double-word at offset {offset} is not erased")
        self._data[offset:offset + DOUBLE_WORD_BYTES] = double_word
        self.programs += 1
        self._write(bytes(self._data))

    def _write(self, data: bytes) -> None:
        """Persist the page image (written to a temporary file and renamed: the file is never half old)."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, data)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)


def entry_bytes(value: int) -> bytes:
    """The double-word of one log entry: ``value`` (low word, LE) and its complement (high word)."""
    return (value & WORD_MASK).to_bytes(4, "little") + (~value & WORD_MASK).to_bytes(4, "little")


def entry_value(double_word: bytes) -> int | None:
    """The value of a log entry, or None (erased, or torn: the complement does not match)."""
    low, high = int.from_bytes(double_word[:4], "little"), int.from_bytes(double_word[4:], "little")
    return low if low ^ high == WORD_MASK else None


def commission(page: NvmPage, value: int = 0) -> None:
    """Provision a blank page with the counter at ``value`` (the commissioning step, next to the key)."""
    if any(entry_value(page.read(i * DOUBLE_WORD_BYTES)) is not None for i in range(ENTRIES)):
        raise FreshnessStoreError(f"NVM page {str(page.path)!r} is already commissioned")
    page.erase()
    page.program(0, entry_bytes(value))


class NvmCounter:
    """A monotonic counter logged in an ``NvmPage`` (module docstring): ``value``, ``advance()``, ``raise_to()``."""

    def __init__(self, page: NvmPage, maximum: int = TRIP_MAX) -> None:
        self.page = page
        self.maximum = maximum
        self.value, self._next_entry = self._scan()

    @classmethod
    def open(cls, path: str | Path) -> NvmCounter:
        """The counter in the page file ``path``; a file that does not exist yet is created and commissioned at 0."""
        fresh = not Path(path).exists()
        page = NvmPage(path)
        if fresh:
            commission(page)
        return cls(page)

    def _scan(self) -> tuple[int, int | None]:
        """(the largest valid entry, index of the first erased double-word after the last used one or None)."""
        values, last_used = [], -1
        for i in range(ENTRIES):
            word = self.page.read(i * DOUBLE_WORD_BYTES)
            if word != ERASED:
                last_used = i
                if (value := entry_value(word)) is not None:
                    values.append(value)
        if not values:
            raise FreshnessStoreError(f"NVM page {str(self.page.path)!r} holds no valid counter entry: unprovisioned, "
                                      "or the count was lost; commission it again with a new key")
        free = last_used + 1
        return max(values), free if free < ENTRIES else None

    def _store(self, value: int) -> None:
        """Log ``value``: the next erased double-word, or entry 0 of the erased page when it is full; read back."""
        if self._next_entry is None:
            self.page.erase()
            self._next_entry = 0
        offset = self._next_entry * DOUBLE_WORD_BYTES
        self.page.program(offset, entry_bytes(value))
        if entry_value(self.page.read(offset)) != value:
            raise FreshnessStoreError(f"NVM page {str(self.page.path)!r}: entry {self._next_entry} did not read back")
        self._next_entry = self._next_entry + 1 if self._next_entry + 1 < ENTRIES else None
        self.value = value

    def advance(self) -> int:
        """Add one (persisted before it is returned): the new value. ``FreshnessStoreError`` past ``maximum``."""
        if self.value >= self.maximum:
            raise FreshnessStoreError(f"trip counter = {self.value} is at its maximum {self.maximum}; a new key is needed")
        self._store(self.value + 1)
        return self.value

    def raise_to(self, value: int) -> bool:
        """Store ``value`` when it is above the counter (a follower's last trip seen); True when it was stored."""
        if not 0 <= value <= self.maximum:
            raise ValueError(f"counter value = {value!r} is out of range; allowed 0 <= value <= {self.maximum}")
        if value <= self.value:
            return False
        self._store(value)
        return True
