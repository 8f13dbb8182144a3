"""Stop table benchmark: every fault reaction of the flexlink profile, measured from the plant's truth.

    python benchmarks/bench_stops.py [--json] [--realtime] [--channel uds:PATH]

Lock-step, in process (``lockstep_case``): the plant and controller node cores wired frame by frame with
the host authenticating its commands, the default beam and controller (``SimSettings()``, the 0.5 rad step),
plant time as the clock. Each case runs the loop until ``fault_at_s`` (default: the sample at which the
undisturbed run's hub turns fastest, "full speed", found by a first run), injects its fault, and runs on
for ``AFTER_S``:

- ``controller_silent``: the controller's frames stop reaching the plant (the plant's watchdog trips);
- ``forged_torque``: a second sender puts a full-scale RUN TorqueCommand (valid CRC, the next counter) after
  every SensorFrame, as in issue 21 (the plant's second-sender latch);
- ``sensor_loss``: the plant's sensor frames stop reaching the controller (its sensor timeout, or the
  plant's watchdog first: the controller has nothing to answer);
- ``forged_sensor``: a second sender's SensorFrame with the plant's counter (the controller's untrusted
  sample: FAULT);
- ``envelope_breach``: the controller's hub-velocity envelope set to half the full speed (FAULT(ENVELOPE)
  where the step crosses it; the case's fault time is that crossing);
- ``host_disable``: the host's authenticated ModeCommand disable;
- ``end_of_run``: the plant's last step, then ``PlantNode.finish_run`` (Ctrl-C and SIGTERM end a run the same
  way: the plant loop ends, then the end-of-run stop);
- ``drive_encoder_lost``: the plant's own hub encoder drops out for good (the drive cannot brake without
  it: STO, the documented choice);
- ``coast_before``: the forged-torque case with the plant's reactions set to STO, what protocol version 3 did.

Each result is the plant's first stop record (``hil.nodes.safe_stop``): cause, stop function, hub rate at
the fault, ``standstill_s`` (|hub rate| < 0.01 rad/s at every later sample), ``settled_s`` (the 0.1-s mean
|hub rate| < 0.01 rad/s from then on: the undamped second mode rings the hub below one encoder count),
stopping angle, drift and how long the hub was watched after settling.

``--realtime`` adds real-time runs over a UDS broker (``run_hil``: separate plant and controller processes)
of the built-in ``silent_controller`` and ``silent_plant`` scenarios, reading the plant's report.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from flexsim.faults import Fault
from flexsim.stop_functions import StopFunction
from hil.can.contract import ModeCode
from hil.can.protocol import Decoder, Encoder, frame_id
from hil.can.secoc import Key, SecOcSender
from hil.core.settings import SimSettings, prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.plant_node import PlantNode

KEY = Key(bytes(range(16)))
AFTER_S = 4.0
"""Plant time [s] each case runs after its fault."""
ENABLE_SETTLE_SAMPLES = 2
CASES = ("controller_silent", "forged_torque", "sensor_loss", "forged_sensor", "envelope_breach", "host_disable",
         "end_of_run", "drive_encoder_lost", "coast_before")
GOAL_S = 1.0
"""Issue 21's goal: every SS1/SS2 reaction brings the hub to standstill within 1 s from full speed."""


class _CoastingPlant(PlantNode):
    """The plant as in protocol version 3: every reaction of its own is STO."""

    fault_stop = StopFunction.STO
    end_of_run_stop = StopFunction.STO


