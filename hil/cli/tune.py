"""``flexlink tune``: cost weights and learning rate for one beam length (``hil.studies.tune``)."""

from __future__ import annotations

import argparse
import json

from flexsim.params import BeamParams
from hil.cli._args import add_beam_argument, add_out_argument, beam_from_args, check_out_dir, validating
from hil.core.errors import ConfigError, RunFailed
from hil.core.jsonvalue import to_json_value
from hil.core.settings_file import SETTINGS_NAME, dump_settings
from hil.core.tuning_table import GAUGE_POSITIONS, TUNED_PATH, write_entry
from hil.studies.tune import LENGTH_RANGE_M, MAX_RADIUS, MIN_DAMPING, TUNED_COSTS, TuneResult, tune_beam

HELP = "tune the cost weights (fixed-point law margins) and the learning rate (learning runs) for one beam"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink tune``."""
    parser.add_argument("--length-m", type=float, help=f"beam length [m] of the built-in beam, {LENGTH_RANGE_M[0]:g}.."
                        f"{LENGTH_RANGE_M[1]:g} (this or --beam)")
    add_beam_argument(parser)
    parser.add_argument("--gauges", type=int, choices=sorted(GAUGE_POSITIONS),
                        help="strain gauges (default: try 1 and 2, keep 2 only if it settles >= 10 %% faster)")
    parser.add_argument("--cost", choices=TUNED_COSTS, default="extended",
                        help="the cost to place: extended (default; Kp, Kd, Kw, alpha) or full-state (observer states "
                             "in the network and the cost, fixed point the observer-based LQR; docs/beyond-paper.md)")
    parser.add_argument("--no-verify", action="store_true", help="skip the learning-rate verification runs")
    parser.add_argument("--json", action="store_true", help="print the tuned entry as one JSON object")
    add_out_argument(parser, f"write DIR/{SETTINGS_NAME}: the settings file every verb takes as --settings")
    parser.add_argument("--ship", action="store_true", help=f"insert the entry into the shipped table {TUNED_PATH}")


def summary(result: TuneResult) -> str:
    """Readable result: the law, its margins, the LQR yardstick and the learning-rate sweep."""
    b, n = result.best, result.best.nominal
    settle = "not settled" if b.settling_time_s is None else f"{b.settling_time_s:.3f} s"
    lines = [
        f"L = {result.length_m:g} m, {result.gauges} gauge(s): Kp {b.kp:.4g} N*m/rad, Kd {b.kd:.4g} N*m*s/rad, "
        f"Kw {b.kw:.4g} N*m, alpha {b.alpha:.3f}",
        f"  linear law, 0.5 rad step: settling {settle}, overshoot {b.overshoot_pct:.1f} %, peak demand {b.peak_demand_nm:.2f} N*m",
        f"  margins (nominal, EI +-20 %, tip mass +-50 %): worst |z| {b.worst_radius:.5f} (<= {MAX_RADIUS}), "
        f"worst dominant damping {b.worst_damping:.2f} (>= {MIN_DAMPING}) -> {'met' if b.meets_margins else 'NOT met'}",
        f"  nominal slowest pole {n.slowest.real:.5f}{n.slowest.imag:+.5f}j, above Nyquist: "
        + (", ".join(f"{f:.1f} Hz" for f in n.above_nyquist_hz) or "none"),
        f"  LQR (full state, saturating): settling {result.lqr_settling_s:.3f} s (tip weight {result.lqr_tip_weight:.4g}); "
        f"ratio {(b.settling_time_s or float('inf')) / result.lqr_settling_s:.2f}",
    ]
    if b.law is not None:
        lines.insert(1, f"  full-state cost: observer of the rigid angle and {b.law['full_state_modes']} mode(s), LQR tip weight "
                        f"{b.law['lqr_tip_weight']:.4g}, observer torque noise {b.law['torque_noise_nm']:g} N*m "
                        "(Kp, Kd above: its gains on the rigid angle and rate)")
    if result.learning_rows:
        cells = ", ".join(f"{lr:g}: {'conv' if ok else 'no'} {rms:.4f} rad" for lr, ok, rms in result.learning_rows)
        lines.append(f"  learning rate {result.learning_rate:g}  [batched float runs: {cells}]; fixed point at that "
                     f"rate: {'converged' if result.fixed_confirmed else 'NOT converged'}")
    return "\n".join(lines)


def beam_of(args: argparse.Namespace) -> BeamParams:
    """The beam to tune: ``--beam`` or the built-in beam of ``--length-m`` (one of them is needed)."""
    beam = beam_from_args(args, args.length_m)
    if beam is not None:
        if args.ship:
            raise ConfigError("--ship is for the built-in beam (--length-m); a beam file's settings go to --out DIR")
        return beam
    if args.length_m is None:
        raise ConfigError("give the beam: --length-m L (the built-in beam) or --beam FILE.toml")
    with validating():
        return BeamParams(length_m=args.length_m)


def command(args: argparse.Namespace) -> str:
    """What was tuned, for the settings file's header: the beam file or the length, and the gauges."""
    beam = f"--beam {args.beam}" if args.beam is not None else f"--length-m {args.length_m:g}"
    gauges = "" if args.gauges is None else f" --gauges {args.gauges}"
    cost = "" if args.cost == "extended" else f" --cost {args.cost}"
    return f"{beam}{gauges}{cost}{' --no-verify' if args.no_verify else ''}"


def run(args: argparse.Namespace) -> int:
    """Tune, print, optionally write the settings file (and the shipped entry); exit 1 when the tune failed
    (margins not met, or the fixed-point verification did not converge), 2 for a length outside the tuner's range."""
    check_out_dir(args.out)
    if args.ship and args.cost != "extended":
        raise ConfigError("--ship writes the shipped table of the default cost; a full-state tune goes to --out DIR or --json")
    beam = beam_of(args)
    with validating():
        result = tune_beam(beam, args.gauges, verify=not args.no_verify, cost=args.cost)
    entry = to_json_value(result.entry())
    print(json.dumps(entry) if args.json else summary(result))
    if not result.succeeded:
        what = "its margins are not met" if not result.best.meets_margins else "the fixed-point run did not converge"
        raise RunFailed(f"tuning failed: {what}; nothing written")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        path = dump_settings(result.controller_settings(), args.out / SETTINGS_NAME,
                             comment=f"flexlink tune: {command(args)}")
        if not args.json:
            print(f"wrote {path}")
    if args.ship:
        path = write_entry(entry)
        if not args.json:
            print(f"wrote {path}")
    return 0
