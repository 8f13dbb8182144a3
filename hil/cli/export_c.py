"""``flexlink export-c``: the C firmware bundle for one configuration and set of weights."""

from __future__ import annotations

import argparse
from pathlib import Path

from firmware_model.c_bundle import export_bundle
from firmware_model.config import ControllerConfig
from firmware_model.weights import Weights
from flexsim.params import BeamParams
from hil.can.protocol import DBC_PATH
from hil.cli._args import (
    add_beam_argument,
    add_out_argument,
    add_settings_argument,
    beam_from_args,
    check_in_file,
    check_out_dir,
    settings_from_args,
    validating,
)
from hil.cli._tuning import tuned_on_the_spot
from hil.core.configure import controller_config_for
from hil.core.errors import ConfigError
from hil.core.plant import Plant, PlantConfig
from hil.core.tuning_table import with_tuned

HELP = "write the C firmware bundle (sources, parameters header, CAN code, Makefile, golden vectors)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink export-c``."""
    parser.add_argument("--length-m", type=float, metavar="L",
                        help="configure for a beam of this length [m]: plant-derived fields from the model, the shipped "
                             "tuned settings of that length (and its offline weights, if shipped), else settings tuned "
                             "on the spot")
    add_beam_argument(parser)
    add_settings_argument(parser)
    parser.add_argument("--weights", type=Path, metavar="FILE.npz",
                        help="trained weights (default: the settings file's, else the configuration's initial weights)")
    add_out_argument(parser, "bundle directory (created)", required=True)
    parser.add_argument(
        "--golden-steps", type=int, default=2000, metavar="N",
        help="steps of golden vectors from the Python model for `make check` (default 2000; 0: none)",
    )


def run(args: argparse.Namespace) -> int:
    """Write the bundle and list what was written."""
    check_in_file(args.weights, "--weights")
    if args.golden_steps < 0:
        raise ConfigError(f"--golden-steps {args.golden_steps}: must be >= 0")
    check_out_dir(args.out)
    config, weights_path = configuration(args)
    with validating():
        weights = Weights.load(weights_path) if weights_path else None
    if weights is not None and weights.hidden_units != config.hidden_units:
        raise ConfigError(f"--weights {str(weights_path)!r} has {weights.hidden_units} hidden units; "
                          f"the configuration has hidden_units = {config.hidden_units}")
    settings = settings_from_args(args, args.length_m)
    zero = 0 if settings is None or settings.calibration is None else settings.calibration.encoder_zero_counts
    written = export_bundle(args.out, config, weights, DBC_PATH, golden_steps=args.golden_steps, encoder_zero_counts=zero)
    for path in written:
        print(f"wrote {path}")
    print(f"next: make -C {args.out} check  (host), make -C {args.out} cortex-m4")
    return 0


def configuration(args: argparse.Namespace) -> tuple[ControllerConfig, str | Path | None]:
    """The bundle's configuration and weights path: ``--settings``', else the tuned settings of ``--beam`` /
    ``--length-m``, else the defaults; ``--weights`` wins over the weights those name."""
    settings = settings_from_args(args, args.length_m)
    beam = beam_from_args(args, args.length_m)
    with validating():
        if settings is not None:
            return settings.controller_config(), args.weights or settings.weights_path
        if beam is None and args.length_m is None:
            return ControllerConfig(), args.weights
        given = f"--beam {args.beam}" if beam is not None else f"--length-m {args.length_m:g}"
        config, tuned_weights = _config_for_beam(beam or BeamParams(length_m=args.length_m), given)
        return config, args.weights or tuned_weights


def _config_for_beam(beam: BeamParams, given: str) -> tuple[ControllerConfig, str | None]:
    """The configuration for ``beam`` (its shipped settings, else tuned on the spot; ``given`` names the beam as
    ``flexlink tune`` takes it) and the tuned weights path."""
    on_the_spot = tuned_on_the_spot(beam, given)
    if on_the_spot is not None:
        plant = Plant(on_the_spot.plant_config(beam=beam))
        return controller_config_for(plant, **on_the_spot.controller_settings()), None
    plant_config, settings, entry = with_tuned(PlantConfig(beam=beam), {})
    config = controller_config_for(Plant(plant_config), **settings)
    return config, None if entry is None else entry.weights_path
