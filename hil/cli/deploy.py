"""``flexlink deploy check`` (pre-flight checklist, never enables torque), ``flexlink deploy run`` (the controller against
the drive) and ``flexlink deploy calibrate`` (gauge tare, gain, polarity, encoder zero, torque sign into a settings file)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
from contextlib import ExitStack
from pathlib import Path

from hil.cli._args import (
    add_beam_argument,
    add_bus_arguments,
    add_out_argument,
    add_settings_argument,
    check_out_dir,
    open_bus_from_args,
    plant_files_from_args,
    validating,
)
from hil.cli._tuning import scenario_from_cli
from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.core.errors import EXIT_INTERRUPTED, EXIT_USAGE, ConfigError, RunFailed
from hil.core.jsonvalue import to_json_value
from hil.core.settings_file import ControllerSettings, dump_settings
from hil.core.settings import prepare
from hil.nodes.drives.base import GEAR_RATIO_RANGE
from hil.nodes.timing import StopFlag
from hil.rig.calibrate import START_TIMEOUT_S, calibration_of, estimate, plan_for, record_over_bus, with_calibration
from hil.rig.deploy import FIRST_MOTION, DeployDrive, Limits, deploy_run
from hil.rig.preflight.checklist import CheckItem, format_checklist
from hil.rig.preflight.cia402 import cia402_checklist, listen_cia402
from hil.rig.preflight.odrive import listen_odrive, odrive_checklist
from hil.rig.run import default_out_dir
from hil.rig.scenario import Scenario, add_scenario_arguments, scenario_data_from_args, scenario_from_dict

TORQUE_LIMIT_RANGE_NM = (1e-4, 1e3)
"""Allowed ``--torque-limit-nm`` [N*m at the hub]."""
HELP = ("deploy to a real drive: 'check' runs the pre-flight checklist (listens, never enables torque); "
        "'run' runs the controller against the drive, logged to MCAP")
EXIT_FAILED = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink deploy``: the ``check`` and ``run`` sub-commands (``--drive odrive|cia402``)."""
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    check = actions.add_parser("check", help="pre-flight checklist; exit 1 on any failed line", description=HELP)
    add_bus_arguments(check)
    add_scenario_arguments(check)
    add_beam_argument(check)
    add_settings_argument(check)
    _add_arm_arguments(check)
    check.add_argument("--drive-torque-limit-nm", type=float, metavar="NM",
                       help="odrive: the drive's configured torque limit [N*m, motor side] (CANSimple cannot read it "
                       "back; cia402 reads 0x6072)")
    check.add_argument("--drive-watchdog-s", type=float, metavar="S",
                       help="odrive: the drive's configured watchdog timeout [s] (cia402 reads 0x1016)")
    check.add_argument("--listen-s", type=float, default=1.0, help="how long to listen [s] (default 1, 0.3..30)")
    check.add_argument("--json", action="store_true", help="print the checklist as JSON")
    check.set_defaults(_action=_check)
    run_parser = actions.add_parser("run", help="the controller against the drive; stops to zero torque on Ctrl-C "
                                    "(exit 130), a fault or a limit breach", description=HELP)
    add_bus_arguments(run_parser)
    add_scenario_arguments(run_parser)
    add_beam_argument(run_parser)
    add_settings_argument(run_parser)
    add_out_argument(run_parser, "run directory (default runs/<time>-deploy)")
    _add_arm_arguments(run_parser)
    run_parser.add_argument("--drive-torque-limit-nm", type=float, metavar="NM",
                            help="odrive: the drive's configured torque limit [N*m, motor side]; a controller limit "
                            "above it (at the hub) is refused (cia402 reads 0x6072 x 0x6076)")
    run_parser.add_argument("--learning", choices=("on", "off"),
                            help="learning during the run (default: the controller's configuration, printed)")
    run_parser.add_argument("--hub-angle-limit-rad", type=float, default=Limits.hub_angle_rad,
                            help=f"stop beyond this |hub angle| [rad] (default {Limits.hub_angle_rad:.4g})")
    run_parser.add_argument("--hub-velocity-limit-rad-s", type=float, default=Limits.hub_velocity_rad_s,
                            help=f"stop beyond this |hub velocity| [rad/s] (default {Limits.hub_velocity_rad_s:g})")
    run_parser.add_argument("--save-weights", type=Path, metavar="FILE.npz",
                            help="after the run, save the learned weights there (load them again with a settings "
                            "file's weights or sim --weights)")
    run_parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    run_parser.set_defaults(_action=_run)
    _add_calibrate(actions)


