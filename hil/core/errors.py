"""The flexlink error tree: what a user can get wrong, what the bus or a run can do to them.

Modelled on python-can's ``can/exceptions.py``: one base, a few kinds a caller can tell apart.
The command line (``hil.cli``) turns each into one line on stderr and an exit status
(``exit_code``); anything else is a bug and keeps its traceback.

``FlexlinkError``
 ├── ``ConfigError`` (also a ``ValueError``): a bad argument, option, file or scenario value,
 │   raised before any work starts — exit 2
 ├── ``BusError``: a CAN channel that cannot be opened or broke during a run — exit 1
 ├── ``RunFailed``: a run that ran and did not do what was asked — exit 1
 └── ``RunInvalid``: a run whose result says nothing about the controller (the harness itself
     missed its deadlines beyond the watchdog horizon) — exit 3
"""

from __future__ import annotations

EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INVALID = 3
EXIT_INTERRUPTED = 130


class FlexlinkError(Exception):
    """Base of every error flexlink expects; ``exit_code`` is the command line's exit status."""

    exit_code = EXIT_FAILED


class ConfigError(FlexlinkError, ValueError):
    """A bad argument, option, input file or scenario value (caught before anything runs)."""

    exit_code = EXIT_USAGE


class BusError(FlexlinkError):
    """A CAN channel (SocketCAN interface or UDS broker) that cannot be opened or failed."""


class RunFailed(FlexlinkError):
    """A run that ran but did not finish as asked (a node died, a file could not be written)."""


class RunInvalid(FlexlinkError):
    """A run whose verdict is void: the harness, not the controller, missed its deadlines."""

    exit_code = EXIT_INVALID
