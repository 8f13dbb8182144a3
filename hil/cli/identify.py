"""``flexlink identify``: excite the arm, fit the beam model to the capture, write DIR/beam.toml (``docs/identify.md``).

The beam file (``--beam``) holds what was measured -- length, cross-section, density, and the tip mass if
it has the key ``tip_mass_kg`` (weighed: held fixed; ``--fit-tip-mass`` fits it from that start) -- and
every other field is a starting guess. The experiment runs over the bus against the plant process of
the drive profile (``hil.rig.identify``), or in process with ``--in-process``; the emulated rig's own
beam and errors come from the ``--rig-*`` options (default: the beam file, the realistic sensors).
Exit 0 with DIR/beam.toml, DIR/identify.mcap, DIR/report.md; 1 when the fit does not validate (no
beam.toml, the report says why); 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json
import tomllib
from dataclasses import asdict, replace
from pathlib import Path

from flexsim.beam_file import dump_beam
from flexsim.faults import Fault
from flexsim.excitation import MAX_DURATION_S, MIN_DURATION_S, design_excitation
from flexsim.identification import FitResult, identify
from flexsim.params import BeamParams
from hil.can.transport.bus_spec import check_multi_process
from hil.cli._args import (
    add_beam_argument,
    add_bus_arguments,
    add_key_argument,
    add_out_argument,
    beam_from_args,
    bus_spec_from_args,
    check_out_dir,
    key_file_from_args,
    validating,
)
from hil.core.errors import ConfigError, RunFailed
from hil.core.plant import PlantConfig, plant_gauges
from hil.logs.mcap_log import RunLog
from hil.nodes.drives.base import PROFILES
from hil.rig.identify import read_capture, replica_of, run_in_process, run_over_bus, write_capture
from hil.rig.identify_report import report_markdown, write_figures

HELP = "identify the beam (EI, hub inertia, tip mass, damping, friction, gauge gain/offset, torque constant) from a capture"
MEASURED_FIELDS = ("length_m", "width_m", "height_m", "density_kgm3", "gear_ratio", "rotor_inertia_kgm2",
                   "stribeck_velocity_rad_s")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink identify``."""
    add_beam_argument(parser)
    parser.add_argument("--drive", choices=PROFILES, default="flexlink", help="drive profile of the plant (default flexlink)")
    parser.add_argument("--node-id", type=int, default=0, metavar="N", help="the arm's flexlink node id 0..7 (default 0)")
    add_bus_arguments(parser)
    parser.add_argument("--in-process", action="store_true", help="run the experiment without a bus")
    parser.add_argument("--duration-s", type=float, default=60.0, metavar="S",
                        help=f"experiment length [s], {MIN_DURATION_S:g}..{MAX_DURATION_S:g} (default 60)")
    parser.add_argument("--torque-limit-nm", type=float, default=2.0, help="drive torque limit [N*m] (default 2)")
    parser.add_argument("--angle-limit-rad", type=float, default=1.0, help="hub angle envelope [rad] (default 1)")
    parser.add_argument("--rate-limit-rad-s", type=float, default=4.0, help="hub rate envelope [rad/s] (default 4)")
    parser.add_argument("--fit-tip-mass", action="store_true",
                        help="fit the tip mass even though the beam file gives tip_mass_kg (else held as weighed)")
    rig = parser.add_argument_group("emulated rig (the plant process / in-process plant)")
    rig.add_argument("--rig-beam", type=Path, metavar="FILE.toml", help="the emulated rig's true beam (default --beam)")
    rig.add_argument("--rig-seed", type=int, default=0, help="sensor noise seed (default 0)")
    rig.add_argument("--rig-torque-constant-scale", type=float, default=1.0, help="delivered / commanded torque")
    rig.add_argument("--rig-gauge-gain", type=float, default=1.0, help="real / nominal gauge slope")
    rig.add_argument("--rig-gauge-offset-counts", type=float, default=0.0, help="extra gauge offset [counts]")
    add_key_argument(parser, "without either the run makes a key of its own")
    add_out_argument(parser, "output directory: beam.toml, identify.mcap, report.md and its figures", required=True)


def _check(args: argparse.Namespace) -> tuple[BeamParams, BeamParams, bool]:
    """(guess, rig beam, tip mass held); ``ConfigError`` naming the option."""
    if args.beam is None:
        raise ConfigError("--beam FILE.toml is required: the measured beam (length, cross-section, density) and the guesses")
    guess = beam_from_args(args, None)
    rig = guess
    if args.rig_beam is not None:
        rig_args = argparse.Namespace(beam=args.rig_beam)
        rig = beam_from_args(rig_args, None)
    if not MIN_DURATION_S <= args.duration_s <= MAX_DURATION_S:
        raise ConfigError(f"--duration-s {args.duration_s:g} is out of range; allowed {MIN_DURATION_S:g}..{MAX_DURATION_S:g}")
    if not 0 <= args.node_id <= 7:
        raise ConfigError(f"--node-id {args.node_id} is out of range; allowed 0..7")
    check_out_dir(args.out)
    weighed = "tip_mass_kg" in tomllib.loads(args.beam.read_text()) and not args.fit_tip_mass
    return guess, rig, weighed


