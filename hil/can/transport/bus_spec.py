"""Which CAN bus a verb opens: any python-can interface, python-can's own configuration, or ``auto``.

``resolve_bus_spec(interface, channel, bitrate)`` applies the precedence

1. the command line (``--interface``, ``--channel``, ``--bitrate``); a channel alone names its
   interface when it can: ``uds:PATH`` -> ``flexlink_uds``, ``vcan0``/``can1``/... ->
   ``socketcan``, ``auto`` -> ``auto``;
2. python-can's configuration, read the way python-can reads it: ``can.rc``, the environment
   (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``) and then the config files
   (``~/can.conf``, ``/etc/can.conf``, ``~/.can``, ``~/.canrc``; section ``[default]``);
   a value from a higher source wins key by key;
3. ``auto``: ``vcan0`` where SocketCAN works and ``vcan0`` exists, else a UDS broker
   (``hil.can.transport.resolve_auto``).

``open_spec`` opens the bus and turns every failure into one ``BusOpenError`` line (no SocketCAN
on this kernel, interface or vendor library not installed, channel missing, ...).
``check_multi_process`` refuses interfaces that cannot carry a run of several processes
(``virtual`` lives inside one process; slcan, gs_usb, serial adapters open in one process only).
"""

from __future__ import annotations

import re
import socket
from dataclasses import dataclass
from typing import Any

import can
import can.util

AUTO = "auto"
UDS_INTERFACE = "flexlink_uds"
UDS_PREFIX = "uds:"
SOCKETCAN_CHANNEL = re.compile(r"^(v|vx|s|sl)?can\d+$")
BITRATE_MIN_BIT_S, BITRATE_MAX_BIT_S = 10_000, 1_000_000
IN_PROCESS_INTERFACES = frozenset({"virtual"})
SINGLE_PROCESS_INTERFACES = frozenset({"slcan", "gs_usb", "serial", "robotell", "seeedstudio", "canalystii",
                                       "cantact", "usb2can", "neousys", "socketcand"})
"""Adapters one process opens at a time (a serial port, a USB device claimed by libusb)."""


class BusOpenError(can.CanInitializationError):
    """A bus could not be opened; the message is one line saying why and what to do."""


@dataclass(frozen=True)
class BusSpec:
    """A python-can bus: interface name (or ``auto``), channel, bitrate [bit/s] and where it came from."""

    interface: str
    channel: str | None
    bitrate: int | None = None
    source: str = "command line"

    def cli_args(self) -> list[str]:
        """The ``--interface/--channel/--bitrate`` arguments that name this bus to a child process."""
        args = ["--interface", self.interface]
        if self.channel is not None:
            args += ["--channel", self.channel]
        if self.bitrate is not None:
            args += ["--bitrate", str(self.bitrate)]
        return args

    def describe(self) -> str:
        """``interface:channel`` with the bitrate, for messages and logs."""
        rate = "" if self.bitrate is None else f" at {self.bitrate} bit/s"
        return f"{self.interface}:{self.channel}{rate}"


def interface_of_channel(channel: str) -> str | None:
    """The interface a channel name implies (``uds:`` -> flexlink_uds, ``vcan0`` -> socketcan, ``auto``), else None."""
    if channel == AUTO:
        return AUTO
    if channel.startswith(UDS_PREFIX):
        return UDS_INTERFACE
    if SOCKETCAN_CHANNEL.match(channel):
        return "socketcan"
    return None


def python_can_config() -> dict[str, Any]:
    """interface/channel/bitrate from ``can.rc``, the environment and the config files (python-can's order)."""
    merged: dict[str, Any] = {}
    sources = (dict(can.rc), can.util.load_environment_config(), can.util.load_file_config())
    for source in sources:
        if "bustype" in source and not source.get("interface"):
            source["interface"] = source["bustype"]
        for key in ("interface", "channel", "bitrate"):
            if source.get(key) not in (None, "") and key not in merged:
                merged[key] = can.util.cast_from_string(source[key]) if isinstance(source[key], str) else source[key]
    return merged


