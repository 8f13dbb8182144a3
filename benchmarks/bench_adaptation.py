"""What online learning buys when the plant changes mid-run: the ANN learning, frozen, its fixed-point law, the LQRs.

Per length and scenario (``hil.studies.adaptation``: payload x0.5 / x2 at mid-run, EI -20 % ramped over the run,
hub friction x2, torque constant -30 %, gauge gain -15 %) every controller runs the same plant change: the float
ANN learning from random weights and from tuned weights (pre-trained on the nominal plant), the same network
frozen at the tuned weights, the fixed-point law run directly, the LQR on true states and the LQR on a Kalman
estimate from the encoder and gauges. Figures: settling and overshoot before and after the change, time to
re-converge, tail RMS, peak torque after the change. A process pool runs the cases.

    python benchmarks/bench_adaptation.py [--json] [--markdown docs/learning-value.md] [--lengths 0.4 0.8 1.6]
        [--scenarios ...] [--controllers ...] [--steps 8] [--pretrain-periods 10] [--workers 2]
        [--from-json FILE]

Default: 0.4, 0.8, 1.6 m, every scenario and controller, 8 steps per run (the change at the 4th step boundary),
pre-training 10 reference periods; about 5 minutes on 2 idle cores.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from multiprocessing import Pool
from pathlib import Path
from typing import Any

from hil.core.jsonvalue import to_json_value
from hil.studies.adaptation import CONTROLLERS, SCENARIOS, Case, pretrain, run_case, verdict
from hil.studies.tune import step_period_s

DEFAULT_LENGTHS_M = (0.4, 0.8, 1.6)
COMPARISONS = (("ann_learning_tuned", "ann_frozen"), ("ann_learning_tuned", "law"), ("ann_learning_random", "law"),
               ("ann_learning_tuned", "observer_lqr"))
"""(learner, other) pairs the verdict table compares after the change."""
LABELS = {"ann_learning_random": "ANN learning, random start", "ann_learning_tuned": "ANN learning, tuned start",
          "ann_frozen": "ANN frozen (tuned weights)", "law": "fixed-point law", "lqr": "LQR, true state",
          "observer_lqr": "LQR + Kalman observer"}


def _pretrain(job: tuple[float, float, str]) -> tuple[float, str]:
    length_m, duration_s, path = job
    return length_m, str(pretrain(length_m, duration_s, Path(path)))


def _run(case: Case) -> dict[str, Any]:
    start = time.perf_counter()
    row = run_case(case)
    return {"name": f"{case.scenario} {case.controller}"} | row | {"wall_s": time.perf_counter() - start}


def _cost(case: Case) -> float:
    """Relative run time, largest first: the friction scenario's stick-slip plant is ~12 x slower."""
    return case.duration_s * (12.0 if case.scenario == "friction_x2" else 1.0)


def run_bench(lengths: list[float], scenarios: list[str], controllers: list[str], steps: int, pretrain_periods: float,
              workers: int) -> dict[str, Any]:
    """Every (length, scenario, controller) case, with the tuned weights pre-trained once per length; ``workers`` 1
    runs them in this process."""
    start = time.perf_counter()
    needs_weights = any(c in ("ann_learning_tuned", "ann_frozen") for c in controllers)
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        pool = stack.enter_context(Pool(workers)) if workers > 1 else None

        def mapped(function, jobs):
            return pool.map(function, jobs, chunksize=1) if pool is not None else [function(job) for job in jobs]

        weights: dict[float, str] = {}
        if needs_weights:
            jobs = [(L, pretrain_periods * step_period_s(L), str(Path(tmp) / f"tuned_{L:g}.npz")) for L in lengths]
            weights = dict(mapped(_pretrain, jobs))
        cases = [Case(L, s, c, steps, weights.get(L)) for L in lengths for s in scenarios for c in controllers]
        rows = mapped(_run, sorted(cases, key=_cost, reverse=True))
    order = {(c.length_m, c.scenario, c.controller): i for i, c in enumerate(cases)}
    rows.sort(key=lambda r: order[(r["length_m"], r["scenario"], r["controller"])])
    found = verdicts(rows)
    return {"lengths_m": lengths, "scenarios": scenarios, "controllers": controllers, "steps": steps,
            "pretrain_periods": pretrain_periods, "workers": workers, "summary": summary(rows, found), "rows": rows,
            "verdicts": found, "wall_s": time.perf_counter() - start}


