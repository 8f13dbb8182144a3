"""What protocol version 5's authenticated torque stream costs: cycles on the emulated Cortex-M4, load on the bus.

1. ``flexlink_secoc_mac`` of one TorqueCommand (the controller's added work per authenticated sample: 2 + 8 + 8 =
   18 bytes, two AES blocks) and ``flexlink_secoc_verify`` of it (the drive's, when the drive is C), in the
   unicorn image of ``firmware_model/cortex_m`` (``profile_secoc``: every emulated MAC must equal the Python one,
   every verify accept, a flipped MAC bit be refused), on golden TorqueCommands made by ``hil.can.secoc``
   (trip 0: the harness's freshness starts cleared; the cost does not depend on the FV's value); the trip sync's MAC (a HeartbeatController, once a second) costs the same per call.
2. The bus: ``hil.rig.busload.planned_load`` (worst-case 135-bit frames) of the default scenario at 8 ms /
   500 kbit/s and 1 ms / 1 Mbit/s, with the chosen rate (one TorqueCommand in ``torque_auth_every``) and, for
   comparison, with every TorqueCommand authenticated.

``python benchmarks/bench_torque_auth.py [--json]`` (cycle counts do not depend on the host's load).
"""

from __future__ import annotations

import argparse
import dataclasses
import random
import tempfile
from pathlib import Path

from firmware_model.config import ControllerConfig
from hil.can.freshness import trip_fv
from hil.can.protocol import Encoder
from hil.can.secoc import Key, authenticated_data, torque_auth_every
from hil.core.settings import SimSettings
from hil.rig.busload import WORST_FRAME_BITS, planned_load

CASES = ((0.008, 500_000), (0.001, 1_000_000))
CLOCK_HZ = 170_000_000


def torque_vectors(n: int, seed: int = 23):
    """(raw key, ``n`` TorqueCommand vectors, FVs 1..n) with the MACs of ``hil.can.secoc``."""
    from firmware_model.cortex_m import SecocVector

    rng = random.Random(seed)
    raw = rng.randbytes(16)
    key, controller = Key(raw), Encoder(0)
    vectors = []
    for k in range(1, n + 1):
        frame = controller.encode("TorqueCommand", {"torque_q15": rng.randrange(-32768, 32768), "sample_counter": k,
                                                    "controller_state": 2})
        fv = trip_fv(0, k)
        vectors.append(SecocVector(frame.arbitration_id, bytes(frame.data), fv, key.mac(authenticated_data([frame], fv))))
    return raw, vectors


def emulated(calls: int = 50) -> dict[str, float]:
    """Mean M4 cycles per TorqueCommand MAC and verify (golden frames, checked against Python)."""
    from firmware_model.cortex_m import profile_secoc

    raw, vectors = torque_vectors(calls)
    with tempfile.TemporaryDirectory() as build:
        verify, mac, _ = profile_secoc(ControllerConfig(), "cortex-m4", raw, vectors, Path(build))
    return {"m4_cycles_torque_mac": round(mac.per_call()[1], 1), "m4_cycles_torque_verify": round(verify.per_call()[1], 1),
            "m4_max_cycles_torque_mac": max(mac.per_call_cycles)}


def bus() -> dict[str, dict[str, float]]:
    """Planned load with the chosen torque authentication rate and with every TorqueCommand authenticated."""
    out = {}
    for period_s, bitrate in CASES:
        base = SimSettings()
        settings = dataclasses.replace(base, plant=dataclasses.replace(base.plant, period_s=period_s))
        load = planned_load(settings, bitrate)
        every = torque_auth_every(period_s)
        extra_all = (1 - 1 / every) / period_s  # the frames authenticating every TorqueCommand would add
        out[f"{period_s * 1e3:g}ms_{bitrate // 1000}kbps"] = {
            "torque_auth_every": every,
            "torque_auth_frames_per_s": 1 / (every * period_s),
            "torque_auth_bits_per_s": WORST_FRAME_BITS / (every * period_s),
            "frames_per_s": load.frames_per_s, "load": load.load,
            "load_every_torque_frame": (load.bits_per_s + extra_all * WORST_FRAME_BITS) / bitrate,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = {**emulated(), "bus": bus(), "clock_hz": CLOCK_HZ}
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_torque_auth.json
        publish("bench_torque_auth", result, indent=1)
        return 0
    print(f"M4 TorqueCommand MAC {result['m4_cycles_torque_mac']} cycles "
          f"({result['m4_cycles_torque_mac'] / CLOCK_HZ * 1e6:.1f} us at 170 MHz), verify {result['m4_cycles_torque_verify']}")
    for case, row in result["bus"].items():
        print(f"{case}: every {row['torque_auth_every']}: +{row['torque_auth_frames_per_s']:.0f} frames/s "
              f"(+{row['torque_auth_bits_per_s'] / 1e3:.1f} kbit/s), load {row['load']:.1%} "
              f"(every frame: {row['load_every_torque_frame']:.1%})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
