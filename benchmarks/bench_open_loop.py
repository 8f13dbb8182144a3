"""Open-loop simulation speed of the RK4 and ZOH integrators as real-time factors, in one run.

Real-time factor = simulated seconds per wall-clock second, stepping the default beam
(``BeamParams()``) one 8 ms control period at a time under the Fig. 9 torque pulses, the way a
closed loop calls ``Integrator.step``. Construction (propagator / matrix exponential) is timed
separately. Best of ``--repeats`` runs.

    /work/venv/bin/python benchmarks/bench_open_loop.py [--length-m 0.4] [--n-modes 2] [--duration-s 60]
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections.abc import Callable

import numpy as np

from flexsim.gauge import pulse_torques_nm
from flexsim.integrate import Integrator, make_integrator
from flexsim.model import build_model
from flexsim.params import BeamParams

PERIOD_S = 0.008


def best_wall_s(function: Callable[[], object], repeats: int) -> float:
    """Shortest wall time [s] of ``repeats`` calls of ``function``."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def run_open_loop(integrator: Integrator, torques_nm: np.ndarray) -> np.ndarray:
    """Step ``integrator`` from rest through ``torques_nm`` [N*m], one call per period; final state."""
    x = np.zeros(integrator.phi.shape[0])
    for torque_nm in torques_nm:
        x = integrator.step(x, float(torque_nm))
    return x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--length-m", type=float, default=BeamParams().length_m)
    parser.add_argument("--n-modes", type=int, default=BeamParams().n_modes)
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print one JSON object (the table goes to stderr)")
    args = parser.parse_args()
    say = functools.partial(print, file=sys.stderr if args.json else sys.stdout)

    params = BeamParams(length_m=args.length_m, n_modes=args.n_modes)
    ss = build_model(params).ss
    torques = pulse_torques_nm(args.duration_s, PERIOD_S, 0.1, 0.1)
    say(f"beam {params.length_m} m, {params.n_modes} modes, {ss.n_states} states; "
          f"{args.duration_s:g} s simulated at {PERIOD_S * 1e3:g} ms periods ({len(torques)} steps), best of {args.repeats}")
    say(f"{'integrator':<10} {'build ms':>9} {'run s':>8} {'real-time factor':>17}")
    factors = {}
    for name in ("rk4", "zoh"):
        build_s = best_wall_s(lambda: make_integrator(name, ss, PERIOD_S), args.repeats)
        integrator = make_integrator(name, ss, PERIOD_S)
        run_s = best_wall_s(lambda: run_open_loop(integrator, torques), args.repeats)
        factors[name] = args.duration_s / run_s
        say(f"{name:<10} {build_s * 1e3:9.3f} {run_s:8.4f} {factors[name]:17.0f}")
    say(f"ratio rk4/zoh real-time factor: {factors['rk4'] / factors['zoh']:.3f}")
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_open_loop.json
        publish("bench_open_loop", {"length_m": params.length_m, "n_modes": params.n_modes, "duration_s": args.duration_s, "repeats": args.repeats, "real_time_factor": factors})


if __name__ == "__main__":
    main()
