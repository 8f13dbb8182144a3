"""The goal table: every length, the shipped tuned settings, 1,000-s learning runs from random weights.

Per length (``hil.studies.goal``): 5 weight seeds (converged after the run and over its last
100 s, worst overshoot and settling of the last 3 steps), the settling bound (2 x LQR, or 1.2 x the
tuned fixed-point law where the law cannot reach 2 x LQR), EI +-20 % and tip mass +-50 %, float vs
fixed RMS tip difference, and the undamped idealisation. Never part of the test suite.

    .venv/bin/python benchmarks/bench_goal.py [--quick] [--json] [--lengths 0.4 0.8] [--jobs 1] [--plot PNG]

``--cost full-state [--no-verify]``: the full-state cost tuned on the spot per length (one gauge; where no LQR
design of the grid holds on every plant variant its gains are refined for them, "K and L refined", if the refined gains
pass their linear check on every variant, else "LQR kept" and what failed; bound:
2 x LQR and 1.2 x its own law, the observer-based LQR run directly on the same plant for the same time: the
"law [s]" column, its overshoot beside it), results in ``bench_goal_full_state.json``.
``--quick``: 200 s, one seed, no robustness runs. Full: ~11 runs x 1,000 s per length (about 15 s each
with the fixed-point controller), so ~20 min on one core.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

from hil.core.jsonvalue import to_json_value
from hil.studies.goal import GOAL_LENGTHS_M, GoalRow, goal_row, plot_goal, row_from_dict


def _row(job: tuple[float, float, int, bool, str, bool]) -> GoalRow:
    length, duration, seeds, robustness, cost, verify = job
    return goal_row(length, duration, seeds, robustness, cost=cost, verify=verify)


class _Serial:
    """``Pool``'s ``imap_unordered`` in this process (``--jobs 1``)."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @staticmethod
    def imap_unordered(function, items):
        return map(function, items)


def _cell(score) -> str:
    return "—" if score is None else ("yes" if score.holds else "**no**")


def _variant_cell(score) -> str:
    """A robustness run: holds or not, its settling [s] and overshoot [%]."""
    settled = "not settled" if score.settling_time_s is None else f"{score.settling_time_s:.2f} s"
    return f"{_cell(score)} ({settled}, {score.overshoot_pct:.0f} %)"


def _refinement_note(design: dict) -> str:
    """The gain's origin in the design cell: refined for the variants, or the LQR kept because the refined gain
    failed its linear check (``hil.studies.tune.check_refined``: what failed)."""
    refinement = design.get("refinement")
    if design.get("robust_gain"):
        return ", K and L refined for the variants" if design.get("robust_observer_gain") else ", K refined for the variants"
    if refinement and not refinement["adopted"]:
        return f", LQR kept ({refinement['reason']})"
    return ""


