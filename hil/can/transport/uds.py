"""``UdsBus``: a python-can interface (``interface="flexlink_uds"``) over the UDS broker.

For machines without SocketCAN. The channel is ``uds:/path/to/broker.sock`` (or the bare
path). Every frame sent reaches every *other* bus connected to the same broker, in order,
with its arbitration id, DLC, data and flags; the receive timestamp is the time the frame
reached the broker. ``receive_own_messages=True`` also returns this bus's own frames.
"""

from __future__ import annotations

import collections
import select
import socket
import time
from typing import Any

import can

from hil.can.transport.wire import RECORD_SIZE, pack, unpack

CHANNEL_PREFIX = "uds:"


def socket_path(channel: str) -> str:
    """The socket path of a ``uds:`` channel (``ValueError`` when it is empty)."""
    path = channel[len(CHANNEL_PREFIX):] if channel.startswith(CHANNEL_PREFIX) else channel
    if not path:
        raise ValueError(f"UDS channel {channel!r} names no socket path; use uds:/path/to/broker.sock")
    return path


class UdsBus(can.BusABC):
    """A CAN bus whose frames travel through a ``hil.can.transport.broker`` Unix socket.

    ``malformed`` counts records from the broker that could not be decoded (dropped).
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
        self.malformed = 0
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one classic CAN frame; ``can.CanOperationError`` if it cannot go out in ``timeout`` s."""
        try:
            record = pack(msg)
        except ValueError as err:
            raise can.CanOperationError(str(err)) from err
        self._sock.settimeout(timeout)
        try:
            self._sock.send(record)
        except TimeoutError as err:
            raise can.CanOperationError(f"send timed out after {timeout} s") from err
        except OSError as err:
            raise can.CanOperationError(f"broker connection failed: {err}") from err
        if self._receive_own:
            own = can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id,
                              is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                              is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=msg.data,
                              channel=self._channel, is_rx=False)
            self._own.append(own)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._own:
            return self._own.popleft(), False
        readable, _, _ = select.select([self._sock], [], [], timeout)
        if not readable:
            return None, False
        try:
            record = self._sock.recv(RECORD_SIZE + 1)
        except OSError as err:
            raise can.CanOperationError(f"broker connection failed: {err}") from err
        if not record:
            raise can.CanOperationError("the flexlink UDS broker closed the connection")
        msg = unpack(record, channel=self._channel)
        if msg is None:
            self.malformed += 1
        return msg, False

    def fileno(self) -> int:
        """The socket's file descriptor (readable when a frame is waiting)."""
        return self._sock.fileno()

    def shutdown(self) -> None:
        """Close the connection to the broker."""
        super().shutdown()
        self._sock.close()
