"""Calibration errors against the emulated truth: in process on the realistic bench, and over the UDS broker in real
time against ``flexlink plant --drive odrive|cia402`` (``hil.rig.calibrate``). One line per run: the tare error
[counts], gauge gain and torque scale errors [%], polarity and torque sign found / true, encoder zero error [counts],
the hub fit's residual over the hub's travel [counts] ("refused": beyond the bound ``deploy calibrate`` writes).

    .venv/bin/python benchmarks/bench_calibrate.py [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

from flexsim.bench import realistic_bench
from flexsim.calibration import CalibrationEstimate
from hil.can.transport import open_bus, start_broker
from hil.core.plant import Plant, PlantConfig, with_bench
from hil.nodes.drives.profile import DriveSettings
from hil.rig.calibrate import MAX_HUB_RESIDUAL_FRACTION, estimate, plan_for, record_in_process, record_over_bus

START_RAD = 0.3
"""The in-process arm rests this far from the power-up zero [rad]."""
BUS_TRUTH = {"realistic_sensors": True, "gauge_gain_scale": -1.1, "torque_constant_scale": 0.9}
IN_PROCESS = (("bench", {}), ("gain 1.15, scale 0.9", {"gauge_gain_scale": 1.15, "torque_constant_scale": 0.9}),
              ("gauge reversed -0.85", {"gauge_gain_scale": -0.85}), ("torque reversed -0.95", {"torque_constant_scale": -0.95}))


def _sign(value: float) -> int:
    return int(math.copysign(1, value))


def _line(label: str, found: CalibrationEstimate, truth: PlantConfig, zero_counts: int = 0) -> str:
    offset = found.gauge_offset_counts[0] - Plant(truth).gauges[0].offset_counts
    gain = 100 * (found.gauge_gain[0] / abs(truth.gauge_gain_scale) - 1)
    scale = 100 * (found.torque_constant_scale / abs(truth.torque_constant_scale) - 1)
    return (f"{label:34s} tare {offset:+6.2f}  gain {gain:+6.2f} %  polarity {found.gauge_polarity[0]:+d}/"
            f"{_sign(truth.gauge_gain_scale):+d}  scale {scale:+6.2f} %  sign {found.torque_sign:+d}/"
            f"{_sign(truth.torque_constant_scale):+d}  zero {found.encoder_zero_counts - zero_counts:+d}  "
            f"residual {found.hub_residual_rms_counts:.2f}/{found.hub_travel_counts}"
            + ("  (refused: residual)" if found.hub_residual_rms_counts > MAX_HUB_RESIDUAL_FRACTION
               * found.hub_travel_counts else ""))


def in_process() -> None:
    for name, errors in IN_PROCESS:
        config = replace(with_bench(PlantConfig(realistic_sensors=True), realistic_bench()), **errors)
        plant = Plant(config)
        plant.state[0] = START_RAD
        found = estimate(record_in_process(plant, plan_for(config, math.pi)), config)
        print(_line(f"in process, {name}", found, config, math.floor(START_RAD / plant.encoder.rad_per_count)))


def over_bus(profile: str, run: int, directory: Path) -> None:
    (directory / "rig.json").write_text(json.dumps({"name": "rig", "duration_s": 60.0, "plant": BUS_TRUTH,
                                                    "drive": {"profile": profile, "node_id": 4}}))
    model = PlantConfig()
    with start_broker(directory / "bus.sock") as broker:
        rig = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--channel", broker.channel, "--scenario",
                                str(directory / "rig.json"), "--watchdog-timeout-s", "0.5"])
        try:
            with open_bus(broker.channel) as bus:
                record = record_over_bus(model, DriveSettings(profile, 4), 0, bus, plan_for(model, math.pi), math.pi,
                                         lambda: False, start_timeout_s=60.0, sensor_timeout_s=0.5)
            print(_line(f"bus {profile}, run {run}", estimate(record, model), PlantConfig(**BUS_TRUTH)))
        except Exception as err:  # a refused run is a result too
            print(f"bus {profile}, run {run}: refused: {err}")
        finally:
            rig.terminate()
            rig.wait(30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="bus runs per profile (default 3)")
    args = parser.parse_args()
    in_process()
    with tempfile.TemporaryDirectory() as tmp:
        for profile in ("odrive", "cia402"):
            for run in range(1, args.runs + 1):
                over_bus(profile, run, Path(tmp))


if __name__ == "__main__":
    main()
