"""Cost of the verdict over long horizons: ``run_metrics`` wall time at 100 s and 1,000 s, as a ratio.

The verdict scores every step (band, dwell peak-to-peak, torque high-pass by cumulative sums), so
its cost should grow linearly with the run: the 1,000-s / 100-s ratio is about 10 for O(n) and
about 100 for O(n^2). Synthetic square-wave runs at 8 ms (10-s steps, a first-order tip response,
a noisy torque); the two lengths are timed alternately, best of ``--repeats`` each, in one process
(on a loaded machine single timings swing by 10x; the interleaved minimum is what is stable).

    .venv/bin/python benchmarks/bench_metrics.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import functools
import sys
import time

import numpy as np

from hil.core.metrics import VerdictBasis, run_metrics

PERIOD_S = 0.008
BASIS = VerdictBasis(first_mode_hz=2.2, torque_limit_nm=2.0)


def synthetic_run(duration_s: float) -> tuple[np.ndarray, ...]:
    """time, tip, reference, torque of a settled square-wave run of ``duration_s``."""
    t = np.arange(0.0, duration_s, PERIOD_S)
    ref = np.where((t // 10.0) % 2 == 0, 0.5, 0.0)
    since = t % 10.0
    before = np.where(ref > 0, 0.0, 0.5)
    tip = before + (ref - before) * (1 - np.exp(-since / 0.3))
    torque = 0.5 * np.exp(-since) + 0.001 * np.random.default_rng(0).standard_normal(len(t))
    return t, tip, ref, torque


def best_wall_s(durations_s: tuple[float, ...], repeats: int) -> list[float]:
    """Shortest wall time [s] of ``run_metrics`` per duration, the durations timed in turn each repeat."""
    runs = [synthetic_run(d) for d in durations_s]
    best = [float("inf")] * len(runs)
    for _ in range(repeats):
        for i, run in enumerate(runs):
            start = time.perf_counter()
            run_metrics(*run, BASIS)
            best[i] = min(best[i], time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--json", action="store_true", help="print one JSON object (the table goes to stderr)")
    args = parser.parse_args()
    say = functools.partial(print, file=sys.stderr if args.json else sys.stdout)
    short, long = best_wall_s((100.0, 1000.0), args.repeats)
    say(f"run_metrics: 100 s {short * 1e3:.2f} ms, 1000 s {long * 1e3:.2f} ms, ratio {long / short:.1f} "
          "(O(n): ~10, O(n^2): ~100)")
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_metrics.json
        publish("bench_metrics", {"repeats": args.repeats, "run_metrics_100s_ms": short * 1e3, "run_metrics_1000s_ms": long * 1e3, "ratio": long / short})


if __name__ == "__main__":
    main()
