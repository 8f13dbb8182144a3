"""CAN transports: ``open_bus`` gives a python-can bus for a SocketCAN interface or a UDS broker.

Channels: ``vcan0``, ``can1``, ``vxcan0``, ... -> python-can ``socketcan``;
``uds:/path/to/broker.sock`` -> ``UdsBus`` (``interface="flexlink_uds"``) for machines
without SocketCAN, with ``start_broker`` to run the broker.
"""

from __future__ import annotations

import errno
import os
import re
import socket
from typing import Any

import can

from hil.can.transport.broker import BrokerHandle, start_broker
from hil.can.transport.uds import CHANNEL_PREFIX, UdsBus

SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux value; Python < 3.12 lacks the name
SOCKETCAN_CHANNEL = re.compile(r"^(v|vx|s|sl)?can\d+$")

__all__ = ["BrokerHandle", "UdsBus", "open_bus", "start_broker"]


def open_bus(channel: str, *, receive_buffer_bytes: int | None = None, **kwargs: Any) -> can.BusABC:
    """A python-can bus for ``channel`` (see the module docstring); ``kwargs`` go to ``can.Bus``.

    receive_buffer_bytes: SocketCAN only — the socket's receive buffer. The kernel default
        (about 210 kB) holds roughly 240 frames; a reader that may fall behind a burst asks
        for more (``SO_RCVBUFFORCE`` when privileged, else ``SO_RCVBUF`` capped by
        ``net.core.rmem_max``). The UDS broker keeps a per-client backlog instead.
    Raises ``ValueError`` for a channel name of neither kind and ``can.CanInitializationError``
    (one line: which channel, why, what to try) when the interface or broker cannot be opened.
    """
    if channel.startswith(CHANNEL_PREFIX):
        return can.Bus(interface="flexlink_uds", channel=channel, **kwargs)
    if SOCKETCAN_CHANNEL.match(channel):
        try:
            bus = can.Bus(interface="socketcan", channel=channel, **kwargs)
        except OSError as err:
            raise can.CanInitializationError(socketcan_error(channel, err)) from err
        if receive_buffer_bytes is not None:
            _grow_receive_buffer(bus.socket, receive_buffer_bytes)
        return bus
    raise ValueError(
        f"CAN channel {channel!r} is not supported; use a SocketCAN interface (vcan0, can0, ...) "
        f"or {CHANNEL_PREFIX}/path/to/broker.sock"
    )


def socketcan_error(channel: str, err: OSError) -> str:
    """Why SocketCAN ``channel`` did not open, in one line, with what to try instead."""
    if err.errno == errno.EAFNOSUPPORT:
        return (f"CAN channel {channel}: this kernel has no SocketCAN (AF_CAN: {os.strerror(err.errno)}); "
                f"use --channel auto or {CHANNEL_PREFIX}PATH, or run inside a vcan VM")
    if err.errno == errno.ENODEV:
        return (f"CAN channel {channel}: no such interface "
                f"(ip link add dev {channel} type vcan && ip link set up {channel})")
    return f"CAN channel {channel}: cannot open it ({err.strerror or err})"


def _grow_receive_buffer(sock: socket.socket, size_bytes: int) -> None:
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, size_bytes)
    except PermissionError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size_bytes)
