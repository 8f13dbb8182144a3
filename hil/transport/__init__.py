"""CAN transports: ``open_bus`` gives a python-can bus for a SocketCAN interface or a UDS broker.

Channels: ``vcan0``, ``can1``, ``vxcan0``, ... -> python-can ``socketcan``;
``uds:/path/to/broker.sock`` -> ``UdsBus`` (``interface="flexlink_uds"``) for machines
without SocketCAN, with ``start_broker`` to run the broker.
"""

from __future__ import annotations

import re
from typing import Any

import can

from hil.transport.broker import BrokerHandle, start_broker
from hil.transport.uds import CHANNEL_PREFIX, UdsBus

SOCKETCAN_CHANNEL = re.compile(r"^(v|vx|s|sl)?can\d+$")

__all__ = ["BrokerHandle", "UdsBus", "open_bus", "start_broker"]


def open_bus(channel: str, **kwargs: Any) -> can.BusABC:
    """A python-can bus for ``channel`` (see the module docstring); ``kwargs`` go to ``can.Bus``.

    Raises ``ValueError`` for a channel name of neither kind and ``can.CanInitializationError``
    when the interface or broker cannot be opened.
    """
    if channel.startswith(CHANNEL_PREFIX):
        return can.Bus(interface="flexlink_uds", channel=channel, **kwargs)
    if SOCKETCAN_CHANNEL.match(channel):
        return can.Bus(interface="socketcan", channel=channel, **kwargs)
    raise ValueError(
        f"CAN channel {channel!r} is not supported; use a SocketCAN interface (vcan0, can0, ...) "
        f"or {CHANNEL_PREFIX}/path/to/broker.sock"
    )
