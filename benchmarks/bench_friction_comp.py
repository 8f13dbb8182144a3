"""Friction compensation on the realistic bench's hub: stuck offset and limit cycle, compensation off / on.

Per length, the fixed-point controller with the shipped tuned settings on a hub with the bench's dry
friction (``flexsim.bench.realistic_bench``: Tc 3 % of the torque limit, Ts 1.3 Tc, ws 0.05 rad/s), compensation
off and on at 0.8 / 1.0 / 1.2 times the true friction (``hil.studies.friction_study``); over the settled
half of the last three dwells: the largest |mean tip error|, the smallest hub peak-to-peak (limit cycle when
above 0.5 % of the step in every one of them), the largest tip peak-to-peak, the verdict.

    .venv/bin/python benchmarks/bench_friction_comp.py [--lengths 0.4 1.2] [--duration-s 100] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses

from hil.studies.friction_study import SCALES, FrictionRun, friction_run


def markdown(rows: list[FrictionRun]) -> str:
    """The table as markdown."""
    lines = ["| L [m] | compensation | offset [rad] | offset [% step] | hub p2p [mrad] | tip p2p [mrad] | limit cycle | converged |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        comp = "off" if r.scale is None else f"{r.scale:g} × true friction"
        lines.append(f"| {r.length_m:g} | {comp} | {r.offset_rad:.4f} | {100 * r.offset_rad / r.step_rad:.1f} | "
                     f"{1e3 * r.hub_p2p_rad:.2f} | {1e3 * r.tip_p2p_rad:.1f} | {'yes' if r.limit_cycle else 'no'} | "
                     f"{r.converged} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=float, nargs="+", default=[0.4, 1.2])
    parser.add_argument("--duration-s", type=float, default=100.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = [friction_run(length, scale, args.duration_s) for length in args.lengths for scale in SCALES]
    if args.json:
        from _results import publish

        publish("bench_friction_comp", {"duration_s": args.duration_s,
                                        "rows": [dataclasses.asdict(r) | {"limit_cycle": r.limit_cycle} for r in rows]})
    else:
        print(markdown(rows))


if __name__ == "__main__":
    main()
