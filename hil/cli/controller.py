"""``flexlink controller``: the controller node process (firmware model behind CAN) on a CAN channel."""

from __future__ import annotations

import argparse
import json
import time
from contextlib import ExitStack
from pathlib import Path

from hil.can.fault_injection import SendPath
from hil.cli._args import add_bus_arguments, check_out_file, open_bus_from_args, validating
from hil.core.settings import prepare
from hil.nodes.controller_node import LOCKSTEP_SENSOR_TIMEOUT_S, ControllerNode, controller_report, run_controller
from hil.nodes.drives.profile import controller_link
from hil.nodes.realtime import add_realtime_arguments, realtime_from_args
from hil.nodes.timing import StopFlag
from hil.rig.scenario import add_scenario_arguments, scenario_from_args

HELP = "HIL controller node: the firmware model behind the CAN layer, until SIGTERM (see hil.nodes.controller_node)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink controller``."""
    add_bus_arguments(parser)
    add_scenario_arguments(parser)
    parser.add_argument("--report", type=Path, metavar="FILE", help="write counters and final state (JSON) here")
    add_realtime_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Serve sensor frames until SIGTERM/SIGINT, then write the report."""
    check_out_file(args.report, "--report")
    with validating():
        scenario = scenario_from_args(args)
        parts = prepare(scenario.settings)  # commissioning: the configuration is filled from the plant model
    lockstep = scenario.timing == "lockstep"
    node = ControllerNode(parts.controller, scenario.node_id,
                          sensor_timeout_s=LOCKSTEP_SENSOR_TIMEOUT_S if lockstep else None,
                          max_age_s=None if lockstep else parts.config.period_s,
                          drive=controller_link(scenario.drive, parts.config.encoder_counts_per_rev))
    stop = StopFlag()
    realtime = realtime_from_args(args, "controller", scenario.timing)
    with ExitStack() as stack:
        bus, _ = open_bus_from_args(args, stack)
        path = SendPath(bus, scenario.faults_of("controller"), seed=scenario.settings.plant.seed + 1)
        start_s = time.monotonic()
        try:
            run_controller(node, bus, path, stop, lambda: time.monotonic() - start_s)
        finally:
            if args.report is not None:
                args.report.write_text(json.dumps(controller_report(node, path) | {"realtime": realtime.as_dict()}))
    return 0
