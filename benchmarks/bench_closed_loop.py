"""Closed-loop speed in one run: real-time factors (RK4, exact ZOH) and controller step times.

Real-time factor = simulated seconds per wall-clock second of ``ClosedLoop.run`` (float ANN,
telemetry recorded, as ``flexlink sim`` runs it), best of ``--repeats``. Controller step time:
median wall time of one ``step()`` over the measurements recorded from the RK4 run, replayed
into a fresh float ANN, fixed-point ANN and baseline controller. Ratios are against the float
ANN measured in the same run.

    /work/venv/bin/python benchmarks/bench_closed_loop.py [--length-m 0.4] [--duration-s 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import functools
import dataclasses
import statistics
import sys
import time

from firmware_model.interface import Measurement
from flexsim.params import BeamParams
from hil.core.controllers import CONTROLLER_KINDS
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings, prepare
from hil.core.trajectory import Trajectory, setpoint_counts
from hil.studies.closed_loop import ClosedLoop


def loop_wall_s(settings: SimSettings) -> tuple[float, Trajectory]:
    """Wall time [s] of one closed-loop run of ``settings`` (construction excluded) and its trajectory."""
    parts = prepare(settings)
    loop = ClosedLoop(parts.plant, parts.controller, parts.reference)
    start = time.perf_counter()
    trajectory = loop.run(settings.duration_s)
    return time.perf_counter() - start, trajectory


def recorded_measurements(trajectory: Trajectory, counts_per_rev: int) -> list[Measurement]:
    """The measurements the controller saw in ``trajectory`` (periods with every sensor present)."""
    return [
        Measurement(encoder, tuple(strain), setpoint_counts(reference, counts_per_rev), setpoint_counts(tip, counts_per_rev))
        for encoder, strain, reference, tip in zip(
            trajectory.encoder_counts, trajectory.strain_adc, trajectory.reference_rad, trajectory.tip_rad)
        if encoder is not None and None not in strain
    ]


def median_step_s(settings: SimSettings, measurements: list[Measurement]) -> float:
    """Median wall time [s] of ``step()`` of a fresh controller of ``settings`` over ``measurements``."""
    controller = prepare(settings).controller
    controller.enable()
    times = []
    for measurement in measurements:
        start = time.perf_counter()
        controller.step(measurement)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--length-m", type=float, default=BeamParams().length_m)
    parser.add_argument("--duration-s", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print one JSON object (the table goes to stderr)")
    args = parser.parse_args()
    say = functools.partial(print, file=sys.stderr if args.json else sys.stdout)

    base = SimSettings(plant=PlantConfig(beam=BeamParams(length_m=args.length_m)), controller="float",
                       reference="square:0.5:10", duration_s=args.duration_s)
    say(f"beam {args.length_m} m, {args.duration_s:g} s simulated per run, best of {args.repeats}")
    say(f"{'closed loop (float ANN)':<26} {'run s':>8} {'real-time factor':>17}")
    factors, trajectory = {}, None
    for integrator in ("rk4", "zoh"):
        settings = dataclasses.replace(base, plant=dataclasses.replace(base.plant, integrator=integrator))
        runs = [loop_wall_s(settings) for _ in range(args.repeats)]
        wall_s = min(w for w, _ in runs)
        trajectory = runs[0][1] if integrator == "rk4" else trajectory
        factors[integrator] = args.duration_s / wall_s
        say(f"{integrator:<26} {wall_s:8.3f} {factors[integrator]:17.1f}")
    say(f"ratio zoh/rk4 real-time factor: {factors['zoh'] / factors['rk4']:.2f}")

    measurements = recorded_measurements(trajectory, base.plant.encoder_counts_per_rev)
    say(f"\ncontroller step() over {len(measurements)} recorded measurements")
    say(f"{'controller':<26} {'median us':>10} {'vs float':>9}")
    steps = {kind: median_step_s(dataclasses.replace(base, controller=kind), measurements) for kind in CONTROLLER_KINDS}
    for kind in ("float", "fixed", "baseline"):
        say(f"{kind:<26} {steps[kind] * 1e6:10.1f} {steps[kind] / steps['float']:9.2f}")
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_closed_loop.json
        publish("bench_closed_loop", {"length_m": args.length_m, "duration_s": args.duration_s, "repeats": args.repeats, "real_time_factor": factors, "step_median_us": {k: v * 1e6 for k, v in steps.items()}})


if __name__ == "__main__":
    main()
