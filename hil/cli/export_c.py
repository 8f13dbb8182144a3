"""``flexlink export-c``: the C firmware bundle for one configuration and set of weights."""

from __future__ import annotations

import argparse
from pathlib import Path

from firmware_model.c_bundle import export_bundle
from firmware_model.c_params import load_config_json
from firmware_model.config import ControllerConfig
from firmware_model.weights import Weights
from hil.can.protocol import DBC_PATH
from hil.cli.errors import CliError

HELP = "write the C firmware bundle (sources, parameters header, CAN code, Makefile, golden vectors)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink export-c``."""
    parser.add_argument("--config", type=Path, metavar="FILE.json", help="ControllerConfig fields as JSON (default: defaults)")
    parser.add_argument("--weights", type=Path, metavar="FILE.npz", help="trained weights (default: the config's initial weights)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="bundle directory (created)")
    parser.add_argument(
        "--golden-steps", type=int, default=2000, metavar="N",
        help="steps of golden vectors from the Python model for `make check` (default 2000; 0: none)",
    )


def run(args: argparse.Namespace) -> int:
    """Write the bundle and list what was written."""
    for name in ("config", "weights"):
        path = getattr(args, name)
        if path is not None and not path.is_file():
            raise CliError(f"--{name} {path}: no such file")
    if args.golden_steps < 0:
        raise CliError(f"--golden-steps {args.golden_steps}: must be >= 0")
    if args.out.exists() and not args.out.is_dir():
        raise CliError(f"--out {args.out}: exists and is not a directory")
    config = load_config_json(args.config) if args.config else ControllerConfig()
    weights = Weights.load(args.weights) if args.weights else None
    written = export_bundle(args.out, config, weights, DBC_PATH, golden_steps=args.golden_steps)
    for path in written:
        print(f"wrote {path}")
    print(f"next: make -C {args.out} check  (host), make -C {args.out} cortex-m4")
    return 0
