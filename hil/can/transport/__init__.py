"""CAN transports: ``open_bus`` gives a python-can bus for any python-can interface or a UDS broker.

A bus is named by a ``BusSpec`` (``hil.can.transport.bus_spec``: command line, then python-can's
config, then ``auto``) or by a channel alone: ``vcan0``, ``can1``, ``vxcan0``, ... -> python-can
``socketcan``; ``uds:/path/to/broker.sock`` -> ``UdsBus`` (``interface="flexlink_uds"``) for
machines without SocketCAN, with ``start_broker`` to run the broker. ``resolve_auto`` turns
``auto`` into ``vcan0`` or a UDS broker and starts a broker for a ``uds:`` channel nobody serves.
"""

from __future__ import annotations

import os
import socket
import tempfile
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import can

from hil.can.transport.broker import BrokerHandle, start_broker
from hil.can.transport.bus_spec import (
    AUTO,
    UDS_INTERFACE,
    BusOpenError,
    BusSpec,
    open_spec,
    resolve_bus_spec,
    socketcan_available,
)
from hil.can.transport.uds import CHANNEL_PREFIX, UdsBus, socket_path

SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux value; Python < 3.12 lacks the name
AUTO_SOCKETCAN_CHANNEL = "vcan0"
STANDALONE_BROKER_PATH = Path(tempfile.gettempdir()) / f"flexlink-{os.getuid()}" / "bus.sock"
"""Where ``auto`` puts the UDS broker for a node started on its own, so a second one finds it."""

__all__ = ["BrokerHandle", "BusOpenError", "BusSpec", "UdsBus", "open_bus", "resolve_auto", "resolve_bus_spec",
           "start_broker", "transport_name"]


def open_bus(bus: str | BusSpec, *, receive_buffer_bytes: int | None = None, **kwargs: Any) -> can.BusABC:
    """A python-can bus for ``bus`` (a ``BusSpec`` or a channel name); ``kwargs`` go to ``can.Bus``.

    receive_buffer_bytes: SocketCAN only — the socket's receive buffer. The kernel default
        (about 210 kB) holds roughly 240 frames; a reader that may fall behind a burst asks
        for more (``SO_RCVBUFFORCE`` when privileged, else ``SO_RCVBUF`` capped by
        ``net.core.rmem_max``). The UDS broker keeps a per-client backlog instead.
    Raises ``ValueError`` for a channel that names no interface and ``can.CanInitializationError``
    (``BusOpenError``, one line) when the interface or broker cannot be opened.
    """
    spec = resolve_bus_spec(channel=bus) if isinstance(bus, str) else bus
    opened = open_spec(spec, **kwargs)
    if spec.interface == "socketcan" and receive_buffer_bytes is not None:
        _grow_receive_buffer(opened.socket, receive_buffer_bytes)
    return opened


def resolve_auto(spec: BusSpec, stack: ExitStack, broker_path: Path | None = None,
                 on_broker: Callable[[BrokerHandle], None] | None = None,
                 launch_broker: Callable[[Path], Any] | None = None) -> BusSpec:
    """A bus others can join: ``auto`` -> ``vcan0`` when it opens, else a UDS broker at ``broker_path``
    (None: in a fresh temp dir); a ``uds:`` channel nobody serves gets a broker (``start_broker``, started by
    ``launch_broker``), which is passed to ``on_broker`` (e.g. to raise its priority). Brokers and temp dirs live
    until ``stack`` closes."""
    if spec.interface == AUTO:
        if socketcan_available():
            candidate = BusSpec("socketcan", AUTO_SOCKETCAN_CHANNEL, spec.bitrate, "auto")
            try:
                open_spec(candidate).shutdown()
                return candidate
            except can.CanError:
                pass
        if broker_path is None:
            broker_path = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="flexlink-bus-"))) / "bus.sock"
        broker_path.parent.mkdir(parents=True, exist_ok=True)
        spec = BusSpec(UDS_INTERFACE, f"{CHANNEL_PREFIX}{broker_path}", spec.bitrate, "auto")
    if spec.interface == UDS_INTERFACE:
        try:
            open_spec(spec).shutdown()
        except can.CanError:
            broker = stack.enter_context(start_broker(socket_path(spec.channel), launch=launch_broker))
            if on_broker is not None:
                on_broker(broker)
    return spec


def transport_name(spec: BusSpec) -> str:
    """``uds`` for the broker, else the python-can interface name (``socketcan``, ``pcan``, ...)."""
    return "uds" if spec.interface == UDS_INTERFACE else spec.interface


def _grow_receive_buffer(sock: socket.socket, size_bytes: int) -> None:
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, size_bytes)
    except PermissionError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size_bytes)
