"""``flexlink controller``: the controller node process (firmware model behind CAN) on a CAN channel."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_model.config import ControllerConfig
from firmware_model.weights import Weights
from hil.can.secoc import load_raw_key
from hil.can.fault_injection import SendPath
from hil.can.freshness_store import NvmCounter
from hil.cli._args import (
    add_beam_argument,
    add_bus_arguments,
    add_fixed_step_argument,
    add_key_argument,
    add_settings_argument,
    check_out_file,
    key_file_from_args,
    key_from_args,
    open_bus_from_args,
    validating,
)
from hil.cli._tuning import scenario_from_cli
from hil.core.controllers import PIL_KIND, build_controller, fixed_step_kind
from hil.core.errors import ConfigError
from hil.core.settings import SimParts, prepare
from hil.nodes.controller_node import LOCKSTEP_SENSOR_TIMEOUT_S, ControllerNode, controller_report, run_controller
from hil.nodes.drives.profile import controller_link
from hil.nodes.realtime import add_realtime_arguments, realtime_from_args
from hil.nodes.timing import StopFlag, scaled_to_period
from hil.nodes.warm_up import rehearse
from hil.rig.scenario import Scenario, add_scenario_arguments

if TYPE_CHECKING:
    from hil.nodes.pil_node import PilNode

HELP = "HIL controller node: the firmware model behind the CAN layer, until SIGTERM (see hil.nodes.controller_node)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink controller``."""
    add_bus_arguments(parser)
    add_scenario_arguments(parser)
    add_beam_argument(parser)
    add_settings_argument(parser)
    parser.add_argument("--report", type=Path, metavar="FILE", help="write counters and final state (JSON) here")
    add_key_argument(parser, "required (the node refuses to run without a key)")
    parser.add_argument("--nvm-file", type=Path, metavar="FILE",
                        help="the trip counter's NVM page (2 KiB, created and commissioned at first use): freshness "
                             "that survives a restart (protocol version 5, docs/security.md); with controller = pil the "
                             "board's NVM page, loaded at boot and written back at exit; default none (trip 0)")
    add_fixed_step_argument(parser)
    add_realtime_arguments(parser)
    pil = parser.add_argument_group("pil (scenario controller = \"pil\": the firmware image in the emulator)")
    pil.add_argument("--pil-crc", choices=("auto", "unit", "software"), default="auto",
                     help="the image's weight CRC: the CRC unit, the software table CRC, or auto (default: the CRC "
                          "unit when the board layer drives one)")


def _sensor_timeout_s(scenario: Scenario, config: ControllerConfig) -> float:
    """The node's sensor timeout: the lock-step one, the scenario's own, or the default scaled to the period."""
    if scenario.timing == "lockstep":
        return LOCKSTEP_SENSOR_TIMEOUT_S
    if "sensor_timeout_s" in scenario.settings.controller_settings:
        return config.sensor_timeout_s
    return scaled_to_period(config.sensor_timeout_s, config.period_s)


def run(args: argparse.Namespace) -> int:
    """Serve sensor frames until SIGTERM/SIGINT, then write the report."""
    check_out_file(args.report, "--report")
    key = key_from_args(args)
    with validating():
        scenario = scenario_from_cli(args)
        parts = prepare(scenario.settings)  # commissioning: the configuration is filled from the plant model
        pil = scenario.settings.controller == PIL_KIND
        kind, notice = fixed_step_kind(scenario.settings.controller, scenario.timing, args.fixed_step, parts.config)
        if kind != scenario.settings.controller:  # the same controller, its step compiled: the same numbers
            weights = None if scenario.settings.weights_path is None else Weights.load(scenario.settings.weights_path)
            parts = dataclasses.replace(parts, controller=build_controller(kind, parts.config, parts.plant, weights))
        freshness = None if args.nvm_file is None or pil else NvmCounter.open(args.nvm_file)
    if pil:
        node = _pil_node(args, scenario, parts)
    else:
        node = ControllerNode(parts.controller, scenario.node_id, key=key,
                              sensor_timeout_s=_sensor_timeout_s(scenario, parts.config),
                              max_age_s=None if scenario.timing == "lockstep" else parts.config.period_s,
                              drive=controller_link(scenario.drive, parts.config.encoder_counts_per_rev,
                                                    parts.config.period_s, parts.config.torque_limit_nm,
                                                    lockstep=scenario.timing == "lockstep"),
                              freshness=freshness,
                              last_sample=round(scenario.settings.duration_s / parts.config.period_s) - 1)
    if notice is not None:
        print(f"flexlink controller: note: {notice}", file=sys.stderr)
    if scenario.timing == "realtime" and not pil:
        rehearse(prepare(scenario.settings), scenario.node_id)  # first calls before the first sample (hil.nodes.warm_up)
    stop = StopFlag()
    with ExitStack() as stack:
        # the bus opens before the scheduler changes: a bus that fails leaves the process as it was
        bus, _ = open_bus_from_args(args, stack, node.receive_filters())
        realtime = realtime_from_args(args, "controller", scenario.timing)
        path = SendPath(bus, scenario.faults_of("controller"), seed=scenario.settings.plant.seed + 1)
        start_s = time.monotonic()
        try:
            run_controller(node, bus, path, stop, lambda: time.monotonic() - start_s,
                           torque_first=scenario.timing != "lockstep")
        finally:
            if pil and args.nvm_file is not None:
                node.runner.save_nvm()
            if args.report is not None:
                report = node.report() | {"send_path": path.stats()} if pil else controller_report(node, path)
                report["step"] = "pil" if pil else step_name(kind)
                args.report.write_text(json.dumps(report | {"realtime": realtime.as_dict()}))
    return 0


def step_name(kind: str) -> str:
    """What ran a ``kind`` controller's step: ``c`` (the compiled C) or ``python`` (a Python model)."""
    return "c" if kind == "c" else "python"


def _pil_node(args: argparse.Namespace, scenario: Scenario, parts: SimParts) -> PilNode:
    """The firmware image for the scenario's configuration and weights on the HIL board (the flexlink profile only;
    the emulator's modules imported only here: a Python controller node starts without them)."""
    from hil.nodes.pil_node import build_pil_node  # noqa: PLC0415

    if scenario.drive.profile != "flexlink":
        raise ConfigError(f"scenario drive.profile = {scenario.drive.profile!r}: --controller pil runs the flexlink "
                          "profile only")
    weights = None if scenario.settings.weights_path is None else Weights.load(scenario.settings.weights_path)
    return build_pil_node(parts.config, load_raw_key(key_file_from_args(args)), scenario.node_id,
                          lockstep=scenario.timing == "lockstep",
                          sensor_timeout_s=_sensor_timeout_s(scenario, parts.config), weights=weights,
                          nvm_file=args.nvm_file,
                          hw_crc=None if args.pil_crc == "auto" else args.pil_crc == "unit")
