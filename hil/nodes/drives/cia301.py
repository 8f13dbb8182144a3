"""CANopen (CiA 301) frames the ``cia402`` profile exchanges, predefined connection set, 11-bit ids.

| frame | id | direction | payload |
|---|---|---|---|
| NMT | 0x000 | master -> | command u8 (0x01 start, 0x02 stop, 0x80 pre-operational, 0x81 reset node, 0x82 reset communication), node id u8 (0: all) |
| SYNC | 0x080 | master -> | counter u8 1..``SYNC_COUNTER_OVERFLOW`` (CiA 301 SYNC counter, object 0x1019 > 1) or empty |
| EMCY | 0x080 + n | drive -> | error code u16, error register u8 (0x1001), 5 manufacturer bytes (zero) |
| TPDO1, TPDO2 | 0x180 + n, 0x280 + n | drive -> | the mapped objects (0x1A00, 0x1A01), little-endian |
| RPDO1 | 0x200 + n | -> drive | the mapped objects (0x1600), little-endian |
| SDO | 0x600 + n / 0x580 + n | master -> / drive -> | expedited transfers: command byte, index u16, subindex u8, 4 data bytes |
| heartbeat | 0x700 + n | node -> | NMT state u8 (0x00 boot-up, 0x04 stopped, 0x05 operational, 0x7F pre-operational) |
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import can

NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE, TPDO2_BASE = 0x180, 0x280
RPDO1_BASE = 0x200
SDO_TX_BASE, SDO_RX_BASE = 0x580, 0x600
HEARTBEAT_BASE = 0x700
NODE_ID_MAX = 127

NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 0x01, 0x02, 0x80, 0x81, 0x82
STATE_BOOTUP, STATE_STOPPED, STATE_OPERATIONAL, STATE_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
NMT_STATE_NAMES = {STATE_BOOTUP: "BOOT-UP", STATE_STOPPED: "STOPPED", STATE_OPERATIONAL: "OPERATIONAL",
                   STATE_PRE_OPERATIONAL: "PRE-OPERATIONAL"}
SYNC_COUNTER_OVERFLOW = 240
"""Object 0x1019 of the master: the SYNC counter runs 1..240 and wraps to 1."""
PDO_INVALID = 0x8000_0000
"""Bit 31 of a PDO COB-ID: the PDO is disabled (set while its mapping is rewritten)."""

SDO_DOWNLOAD = {1: 0x2F, 2: 0x2B, 3: 0x27, 4: 0x23}
"""Expedited download request command byte by data size [bytes]."""
SDO_UPLOAD_REQUEST = 0x40
SDO_DOWNLOAD_RESPONSE = 0x60
SDO_ABORT = 0x80


def check_node_id(node_id: int) -> None:
    """``ValueError`` unless ``node_id`` is a CANopen node id 1..127."""
    if not isinstance(node_id, int) or isinstance(node_id, bool) or not 1 <= node_id <= NODE_ID_MAX:
        raise ValueError(f"cia402 node_id = {node_id!r} is not allowed; allowed 1 <= node_id <= {NODE_ID_MAX}")


def frame(can_id: int, data: bytes, timestamp_s: float = 0.0) -> can.Message:
    """A standard-id data frame."""
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, timestamp=timestamp_s)


def nmt(command: int, node_id: int, timestamp_s: float = 0.0) -> can.Message:
    """An NMT command to ``node_id`` (0: every node)."""
    return frame(NMT_ID, bytes((command, node_id)), timestamp_s)


def sync(counter: int | None, timestamp_s: float = 0.0) -> can.Message:
    """SYNC with the counter byte 1..``SYNC_COUNTER_OVERFLOW`` (None: the empty SYNC)."""
    return frame(SYNC_ID, b"" if counter is None else bytes((counter,)), timestamp_s)


def next_sync_counter(counter: int) -> int:
    """The counter after ``counter`` (1..240, wrapping to 1)."""
    return counter % SYNC_COUNTER_OVERFLOW + 1


def heartbeat(node_id: int, state: int, timestamp_s: float = 0.0) -> can.Message:
    """The heartbeat (or boot-up, state 0) of ``node_id``."""
    return frame(HEARTBEAT_BASE + node_id, bytes((state,)), timestamp_s)


def emcy(node_id: int, error_code: int, error_register: int, timestamp_s: float = 0.0) -> can.Message:
    """An EMCY frame (error code 0: error reset / no error)."""
    return frame(EMCY_BASE + node_id, struct.pack("<HB5x", error_code, error_register), timestamp_s)


def sdo_download(node_id: int, index: int, subindex: int, data: bytes, timestamp_s: float = 0.0) -> can.Message:
    """An expedited SDO download request writing ``data`` (1..4 bytes) to ``index:subindex``."""
    if len(data) not in SDO_DOWNLOAD:
        raise ValueError(f"expedited SDO data of {len(data)} bytes is not allowed; allowed 1..4 bytes")
    return frame(SDO_RX_BASE + node_id, struct.pack("<BHB", SDO_DOWNLOAD[len(data)], index, subindex)
                 + data.ljust(4, b"\0"), timestamp_s)


def sdo_upload(node_id: int, index: int, subindex: int, timestamp_s: float = 0.0) -> can.Message:
    """An SDO upload (read) request of ``index:subindex``."""
    return frame(SDO_RX_BASE + node_id, struct.pack("<BHB4x", SDO_UPLOAD_REQUEST, index, subindex), timestamp_s)


@dataclass(frozen=True)
class SdoResponse:
    """A server's SDO answer: index, subindex, the uploaded bytes (b"" for a download), abort code (0: none)."""

    index: int
    subindex: int
    data: bytes
    abort_code: int = 0


def decode_sdo_response(message: can.Message) -> SdoResponse | None:
    """The expedited answer in ``message`` (an SDO server frame), else None (segmented, malformed)."""
    data = bytes(message.data)
    if len(data) != 8:
        return None
    command = data[0]
    index, subindex = struct.unpack_from("<HB", data, 1)
    if command == SDO_ABORT:
        return SdoResponse(index, subindex, b"", struct.unpack_from("<I", data, 4)[0])
    if command == SDO_DOWNLOAD_RESPONSE:
        return SdoResponse(index, subindex, b"")
    if command & 0xE0 == 0x40 and command & 0x02:  # expedited upload response
        size = 4 - ((command >> 2) & 0x3) if command & 0x01 else 4
        return SdoResponse(index, subindex, data[4:4 + size])
    return None