def _add_calibrate(actions: argparse._SubParsersAction) -> None:
    calibrate = actions.add_parser("calibrate", description=HELP, help="gauge tare, gain and polarity, encoder zero "
                                   "and torque sign from a small torque doublet, into the settings file's [calibration]")
    add_bus_arguments(calibrate)
    add_scenario_arguments(calibrate)
    add_beam_argument(calibrate)
    add_settings_argument(calibrate)
    calibrate.add_argument("--write", type=Path, metavar="FILE.toml",
                           help="the settings file to write (default: the --settings file, its [calibration] replaced)")
    calibrate.add_argument("--pulse-nm", type=float, metavar="NM",
                           help="the doublet's torque [N*m] (default 10 %% of the torque limit)")
    calibrate.add_argument("--hub-angle-limit-rad", type=float, default=Limits.hub_angle_rad,
                           help=f"stop beyond this |hub travel| [rad] (default {Limits.hub_angle_rad:.4g})")
    calibrate.add_argument("--start-timeout-s", type=float, default=START_TIMEOUT_S, metavar="S",
                           help=f"wait this long for the drive's heartbeat [s] (default {START_TIMEOUT_S:g}, 0.1..600)")
    calibrate.add_argument("--json", action="store_true", help="print the estimate as JSON")
    calibrate.set_defaults(_action=_calibrate)


def _add_arm_arguments(parser: argparse.ArgumentParser) -> None:
    low, high = GEAR_RATIO_RANGE
    parser.add_argument("--torque-limit-nm", type=float, metavar="NM",
                        help="the controller's torque limit at the hub [N*m] (default: the settings file's or the "
                        "scenario's torque_limit_nm)")
    parser.add_argument("--gear-ratio", type=float, metavar="N",
                        help=f"motor revolutions per hub revolution ({low:g}..{high:g}; default: the settings file's "
                        "gear_ratio, else 1): the drive's motor angles and torques are converted with it")


def _deploy_scenario(args: argparse.Namespace, first_motion: bool = False) -> tuple[Scenario, float]:
    """The scenario with the controller's command limit set from ``--torque-limit-nm`` (at the hub, over the
    settings file's / scenario's ``torque_limit_nm``), and the arm's gear ratio (``--gear-ratio`` over the
    model's); with ``first_motion`` (``deploy run``) no reference (flag or scenario file) means ``FIRST_MOTION``."""
    if first_motion and args.reference is None and args.scenario is None:
        args.reference = FIRST_MOTION
    with validating():
        scenario = scenario_from_cli(args)
        plant = prepare(scenario.settings).plant.config
    model_ratio = plant.beam.gear_ratio
    gear_ratio = model_ratio if args.gear_ratio is None else args.gear_ratio
    low, high = GEAR_RATIO_RANGE
    if not low <= gear_ratio <= high:
        raise ConfigError(f"gear_ratio = {gear_ratio!r} is out of range; allowed {low:g} <= gear_ratio <= {high:g}")
    hub_limit_nm = plant.torque_limit_nm if args.torque_limit_nm is None else args.torque_limit_nm
    low, high = TORQUE_LIMIT_RANGE_NM
    if not low <= hub_limit_nm <= high:
        raise ConfigError(f"torque_limit_nm = {hub_limit_nm!r} is out of range; allowed {low:g} <= torque_limit_nm "
                          f"<= {high:g} [N*m at the hub]")
    data = dict(scenario.data)
    data["plant"] = dict(data.get("plant", {})) | {"torque_limit_nm": hub_limit_nm / model_ratio}
    with validating():
        return scenario_from_dict(data), gear_ratio


