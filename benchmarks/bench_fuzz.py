"""Fuzz benchmark: random frames (``hil.nodes.fuzz``) through both node cores, in process.

    python benchmarks/bench_fuzz.py [--frames 1000000] [--seed 1] [--json]

Both cores run a genuine loop (the controller enabled by an authenticated command, one plant
sample per ``--per-sample`` fuzz frames) and every fuzz frame goes to both: random bytes on every
flexlink id with DLC 0..8, DBC messages with valid and flipped CRCs and random counters, SecOcAuth
frames made with a wrong key, replays of earlier frames, in random order. Reported: frames per
second, crashes (any exception: the run stops and says where), torque taken outside RUN (a
non-zero plant torque from a frame that did not say RUN: must be 0), and the accounting check
(every frame in exactly one decoder counter) with the counters of both cores.
"""

from __future__ import annotations

import argparse
import json
import random
import time

from hil.can.contract import ModeCode
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender
from hil.core.settings import SimSettings, prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.fuzz import check_accounting, random_frames
from hil.nodes.plant_node import PlantNode

KEY = Key(bytes(range(16)))


def run(frames: int, seed: int, per_sample: int) -> dict:
    """Push ``frames`` fuzz frames through both cores (module docstring); the counts."""
    parts = prepare(SimSettings(controller="fixed", duration_s=frames / per_sample * 0.008 + 1.0))
    plant, controller = PlantNode(parts.plant, parts.reference, key=KEY), ControllerNode(parts.controller, key=KEY)
    for frame in SecOcSender(KEY).secure("ModeCommand", Encoder(0).encode("ModeCommand", {"command": ModeCode.ENABLE})):
        controller.on_frame(frame, 0.0)
    rng = random.Random(seed)
    fuzz = random_frames(rng, Key(bytes(16)), frames)
    torque_outside_run = crashes = 0
    now = 0.0
    started = time.perf_counter()
    try:
        for i, frame in enumerate(fuzz):
            if i % per_sample == 0:
                if plant.in_sample:
                    plant.end_sample()
                now += 0.008
                for genuine in plant.begin_sample(now):
                    for answer in controller.on_frame(genuine, now):
                        plant.on_frame(answer, now)
                controller.poll(now)
            outside = plant.torque_outside_run
            plant.on_frame(frame, now)
            if plant.torque_outside_run != outside and plant._answer is not None and plant._answer[0] != 0:
                torque_outside_run += 1
            for answer in controller.on_frame(frame, now):
                plant.on_frame(answer, now)
    except Exception as error:  # a crash is the finding: report it, do not hide it
        crashes = 1
        print(f"crash after {i} frames: {error!r} on {frame}")
    elapsed_s = time.perf_counter() - started
    check_accounting(plant.counters())
    check_accounting(controller.counters())
    return {"frames": frames, "seconds": elapsed_s, "frames_per_s": frames / elapsed_s, "crashes": crashes,
            "torque_outside_run_applied": torque_outside_run, "accounting": "ok",
            "plant": plant.counters() | {"conflicts": plant.conflicts, "torque_outside_run": plant.torque_outside_run},
            "controller": controller.counters() | {"state": controller.state.name}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--per-sample", type=int, default=4, help="fuzz frames per plant sample")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = run(args.frames, args.seed, args.per_sample)
    if args.json:
        print(json.dumps(result))
        return
    print(f"{result['frames']} frames in {result['seconds']:.1f} s ({result['frames_per_s']:.0f}/s): "
          f"{result['crashes']} crashes, {result['torque_outside_run_applied']} torques taken outside RUN, "
          f"accounting {result['accounting']}")
    for node in ("plant", "controller"):
        print(f"  {node}: {json.dumps(result[node])}")


if __name__ == "__main__":
    main()