class Loop:
    """Plant and controller cores wired frame by frame; the host authenticates its commands (plant time is the
    clock of every ``now_s``)."""

    def __init__(self, settings: SimSettings, plant_class: type[PlantNode] = PlantNode) -> None:
        parts = prepare(settings)
        self.period_s = parts.plant.config.period_s
        self.plant = plant_class(parts.plant, parts.reference, key=KEY)
        self.controller = ControllerNode(parts.controller, key=KEY)
        self.host, self.secoc = Encoder(0), SecOcSender(KEY)
        self.rogue = Encoder(0)
        self.now_s = 0.0
        self.controller_silent = self.sensor_loss = self.forge_torque = False
        self.forged_sensor_at: int | None = None
        self._controller_ids = {frame_id(n) for n in self.controller.accepts}
        self._sensor_ids = {frame_id("SensorFrame"), frame_id("SensorStrain")}

    def command(self, code: ModeCode) -> None:
        """The host's authenticated ModeCommand ``code``."""
        for frame in self.secoc.secure("ModeCommand", self.host.encode("ModeCommand", {"command": int(code)})):
            self.deliver(frame)

    def deliver(self, frame, from_controller: bool = False) -> None:
        """``frame`` on the bus: every node that consumes it gets it (the controller's answers in turn)."""
        if from_controller and self.controller_silent:
            return
        to_controller = frame.arbitration_id in self._controller_ids
        if to_controller and not (self.sensor_loss and frame.arbitration_id in self._sensor_ids):
            for answer in self.controller.on_frame(frame, self.now_s):
                self.deliver(answer, from_controller=True)
        if frame.arbitration_id in (frame_id("TorqueCommand"), frame_id("HeartbeatController"), frame_id("SecOcAuth")):
            self.plant.on_frame(frame, self.now_s)

    def sample(self) -> None:
        """One plant period with the active faults."""
        self.now_s += self.period_s
        k = self.plant.plant.periods
        for frame in self.plant.begin_sample(self.now_s):
            self.deliver(frame)
        if self.forge_torque:
            counter = self.controller.encoder._rolling.get("TorqueCommand", 0) % 16
            self.deliver(self.rogue.encode("TorqueCommand", {"torque_q15": 32767, "sample_counter": k % 65536,
                                                             "controller_state": 2}, counter=counter))
        if self.forged_sensor_at == k:
            self.deliver(self.rogue.encode("SensorFrame", {"encoder_counts": 5000, "strain_adc_0": 0}, counter=k % 16))
        for frame in self.controller.poll(self.now_s):
            self.deliver(frame, from_controller=True)
        for frame in self.plant.end_sample():
            self.deliver(frame)

    def run_until(self, time_s: float) -> None:
        """Sample until plant time ``time_s`` [s]."""
        while self.plant.time_s < time_s - 1e-9:
            self.sample()


def _settings(envelope_rad_s: float | None = None, encoder_lost_at_s: float | None = None) -> SimSettings:
    settings = SimSettings(duration_s=100.0)
    if envelope_rad_s is not None:
        settings = replace(settings, controller_settings={"envelope_hub_velocity_rad_s": envelope_rad_s})
    if encoder_lost_at_s is not None:
        plant = replace(settings.plant, encoder_faults=(Fault("dropout", encoder_lost_at_s, 1e3),))
        settings = replace(settings, plant=plant)
    return settings


def _enabled(settings: SimSettings, plant_class: type[PlantNode] = PlantNode) -> Loop:
    loop = Loop(settings, plant_class)
    loop.command(ModeCode.ENABLE)
    return loop


def full_speed(horizon_s: float = 3.0) -> tuple[float, float]:
    """(time [s], hub rate [rad/s]) of the fastest hub of the undisturbed default run in its first ``horizon_s``."""
    loop = _enabled(_settings())
    loop.run_until(horizon_s)
    hub = loop.plant.log.column("hub_rad")
    rate = np.diff(hub) / loop.period_s
    i = int(np.argmax(np.abs(rate)))
    return float(loop.plant.log.column("time_s")[i]), float(rate[i])


def lockstep_case(case: str, fault_at_s: float, full_speed_rad_s: float) -> dict[str, object]:
    """Run ``case`` (module docstring) with its fault at ``fault_at_s`` [s]; the plant's first stop record."""
    if case not in CASES:
        raise ValueError(f"case = {case!r} is not allowed; choose one of {', '.join(CASES)}")
    settings = _settings(envelope_rad_s=abs(full_speed_rad_s) / 2 if case == "envelope_breach" else None,
                         encoder_lost_at_s=fault_at_s if case == "drive_encoder_lost" else None)
    loop = _enabled(settings, _CoastingPlant if case == "coast_before" else PlantNode)
    if case != "envelope_breach":
        loop.run_until(fault_at_s)
    if case == "controller_silent":
        loop.controller_silent = True
    elif case in ("forged_torque", "coast_before"):
        loop.forge_torque = True
    elif case == "sensor_loss":
        loop.sensor_loss = True
    elif case == "forged_sensor":
        loop.forged_sensor_at = loop.plant.plant.periods
    elif case == "host_disable":
        loop.command(ModeCode.DISABLE)
    if case == "end_of_run":
        loop.plant.finish_run(AFTER_S)
    else:
        loop.run_until(fault_at_s + AFTER_S)
    records = loop.plant.summary()["stop_records"]
    result: dict[str, object] = {"case": case, "stops": len(records),
                                 "controller_state": loop.controller.state.name}
    if records:
        result |= records[0]
    else:  # no stop of the plant's own: what the hub did after the fault
        hub = loop.plant.log.column("hub_rad")
        result |= {"function": None, "hub_rate_at_end_rad_s": float((hub[-1] - hub[-2]) / loop.period_s)}
    return result


