"""Fixed-point vs float controller ``step()`` time (learning on and frozen) and the fixed closed loop's real-time factor.

Step time: median wall time of one ``step()`` over the measurements of a float closed-loop run,
replayed into fresh float and fixed controllers from the same weights (``hil.studies.accuracy``);
ratio = fixed / float. Real-time factor: simulated seconds per wall-clock second of the
in-process closed loop with the fixed controller (RK4 plant, telemetry off, as the accuracy
sweep runs it), best of ``--repeats``.

    /work/venv/bin/python benchmarks/bench_fixed_step.py [--length-m 0.4] [--duration-s 10] [--repeats 3]
"""

from __future__ import annotations

import argparse
import functools
import dataclasses
import statistics
import sys
import time
from collections.abc import Sequence

from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Measurement
from firmware_model.weights import Weights
from flexsim.params import BeamParams
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings, prepare
from hil.studies.accuracy_compare import recorded_measurements, run_loop


def median_step_s(controller: FloatController | FixedController, measurements: Sequence[Measurement]) -> float:
    """Median wall time [s] of ``controller.step`` over ``measurements`` (enabled first)."""
    controller.enable()
    times = []
    for measurement in measurements:
        start = time.perf_counter()
        controller.step(measurement)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def step_times_s(config: ControllerConfig, weights: Weights, measurements: Sequence[Measurement]) -> dict[str, float]:
    """Median step time [s] of float and fixed, learning on and frozen: keys ``float``/``fixed`` x ``learning``/``frozen``."""
    times = {}
    for learning in (True, False):
        c = dataclasses.replace(config, learning_enabled=learning)
        mode = "learning" if learning else "frozen"
        for kind, cls in (("float", FloatController), ("fixed", FixedController)):
            times[f"{kind} {mode}"] = median_step_s(cls(c, weights.copy()), measurements)
    return times


def best_real_time_factor(settings: SimSettings, repeats: int) -> float:
    """Simulated / wall seconds of the fixed closed loop (construction included), best of ``repeats``."""
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        run_loop(settings)
        best = max(best, settings.duration_s / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--length-m", type=float, default=BeamParams().length_m)
    parser.add_argument("--duration-s", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print one JSON object (the table goes to stderr)")
    args = parser.parse_args()
    say = functools.partial(print, file=sys.stderr if args.json else sys.stdout)

    settings = SimSettings(plant=PlantConfig(beam=BeamParams(length_m=args.length_m)), controller="float",
                           duration_s=args.duration_s)
    float_run = run_loop(settings)
    config = prepare(settings).config
    measurements = recorded_measurements(float_run.trajectory, config.encoder_counts_per_rev)
    times = step_times_s(config, float_run.initial_weights, measurements)
    say(f"beam {args.length_m:g} m, {len(measurements)} recorded measurements, default controller settings")
    say(f"{'step()':<10} {'float µs':>9} {'fixed µs':>9} {'fixed/float':>12}")
    for mode in ("learning", "frozen"):
        f, x = times[f"float {mode}"], times[f"fixed {mode}"]
        say(f"{mode:<10} {f * 1e6:9.1f} {x * 1e6:9.1f} {x / f:12.1f}")
    factor = best_real_time_factor(dataclasses.replace(settings, controller="fixed"), args.repeats)
    say(f"closed loop, fixed controller, RK4 plant: real-time factor {factor:.1f} "
          f"({args.duration_s:g} s simulated, best of {args.repeats})")
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_fixed_step.json
        publish("bench_fixed_step", {"length_m": args.length_m, "duration_s": args.duration_s, "repeats": args.repeats, "step_us": {k: v * 1e6 for k, v in times.items()}, "fixed_closed_loop_real_time_factor": factor})


if __name__ == "__main__":
    main()
