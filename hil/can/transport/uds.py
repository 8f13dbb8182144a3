"""``UdsBus``: a python-can interface (``interface="flexlink_uds"``) over the UDS broker.

For machines without SocketCAN. The channel is ``uds:/path/to/broker.sock`` (or the bare
path). Every frame sent reaches every *other* bus connected to the same broker, in order,
with its arbitration id, DLC, data and flags; the receive timestamp is the time the frame
reached the broker. ``receive_own_messages=True`` also returns this bus's own frames.

``can_filters`` (python-can's rule, ``set_filters`` too) go to the broker, which applies them
before fan-out, so frames that do not pass never reach this process. ``set_filters`` waits for
the broker's acknowledgement; frames that arrive before it are filtered here.

``send_many`` sends several frames as one burst record (``hil.can.transport.wire``: one datagram, one
system call, one wake-up of each receiver); a burst received is handed out a frame at a time by
``recv`` / ``recv_record``, the frames after the first without another system call.
"""

from __future__ import annotations

import collections
import select
import socket
import time
from typing import Any

import can

from hil.can.transport.filters import check_filters
from hil.can.transport.wire import (
    BURST_MAX_FRAMES,
    DATAGRAM_MAX_BYTES,
    FILTER_ACK,
    MAX_CLIENTS,
    RECORD_SIZE,
    REFUSED_FULL,
    burst_records,
    is_burst,
    pack,
    pack_burst,
    pack_filters,
    unpack,
    well_formed,
)

CHANNEL_PREFIX = "uds:"
FILTER_ACK_TIMEOUT_S = 5.0


def socket_path(channel: str) -> str:
    """The socket path of a ``uds:`` channel (``ValueError`` when it is empty)."""
    path = channel[len(CHANNEL_PREFIX):] if channel.startswith(CHANNEL_PREFIX) else channel
    if not path:
        raise ValueError(f"UDS channel {channel!r} names no socket path; use uds:/path/to/broker.sock")
    return path