def realtime_case(scenario: str, channel: str | None) -> dict[str, object]:
    """A built-in scenario in real time over a UDS broker (``run_hil``); the plant report's stop records."""
    from hil.rig.run import run_hil
    from hil.rig.scenario import builtin_scenario, load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        bus = channel or f"uds:{tmp}/bus"
        result = run_hil(load_scenario(builtin_scenario(scenario)), bus=bus, out_dir=Path(tmp) / "run")
        report = json.loads((Path(tmp) / "run" / "plant.json").read_text())
    return {"scenario": scenario, "passed": result.passed, "transport": result.summary.get("transport"),
            "stop_records": report["stop_records"], "stop_requests": report["stop_requests"]}


def run(realtime: bool = False, channel: str | None = None) -> dict[str, object]:
    """The whole table (module docstring)."""
    at_s, speed_rad_s = full_speed()
    cases = [lockstep_case(case, at_s, speed_rad_s) for case in CASES]
    judged = [c for c in cases if c.get("function") in ("SS1", "SS2") and c["case"] != "coast_before"]
    result: dict[str, object] = {
        "full_speed": {"at_s": at_s, "hub_rate_rad_s": speed_rad_s},
        "lockstep": cases,
        "goal_s": GOAL_S,
        "worst_settled_s": max((c["settled_s"] if c["settled_s"] is not None else float("inf")) for c in judged),
        "worst_standstill_s": max((c["standstill_s"] if c["standstill_s"] is not None else float("inf"))
                                  for c in judged),
    }
    if realtime:
        result["realtime"] = [realtime_case(name, channel) for name in ("silent_controller", "silent_plant")]
    return result


def _table(result: dict[str, object]) -> str:
    """The lock-step cases as a text table."""
    def fmt(value: object, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    lines = [f"full speed {result['full_speed']['hub_rate_rad_s']:+.3f} rad/s at {result['full_speed']['at_s']:.3f} s",
             f"{'case':20} {'cause':18} {'stop':8} {'rate@fault':>10} {'standstill':>10} {'settled':>8} "
             f"{'angle':>8} {'drift':>8} {'held':>6} {'travel':>8}"]
    for c in result["lockstep"]:
        lines.append(f"{c['case']:20} {str(c.get('cause', '-')):18} {str(c.get('function')):8} "
                     f"{fmt(c.get('hub_rate_at_fault_rad_s'), '+10.3f')} {fmt(c.get('standstill_s'), '10.3f')} "
                     f"{fmt(c.get('settled_s'), '8.3f')} {fmt(c.get('stopping_angle_rad'), '+8.4f')} "
                     f"{fmt(c.get('drift_rad'), '8.5f')} {fmt(c.get('held_s'), '6.2f')} {fmt(c.get('travel_rad'), '+8.3f')}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the result as JSON (and keep it in results/)")
    parser.add_argument("--realtime", action="store_true", help="add the real-time runs over a UDS broker")
    parser.add_argument("--channel", help="bus of the real-time runs (default: a UDS broker in a temp dir)")
    args = parser.parse_args(argv)
    result = run(args.realtime, args.channel)
    if args.json:
        from _results import publish

        publish("bench_stops", result)
    else:
        print(_table(result))
        for rt in result.get("realtime", []):
            print(rt["scenario"], "passed" if rt["passed"] else "FAILED", json.dumps(rt["stop_records"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
