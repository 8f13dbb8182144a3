"""The trip counter in an emulated NVM page (``hil.can.freshness_store``): flash rules, the log, wear, torn writes.

Wear is checked against the count worked out independently (the log holds ``ENTRIES`` values per erase, entry 0
written at commissioning) and against the naive scheme (erase + program per reset), not against a number
written down by hand.
"""

import pytest

from hil.can.freshness import TRIP_SHIFT, reconstruct_in_trip, trip_fv, trip_of
from hil.can.freshness_store import (
    DOUBLE_WORD_BYTES,
    ENTRIES,
    PAGE_BYTES,
    FreshnessStoreError,
    NvmCounter,
    NvmPage,
    commission,
    entry_bytes,
    entry_value,
)


def test_the_page_is_a_2_kib_file_erased_to_ff_programmed_only_where_erased(tmp_path):
    page = NvmPage(tmp_path / "nvm.bin")
    assert (tmp_path / "nvm.bin").read_bytes() == b"\xff" * PAGE_BYTES
    page.program(8, entry_bytes(5))
    with pytest.raises(ValueError, match="not erased"):
        page.program(8, entry_bytes(6))
    with pytest.raises(ValueError, match="8-byte aligned"):
        page.program(4, entry_bytes(6))
    assert NvmPage(tmp_path / "nvm.bin").read(8) == entry_bytes(5)  # persisted: a new runner sees it
    page.erase()
    assert page.erases == 1 and NvmPage(tmp_path / "nvm.bin").read(0, PAGE_BYTES) == b"\xff" * PAGE_BYTES


def test_a_file_of_another_size_is_refused_naming_the_size(tmp_path):
    (tmp_path / "nvm.bin").write_bytes(b"\xff" * 100)
    with pytest.raises(FreshnessStoreError, match="100 bytes; allowed exactly 2048"):
        NvmPage(tmp_path / "nvm.bin")


def test_an_entry_is_the_value_and_its_complement_and_a_torn_one_reads_as_none():
    assert entry_value(entry_bytes(0x1234)) == 0x1234
    assert entry_value(b"\xff" * DOUBLE_WORD_BYTES) is None
    torn = entry_bytes(7)[:4] + b"\xff" * 4  # power lost before the high word was programmed
    assert entry_value(torn) is None


def test_the_counter_advances_once_per_start_and_survives_a_power_cycle(tmp_path):
    path = tmp_path / "nvm.bin"
    assert NvmCounter.open(path).value == 0  # commissioned at first use
    for expected in (1, 2, 3):
        assert NvmCounter.open(path).advance() == expected  # each start: a new runner on the same file
    assert NvmCounter.open(path).value == 3


def test_wear_erases_per_1000_resets(tmp_path):
    """One erase per ENTRIES increments (the first page holds the commissioning entry), against 1,000 for an
    erase-and-rewrite of a single value per reset."""
    path = tmp_path / "nvm.bin"
    NvmCounter.open(path)
    erases = programs = 0
    for _ in range(1000):
        counter = NvmCounter(NvmPage(path))  # a power cycle: the page re-read from the file
        counter.advance()
        erases, programs = erases + counter.page.erases, programs + counter.page.programs
    used, expected_erases = 1, 0  # independent walk of the log: commissioning used entry 0
    for _ in range(1000):
        if used == ENTRIES:
            expected_erases, used = expected_erases + 1, 0
        used += 1
    assert erases == expected_erases == 1000 // ENTRIES == 3 and programs == 1000
    assert NvmCounter.open(path).value == 1000


def test_a_torn_entry_is_skipped_and_never_reused(tmp_path):
    path = tmp_path / "nvm.bin"
    counter = NvmCounter.open(path)
    counter.advance()  # entries 0 (0) and 1 (1)
    counter.page.program(2 * DOUBLE_WORD_BYTES, entry_bytes(2)[:4] + b"\x00\x00\x00\x00")  # torn: the trip 2 never used
    again = NvmCounter.open(path)
    assert again.value == 1
    assert again.advance() == 2 and entry_value(again.page.read(3 * DOUBLE_WORD_BYTES)) == 2


def test_a_blank_page_after_commissioning_is_refused_not_restarted_at_0(tmp_path):
    """Power lost between the erase of a full page and its first program: starting over at 0 would reopen replay."""
    path = tmp_path / "nvm.bin"
    NvmCounter.open(path).advance()
    NvmPage(path).erase()
    with pytest.raises(FreshnessStoreError, match="no valid counter entry"):
        NvmCounter.open(path)
    with pytest.raises(FreshnessStoreError, match="already commissioned"):
        commission(NvmPage(tmp_path / "other.bin")) or commission(NvmPage(tmp_path / "other.bin"))


def test_a_follower_raises_its_last_trip_seen_only_upwards_and_the_maximum_stops(tmp_path):
    follower = NvmCounter.open(tmp_path / "seen.bin")
    assert follower.raise_to(4) and not follower.raise_to(3) and not follower.raise_to(4)
    assert NvmCounter.open(tmp_path / "seen.bin").value == 4
    full = NvmCounter(NvmPage(tmp_path / "seen.bin"), maximum=4)
    with pytest.raises(FreshnessStoreError, match="a new key is needed"):
        full.advance()


def test_freshness_values_of_another_trip_never_reconstruct():
    fv = trip_fv(3, 70_000)
    assert trip_of(fv) == 3 and fv == (3 << TRIP_SHIFT) + 70_000
    assert reconstruct_in_trip(None, fv & 0xFFFF, 3) == trip_fv(3, 70_000 & 0xFFFF)  # nothing seen: the first 2**16
    assert reconstruct_in_trip(trip_fv(3, 69_999), fv & 0xFFFF, 3) == fv
    assert reconstruct_in_trip(None, 5, 4) == trip_fv(4, 5)  # a recording of trip 3 is rebuilt in trip 4: MAC fails
    assert reconstruct_in_trip(trip_fv(3, (1 << 32) - 1), 0, 3) is None  # the next would be trip 4's
