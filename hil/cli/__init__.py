"""The ``flexlink`` command line: one module per verb in this package.

Each verb module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` (the process exit code). Verbs are discovered from the
modules of this package, so adding a verb means adding one module; a module
name's underscores become dashes on the command line (``export_c`` ->
``export-c``).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from hil.cli.errors import CliError


def _verb_modules() -> dict[str, object]:
    modules = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name.startswith("_") or info.name == "errors":
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        modules[info.name.replace("_", "-")] = module
    return modules


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, one sub-command per verb module."""
    parser = argparse.ArgumentParser(
        prog="flexlink",
        description="Flexible-link ANN controller: plant analysis, simulation, "
        "fixed-point firmware, CAN hardware-in-the-loop.",
    )
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for name, module in _verb_modules().items():
        sub = verbs.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flexlink`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except CliError as error:
        print(f"flexlink {args.verb}: error: {error}", file=sys.stderr)
        return 2
    except ValueError as error:  # configuration errors: stop before anything runs
        print(f"flexlink {args.verb}: invalid configuration: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
