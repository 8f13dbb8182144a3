"""Calibration of the identification intervals' twin ensemble on seeds kept apart from the published run.

Per seed of ``bench_identify.draw_rig`` (default seeds 100-111; the published run is 0-19): the experiment, and the
fit with ``--twins`` twins and no CPU budget, keeping per quantity the estimate, the truth, the HAC sigma and every
twin's error (``FitResult.noise_sigma``, ``model_error_samples``) and each twin's CPU time. Then, for the rules below
and the first K twins, the coverage over all (quantity, seed) pairs, per quantity, and the median relative
half-width, and the K the fit's CPU budget (``flexsim.identification.TWIN_CPU_BUDGET_S``) would have allowed:

- ``noise``: ``1.96 sigma``; ``single``: ``1.96 sigma + |e_1|`` (the previous round's single twin at the fit);
- ``normal``: ``1.96 sqrt(sigma^2 + m)``, m the mean square of the first K twins' errors;
- ``student``: ``t(0.975, nu) sqrt(sigma^2 + m)``, nu the Welch-Satterthwaite degrees of freedom (what
  ``identify`` uses, ``_ensemble_half_widths``).

    python benchmarks/calibrate_identify_intervals.py --first-seed 100 --seeds 12 --jobs 2 --rows runs/cal.jsonl
    python benchmarks/calibrate_identify_intervals.py --rows runs/cal.jsonl --analyse-only
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from scipy.stats import norm

from flexsim.excitation import design_excitation
from flexsim.identification import TWIN_CPU_BUDGET_S, TWINS, _ensemble_half_widths, identify
from flexsim.model import build_model
from hil.rig.identify import capture_in_process, replica_of

_spec = importlib.util.spec_from_file_location("bench_identify", Path(__file__).with_name("bench_identify.py"))
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)
KS = (1, 2, 3, 4, 6, 8)


def calibration_row(seed: int, twins: int, duration_s: float = 60.0) -> dict[str, object]:
    """One seed's fit with ``twins`` twins and no CPU budget: per quantity the estimate, truth, HAC sigma and twin
    errors; the fit's CPU time and each twin's [s]."""
    config, truth = bench.draw_rig(seed)
    guess = bench.guess_beam()
    plan = design_excitation(guess, duration_s, torque_limit_nm=bench.TORQUE_LIMIT_NM)
    capture = capture_in_process(config, plan)
    replica, costs = replica_of(config), []

    def timed(*args):
        started = time.process_time()
        twin = replica(*args)
        costs.append(time.process_time() - started)
        return twin

    result = identify(capture, guess, replica=timed, twins=twins, twin_cpu_budget_s=math.inf)
    truth = truth | {f"f{i + 1}": float(f) for i, f in enumerate(build_model(config.beam).natural_frequencies_hz)}
    values = {name: e.value for name, e in result.estimates.items() if not e.fixed}
    values |= {f"f{i + 1}": f.value for i, f in enumerate(result.frequencies)}
    return {"seed": seed, "fit_cpu_s": result.fit_cpu_s, "twin_cpu_s": costs, "values": values,
            "truth": {name: truth[name] for name in values}, "sigma": {name: result.noise_sigma[name] for name in values},
            "samples": {name: result.model_error_samples[name] for name in values}, "passed": result.passed}


def budget_twins(row: dict[str, object], budget_s: float = TWIN_CPU_BUDGET_S) -> int:
    """The twins ``identify``'s defaults would have run on this row's fit: at most ``TWINS``, the fit without twins
    then each twin while the CPU so far plus the last twin's cost stays within ``budget_s``."""
    used, cost, count = row["fit_cpu_s"] - sum(row["twin_cpu_s"]), 0.0, 0
    for twin_s in row["twin_cpu_s"][:TWINS]:
        if count and used + cost > budget_s:
            break
        used, cost, count = used + twin_s, twin_s, count + 1
    return count


def half_width(rule: str, sigma: float, samples: list[float], k: int) -> float:
    """The 95 % half-width of one quantity by ``rule`` (module docstring) from the first ``k`` twins."""
    errors = np.asarray(samples[:k], dtype=float).reshape(-1, 1)
    if rule == "noise":
        return float(norm.ppf(0.975) * sigma)
    if rule == "single":
        return float(norm.ppf(0.975) * sigma + abs(errors[0, 0]))
    if rule == "normal":
        return float(norm.ppf(0.975) * math.sqrt(sigma**2 + float(np.mean(errors**2))))
    return float(_ensemble_half_widths(np.array([sigma]), errors)[0])


def summary(rows: list[dict[str, object]], rule: str, k: int | None) -> dict[str, object]:
    """Coverage and median relative half-width of ``rule`` with the first ``k`` twins (None: the budget's)."""
    covered: dict[str, list[bool]] = {}
    relative: dict[str, list[float]] = {}
    for row in rows:
        count = budget_twins(row) if k is None else k
        for name, value in row["values"].items():
            width = half_width(rule, row["sigma"][name], row["samples"][name], count)
            covered.setdefault(name, []).append(abs(value - row["truth"][name]) <= width)
            relative.setdefault(name, []).append(width / abs(value) if value else width)
    pairs = [c for column in covered.values() for c in column]
    return {"rule": rule, "twins": "budget" if k is None else k, "coverage": float(np.mean(pairs)),
            "covered_pairs": int(sum(pairs)), "pairs": len(pairs),
            "coverage_by_parameter": {name: float(np.mean(c)) for name, c in covered.items()},
            "median_relative_half_width": {name: float(np.median(r)) for name, r in relative.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-seed", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--twins", type=int, default=max(KS))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--rows", required=True, help="JSON-lines file of the per-seed rows (appended to)")
    parser.add_argument("--analyse-only", action="store_true", help="no fits: the table from the rows in --rows")
    args = parser.parse_args()
    if not args.analyse_only:
        if args.first_seed < 20:
            parser.error(f"--first-seed {args.first_seed}: seeds 0-19 are the published run's; calibrate on 20 or above")
        with open(args.rows, "a") as out, ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = [pool.submit(calibration_row, seed, args.twins)
                       for seed in range(args.first_seed, args.first_seed + args.seeds)]
            for done in as_completed(futures):
                out.write(json.dumps(done.result()) + "\n")
                out.flush()
    rows = sorted((json.loads(line) for line in Path(args.rows).read_text().splitlines() if line),
                  key=lambda r: r["seed"])
    twins = min(len(r["twin_cpu_s"]) for r in rows)
    tables = [summary(rows, "noise", 1), summary(rows, "single", 1)]
    tables += [summary(rows, rule, k) for rule in ("normal", "student") for k in KS if 1 < k <= twins]
    tables.append(summary(rows, "student", None))
    print(json.dumps({"seeds": [r["seed"] for r in rows], "budget_twins": [budget_twins(r) for r in rows],
                      "fit_cpu_s_with_budget": [round(r["fit_cpu_s"] - sum(r["twin_cpu_s"][budget_twins(r):]), 1)
                                                for r in rows], "tables": tables}, indent=1))


if __name__ == "__main__":
    main()
