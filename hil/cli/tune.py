"""``flexlink tune``: cost weights and learning rate for one beam length (``hil.studies.tune``)."""

from __future__ import annotations

import argparse
import json

from hil.cli._args import add_out_argument, check_out_dir, validating
from hil.core.jsonvalue import to_json_value
from hil.core.tuning_table import GAUGE_POSITIONS, TUNED_PATH, write_entry
from hil.studies.tune import MAX_RADIUS, MIN_DAMPING, TuneResult, tune_length

HELP = "tune the cost weights (fixed-point law margins) and the learning rate (learning runs) for one length"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink tune``."""
    parser.add_argument("--length-m", type=float, required=True, help="beam length [m]")
    parser.add_argument("--gauges", type=int, choices=sorted(GAUGE_POSITIONS),
                        help="strain gauges (default: try 1 and 2, keep 2 only if it settles >= 10 %% faster)")
    parser.add_argument("--no-verify", action="store_true", help="skip the learning-rate verification runs")
    parser.add_argument("--json", action="store_true", help="print the tuned entry as one JSON object")
    add_out_argument(parser, "write DIR/tuned.json (a one-entry table)")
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
    if result.learning_rows:
        cells = ", ".join(f"{lr:g}: {'conv' if ok else 'no'} {rms:.4f} rad" for lr, ok, rms in result.learning_rows)
        lines.append(f"  learning rate {result.learning_rate:g}  [batched float runs: {cells}]; fixed point at that "
                     f"rate: {'converged' if result.fixed_confirmed else 'NOT converged'}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Tune, print, optionally write the entry."""
    check_out_dir(args.out)
    with validating():
        result = tune_length(args.length_m, args.gauges, verify=not args.no_verify)
    entry = to_json_value(result.entry())
    print(json.dumps(entry) if args.json else summary(result))
    if args.out is not None:
        path = write_entry(entry, args.out / "tuned.json")
        if not args.json:
            print(f"wrote {path}")
    if args.ship:
        path = write_entry(entry)
        if not args.json:
            print(f"wrote {path}")
    return 0
