"""The ``flexlink`` command line: one module per verb in this package, dispatched by ``VERBS``.

Each verb module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` (the process exit code); ``VERBS`` maps the command-line name to it. A verb's
module is imported only when the parser needs it: a command line that names a verb builds that
verb's parser alone, so ``flexlink plant`` (a HIL run's node process) does not import the plotting,
tuning and study code of the other verbs; ``flexlink --help`` and an unknown verb build them all.

A usage mistake is argparse's (``hil.cli._parser.Parser``): the usage of the (sub-)command, one
line ``flexlink VERB ...: error: ...`` naming the closest valid option or verb, exit 2.

One error path (``main``): a ``hil.core.errors.FlexlinkError`` or an ``OSError`` (disk full,
permission denied, ...) ends the verb with one line on stderr, ``flexlink VERB: error: ...``, and
the error's exit status (2 bad arguments or configuration, 1 a run or the bus failed, 3 a run
invalidated by the harness); Ctrl-C exits 130; a closed stdout (``flexlink replay ... | head``)
ends quietly. ``--debug`` re-raises instead, with the traceback. Anything else is a bug and
keeps its traceback.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import importlib
import os
import sys
import threading
from collections.abc import Sequence
from types import ModuleType

from hil.cli._parser import Parser
from hil.core.errors import EXIT_FAILED, EXIT_INTERRUPTED, FlexlinkError

VERBS: dict[str, str] = {
    "analyze": "analyze",
    "sim": "sim",
    "paper": "paper",
    "accuracy": "accuracy",
    "tune": "tune",
    "sweep": "sweep",
    "plant": "plant",
    "controller": "controller",
    "hil": "hil",
    "identify": "identify",
    "deploy": "deploy",
    "report": "report",
    "replay": "replay",
    "export-c": "export_c",
    "export-log": "export_log",
    "keygen": "keygen",
}
"""Command-line name -> module name in this package."""


def verb_module(name: str) -> ModuleType:
    """The module of verb ``name`` (imported on first use)."""
    return importlib.import_module(f"{__name__}.{VERBS[name]}")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser, one sub-command per entry of ``VERBS`` (every one a ``Parser``); with ``argv``
    whose first word is a verb, that verb's sub-command only (the same parse, fewer imports)."""
    from hil.logs.mcap_log import package_version  # noqa: PLC0415 - with the verb's imports (``main``: no collection)

    parser = Parser(
        prog="flexlink",
        description="Flexible-link ANN controller: plant analysis, simulation, "
        "fixed-point firmware, CAN hardware-in-the-loop.",
    )
    parser.add_argument("--version", action="version", version=f"flexlink {package_version()}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error instead of one line")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for name in _verbs_needed(argv):
        module = verb_module(name)
        sub = verbs.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run)
    return parser


def _verbs_needed(argv: Sequence[str] | None) -> list[str]:
    """The verb ``argv`` names (after the global options), else every verb."""
    words = [word for word in (sys.argv[1:] if argv is None else argv) if word != "--debug"]
    return [words[0]] if words and words[0] in VERBS else list(VERBS)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flexlink`` console script (see the module docstring)."""
    collecting = gc.isenabled()
    gc.disable()  # the verb's imports (numpy, scipy, cantools, ...) build no garbage: 10-20 % of their CPU were collections
    try:
        parser = build_parser(argv)
    finally:
        if collecting:
            gc.enable()
    args = parser.parse_args(argv)
    code = _run(args)
    if argv is None and getattr(args, "exit_at_once", False):
        _exit_at_once(code)
    return code


def _run(args: argparse.Namespace) -> int:
    """The verb's exit status, through the one error path (see the module docstring)."""
    try:
        code = int(args._run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the error path, not at interpreter exit
        return code
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_FAILED
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"flexlink {args.verb}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (FlexlinkError, OSError) as error:
        if args.debug:
            raise
        print(f"flexlink {getattr(args, 'error_prefix', args.verb)}: error: {describe(error)}", file=sys.stderr)
        return error.exit_code if isinstance(error, FlexlinkError) else EXIT_FAILED


def _exit_at_once(code: int) -> None:
    """End the process with ``code`` now, without the interpreter's teardown of its modules (numpy, scipy, the
    run's data: 0.1 s on a quiet host, 0.6-0.7 s on a loaded one): for a verb that closed every file and waited for
    every child it started (``hil run``: its MCAP finalised, its report written, its processes ended), in a process
    that runs no other thread. The ``atexit`` handlers run first (a profiler's dump, say) and stdout and stderr are
    flushed; with a thread still running, the interpreter's own exit."""
    if threading.active_count() > 1:
        return
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``_silence_stdout``), a closed stream
            pass
    os._exit(code)


def describe(error: BaseException) -> str:
    """One line for ``error``: an ``OSError`` as ``what: path`` (``No space left on device: 'run.mcap'``)."""
    if isinstance(error, OSError) and error.strerror:
        where = f": {error.filename!r}" if error.filename is not None else ""
        return f"{error.strerror}{where}"
    return " ".join(str(error).split()) or type(error).__name__


def _silence_stdout() -> None:
    """A reader closed our stdout: point it at /dev/null so the interpreter's final flush is quiet too."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
