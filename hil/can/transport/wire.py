"""The frame record exchanged with the UDS broker: one fixed-size SEQPACKET datagram per frame.

Layout (little-endian, 22 bytes): timestamp_s float64, arbitration_id uint32, flags uint8
(bit 0 extended id, bit 1 remote, bit 2 error frame), dlc uint8, data 8 bytes (zero padded).
Classic CAN only: a DLC above 8 or a CAN FD frame is refused.
"""

from __future__ import annotations

import struct

import can

RECORD = struct.Struct("<dIBB8s")
RECORD_SIZE = RECORD.size
FLAG_EXTENDED = 0x01
FLAG_REMOTE = 0x02
FLAG_ERROR = 0x04
CLASSIC_MAX_DLC = 8
STANDARD_ID_MAX = 0x7FF
EXTENDED_ID_MAX = 0x1FFFFFFF


def pack(msg: can.Message) -> bytes:
    """The wire record of ``msg`` (``ValueError`` for FD frames, DLC > 8 or an id out of range)."""
    if msg.is_fd or msg.dlc > CLASSIC_MAX_DLC or len(msg.data) > CLASSIC_MAX_DLC:
        raise ValueError(f"classic CAN only: dlc {msg.dlc}, {len(msg.data)} data bytes, fd={msg.is_fd}")
    id_max = EXTENDED_ID_MAX if msg.is_extended_id else STANDARD_ID_MAX
    if not 0 <= msg.arbitration_id <= id_max:
        raise ValueError(f"arbitration id 0x{msg.arbitration_id:X} is out of range 0..0x{id_max:X}")
    flags = (FLAG_EXTENDED * msg.is_extended_id) | (FLAG_REMOTE * msg.is_remote_frame) | (FLAG_ERROR * msg.is_error_frame)
    return RECORD.pack(msg.timestamp, msg.arbitration_id, flags, msg.dlc, bytes(msg.data))


def with_timestamp(record: bytes, timestamp_s: float) -> bytes:
    """``record`` with its timestamp replaced."""
    return struct.pack("<d", timestamp_s) + record[8:]


def unpack(record: bytes, channel: str | None = None) -> can.Message | None:
    """The ``can.Message`` of a wire record, or ``None`` when the record is malformed."""
    if len(record) != RECORD_SIZE:
        return None
    timestamp_s, arbitration_id, flags, dlc, data = RECORD.unpack(record)
    if dlc > CLASSIC_MAX_DLC:
        return None
    return can.Message(
        timestamp=timestamp_s, arbitration_id=arbitration_id, is_extended_id=bool(flags & FLAG_EXTENDED),
        is_remote_frame=bool(flags & FLAG_REMOTE), is_error_frame=bool(flags & FLAG_ERROR),
        dlc=dlc, data=b"" if flags & FLAG_REMOTE else data[:dlc], channel=channel, is_rx=True,
    )
