"""The frame record exchanged with the UDS broker: one fixed-size SEQPACKET datagram per frame.

Layout (little-endian, 22 bytes): timestamp_s float64, arbitration_id uint32, flags uint8
(bit 0 extended id, bit 1 remote, bit 2 error frame), dlc uint8, data 8 bytes (zero padded).
Classic CAN only: a DLC above 8 or a CAN FD frame is refused.

A client sets its receive filters with a *filter record* (``pack_filters``): magic ``FLTR``,
uint16 count, 2 reserved bytes, then per filter can_id uint32, can_mask uint32, extended int8
(-1 any format, 0 standard, 1 extended) and 3 pad bytes — 8 + 12 n bytes, never the 22 of a
frame record. The broker answers with ``FILTER_ACK`` queued behind the frames already on
their way to that client, so every frame after the ack has passed the new filters. A broker
that already serves its ``MAX_CLIENTS`` answers a new connection with ``REFUSED_FULL`` (8 bytes)
and closes it.

A *burst record* (``pack_burst``) carries several frames in one datagram, so a node sends a sample's
frames with one system call and the broker wakes each receiver once: magic ``BRST``, uint16 count
n (1 <= n <= ``BURST_MAX_FRAMES``), 2 reserved bytes, then n frame records as above, back to back —
8 + 22 n bytes (never 22; told from a filter record by its magic). The frames are in bus order. A
burst whose size does not match its count, or with one frame record a single datagram would not
carry (DLC above 8), is malformed as a whole (``burst_records`` returns None). A single frame
record stays valid: a sender with one frame sends that. The broker forwards a burst to each
client as one datagram holding the frames that pass the client's filters, in order (a single
record when only one passes). A burst is a transport optimisation of the UDS broker only: a CAN
bus (SocketCAN, an adapter) carries one frame per write.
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
FILTER_MAGIC = b"FLTR"
FILTER_HEADER = struct.Struct("<4sHxx")
FILTER_ENTRY = struct.Struct("<IIbxxx")
FILTER_MAX = 256
FILTER_ACK = FILTER_MAGIC + b"\x00ACK"
REFUSED_FULL = FILTER_MAGIC + b"\x00FUL"
MAX_CLIENTS = 32
"""Connections one broker serves (a run uses 4: plant, controller, tap, host; a CAN bus rarely has 30 nodes)."""
CONTROL_MAX_BYTES = FILTER_HEADER.size + FILTER_MAX * FILTER_ENTRY.size
ID_AND_FLAGS = struct.Struct("<IB")
DLC_OFFSET = 13
"""The DLC's byte in a frame record (after the timestamp, the id and the flags)."""
BURST_MAGIC = b"BRST"
BURST_HEADER = struct.Struct("<4sHxx")
BURST_MAX_FRAMES = 256
"""Frames one burst record carries at most (5,640 bytes: far inside a Unix socket's send buffer)."""
DATAGRAM_MAX_BYTES = max(CONTROL_MAX_BYTES, BURST_HEADER.size + BURST_MAX_FRAMES * RECORD_SIZE)
"""The largest datagram either side sends (a full burst): a receive buffer one byte larger tells a longer one."""
TIMESTAMP = struct.Struct("<d")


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
    return TIMESTAMP.pack(timestamp_s) + record[8:]


def pack_burst(records: list[bytes]) -> bytes:
    """The burst record of frame records ``records`` (``ValueError`` for none or more than ``BURST_MAX_FRAMES``)."""
    if not 1 <= len(records) <= BURST_MAX_FRAMES:
        raise ValueError(f"a burst of {len(records)} frames; allowed 1 to {BURST_MAX_FRAMES}")
    return BURST_HEADER.pack(BURST_MAGIC, len(records)) + b"".join(records)


def is_burst(datagram: bytes) -> bool:
    """True when ``datagram`` claims to be a burst record (its magic; ``burst_records`` checks the rest)."""
    return datagram[:4] == BURST_MAGIC


def burst_records(datagram: bytes, timestamp_s: float | None = None) -> list[bytes] | None:
    """The frame records of a burst record, in order (each restamped with ``timestamp_s`` unless None), or None when
    ``datagram`` is not a well-formed burst (magic, count 1..``BURST_MAX_FRAMES``, size, every DLC <= 8)."""
    header = BURST_HEADER.size
    if len(datagram) < header or datagram[:4] != BURST_MAGIC:
        return None
    count = BURST_HEADER.unpack_from(datagram)[1]
    if not 1 <= count <= BURST_MAX_FRAMES or len(datagram) != header + count * RECORD_SIZE:
        return None
    ends = range(header + RECORD_SIZE, len(datagram) + 1, RECORD_SIZE)
    if any(datagram[end - RECORD_SIZE + DLC_OFFSET] > CLASSIC_MAX_DLC for end in ends):
        return None
    if timestamp_s is None:
        return [datagram[end - RECORD_SIZE:end] for end in ends]
    stamp = TIMESTAMP.pack(timestamp_s)
    return [stamp + datagram[end - RECORD_SIZE + 8:end] for end in ends]


def frames_in(datagram: bytes) -> int:
    """Frames a datagram the broker queues carries: 1 for a frame record, n for a burst, 0 for a control record."""
    if len(datagram) == RECORD_SIZE:
        return 1
    return (len(datagram) - BURST_HEADER.size) // RECORD_SIZE if datagram[:4] == BURST_MAGIC else 0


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


def well_formed(record: bytes) -> bool:
    """True when ``unpack`` would make a frame of ``record`` (its size and DLC), without building the message."""
    return len(record) == RECORD_SIZE and record[DLC_OFFSET] <= CLASSIC_MAX_DLC


def pack_filters(triples: list[tuple[int, int, int]]) -> bytes:
    """The filter record of ``(can_id, can_mask, extended)`` triples (``ValueError`` beyond ``FILTER_MAX``)."""
    if len(triples) > FILTER_MAX:
        raise ValueError(f"{len(triples)} receive filters; allowed at most {FILTER_MAX}")
    return FILTER_HEADER.pack(FILTER_MAGIC, len(triples)) + b"".join(FILTER_ENTRY.pack(*t) for t in triples)


def unpack_filters(record: bytes) -> list[tuple[int, int, int]] | None:
    """The triples of a filter record, or ``None`` when ``record`` is not a well-formed one."""
    if len(record) < FILTER_HEADER.size or not record.startswith(FILTER_MAGIC):
        return None
    _, count = FILTER_HEADER.unpack_from(record)
    if count > FILTER_MAX or len(record) != FILTER_HEADER.size + count * FILTER_ENTRY.size:
        return None
    triples = [FILTER_ENTRY.unpack_from(record, FILTER_HEADER.size + i * FILTER_ENTRY.size) for i in range(count)]
    if any(not (0 <= i <= EXTENDED_ID_MAX and 0 <= m <= EXTENDED_ID_MAX and -1 <= e <= 1) for i, m, e in triples):
        return None
    return triples


def id_and_extended(record: bytes) -> tuple[int, bool]:
    """Arbitration id and extended flag of a (well-formed) frame record, without building a message."""
    arbitration_id, flags = ID_AND_FLAGS.unpack_from(record, 8)
    return arbitration_id, bool(flags & FLAG_EXTENDED)
