"""Tuning on the spot: a beam without a shipped entry is tuned before a verb runs it, never given a neighbour's.

``tuned_on_the_spot(beam, given)`` returns None when the shipped table has the beam
(``hil.core.tuning_table.shipped_entry``: the built-in beam at a shipped length, within
``LENGTH_TOLERANCE_M``); else it runs the tuner (``hil.studies.tune.tune_beam``, with its
verification runs), says so on stderr in one line with the time it took and how to skip it next
time (``flexlink tune ... --out DIR``, then ``--settings DIR/settings.toml``), and returns the
settings. A length outside the tuner's range is a ``ConfigError`` (exit 2); a tune whose margins
are not met, or whose fixed-point verification does not converge, a ``RunFailed`` (exit 1).
"""

from __future__ import annotations

import argparse
import sys
import time

from flexsim.beam_file import beam_from_table
from flexsim.params import BeamParams
from hil.cli._args import plant_files_from_args, validating
from hil.core.errors import RunFailed
from hil.core.settings_file import ControllerSettings
from hil.core.tuning_table import is_builtin_beam, shipped_entry
from hil.core.typecheck import check_table
from hil.rig.scenario import Scenario, scenario_data_from_args, scenario_from_dict, with_controller
from hil.studies.tune import tune_beam


def tuned_on_the_spot(beam: BeamParams, given: str, gauges: int | None = None) -> ControllerSettings | None:
    """None when ``beam`` has a shipped entry; else the settings tuned now for it (``gauges``: the count to tune,
    None: the tuner's choice). ``given`` says how the beam was named (``--length-m 0.6``, ``--beam arm.toml``), for
    the line on stderr."""
    if shipped_entry(beam) is not None:
        return None
    start_s = time.monotonic()
    with validating():
        result = tune_beam(beam, gauges)
    took_s = time.monotonic() - start_s
    if not result.succeeded:
        what = "its margins are not met" if not result.best.meets_margins else "the fixed-point run did not converge"
        raise RunFailed(f"no shipped settings for {given} and tuning it on the spot failed ({took_s:.0f} s): {what}; "
                        f"see `flexlink tune {given}`")
    print(f"flexlink: no shipped settings for {given}: tuned on the spot in {took_s:.1f} s; to skip this next time: "
          f"flexlink tune {given} --out DIR, then --settings DIR/settings.toml", file=sys.stderr)
    return result.controller_settings()


def scenario_from_cli(args: argparse.Namespace) -> Scenario:
    """The scenario of a scenario verb's arguments (``--beam``, ``--settings`` and the overrides): with
    ``tuned = true`` and a beam without a shipped entry, its controller tuned on the spot."""
    files = plant_files_from_args(args)
    with validating():
        data = scenario_data_from_args(args, **files)
        if files["settings"] is None and data.get("tuned", True) is True:
            beam = beam_from_table(check_table("scenario beam", data.get("beam", {})), "scenario [beam]")
            on_the_spot = tuned_on_the_spot(beam, _given(args, beam))
            if on_the_spot is not None:
                data = with_controller(data, on_the_spot)
        return scenario_from_dict(data)


def _given(args: argparse.Namespace, beam: BeamParams) -> str:
    """The scenario's beam as ``flexlink tune`` takes it: ``--beam FILE``, else ``--length-m L`` for the built-in beam."""
    if args.beam is not None:
        return f"--beam {args.beam}"
    if is_builtin_beam(beam):
        return f"--length-m {beam.length_m:g}"
    return "--beam FILE.toml (the scenario's [beam] as a beam file)"
