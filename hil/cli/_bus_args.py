"""``--interface/--channel/--bitrate`` for every verb that opens a CAN bus.

Modelled on python-can's ``can.cli.add_bus_arguments``: the options default to "not given", so
``hil.can.transport.bus_spec.resolve_bus_spec`` can fall back to python-can's environment and
config files and then to ``auto`` (precedence: command line, python-can config, ``auto``).
"""

from __future__ import annotations

import argparse
from contextlib import ExitStack

import can

from hil.can.transport import STANDALONE_BROKER_PATH, BusSpec, open_bus, resolve_auto, resolve_bus_spec
from hil.cli.errors import CliError


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the bus options to ``parser`` (one argument group)."""
    group = parser.add_argument_group("CAN bus (default: python-can's CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE "
                                      "or config file, else auto)")
    group.add_argument("--interface", metavar="NAME",
                       help="python-can interface: socketcan, pcan, kvaser, slcan, gs_usb, ixxat, vector, virtual, "
                            "flexlink_uds, ... or auto (vcan0 where SocketCAN exists, else a UDS broker)")
    group.add_argument("--channel", metavar="CH",
                       help="the interface's channel: vcan0, can0, PCAN_USBBUS1, /dev/ttyACM0, uds:/path/broker.sock, "
                            "... ('auto' as for --interface)")
    group.add_argument("--bitrate", type=int, metavar="N", help="bit rate [bit/s], 10000..1000000 (adapters that set it)")


def bus_spec_from_args(args: argparse.Namespace) -> BusSpec:
    """The bus the parsed options name (``ValueError`` naming the field for bad values)."""
    return resolve_bus_spec(args.interface, args.channel, args.bitrate)


def open_bus_from_args(args: argparse.Namespace, stack: ExitStack) -> tuple[can.BusABC, BusSpec]:
    """Open the bus the options name for a node started on its own; closed (with any broker) by ``stack``.

    ``auto`` puts a UDS broker at ``STANDALONE_BROKER_PATH`` when there is no vcan0, so a second
    node started the same way joins it. Failures are one-line ``CliError`` s.
    """
    try:
        spec = resolve_auto(bus_spec_from_args(args), stack, STANDALONE_BROKER_PATH)
        bus = open_bus(spec)
    except can.CanError as err:
        raise CliError(str(err)) from err
    stack.callback(bus.shutdown)
    return bus, spec
