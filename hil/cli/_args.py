"""Arguments several verbs share, and their checks: output paths, CAN channels, input files.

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
from contextlib import contextmanager
from pathlib import Path

import can

from hil.can.transport import open_bus
from hil.core.errors import BusError, ConfigError

CHANNEL_HELP = "CAN channel: vcan0, can0, ... (SocketCAN) or uds:/path/broker.sock (flexlink UDS broker)"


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


def add_channel_argument(parser: argparse.ArgumentParser, *, default: str | None = None, help: str = CHANNEL_HELP) -> None:
    """``--channel``: required unless ``default`` is given."""
    parser.add_argument("--channel", required=default is None, default=default, help=help)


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


def open_channel(channel: str, can_filters: list[dict] | None = None) -> can.BusABC:
    """The bus of ``channel`` (``hil.can.transport.open_bus``) receiving only ``can_filters`` (python-can
    filter dicts; None: everything), or a ``BusError`` saying why it cannot open."""
    with validating():
        try:
            return open_bus(channel, can_filters=can_filters)
        except can.CanError as err:
            raise BusError(str(err)) from err