def run(args: argparse.Namespace) -> int:
    """Experiment, fit, report; exit 1 when the fit does not validate."""
    guess, rig_beam, weighed = _check(args)
    with validating():
        plan = design_excitation(guess, args.duration_s, torque_limit_nm=args.torque_limit_nm,
                                 angle_limit_rad=args.angle_limit_rad, rate_limit_rad_s=args.rate_limit_rad_s)
        config = PlantConfig(beam=rig_beam, realistic_sensors=True, torque_limit_nm=args.torque_limit_nm,
                             seed=args.rig_seed, torque_constant_scale=args.rig_torque_constant_scale,
                             gauge_gain_scale=args.rig_gauge_gain)
        spec = None if args.in_process else bus_spec_from_args(args)
        if spec is not None:
            check_multi_process(spec, "identify")
    key_file = key_file_from_args(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "beam.toml").unlink(missing_ok=True)  # a failed fit must not leave an earlier model behind
    mcap = out / "identify.mcap"
    with RunLog(mcap) as log:
        if spec is None:
            controller = run_in_process(_with_offset(config, args.rig_gauge_offset_counts), plan)
        else:
            controller = run_over_bus(config, plan, spec, out, log, args.drive, args.node_id,
                                      args.rig_gauge_offset_counts, key_file)
        counts_per_strain = plant_gauges(config)[0].counts_per_strain
        write_capture(log, controller, counts_per_strain, config.gauge_xi,
                      {"drive": args.drive, "in_process": spec is None})
    capture, _ = read_capture(mcap)
    result = identify(capture, guess, fit_tip_mass=not weighed, replica=replica_of(config))
    fixed = {name: float(getattr(guess, name)) for name in MEASURED_FIELDS}
    if guess.coulomb_friction_nm > 0:
        fixed["static / Coulomb friction"] = guess.static_friction_nm / guess.coulomb_friction_nm
    if weighed:
        fixed["tip_mass_kg"] = guess.tip_mass_kg
    context = {"beam file": str(args.beam), "transport": "in process" if spec is None else f"{args.drive} over {spec.describe()}",
               "duration": f"{args.duration_s:g} s", "envelope stop": controller.tripped or "not reached"}
    write_figures(out, capture, result)
    (out / "report.md").write_text(report_markdown(result, capture, fixed, context))
    (out / "identify.json").write_text(json.dumps(_summary(result), indent=1))
    if not result.passed:
        raise RunFailed(f"the identified model is not written: {result.reason} (see {out / 'report.md'})")
    sensors = ", ".join(f"gauge {g}: gain {result.estimates[f'gauge_gain_{g}'].value:.4f}, offset "
                        f"{result.estimates[f'gauge_offset_counts_{g}'].value:.1f} counts at t = 0, drift "
                        f"{result.estimates[f'gauge_offset_drift_counts_s_{g}'].value:+.3f} counts/s"
                        for g in range(capture.gauges))
    dump_beam(result.beam, out / "beam.toml",
              f"identified by flexlink identify from {mcap.name}\ntorque constant scale "
              f"{result.torque_constant_scale:.4f}; {sensors}")
    f = ", ".join(f"f{i + 1} {e.value:.3f} +- {e.half_width:.3f} Hz" for i, e in enumerate(result.frequencies))
    print(f"identified: {f}; validation NRMSE " + ", ".join(f"{k} {v:.3f}" for k, v in result.nrmse_validation.items()))
    print(f"  wrote {out / 'beam.toml'}, {mcap}, {out / 'report.md'}")
    return 0


def _with_offset(config: PlantConfig, offset_counts: float) -> PlantConfig:
    """``config`` with a constant extra gauge offset (a strain ``bias`` fault over the whole run)."""
    if not offset_counts:
        return config
    return replace(config, strain_faults=(Fault("bias", 0.0, 1e9, float(offset_counts)),))


def _summary(result: FitResult) -> dict[str, object]:
    """identify.json: the estimates, frequencies, NRMSE and verdict."""
    return {"estimates": {k: asdict(v) for k, v in result.estimates.items()},
            "frequencies_hz": [asdict(f) for f in result.frequencies], "nrmse_fit": result.nrmse_fit,
            "nrmse_validation": result.nrmse_validation, "passed": result.passed, "reason": result.reason,
            "fit_time_s": result.fit_time_s, "fit_cpu_s": result.fit_cpu_s, "evaluations": result.evaluations}
