"""The rigs of a suite: one CAN bus per case that runs at the same time, so parallel cases never hear each other.

``rig_channels(option, count, directory)`` names ``count`` buses, one per rig:

- ``auto`` (the default): SocketCAN ``vcan0`` .. ``vcan{count-1}`` when every one of them opens
  (the vcan VM with ``VCAN_VM_IFACES="vcan0 vcan1"``), else one UDS broker per rig;
- ``uds``: one UDS broker per rig, ``uds:<directory>/rigK.sock``;
- ``CH[,CH...]``: those channels (``vcan0,vcan1``, ``uds:/tmp/a.sock,uds:/tmp/b.sock``), at least
  ``count`` of them and all distinct.

A ``uds:`` channel nobody serves gets its broker from ``run_hil`` (``hil.can.transport.resolve_auto``)
for the case that runs on it, stopped when that case ends: every case has a bus of its own, and
a rig's next case starts a fresh broker. ``RigPool`` hands the channels out one case at a time.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import can

from hil.can.transport import open_bus, resolve_bus_spec
from hil.can.transport.bus_spec import socketcan_available

AUTO = "auto"
UDS = "uds"
VCAN_PREFIX = "vcan"


def rig_channels(option: str, count: int, directory: Path) -> list[str]:
    """``count`` distinct channel names for ``option`` (see the module docstring); ``ValueError`` naming
    the option when it lists too few or repeats one, or names a bus no interface carries."""
    if option == AUTO:
        return vcan_channels(count) or uds_channels(count, directory)
    if option == UDS:
        return uds_channels(count, directory)
    channels = [channel.strip() for channel in option.split(",")]
    if len(set(channels)) != len(channels) or "" in channels:
        raise ValueError(f"--channels {option!r}: each rig needs a bus of its own; list distinct channels")
    if len(channels) < count:
        raise ValueError(f"--channels {option!r}: {len(channels)} channel(s) for --parallel {count}; "
                         f"give at least {count}")
    for channel in channels:
        resolve_bus_spec(channel=channel)  # ValueError for a channel that names no interface
    return channels


def vcan_channels(count: int) -> list[str]:
    """``vcan0`` .. ``vcan{count-1}`` when SocketCAN is there and every one opens, else ``[]``."""
    if not socketcan_available():
        return []
    channels = [f"{VCAN_PREFIX}{index}" for index in range(count)]
    for channel in channels:
        try:
            open_bus(channel).shutdown()
        except can.CanError:
            return []
    return channels


def uds_channels(count: int, directory: Path) -> list[str]:
    """One broker socket per rig in ``directory``: ``uds:<directory>/rig0.sock`` ...."""
    return [f"uds:{directory / f'rig{index}.sock'}" for index in range(count)]


class RigPool:
    """The rigs' channels, each held by one case at a time (first free first)."""

    def __init__(self, channels: list[str]) -> None:
        self._free = deque(channels)

    def take(self) -> str:
        """A free rig's channel (``IndexError`` when every rig is busy)."""
        return self._free.popleft()

    def give_back(self, channel: str) -> None:
        """``channel``'s case has ended: its rig is free again."""
        self._free.append(channel)

    @property
    def free(self) -> int:
        """How many rigs are free."""
        return len(self._free)
