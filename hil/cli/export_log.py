"""``flexlink export-log``: a HIL run's raw CAN frames as a candump, Vector ASC/BLF or PEAK TRC capture (hil.logs.capture)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.cli._args import check_in_file, check_out_file, validating
from hil.logs.capture import FORMATS, export_capture

HELP = "write a HIL run's raw CAN frames as a capture the CAN tools read (candump .log, .asc, .blf, .trc)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink export-log``."""
    parser.add_argument("mcap", type=Path, metavar="RUN.mcap", help="HIL run log (finalised or truncated)")
    parser.add_argument("--format", choices=tuple(FORMATS), help="capture format (default: by the --out suffix: "
                        + ", ".join(f"{suffix} {name}" for name, suffix in FORMATS.items()) + ")")
    parser.add_argument("--out", type=Path, metavar="FILE", required=True, help="capture file to write")
    parser.add_argument("--channel", default="vcan0", help="channel name a candump log carries (default vcan0)")


def run(args: argparse.Namespace) -> int:
    """Export; prints what was written."""
    check_in_file(args.mcap, "RUN.mcap")
    check_out_file(args.out, "--out")
    with validating():
        frames = export_capture(args.mcap, args.out, args.format, args.channel)
    print(f"{frames} frames -> {args.out}")
    return 0
