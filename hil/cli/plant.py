"""``flexlink plant``: the plant node process (beam, emulated sensors and actuator) on a CAN channel."""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from contextlib import ExitStack
from pathlib import Path

from hil.can.fault_injection import SendPath
from hil.can.secoc import Key, generate_key
from hil.cli._args import (
    add_beam_argument,
    add_bus_arguments,
    add_key_argument,
    add_settings_argument,
    check_out_file,
    key_file_from_args,
    key_from_args,
    open_bus_from_args,
    validating,
)
from hil.cli._tuning import scenario_from_cli
from hil.core.errors import ConfigError
from hil.core.plant import Plant
from hil.core.reference import parse_reference
from hil.core.settings import prepare
from hil.nodes.drives.emulated_cia402 import EmulatedCiA402Plant, run_on_sync
from hil.nodes.drives.profile import plant_node
from hil.nodes.plant_node import (
    WATCHDOG_TIMEOUT_S,
    plant_report,
    run_lockstep,
    run_realtime,
    wait_for_controller,
)
from hil.nodes.realtime import add_realtime_arguments, realtime_from_args
from hil.nodes.step_log import StepLog, step_log_path
from hil.nodes.timing import LatenessStats, StopFlag, scaled_to_period
from hil.nodes.warm_up import rehearse
from hil.rig.scenario import add_scenario_arguments

HELP = "HIL plant node: simulate the beam, send sensor frames, apply torque frames (see hil.nodes.plant_node)"
EXIT_NO_CONTROLLER = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink plant``."""
    add_bus_arguments(parser)
    add_scenario_arguments(parser)
    add_beam_argument(parser)
    add_settings_argument(parser)
    parser.add_argument("--watchdog-timeout-s", type=float,
                        help=f"torque watchdog [s of plant time] (default {WATCHDOG_TIMEOUT_S} at the 8 ms period, "
                             "scaled to the scenario's period)")
    parser.add_argument("--start-timeout-s", type=float, default=30.0,
                        help="wait this long for the controller to report RUN (default 30)")
    parser.add_argument("--report", type=Path, metavar="FILE",
                        help="write the counters (JSON) here, and stream the per-sample records (hil.nodes.step_log) "
                             "to FILE with the suffix .steps")
    parser.add_argument("--stream-idle", action="store_true",
                        help="odrive: stream estimates, gauge frames and heartbeats from the start, before any client "
                             "enables the axis, as a real ODrive does (for a pre-flight rehearsal); real time only")
    add_key_argument(parser, "required with the flexlink profile (the node refuses to run without a key)")
    add_realtime_arguments(parser)


def _key(args: argparse.Namespace, profile: str) -> Key:
    """The flexlink plant needs the deployment key (it authenticates its sensor samples and setpoints); an
    emulated ODrive on its own authenticates its Setpoint frames with a key nobody else has, so a controller
    takes the setpoint from its real host only."""
    if profile == "flexlink" or key_file_from_args(args) is not None:
        return key_from_args(args)
    return Key(generate_key())


def run(args: argparse.Namespace) -> int:
    """Run the plant for the scenario's duration; exit 3 if the controller never reports RUN."""
    check_out_file(args.report, "--report")
    with validating():
        scenario = scenario_from_cli(args)
    key = _key(args, scenario.drive.profile)
    plant = Plant(scenario.settings.plant)
    watchdog_s = args.watchdog_timeout_s
    if watchdog_s is None:
        watchdog_s = scaled_to_period(WATCHDOG_TIMEOUT_S, plant.config.period_s)
    if args.stream_idle and (scenario.drive.profile != "odrive" or scenario.timing != "realtime"):
        raise ConfigError("stream_idle is allowed only with --drive odrive and --timing realtime")
    log = None if args.report is None else StepLog(step_log_path(args.report))
    node = plant_node(scenario.drive, plant, parse_reference(scenario.settings.reference), scenario.node_id,
                      watchdog_s, stream_idle=args.stream_idle, log=log, lockstep=scenario.timing == "lockstep",
                      key=key)
    steps = round(scenario.settings.duration_s / plant.config.period_s)
    if scenario.timing == "realtime":  # first calls before the first sample (hil.nodes.warm_up; a float controller
        rehearse(prepare(dataclasses.replace(scenario.settings, controller="float")), scenario.node_id)  # answers it)
    stop = StopFlag()
    with ExitStack() as stack:
        # the bus opens before the scheduler changes: a bus that fails leaves the process as it was
        bus, spec = open_bus_from_args(args, stack, node.receive_filters())
        realtime = realtime_from_args(args, "plant", scenario.timing)
        path = SendPath(bus, scenario.faults_of("plant"), seed=plant.config.seed)
        lateness = None
        loop_start_s = loop_end_s = None
        try:
            if isinstance(node, EmulatedCiA402Plant):  # SYNC-driven in both timings: the master paces the samples
                loop_start_s = time.monotonic()
                lateness = None if scenario.timing == "lockstep" else LatenessStats(plant.config.period_s)
                if not run_on_sync(node, bus, path, steps, stop, args.start_timeout_s, lateness):
                    print(f"flexlink plant: no CANopen master enabled the drive on {spec.describe()} "
                          f"within {args.start_timeout_s} s")
                    return EXIT_NO_CONTROLLER
                loop_end_s = time.monotonic()
                return 0
            if not wait_for_controller(node, bus, path, args.start_timeout_s):
                waited_for = "controller in RUN" if scenario.drive.profile == "flexlink" else "client enabled the drive"
                print(f"flexlink plant: no {waited_for} on {spec.describe()} within {args.start_timeout_s} s")
                return EXIT_NO_CONTROLLER
            loop_start_s = time.monotonic()
            if scenario.timing == "lockstep":
                run_lockstep(node, bus, path, steps, stop)
            else:
                lateness = run_realtime(node, bus, path, steps, stop)
            loop_end_s = time.monotonic()
            node.finish_run()  # the end-of-run stop on the plant's encoder (its figures in the report)
        finally:
            node.log.close()
            if args.report is not None:
                wall_s = None if loop_end_s is None else loop_end_s - loop_start_s
                args.report.write_text(json.dumps(plant_report(node, path, lateness) | {
                    "loop_wall_s": wall_s, "realtime": realtime.as_dict()}))
    return 0