def resolve_bus_spec(interface: str | None = None, channel: str | None = None,
                     bitrate: int | None = None) -> BusSpec:
    """The bus to open (see the module docstring); ``ValueError`` naming the field for bad input."""
    source = "command line"
    if interface is None and channel is not None:
        interface = interface_of_channel(channel)
    if interface is None:
        config = python_can_config()
        if "interface" in config:
            interface, source = str(config["interface"]), "python-can config"
            channel = channel if channel is not None else _text(config.get("channel"))
            bitrate = bitrate if bitrate is not None else config.get("bitrate")
        elif channel is not None:
            raise ValueError(f"channel = {channel!r} does not name its interface; give --interface "
                             f"(one of python-can's: {', '.join(sorted(can.VALID_INTERFACES))})")
    if interface is None:
        return BusSpec(AUTO, None, bitrate, "default")
    _check_interface(interface)
    if interface != AUTO and channel in (None, ""):
        raise ValueError(f"channel is missing for interface {interface!r}; give --channel "
                         f"(or CAN_CHANNEL / 'channel' in python-can's config file)")
    _check_bitrate(bitrate)
    return BusSpec(interface, None if interface == AUTO else channel, bitrate, source)


def _text(value: Any) -> str | None:
    return None if value is None else str(value)


def _check_interface(interface: str) -> None:
    allowed = {AUTO, UDS_INTERFACE, *can.VALID_INTERFACES}
    if interface not in allowed:
        raise ValueError(f"interface = {interface!r} is not a python-can interface; allowed: auto, "
                         f"{', '.join(sorted(allowed - {AUTO}))}")


def _check_bitrate(bitrate: object) -> None:
    if bitrate is None:
        return
    if not isinstance(bitrate, int) or isinstance(bitrate, bool) or not BITRATE_MIN_BIT_S <= bitrate <= BITRATE_MAX_BIT_S:
        raise ValueError(f"bitrate = {bitrate!r} is not allowed; allowed {BITRATE_MIN_BIT_S} <= bitrate "
                         f"<= {BITRATE_MAX_BIT_S} bit/s (classic CAN)")


def check_multi_process(spec: BusSpec, verb: str) -> None:
    """``ValueError`` when ``spec`` cannot carry ``verb``, whose nodes are separate processes."""
    if spec.interface in IN_PROCESS_INTERFACES:
        raise ValueError(f"interface = {spec.interface!r} cannot cross processes and {verb} runs its nodes "
                         f"as processes; use socketcan (vcan0), auto (a UDS broker) or an adapter")
    if spec.interface in SINGLE_PROCESS_INTERFACES:
        raise ValueError(f"interface = {spec.interface!r} opens in one process only and {verb} needs the plant, "
                         f"controller, host and tap on the bus; in a deploy run the controller node owns it")


def socketcan_available() -> bool:
    """True when this kernel offers SocketCAN (a raw ``AF_CAN`` socket can be created)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (AttributeError, OSError):
        return False
    return True


def open_spec(spec: BusSpec, **kwargs: Any) -> can.BusABC:
    """Open ``spec`` (not ``auto``: resolve it first) with python-can; ``BusOpenError`` (one line) on failure.

    ``kwargs`` go to ``can.Bus``; python-can fills the keys neither gives from its own config.
    """
    if spec.interface == AUTO:
        raise ValueError("open_spec needs a concrete bus; resolve 'auto' first (hil.can.transport.resolve_auto)")
    if spec.interface == "socketcan" and not socketcan_available():
        raise BusOpenError(f"CAN channel {spec.channel}: SocketCAN is not available on this kernel (no SocketCAN "
                           "sockets, AF_CAN); use --channel auto or --interface auto (a UDS broker), uds:PATH, or an "
                           "adapter's python-can interface")
    options = dict(kwargs)
    if spec.bitrate is not None:
        options["bitrate"] = spec.bitrate
    try:
        return can.Bus(interface=spec.interface, channel=spec.channel, **options)
    except can.CanInterfaceNotImplementedError as err:
        raise BusOpenError(f"interface {spec.interface!r} is not installed: {_one_line(err)}") from err
    except (NameError, ImportError) as err:  # vendor wrappers (kvaser, ...) fail like this without their library
        raise BusOpenError(f"interface {spec.interface!r} is not installed (vendor library missing): "
                           f"{_one_line(err)}") from err
    except OSError as err:
        raise BusOpenError(_os_error_text(spec, err)) from err
    except can.CanError as err:
        raise BusOpenError(f"cannot open {spec.describe()}: {_one_line(err)}") from err


def _os_error_text(spec: BusSpec, err: OSError) -> str:
    if spec.interface == "socketcan" and err.errno == 19:  # ENODEV
        return (f"SocketCAN interface {spec.channel!r} does not exist here (create it: ip link add dev "
                f"{spec.channel} type vcan && ip link set up {spec.channel})")
    return f"cannot open {spec.describe()}: {_one_line(err)}"


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__