def markdown(rows: list[GoalRow], duration_s: float) -> str:
    """The goal table as markdown."""
    head = ("| L [m] | gauges | Kp, Kd, Kw, α | converged (seeds) after "
            f"{duration_s:g} s / last 100 s | overshoot max [%] | settling max [s] | LQR [s] | law [s] | bound [s] | "
            "EI ±20 %, m ±50 % | float vs fixed [% step] | undamped | goal |")
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        s = r.settings
        if r.cost == "full-state":
            d = r.design
            gains = (f"full-state, {d['full_state_modes']} mode(s), w {d['lqr_tip_weight']:.3g}, q {d['lqr_rate_weight']:.3g}"
                     + _refinement_note(d) if d else f"full-state, {len(s['state_weights']) // 2 - 1} mode(s)")
        else:
            gains = f"{s['q']:.3g}, {s['s']:.3g}, {s['strain_rate_weight'] * s['c3b']:.3g}, {s['tip_blend']:.2f}"
        conv = f"{sum(x.converged for x in r.seeds)}/{len(r.seeds)} / {sum(x.converged_tail for x in r.seeds)}/{len(r.seeds)}"
        settle = "not settled" if r.worst_settling_s is None else f"{r.worst_settling_s:.2f}"
        law = "—" if r.law_settling_s is None else f"{r.law_settling_s:.2f}"
        if r.law_run is not None:  # the full-state cost: its law run directly (settling, overshoot)
            settled = "not settled" if r.law_run.settling_time_s is None else f"{r.law_run.settling_time_s:.2f}"
            law = f"{settled} ({r.law_run.overshoot_pct:.1f} %)"
        variants = " ".join(_variant_cell(v) for v in r.variants.values()) or "—"
        ff = "—" if r.float_fixed_rms_pct is None else f"{r.float_fixed_rms_pct:.2f}"
        lines.append(
            f"| {r.length_m:g} | {r.gauges} | {gains} | {conv} | {r.worst_overshoot_pct:.1f} | {settle} | "
            f"{r.lqr_settling_s:.2f} | {law} | {r.settling_bound_s:.2f} ({r.bound_kind}) | {variants} | {ff} | "
            f"{_cell(r.undamped)} | {'met' if r.goal_met else '**missed**'} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="200 s, 1 seed, no robustness runs")
    parser.add_argument("--duration-s", type=float, help="run length [s] (default 1000; --quick 200)")
    parser.add_argument("--seeds", type=int, help="weight seeds (default 5; --quick 1)")
    parser.add_argument("--no-robustness", action="store_true", help="skip the EI / tip-mass / undamped / float runs")
    parser.add_argument("--lengths", type=float, nargs="+", default=list(GOAL_LENGTHS_M), help="beam lengths [m]")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1: the machine is shared)")
    parser.add_argument("--cost", choices=("extended", "full-state"), default="extended",
                        help="extended: the shipped tuned settings (default); full-state: the full-state cost tuned on the spot")
    parser.add_argument("--no-verify", action="store_true",
                        help="full-state: skip the tuner's learning-rate runs (its default rate, 0.1)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--from-json", type=Path, nargs="+", metavar="FILE",
                        help="no runs: render the table (and --plot) from earlier --json outputs")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="write the goal figure (settling per length, run tails)")
    args = parser.parse_args()
    duration = args.duration_s or (200.0 if args.quick else 1000.0)
    seeds = args.seeds or (1 if args.quick else 5)
    jobs = [(length, duration, seeds, not (args.quick or args.no_robustness), args.cost,
             not args.no_verify) for length in args.lengths]
    start = time.perf_counter()
    if args.from_json:
        loaded = [json.loads(path.read_text()) for path in args.from_json]
        loaded = [data.get("result", data) for data in loaded]  # a published file wraps the result with its meta
        duration = loaded[0]["duration_s"]
        rows = sorted((row_from_dict(r) for data in loaded for r in data["rows"]), key=lambda r: r.length_m)
    else:
        rows = []
        with Pool(args.jobs) if args.jobs > 1 else _Serial() as pool:
            for row in pool.imap_unordered(_row, jobs):  # each row on stderr as it is done (runs take minutes)
                rows.append(row)
                print(markdown([row], duration).splitlines()[-1], file=sys.stderr, flush=True)
        rows.sort(key=lambda r: r.length_m)
    wall = time.perf_counter() - start
    if args.plot is not None:
        plot_goal(rows, args.plot)
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_goal.json
        # the rows without their run tails (the figure's traces: megabytes; --plot draws them from a live run)
        result = to_json_value({"duration_s": duration, "seeds": seeds, "wall_s": wall, "cost": args.cost,
                                "rows": [r.as_dict() | {"tail": {}} for r in rows]})
        if args.cost == "extended":
            publish("bench_goal", result)
        else:  # its own results file: the full-state cost's goal table
            publish("bench_goal_full_state", result)
    else:
        print(markdown(rows, duration))
        print(f"\n{len(rows)} lengths, {duration:g} s runs, {seeds} seed(s), wall {wall:.0f} s", file=sys.stderr)
    return 0 if all(r.goal_met for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
