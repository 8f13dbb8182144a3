"""HIL timing benchmark: real-time lateness, round trip, CAN bus load, lock-step speed.

    python benchmarks/bench_hil.py [--duration-s 60] [--controller fixed] [--channel auto] [--json]

Runs one real-time HIL run of ``--duration-s`` at the 8 ms period and one lock-step run of
``--lockstep-s``, on ``--channel`` (``auto``: vcan0 where it exists — e.g. inside
``../shared/vcan-vm/run-in-vcan-vm`` — else the UDS broker). Reports lateness p50/p99/max and
deadline misses (plant node), sensor->torque round trip p50/p99/max (plant node, wall clock),
bus load (bits on the wire per second / 500 kbit/s, every frame of the real-time run from
the MCAP, with the exact bit stuffing of each frame incl. its CRC-15) and lock-step speed
(simulated s per wall s of the plant loop). Goals: p99 lateness <= 0.5 ms, no deadline
miss, round trip p99 <= 1 ms, lock-step >= 20x real time.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from hil.logs.mcap_log import read_run
from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides

BITRATE_BPS = 500_000
CAN_CRC15_POLY = 0x4599
INTERFRAME_BITS = 3
TAIL_BITS = 1 + 1 + 1 + 7  # CRC delimiter, ACK slot, ACK delimiter, EOF (never stuffed)


def _bits(value: int, width: int) -> list[int]:
    return [(value >> i) & 1 for i in range(width - 1, -1, -1)]


def crc15(bits: list[int]) -> int:
    """The CAN CRC-15 of a bit sequence (SOF through data)."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CAN_CRC15_POLY
    return crc


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits on the wire of a classic base-format data frame, stuff bits and interframe space included."""
    payload = [0, *_bits(arbitration_id, 11), 0, 0, 0, *_bits(len(data), 4)]  # SOF, id, RTR, IDE, r0, DLC
    for byte in data:
        payload += _bits(byte, 8)
    stuffed = payload + _bits(crc15(payload), 15)
    stuff, run, last = 0, 0, None
    for bit in stuffed:
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuff += 1
            last, run = 1 - bit, 1  # the stuff bit starts a new run
    return len(stuffed) + stuff + TAIL_BITS + INTERFRAME_BITS


def bus_load(mcap: Path, duration_s: float) -> float:
    """Fraction of 500 kbit/s used by all frames logged in ``mcap`` over ``duration_s``."""
    frames = read_run(mcap).messages["/can/frames"]
    bits = sum(frame_bits(m.data["id"], bytes.fromhex(m.data["data"])) for m in frames)
    return bits / duration_s / BITRATE_BPS


def _run(controller: str, duration_s: float, timing: str, channel: str, out: Path) -> dict:
    scenario = scenario_from_dict(with_overrides({"name": f"bench-{timing}", "controller": controller,
                                                  "duration_s": duration_s, "timing": timing}))
    return run_hil(scenario, channel, out).summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0, help="real-time run length [s] (default 60)")
    parser.add_argument("--lockstep-s", type=float, default=20.0, help="lock-step run length [s] (default 20)")
    parser.add_argument("--controller", default="fixed", help="controller kind (default fixed)")
    parser.add_argument("--channel", default="auto", help="vcan0, uds:PATH or auto (default)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-hil-") as tmp:
        realtime = _run(args.controller, args.duration_s, "realtime", args.channel, Path(tmp) / "rt")
        load = bus_load(Path(realtime["mcap"]), realtime["duration_s"])
        lockstep = _run(args.controller, args.lockstep_s, "lockstep", args.channel, Path(tmp) / "ls")
    result = {
        "transport": realtime["transport"], "controller": args.controller, "duration_s": realtime["duration_s"],
        "lateness_s": realtime["lateness_s"], "deadline_misses": realtime["deadline_misses"],
        "roundtrip_s": realtime["roundtrip_s"], "bus_load": load,
        "lockstep_speed": lockstep["duration_s"] / lockstep["wall_s"] if lockstep["wall_s"] else None,
        "lockstep_roundtrip_s": lockstep["roundtrip_s"],
    }
    if args.json:
        print(json.dumps(result))
    else:
        ms = {k: {q: None if v is None else round(v * 1e3, 3) for q, v in result[k].items()}
              for k in ("lateness_s", "roundtrip_s")}
        print(f"HIL bench, {args.controller} controller over {result['transport']}, {result['duration_s']:g} s real time")
        print(f"  lateness [ms] {ms['lateness_s']}, deadline misses {result['deadline_misses']}")
        print(f"  round trip [ms] {ms['roundtrip_s']}")
        print(f"  bus load {result['bus_load'] * 100:.1f} % of 500 kbit/s")
        print(f"  lock-step speed {result['lockstep_speed']:.1f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
