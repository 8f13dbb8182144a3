"""Arguments several verbs share, and their checks: output paths, the CAN bus, input files, the beam and settings.

Modelled on python-can's ``can/cli.py`` (``add_bus_arguments``): a verb adds the shared option
with ``add_*`` and checks it with the matching ``check_*`` / ``open_*`` before any work starts,
so a mistake is one ``ConfigError`` (exit 2) naming the option and what is wrong with it.
``validating()`` turns the ``ValueError`` of a library's own argument checks into one too.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import can

from flexsim.beam_file import load_beam
from flexsim.params import BeamParams
from hil.can.secoc import KEY_FILE_ENV, Key, load_key
from hil.can.transport import STANDALONE_BROKER_PATH, BusSpec, open_bus, resolve_auto, resolve_bus_spec
from hil.core.controllers import FIXED_STEPS
from hil.core.errors import BusError, ConfigError
from hil.core.settings_file import ControllerSettings, load_settings


@contextmanager
def validating() -> Iterator[None]:
    """Within the block, a ``ValueError`` (a library's check of an argument) becomes a ``ConfigError``."""
    try:
        yield
    except ConfigError:
        raise
    except ValueError as err:
        raise ConfigError(str(err)) from err


def add_out_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup, help: str, *,
                     required: bool = False, metavar: str = "DIR") -> None:
    """``--out DIR``: a directory the verb creates (checked by ``check_out_dir``)."""
    parser.add_argument("--out", type=Path, metavar=metavar, required=required, help=help)


def check_out_dir(path: Path | None, option: str = "--out") -> None:
    """``ConfigError`` unless ``path`` is a writable directory or can be created as one (None: nothing to check)."""
    if path is None:
        return
    if path.exists():
        if not path.is_dir():
            raise ConfigError(f"{option} {str(path)!r} exists and is not a directory")
        _check_writable(path, option, path)
        return
    parent = _existing_ancestor(path)
    if not parent.is_dir():
        raise ConfigError(f"{option} {str(path)!r} cannot be created: {str(parent)!r} is not a directory")
    _check_writable(parent, option, path)


def check_out_file(path: Path | None, option: str) -> None:
    """``ConfigError`` unless ``path`` is a file that can be written (its directory exists or can be made)."""
    if path is None:
        return
    if path.is_dir():
        raise ConfigError(f"{option} {str(path)!r} is a directory, not a file")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise ConfigError(f"{option} {str(path)!r} is not writable")
        return
    check_out_dir(path.parent if str(path.parent) else Path("."), option)


def check_in_file(path: Path | None, option: str) -> None:
    """``ConfigError`` unless ``path`` is an existing, readable file (None: nothing to check)."""
    if path is None:
        return
    if not path.is_file():
        raise ConfigError(f"{option} {str(path)!r}: no such file")
    if not os.access(path, os.R_OK):
        raise ConfigError(f"{option} {str(path)!r} is not readable")


def _existing_ancestor(path: Path) -> Path:
    path = path.absolute()
    while not path.exists():
        path = path.parent
    return path


def _check_writable(directory: Path, option: str, path: Path) -> None:
    """Create and remove a probe file in ``directory`` (``os.access`` says yes to root everywhere, even /proc)."""
    try:
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as err:
        where = "" if directory == path else f" (in {str(directory)!r})"
        raise ConfigError(f"{option} {str(path)!r} is not writable{where}: {err.strerror or err}") from None


def add_beam_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--beam FILE``: the beam as a TOML file of ``BeamParams`` fields (``flexsim.beam_file``), instead of ``--length-m``."""
    parser.add_argument("--beam", type=Path, metavar="FILE.toml",
                        help="the beam: a TOML file of BeamParams fields (length_m, width_m, tip_mass_kg, gear_ratio, "
                             "coulomb_friction_nm, ...; flexsim.beam_file); not with --length-m")


def beam_from_args(args: argparse.Namespace, length_m: object) -> BeamParams | None:
    """The beam of ``--beam`` (None without it), checked; ``length_m`` is the verb's ``--length-m`` value (None: not
    given). A ``ConfigError`` when both are given or the file is bad (naming the file, the key and its range)."""
    if args.beam is None:
        return None
    if length_m is not None:
        raise ConfigError("--beam and --length-m are exclusive: the beam file gives the length (length_m)")
    check_in_file(args.beam, "--beam")
    with validating():
        return load_beam(args.beam)


def add_settings_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--settings FILE``: the controller settings for one beam (``flexlink tune --out DIR`` writes DIR/settings.toml)."""
    parser.add_argument("--settings", type=Path, metavar="FILE.toml",
                        help="controller settings, the beam and its gauges (DIR/settings.toml of `flexlink tune "
                             "--out DIR`; hil.core.settings_file); not with --beam or --length-m")