class UdsBus(can.BusABC):
    """A CAN bus whose frames travel through a ``hil.can.transport.broker`` Unix socket.

    ``malformed`` counts records from the broker that could not be decoded (dropped; a malformed burst counts once).
    """

    def __init__(self, channel: str, can_filters: can.typechecking.CanFilters | None = None,
                 receive_own_messages: bool = False, **kwargs: Any) -> None:
        path = socket_path(str(channel))
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._sock.connect(path)
        except OSError as err:
            self._sock.close()
            raise can.CanInitializationError(
                f"CAN channel {channel}: no flexlink UDS broker answers at {path} ({err.strerror or err})") from err
        self.channel_info = f"flexlink UDS broker {path}"
        self._channel = str(channel)
        self._receive_own = receive_own_messages
        self._own: collections.deque[can.Message] = collections.deque()
        self._early: collections.deque[can.Message] = collections.deque()
        self._burst: collections.deque[bytes] = collections.deque()
        """The frame records of the last burst received that ``recv`` has not handed out yet."""
        self.malformed = 0
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one classic CAN frame; ``can.CanOperationError`` if it cannot go out in ``timeout`` s."""
        try:
            record = pack(msg)
        except ValueError as err:
            raise can.CanOperationError(str(err)) from err
        try:
            self._send(record, timeout)
        except OSError as err:
            raise can.CanOperationError(f"broker connection failed: {err}") from err
        if self._receive_own:
            self._keep_own(msg)

    def send_many(self, msgs: list[can.Message], timeout: float | None = None) -> None:
        """Send ``msgs`` in order as one burst record (one datagram; ``BURST_MAX_FRAMES`` a datagram, a longer list in
        several; a single frame as its plain record). ``can.CanOperationError`` like ``send``; a frame that cannot be
        packed fails the whole call before anything goes out."""
        try:
            records = [pack(msg) for msg in msgs]
        except ValueError as err:
            raise can.CanOperationError(str(err)) from err
        try:
            for start in range(0, len(records), BURST_MAX_FRAMES):
                chunk = records[start:start + BURST_MAX_FRAMES]
                self._send(chunk[0] if len(chunk) == 1 else pack_burst(chunk), timeout)
        except OSError as err:
            raise can.CanOperationError(f"broker connection failed: {err}") from err
        if self._receive_own:
            for msg in msgs:
                self._keep_own(msg)

    def _keep_own(self, msg: can.Message) -> None:
        self._own.append(can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id,
                                     is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                                     is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=msg.data,
                                     channel=self._channel, is_rx=False))

    def _send(self, record: bytes, timeout: float | None) -> None:
        """Send ``record`` at once when the socket takes it (one system call: no timeout on the socket, so no poll
        before the send and no fcntl to switch modes), else wait up to ``timeout`` s (None: for ever) for room."""
        if self._sock.gettimeout() is not None:  # only after the filter handshake's timeout
            self._sock.settimeout(None)
        deadline_s = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                self._sock.send(record, socket.MSG_DONTWAIT)
                return
            except BlockingIOError:
                left_s = None if deadline_s is None else deadline_s - time.monotonic()
                if left_s is not None and left_s <= 0:
                    raise can.CanOperationError(f"send timed out after {timeout} s") from None
                select.select([], [self._sock], [], left_s)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """Send the filters to the broker and wait for its acknowledgement (frames before it: checked here)."""
        triples = check_filters(filters)
        try:
            self._sock.settimeout(FILTER_ACK_TIMEOUT_S)
            try:
                self._sock.send(pack_filters(triples))
            except OSError:
                self._check_refused(self._sock.recv(DATAGRAM_MAX_BYTES, socket.MSG_DONTWAIT))
                raise
            while (record := self._sock.recv(DATAGRAM_MAX_BYTES + 1)) != FILTER_ACK:
                self._check_refused(record)
                if not record:
                    raise can.CanOperationError("the flexlink UDS broker closed the connection")
                for frame_record in (burst_records(record) or []) if is_burst(record) else [record]:
                    msg = unpack(frame_record, channel=self._channel)
                    if msg is not None and self._matches_filters(msg):
                        self._early.append(msg)
        except TimeoutError as err:
            raise can.CanOperationError(f"no filter acknowledgement within {FILTER_ACK_TIMEOUT_S} s") from err
        except OSError as err:
            raise can.CanOperationError(f"broker connection failed: {err}") from err

    def _check_refused(self, record: bytes) -> None:
        """``can.CanInitializationError`` when ``record`` is the broker's "full" answer."""
        if record == REFUSED_FULL:
            raise can.CanInitializationError(f"CAN channel {self._channel}: the flexlink UDS broker refused "
                                             f"the connection: it already serves {MAX_CLIENTS} clients")

    def _recv_internal(self, timeout: float | None, raw: bool = False) -> tuple[Any, bool]:
        if self._own:
            return self._own.popleft(), False  # own frames never went through the broker's filter
        if self._early:
            return self._early.popleft(), True
        record = self._burst.popleft() if self._burst else self._receive(timeout)
        if record is None:
            return None, True
        if raw:
            if well_formed(record):
                return record, True
            self.malformed += 1
            return None, True
        msg = unpack(record, channel=self._channel)
        if msg is None:
            self.malformed += 1
        return msg, True

    def _receive(self, timeout: float | None) -> bytes | None:
        """The next frame record from the socket within ``timeout`` [s] (0: a poll); a burst's first, its others kept
        for the next calls; a malformed burst is counted and None returned."""
        if self._sock.gettimeout() is not None:  # a socket timeout would make recv poll before it reads
            self._sock.settimeout(None)
        if timeout != 0.0:  # wait for a frame (a poll, timeout 0, reads at once: one system call, no select)
            readable, _, _ = select.select([self._sock], [], [], timeout)
            if not readable:
                return None
        try:
            record = self._sock.recv(DATAGRAM_MAX_BYTES + 1, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError as err:
            raise can.CanOperationError(f"broker connection failed: {err}") from err
        if not record:
            raise can.CanOperationError("the flexlink UDS broker closed the connection")
        if len(record) == RECORD_SIZE or not is_burst(record):
            return record
        records = burst_records(record)
        if records is None:
            self.malformed += 1
            return None
        self._burst.extend(records[1:])
        return records[0]

    def recv_record(self, timeout: float | None) -> bytes | None:
        """The next frame as its wire record (``hil.can.transport.wire``), not a ``can.Message``: for a reader that
        takes records in blocks (the HIL tap, ``hil.rig.tap``); None when none came within ``timeout`` [s] (0: a
        poll) or the record was malformed (counted). No software filter is applied (the tap's bus has none)."""
        if self._own or self._early:
            return pack(self._own.popleft() if self._own else self._early.popleft())
        msg_or_record, _ = self._recv_internal(timeout, raw=True)
        return msg_or_record

    def fileno(self) -> int:
        """The socket's file descriptor (readable when a datagram is waiting; the frames after the first of a burst
        already received wait in the bus, not in the socket)."""
        return self._sock.fileno()

    def shutdown(self) -> None:
        """Close the connection to the broker."""
        super().shutdown()
        self._sock.close()