def summary(rows: list[dict[str, Any]], found: list[dict[str, Any]]) -> dict[str, Any]:
    """Headline counts: per controller the runs that diverged and that did not re-converge; per comparison the
    verdicts."""
    out: dict[str, Any] = {}
    for controller in dict.fromkeys(r["controller"] for r in rows):
        mine = [r for r in rows if r["controller"] == controller]
        out[controller] = {"runs": len(mine), "diverged": sum(r["verdict"] == "diverged" for r in mine),
                           "not_reconverged": sum(r["reconverge_s"] is None for r in mine)}
    for learner, other in COMPARISONS:
        pair = [v["verdict"] for v in found if (v["learner"], v["other"]) == (learner, other)]
        if pair:
            out[f"{learner}_vs_{other}"] = {k: pair.count(k) for k in ("helps", "hurts", "neutral")}
    return out


def verdicts(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per length, scenario and ``COMPARISONS`` pair present: the learner's ``verdict`` against the other."""
    by = {(r["length_m"], r["scenario"], r["controller"]): r for r in rows}
    out = []
    for (length_m, scenario, controller), row in by.items():
        for learner, other in COMPARISONS:
            if controller == learner and (length_m, scenario, other) in by:
                out.append({"name": f"{scenario} {learner} vs {other}", "length_m": length_m, "scenario": scenario,
                            "learner": learner, "other": other,
                            "verdict": verdict(row, by[(length_m, scenario, other)])})
    return out


def _num(value: float | None, spec: str = ".2f") -> str:
    return "—" if value is None else format(value, spec)


def _window(window: dict[str, Any], converged_key: str = "settled") -> str:
    mark = "yes" if window[converged_key] else "**no**"
    return f"{mark} / {_num(window['settling_s'])} / {_num(window['overshoot_pct'], '.1f')}"


def _row(r: dict[str, Any]) -> str:
    diverged = r["verdict"] == "diverged"
    tail = "diverged" if diverged else _num(r["tail_rms_rad"] * 1e3, ".1f")
    return (f"| {r['scenario']} | {LABELS[r['controller']]} | {_window(r['before'])} | "
            f"{_window(r['after'], 'converged')} | {_num(r['reconverge_s'])} | {tail} | "
            f"{r['peak_torque_after_nm']:.2f} |")


def counts(result: dict[str, Any], learner: str, other: str) -> dict[str, list[str]]:
    """``{"helps": [...], "hurts": [...], "neutral": [...]}`` of "L m scenario" labels for one pair."""
    out: dict[str, list[str]] = {"helps": [], "hurts": [], "neutral": []}
    for v in result["verdicts"]:
        if (v["learner"], v["other"]) == (learner, other):
            out[v["verdict"]].append(f"{v['length_m']:g} m {v['scenario']}")
    return out


def markdown(result: dict[str, Any], meta: dict[str, Any] | None = None) -> str:
    """``docs/learning-value.md`` from a result (and its ``_results`` metadata when published)."""
    lines = ["# What online learning buys: the adaptation bench", "",
             "Generated by `python benchmarks/bench_adaptation.py --json --markdown docs/learning-value.md` "
             "(`hil/studies/adaptation.py`); do not edit by hand."]
    if meta:
        load = " / ".join(f"{x:.2f}" for x in meta.get("load_average_1_5_15") or [])
        lines += ["", f"Measured {meta.get('finished_utc')} on {meta.get('machine', {}).get('cpu_model')}, "
                      f"{meta.get('machine', {}).get('cpu_count')} CPUs, load {load}; "
                      f"{result['wall_s']:.0f} s of wall time with {result['workers']} workers."]
    lines += ["", "## The bench", "",
              "Every run: the goal plant (4 modes, ζ = 0.5 %, realistic gauge noise and offset, 14-bit encoder), the "
              "shipped tuned settings of the length, the goal reference (0.5 rad steps, 10 s each, 20 s beyond 1.4 m), "
              f"{result['steps']} steps; the plant changes at the middle step boundary (`[[plant_change]]`, "
              "`flexsim/plant_change.py`), except the EI ramp, which runs from 0 to the end (−20 % at the end; the "
              "before/after split is still the middle). The friction scenario's plant has hub Coulomb friction "
              "Tc = Kp × 0.0025 rad (static 1.3 Tc): the tuned law holds a stuck offset of 0.5 % of the step, 1 % after "
              "the doubling; the other scenarios have no dry friction.", "",
              "- **ANN learning, random start**: the float ANN, learning on, random weights (seed 0) at t = 0;",
              "- **ANN learning, tuned start**: the same from the *tuned weights*: the weights the network holds "
              f"after {result['pretrain_periods']:g} reference periods of learning on the nominal plant;",
              "- **ANN frozen**: that network at the tuned weights, learning off;",
              "- **fixed-point law**: τ = Kp e_blend − Kd v − Kw ε̇ₙ, the law the learning rule is driven to "
              "(`docs/beyond-paper.md`), run directly on the same sensors and estimators (`hil/core/law_controller.py`);",
              "- **LQR, true state**: `hil/core/lqr.py` (reads the plant state; simulation only);",
              "- **LQR + Kalman observer**: the same gain on a steady-state Kalman estimate from the encoder and the "
              "gauges (`hil/core/observer_lqr.py`), designed on the nominal model.", "",
              "Columns: *before* = the last 3 steps before the change (all settled / worst 2 % settling [s] / worst "
              "overshoot [%]); *after* = every step after it (the last 3 settled / worst settling / worst overshoot); "
              "*re-converge* = from the change to the settling instant of the first step after which every step "
              "settled (— : the last step did not settle); *tail RMS* = RMS tip error over the last reference period "
              "[mrad] (two steps, transients included); *peak τ* = largest |applied torque| after the change [N·m].", ""]
    for length_m in result["lengths_m"]:
        rows = [r for r in result["rows"] if r["length_m"] == length_m]
        lines += [f"## {length_m:g} m", "",
                  "| scenario | controller | before: settled / settling [s] / overshoot [%] | after: converged / "
                  "settling [s] / overshoot [%] | re-converge [s] | tail RMS [mrad] | peak τ after [N·m] |",
                  "|---|---|---|---|---|---|---|", *(_row(r) for r in rows), ""]
    lines += ["## Where learning helps, hurts, or is neutral", "",
              "A learner's run against another controller's on the same length and scenario, after the change: "
              "re-converging where the other does not (or the reverse) decides; else the worst settling after the "
              "change, then the tail RMS, when they differ by more than 10 % (`hil.studies.adaptation.verdict`).", "",
              "| length, scenario | " + " | ".join(f"{LABELS[a]} vs {LABELS[b]}" for a, b in COMPARISONS) + " |",
              "|---|" + "---|" * len(COMPARISONS)]
    keyed = {(v["length_m"], v["scenario"], v["learner"], v["other"]): v["verdict"] for v in result["verdicts"]}
    for length_m in result["lengths_m"]:
        for scenario in result["scenarios"]:
            cells = [keyed.get((length_m, scenario, a, b), "—") for a, b in COMPARISONS]
            lines.append(f"| {length_m:g} m {scenario} | " + " | ".join(cells) + " |")
    lines += ["", "In numbers:", ""]
    for learner, other in COMPARISONS:
        c = counts(result, learner, other)
        total = sum(len(v) for v in c.values())
        if total:
            lines.append(f"- {LABELS[learner]} vs {LABELS[other]}: helps in {len(c['helps'])} of {total}"
                         f"{_cases(c['helps'])}, hurts in {len(c['hurts'])}{_cases(c['hurts'])}, neutral in "
                         f"{len(c['neutral'])}.")
    return "\n".join(lines + conclusion(result)) + "\n"


def _median_ratio(result: dict[str, Any], learner: str, other: str) -> tuple[float | None, int]:
    """Median over lengths and scenarios of the learner's worst settling after the change over ``other``'s (both
    re-converged), and how many pairs it covers."""
    by = {(r["length_m"], r["scenario"], r["controller"]): r for r in result["rows"]}
    ratios = []
    for (length_m, scenario, controller), row in by.items():
        theirs = by.get((length_m, scenario, other))
        if controller == learner and theirs and row["reconverge_s"] is not None and theirs["reconverge_s"] is not None:
            if row["after"]["settling_s"] and theirs["after"]["settling_s"]:
                ratios.append(row["after"]["settling_s"] / theirs["after"]["settling_s"])
    return (statistics.median(ratios) if ratios else None), len(ratios)


def _failures(result: dict[str, Any], controller: str, key: str) -> list[str]:
    """"L m scenario" of the runs of ``controller`` that diverged (``key`` "diverged") or did not re-converge."""
    rows = [r for r in result["rows"] if r["controller"] == controller]
    bad = [r for r in rows if (r["verdict"] == "diverged" if key == "diverged" else r["reconverge_s"] is None)]
    return [f"{r['length_m']:g} m {r['scenario']}" for r in bad]


def conclusion(result: dict[str, Any]) -> list[str]:
    """The page's closing section, every statement computed from ``result``."""
    lines = ["", "## Conclusion", ""]
    rows = result["rows"]
    controllers = {r["controller"] for r in rows}
    total = len({(r["length_m"], r["scenario"]) for r in rows})
    if "ann_frozen" in controllers:
        frozen = _failures(result, "ann_frozen", "diverged")
        early = sum(not r["before"]["settled"] for r in rows if r["controller"] == "ann_frozen")
        lines.append(f"- **Learning is what keeps the network's loop stable.** Frozen at its tuned weights, the same "
                     f"network diverged in {len(frozen)} of {total} runs (in {early} of them it had not settled "
                     "before the change either): the tuned weights are not a stored law. The learner refits them every 8 ms towards the fixed-point "
                     "target of the moment, and only that refitting makes the loop the law it settles like. Against "
                     "its frozen self, learning helps everywhere.")
    if {"ann_learning_tuned", "law"} <= controllers:
        c = counts(result, "ann_learning_tuned", "law")
        ratio, n = _median_ratio(result, "ann_learning_tuned", "law")
        median = "" if ratio is None else f"; over the {n} cases where both re-converged, its worst settling after the " \
                                          f"change is {ratio:.2f} × the law's (median)"
        lines.append(f"- **Against its own fixed-point law, learning is neutral in {len(c['neutral'])} of {total} "
                     f"cases{median}.** It helps in {len(c['helps'])}{_cases(c['helps'])} and hurts in "
                     f"{len(c['hurts'])}{_cases(c['hurts'])}. The cost's plant gains are assumed, not learned, so "
                     "after a change the rule drives the network back to the same law: what the change does to the "
                     "law it does to the learner.")
    if {"ann_learning_random", "law"} <= controllers:
        c = counts(result, "ann_learning_random", "law")
        lines.append(f"- From random weights, after the change the learner is on par with the law in {len(c['neutral'])} of {total} cases, better in {len(c['helps'])}"
                     f"{_cases(c['helps'])}, worse in {len(c['hurts'])}{_cases(c['hurts'])}.")
    for yardstick, label in (("lqr", "The LQR on the true state"), ("observer_lqr", "The LQR with the Kalman observer")):
        if {"ann_learning_tuned", yardstick} <= controllers:
            diverged = _failures(result, yardstick, "diverged")
            ratio, n = _median_ratio(result, "ann_learning_tuned", yardstick)
            faster = "" if ratio is None else f" Where both re-converged ({n} cases) the learner's worst settling " \
                                              f"after the change is {ratio:.1f} × its (median)."
            lines.append(f"- **{label}** diverged in {len(diverged)} of {total} runs{_cases(diverged)}; the learner "
                         f"in {len(_failures(result, 'ann_learning_tuned', 'diverged'))}.{faster}")
    lines += ["", "In one line each, for the learner from tuned weights after the change:", ""]
    for word in ("helps", "hurts", "neutral"):
        where = [f"against the {LABELS[b]}: {len(counts(result, a, b)[word])} of {total}"
                 for a, b in COMPARISONS if a == "ann_learning_tuned" and {a, b} <= controllers]
        lines.append(f"- learning is **{word}** " + "; ".join(where) + "." if word == "neutral"
                     else f"- learning **{word}** " + "; ".join(where) + ".")
    return lines


def _cases(labels: list[str]) -> str:
    return f" ({', '.join(labels)})" if labels else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=float, nargs="+", default=list(DEFAULT_LENGTHS_M), help="beam lengths [m]")
    parser.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    parser.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    parser.add_argument("--steps", type=int, default=8, help="reference steps per run (even, >= 8 judges 3 + 3)")
    parser.add_argument("--pretrain-periods", type=float, default=10.0, help="reference periods of pre-training")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes (default 2)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON, keep it in benchmarks/results/")
    parser.add_argument("--markdown", type=Path, metavar="FILE", help="write the page (docs/learning-value.md)")
    parser.add_argument("--from-json", type=Path, metavar="FILE", help="render --markdown from a results file")
    args = parser.parse_args()
    if args.steps < 4 or args.steps % 2:
        parser.error(f"--steps {args.steps}: allowed an even number >= 4")
    if args.from_json is not None:
        record = json.loads(args.from_json.read_text())
        result, meta = record.get("result", record), record.get("meta")
    else:
        result = to_json_value(run_bench(args.lengths, args.scenarios, args.controllers, args.steps,
                                         args.pretrain_periods, args.workers))
        meta = None
        if args.json:
            from _results import publish

            publish("bench_adaptation", result)
            meta = json.loads((Path(__file__).parent / "results" / "bench_adaptation.json").read_text())["meta"]
        else:
            print(json.dumps(result, indent=1))
    if args.markdown is not None:
        args.markdown.write_text(markdown(result, meta))
        print(f"wrote {args.markdown}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