def run(args: argparse.Namespace) -> int:
    """``check`` or ``run``."""
    return args._action(args)


def _run(args: argparse.Namespace) -> int:
    """The deploy run; exit 130 when Ctrl-C (SIGINT) stopped it (the drive at zero torque, the log of what
    ran written), else 1 unless it ran its duration (or was stopped by SIGTERM) without a fault."""
    with validating():
        limits = Limits(args.hub_angle_limit_rad, args.hub_velocity_limit_rad_s)
    scenario, gear_ratio = _deploy_scenario(args, first_motion=True)
    _check_drive(scenario, "run")
    if scenario.drive.profile == "cia402" and args.drive_torque_limit_nm is not None:
        raise ConfigError("drive_torque_limit_nm is not allowed with --drive cia402; allowed with --drive odrive only "
                          "(the cia402 master reads the drive's own 0x6072 and 0x6076)")
    _check_save_weights(args.save_weights, scenario)
    with validating():
        drive = DeployDrive(gear_ratio, args.drive_torque_limit_nm)
    out = args.out if args.out is not None else default_out_dir("deploy")
    check_out_dir(out)
    stop = StopFlag()
    learning = None if args.learning is None else args.learning == "on"
    with ExitStack() as stack:
        bus, _ = open_bus_from_args(args, stack)
        summary = deploy_run(scenario, bus, out, limits, stop, settings_file=args.settings, drive=drive,
                             learning=learning, save_weights=args.save_weights)
    print(json.dumps(summary) if args.json else "\n".join(f"  {k}: {v}" for k, v in summary.items()))
    if str(summary["stopped_by"]).startswith("refused: "):
        print(f"flexlink deploy: {summary['stopped_by']}", file=sys.stderr)
        return EXIT_USAGE
    if stop.signum == signal.SIGINT:
        print("flexlink deploy: interrupted: drive stopped at zero torque, log of what ran written", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0 if summary["stopped_by"] in ("duration", "stop signal") else EXIT_FAILED


def _check(args: argparse.Namespace) -> int:
    """Listen, print one line per check, exit 1 when any failed."""
    if not 0.3 <= args.listen_s <= 30.0:
        raise ConfigError(f"listen_s = {args.listen_s!r} is out of range; allowed 0.3 <= listen_s <= 30")
    scenario, gear_ratio = _deploy_scenario(args)
    _check_drive(scenario, "check")
    profile = scenario.drive.profile
    if profile == "cia402":
        for option in ("drive_torque_limit_nm", "drive_watchdog_s"):
            if getattr(args, option) is not None:
                raise ConfigError(f"{option} is not allowed with --drive cia402; allowed with --drive odrive only "
                                  "(the cia402 check reads the drive's own 0x6072 and 0x1016)")
    with validating():
        parts = prepare(scenario.settings)
    config = parts.config
    hub_limit_nm = config.torque_limit_nm * parts.plant.config.beam.gear_ratio
    node_id = scenario.drive.node_id
    with ExitStack() as stack:
        bus, spec = open_bus_from_args(args, stack)
        if profile == "odrive":
            items = odrive_checklist(listen_odrive(bus, node_id, scenario.node_id, args.listen_s), config.period_s,
                                     hub_limit_nm, args.drive_torque_limit_nm, args.drive_watchdog_s, gear_ratio)
        else:
            items = cia402_checklist(listen_cia402(bus, node_id, scenario.node_id, config.period_s, args.listen_s),
                                     node_id, hub_limit_nm, config.encoder_counts_per_rev, gear_ratio=gear_ratio)
    _print_checklist(items, f"pre-flight, {profile} node {node_id} on {spec.describe()}:", args.json)
    return 0 if all(i.passed for i in items) else EXIT_FAILED


def _check_save_weights(path: Path | None, scenario: Scenario) -> None:
    """``--save-weights``: an ``.npz`` in an existing directory, and a controller that has weights."""
    if path is None:
        return
    if path.suffix != ".npz":
        raise ConfigError(f"save_weights = {str(path)!r} is not allowed; allowed a file name ending in .npz")
    if not path.parent.is_dir():
        raise ConfigError(f"save_weights = {str(path)!r}: directory {str(path.parent)!r} does not exist")
    if scenario.settings.controller not in ("fixed", "float", "c"):
        raise ConfigError(f"save_weights is not allowed with controller = {scenario.settings.controller!r}; "
                          "allowed fixed, float, c (the ANN controllers)")


def _check_drive(scenario: Scenario, action: str) -> None:
    """A drive profile, and with cia402 a node id other than the master's own (its heartbeat 0x700 + 127)."""
    drive = scenario.drive
    if drive.profile not in ("odrive", "cia402"):
        raise ConfigError(f"drive = {drive.profile!r} is not allowed in deploy {action}; allowed odrive, cia402")
    if drive.profile == "cia402" and drive.node_id == DEFAULT_MASTER_NODE_ID:
        raise ConfigError(f"node_id = {drive.node_id} is not allowed with --drive cia402 (the master's own node id); "
                          f"allowed 1 <= node_id <= {DEFAULT_MASTER_NODE_ID - 1}")


def _print_checklist(items: list[CheckItem], header: str, as_json: bool) -> None:
    if as_json:
        print(json.dumps([{"check": i.name, "passed": i.passed, "detail": i.detail} for i in items]))
    else:
        print("\n".join([header, *format_checklist(items)]))


def _calibrate(args: argparse.Namespace) -> int:
    """The doublet against the drive, the estimate against the settings' (or --beam's) model, the [calibration]
    written; exit 1 (nothing written) on a reversed torque sign or a failed run."""
    if not 0.1 <= args.start_timeout_s <= 600.0:
        raise ConfigError(f"start_timeout_s = {args.start_timeout_s!r} is out of range; allowed 0.1 <= start_timeout_s "
                          "<= 600")
    with validating():
        Limits(hub_angle_rad=args.hub_angle_limit_rad)  # a finite limit > 0
        files = plant_files_from_args(args)
        if args.write is None and files["settings"] is None:
            raise ConfigError("write = None is not allowed without --settings; give --settings FILE (its "
                              "[calibration] replaced) or --write FILE.toml")
        data = scenario_data_from_args(args, **files)
        data["tuned"] = False  # the doublet needs the model, not a tuned controller
        scenario = scenario_from_dict(data)
        plant_config = scenario.settings.plant
        plan = plan_for(plant_config, args.hub_angle_limit_rad, args.pulse_nm)
    _check_drive(scenario, "calibrate")
    settings = files["settings"] or ControllerSettings(beam=plant_config.beam, controller={},
                                                       gauge_xi=plant_config.gauge_xi,
                                                       torque_limit_nm=plant_config.torque_limit_nm)
    stop = StopFlag()
    with ExitStack() as stack:
        bus, _ = open_bus_from_args(args, stack)
        record = _record(args, scenario, plan, bus, stop)
    try:
        found = estimate(record, plant_config)
    except ValueError as err:  # the hub did not move: a run's outcome, not an argument
        raise RunFailed(f"calibration: {err}; nothing was written") from None
    print(json.dumps(to_json_value(dataclasses.asdict(found))) if args.json
          else "\n".join(f"  {k}: {v}" for k, v in dataclasses.asdict(found).items()))
    calibration = calibration_of(found, plan.pulse_nm)
    path = dump_settings(with_calibration(settings, calibration), args.write or args.settings,
                         comment="settings with the [calibration] of flexlink deploy calibrate")
    print(f"wrote [calibration] into {path}", file=sys.stderr)
    return 0


def _record(args: argparse.Namespace, scenario: Scenario, plan, bus, stop: StopFlag):
    """The doublet's record, in real time (the settings' sensor timeout applies)."""
    return record_over_bus(scenario.settings.plant, scenario.drive, scenario.node_id, bus, plan,
                           args.hub_angle_limit_rad, stop, start_timeout_s=args.start_timeout_s,
                           sensor_timeout_s=scenario.settings.controller_settings.get("sensor_timeout_s"))
