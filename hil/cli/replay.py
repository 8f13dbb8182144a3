"""``flexlink replay``: a HIL or deploy run's recorded frames, or a CAN capture, into a fresh controller; torque
commands bit for bit (hil.logs.replay).

An MCAP (of ``hil run`` or ``deploy run``) carries its own configuration and drive profile; a capture (candump ``.log``, ``.asc``, ``.blf``, ``.trc``, e.g. of
the C firmware on a drive) is replayed with the configuration the scenario options give (``--scenario``,
``--length-m``, ``--controller``, ... as for ``hil run``: what the drive was exported with).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hil.can.secoc import load_key
from hil.cli._args import add_key_argument, check_in_file, key_file_from_args, validating
from hil.core.controllers import NODE_CONTROLLER_KINDS
from hil.core.errors import ConfigError
from hil.logs.capture import READABLE_SUFFIXES
from hil.rig.scenario import add_scenario_arguments, scenario_from_args

HELP = ("replay a HIL or deploy run's frames (or a candump/ASC/BLF/TRC capture) into a fresh controller; exit 0 if "
        "its torque commands match bit for bit, else 1")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink replay``."""
    parser.add_argument("mcap", type=Path, metavar="RUN.mcap|CAPTURE",
                        help="HIL or deploy run log (finalised or truncated), or a capture: " + ", ".join(READABLE_SUFFIXES))
    add_scenario_arguments(parser)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", dest="settings",
                        help="replace a recorded ControllerConfig field, e.g. learning_rate=0.1 (repeatable)")
    add_key_argument(parser, "without either the recorded MACs are trusted (their freshness is still checked)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def run(args: argparse.Namespace) -> int:
    """Replay, print the comparison; 0 on a full match, 1 on any mismatch."""
    from hil.logs.replay import parse_settings, replay_capture, replay_run
    from hil.rig.run import run_config_of

    check_in_file(args.mcap, "RUN.mcap|CAPTURE")
    with validating():
        settings = parse_settings(args.settings)
        if args.controller is not None and args.controller not in NODE_CONTROLLER_KINDS:
            raise ConfigError(f"--controller {args.controller!r} is not allowed; choose one of "
                              f"{', '.join(NODE_CONTROLLER_KINDS)}")
        run_config = None if args.mcap.suffix == ".mcap" else run_config_of(scenario_from_args(args))
    key_file = key_file_from_args(args)
    key = None if key_file is None else load_key(key_file)
    try:
        if run_config is None:
            result = replay_run(args.mcap, args.controller, settings, key)
        else:
            result = replay_capture(args.mcap, run_config, args.controller, settings, key)
    except ValueError as error:  # not a HIL or deploy run's MCAP, or not a capture
        raise ConfigError(str(error)) from error
    data = result.as_dict()
    print(json.dumps(data) if args.json else _text(data))
    return 0 if result.matched else 1


def _text(data: dict) -> str:
    verdict = "MATCH" if data["matched"] else "MISMATCH"
    lines = [f"{verdict}: {data['controller']} controller{_settings(data['settings'])} on {data['mcap']}"
             f"{'' if data['complete_file'] else ' (truncated file)'}",
             f"  torque commands recorded {data['recorded']}, replayed {data['replayed']}, compared {data['compared']}, "
             f"mismatches {data['mismatches']}",
             f"  corrupted on the link (not compared) {data['corrupted_recorded']}, "
             f"replayed without a recorded answer {data['not_recorded']}",
             f"  parameter answers (ParamAck) recorded {data['acks_recorded']}, replayed {data['acks_replayed']}, "
             f"compared {data['acks_compared']}, mismatches {data['ack_mismatches']}"]
    first = data["first_mismatch"]
    if first is not None:
        lines.append(f"  first mismatch at sample {first['sample']}: recorded {first['recorded_hex']} "
                     f"{first['recorded_signals']}, replayed {first['replayed_hex']} {first['replayed_signals']}")
    ack = data["first_ack_mismatch"]
    if ack is not None:
        lines.append(f"  first ParamAck mismatch (#{ack['index']}): recorded {ack['recorded_hex']} "
                     f"{ack['recorded_signals']}, replayed {ack['replayed_hex']} {ack['replayed_signals']}")
    return "\n".join(lines)


def _settings(settings: dict) -> str:
    return "".join(f" {name}={value}" for name, value in settings.items())
