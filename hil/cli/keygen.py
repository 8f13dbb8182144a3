"""``flexlink keygen``: a new per-deployment SecOC key (AES-128) in a file readable by its owner only."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.can.secoc import write_key_file
from hil.cli._args import check_out_file
from hil.core.errors import ConfigError

HELP = "make a SecOC key file (16 random bytes as hex, mode 0600) for --key-file of plant, controller, hil run"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink keygen``."""
    parser.add_argument("--out", type=Path, required=True, metavar="FILE",
                        help="the key file to create (refused if it exists; the key is never printed)")


def run(args: argparse.Namespace) -> int:
    """Write the key file; print its path (never the key)."""
    if args.out.exists():
        raise ConfigError(f"--out {str(args.out)!r} exists; a key file is never overwritten (remove it first)")
    check_out_file(args.out, "--out")
    write_key_file(args.out)
    print(f"flexlink keygen: wrote a new key to {args.out} (mode 0600); give it to both nodes with --key-file")
    return 0
