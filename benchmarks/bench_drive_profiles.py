"""Per drive profile: frames per sample, CAN bus load at 500 kbit/s and 1 Mbit/s, sensor->torque round trip.

    python benchmarks/bench_drive_profiles.py [--duration-s 10] [--channel auto] [--json]

One real-time HIL run per profile (flexlink, odrive, cia402) of ``--duration-s`` at the 8 ms period on
``--channel`` (``auto``: vcan0 where it exists, e.g. inside ``../shared/vcan-vm/run-in-vcan-vm``,
else the UDS broker). From the run's MCAP: frames per sample split into *control* (what a real rig
needs each sample: the drive's feedback and command frames, the gauge frame), *record*
(telemetry and, in a drive profile, the TorqueCommand record), *debug* (PlantTruth, HIL only) and
the rest (heartbeats, setpoints), each frame's exact stuffed bit count (``bench_hil.frame_bits``),
and the bus load of all frames and of the frames a rig would carry (all but debug). Round trip:
the plant node's sensor frame (cia402: the SYNC it samples on) -> torque answer, wall clock.
"""

from __future__ import annotations

import argparse
import tempfile
from collections import Counter
from pathlib import Path

from bench_hil import frame_bits

from hil.can.protocol import frame_id
from hil.logs.mcap_log import frame_data, read_run
from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides

PROFILES = ("flexlink", "odrive", "cia402")
BITRATES_BPS = (500_000, 1_000_000)
DEBUG = {frame_id("PlantTruthAngles"), frame_id("PlantTruthModal")}
RECORD = {frame_id(n) for n in ("TelemetryCost", "TelemetryStatus", "TelemetryTiming")}
FLEXLINK_CONTROL = {frame_id(n) for n in ("TorqueCommand", "SensorFrame", "SensorStrain")}
ODRIVE_NODE = 1
CIA402_NODE = 1
CIA402_CONTROL = {0x080, 0x180 + CIA402_NODE, 0x280 + CIA402_NODE, 0x200 + CIA402_NODE}
"""SYNC, TPDO1 (statusword + position), TPDO2 (velocity), RPDO1 (controlword + target torque)."""


def _kind(profile: str, can_id: int) -> str:
    if can_id in DEBUG:
        return "debug"
    if can_id in RECORD or (profile != "flexlink" and can_id == frame_id("TorqueCommand")):
        return "record"
    if profile == "flexlink" and can_id in FLEXLINK_CONTROL:
        return "control"
    if profile == "odrive" and (can_id == frame_id("GaugeFrame") or can_id in ((ODRIVE_NODE << 5) | 0x09,
                                                                              (ODRIVE_NODE << 5) | 0x0E)):
        return "control"
    if profile == "cia402" and (can_id == frame_id("GaugeFrame") or can_id in CIA402_CONTROL):
        return "control"
    return "other"


def measure(profile: str, duration_s: float, channel: str, out: Path) -> dict:
    """One real-time run of ``profile``; frames per sample, bus loads and round trip."""
    scenario = scenario_from_dict(with_overrides({"name": f"bench-{profile}", "controller": "fixed",
                                                  "duration_s": duration_s, "timing": "realtime"}, drive=profile))
    summary = run_hil(scenario, channel, out).summary
    frames = read_run(Path(summary["mcap"])).messages["/can/frames"]
    samples = round(duration_s / 0.008)
    counts, bits = Counter(), Counter()
    for m in frames:
        kind = _kind(profile, m.data["id"])
        counts[kind] += 1
        bits[kind] += frame_bits(m.data["id"], frame_data(m.data))
    rig_bits = sum(v for k, v in bits.items() if k != "debug")
    return {
        "profile": profile, "transport": summary["transport"], "passed": summary["passed"],
        "failures": summary["failures"],
        "frames_per_sample": {k: round(v / samples, 2) for k, v in sorted(counts.items())},
        "bus_load_all": {str(b): round(sum(bits.values()) / duration_s / b, 4) for b in BITRATES_BPS},
        "bus_load_rig": {str(b): round(rig_bits / duration_s / b, 4) for b in BITRATES_BPS},
        "bus_load_control": {str(b): round(bits["control"] / duration_s / b, 4) for b in BITRATES_BPS},
        "roundtrip_ms": {q: None if v is None else round(v * 1e3, 3) for q, v in summary["roundtrip_s"].items()},
        "deadline_misses": summary["deadline_misses"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=10.0, help="real-time run length per profile [s]")
    parser.add_argument("--channel", default="auto", help="vcan0, uds:PATH or auto (default)")
    parser.add_argument("--json", action="store_true", help="print one JSON list")
    parser.add_argument("--profiles", nargs="+", choices=PROFILES, default=list(PROFILES), help="profiles to run (default all)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-drives-") as tmp:
        results = [measure(p, args.duration_s, args.channel, Path(tmp) / p) for p in args.profiles]
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_drive_profiles.json
        publish("bench_drive_profiles", results)
    else:
        for r in results:
            print(f"{r['profile']} over {r['transport']} (passed {r['passed']} {r['failures']}): frames/sample {r['frames_per_sample']}")
            print(f"  bus load all {r['bus_load_all']}, rig (no debug) {r['bus_load_rig']}, control {r['bus_load_control']}")
            print(f"  round trip [ms] {r['roundtrip_ms']}, deadline misses {r['deadline_misses']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