def settings_from_args(args: argparse.Namespace, length_m: object) -> ControllerSettings | None:
    """The settings of ``--settings`` (None without it), checked; ``length_m`` is the verb's ``--length-m`` value.
    A ``ConfigError`` when ``--beam`` or ``--length-m`` is given too (the file has the beam) or the file is bad."""
    if args.settings is None:
        return None
    for option, value in (("--beam", args.beam), ("--length-m", length_m)):
        if value is not None:
            raise ConfigError(f"--settings and {option} are exclusive: the settings file gives the beam it was tuned for")
    check_in_file(args.settings, "--settings")
    with validating():
        return load_settings(args.settings)


def plant_files_from_args(args: argparse.Namespace) -> dict[str, BeamParams | ControllerSettings | None]:
    """``beam`` and ``settings`` of ``--beam`` / ``--settings`` (each None when not given), checked as
    ``beam_from_args`` / ``settings_from_args`` do: the keywords of ``hil.rig.scenario.scenario_from_args``."""
    settings = settings_from_args(args, args.length_m)
    return {"beam": beam_from_args(args, args.length_m), "settings": settings}


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """``--interface/--channel/--bitrate`` for every verb that opens a CAN bus (one argument group).

    The options default to "not given", so ``hil.can.transport.bus_spec.resolve_bus_spec`` can fall
    back to python-can's environment and config files and then to ``auto`` (precedence: command
    line, python-can config, ``auto``).
    """
    group = parser.add_argument_group("CAN bus (default: python-can's CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE "
                                      "or config file, else auto)")
    group.add_argument("--interface", metavar="NAME",
                       help="python-can interface: socketcan, pcan, kvaser, slcan, gs_usb, ixxat, vector, virtual, "
                            "flexlink_uds, ... or auto (vcan0 where SocketCAN exists, else a UDS broker)")
    group.add_argument("--channel", metavar="CH",
                       help="the interface's channel: vcan0, can0, PCAN_USBBUS1, /dev/ttyACM0, uds:/path/broker.sock, "
                            "... ('auto' as for --interface)")
    group.add_argument("--bitrate", type=int, metavar="N",
                       help="bit rate [bit/s], 10000..1000000 (set on adapters that take it; the run's bus load "
                            "is checked against it; default the scenario's bitrate_bps, 500000)")


def bus_spec_from_args(args: argparse.Namespace) -> BusSpec:
    """The bus the parsed options name; a bad value is a ``ConfigError`` naming the field."""
    with validating():
        return resolve_bus_spec(args.interface, args.channel, args.bitrate)


def open_bus_from_args(args: argparse.Namespace, stack: ExitStack,
                       can_filters: list[dict] | None = None) -> tuple[can.BusABC, BusSpec]:
    """Open the bus the options name for a node started on its own, receiving only ``can_filters``
    (python-can filter dicts; None: everything); closed (with any broker) by ``stack``.

    ``auto`` puts a UDS broker at ``STANDALONE_BROKER_PATH`` when there is no vcan0, so a second
    node started the same way joins it. A bad option is a ``ConfigError``, a bus that does not
    open a ``BusError`` (one line each).
    """
    spec = bus_spec_from_args(args)
    with validating():
        try:
            spec = resolve_auto(spec, stack, STANDALONE_BROKER_PATH)
            bus = open_bus(spec, can_filters=can_filters)
        except can.CanError as err:
            raise BusError(str(err)) from err
    stack.callback(bus.shutdown)
    return bus, spec


def add_fixed_step_argument(parser: argparse.ArgumentParser) -> None:
    """``--fixed-step auto|c|python``: which step runs the ``fixed`` controller (``hil.core.controllers.FIXED_STEPS``)."""
    parser.add_argument("--fixed-step", choices=FIXED_STEPS, default="auto",
                        help="the fixed-point controller's step: c, the compiled C firmware step (bit-exact with the "
                             "Python model, about 7x faster); python, the Python model; auto (default), the C in "
                             "lock-step when a C compiler builds it, else (and in real time) the Python model")


def add_key_argument(parser: argparse.ArgumentParser, default: str) -> None:
    """``--key-file FILE``: the deployment's SecOC key (``flexlink keygen``); ``default`` says what happens without it."""
    parser.add_argument("--key-file", type=Path, metavar="FILE",
                        help=f"SecOC key file made by `flexlink keygen` (mode 0600), else ${KEY_FILE_ENV}; {default}")


def key_file_from_args(args: argparse.Namespace) -> Path | None:
    """``--key-file``, else ``$FLEXLINK_KEY_FILE``, else None; the file checked (``ConfigError`` naming what is wrong)."""
    path = args.key_file if args.key_file is not None else os.environ.get(KEY_FILE_ENV)
    if path is None:
        return None
    with validating():
        load_key(path)
    return Path(path)


def key_from_args(args: argparse.Namespace) -> Key:
    """The key a node must have: ``ConfigError`` when there is none (a node never runs unauthenticated)."""
    path = key_file_from_args(args)
    if path is None:
        raise ConfigError(f"no SecOC key: give --key-file FILE (make one with `flexlink keygen --out FILE`) "
                          f"or set {KEY_FILE_ENV}")
    return load_key(path)
