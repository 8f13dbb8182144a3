"""CiA 301 frames: node ids, the SYNC counter, expedited SDO requests and the answers decoded."""

from __future__ import annotations

import struct

import pytest

from hil.nodes.drives import cia301


@pytest.mark.parametrize("node_id", [0, 128, True, 1.0])
def test_node_ids_outside_1_to_127_are_refused(node_id) -> None:
    with pytest.raises(ValueError, match="node_id"):
        cia301.check_node_id(node_id)


def test_the_sync_counter_runs_1_to_240_and_wraps_to_1() -> None:
    counters = [1]
    for _ in range(240):
        counters.append(cia301.next_sync_counter(counters[-1]))
    assert counters[:3] == [1, 2, 3] and counters[239:] == [240, 1]
    assert bytes(cia301.sync(7).data) == b"\x07" and bytes(cia301.sync(None).data) == b""


def test_expedited_download_carries_its_size_in_the_command_byte() -> None:
    request = cia301.sdo_download(4, 0x6040, 0, struct.pack("<H", 0x0F))
    assert request.arbitration_id == cia301.SDO_RX_BASE + 4
    assert bytes(request.data) == bytes((0x2B, 0x40, 0x60, 0x00, 0x0F, 0x00, 0x00, 0x00))
    with pytest.raises(ValueError, match="1..4 bytes"):
        cia301.sdo_download(4, 0x6040, 0, b"12345")


@pytest.mark.parametrize("data, expected", [
    (bytes((0x4B, 0x41, 0x60, 0x00, 0x27, 0x02, 0, 0)), cia301.SdoResponse(0x6041, 0, b"\x27\x02")),
    (bytes((0x60, 0x40, 0x60, 0x00, 0, 0, 0, 0)), cia301.SdoResponse(0x6040, 0, b"")),
    (bytes((0x80, 0x76, 0x60, 0x00)) + struct.pack("<I", 0x0602_0000), cia301.SdoResponse(0x6076, 0, b"", 0x0602_0000)),
    (bytes((0x41, 0x08, 0x10, 0x00, 9, 0, 0, 0)), None),  # segmented upload: not expedited
    (b"\x60\x40\x60", None),
])
def test_sdo_answers_decode_expedited_uploads_downloads_and_aborts(data, expected) -> None:
    assert cia301.decode_sdo_response(cia301.frame(cia301.SDO_TX_BASE + 4, data)) == expected


def test_nmt_heartbeat_and_emcy_layouts() -> None:
    assert bytes(cia301.nmt(cia301.NMT_START, 4).data) == b"\x01\x04" and cia301.nmt(1, 4).arbitration_id == 0
    beat = cia301.heartbeat(127, cia301.STATE_OPERATIONAL)
    assert beat.arbitration_id == 0x77F and bytes(beat.data) == b"\x05"
    emcy = cia301.emcy(4, 0x2310, 0x03)
    assert emcy.arbitration_id == 0x084 and bytes(emcy.data) == b"\x10\x23\x03" + bytes(5)
