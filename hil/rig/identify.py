"""The identification experiment on a rig: the excitation commander as the torque source, in process or over CAN.

``ExcitationController`` wraps ``flexsim.excitation.ExcitationCommander`` in the controller interface
(``firmware_model.interface.Controller``), so the one commander serves both paths and records what
the sensors delivered:

- ``run_in_process``: ``hil.core.plant.Plant`` stepped directly (no bus);
- ``run_over_bus``: the plant process of any drive profile (``python -m hil plant``, the same node
  ``hil run`` starts) on the bus, and the commander behind ``hil.nodes.controller_node.ControllerNode``
  with that profile's drive link in this process, so the frames are the ones a controller sends
  (enabled by an authenticated ModeCommand fed to the node). Lock-step timing. Every frame both ways
  goes to the MCAP (``/can/frames``).

Either way the capture is written to ``identify.mcap`` (``write_capture``): the per-sample records on
``/identify/samples`` (encoder counts, strain codes, commanded torque) and the plan and sensor
constants as metadata ``identify``; ``read_capture`` reads it back for the fit. The envelope's
stop (``EnvelopeGuard``) makes the commander send zero torque from the crossing on; the capture
ends there.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.interface import Command, Measurement
from firmware_model.safety import SafetyCommands, SafetyMonitor
from flexsim.beam_file import beam_table
from flexsim.excitation import ExcitationCommander, ExcitationPlan
from flexsim.identification import Capture, Replica
from flexsim.params import BeamParams
from hil.can.contract import ModeCode
from hil.can.fault_injection import SendPath
from hil.can.protocol import Encoder
from hil.can.secoc import SecOcSender, load_key
from hil.can.transport import BusSpec, open_bus, resolve_auto
from hil.can.transport.lifeline import spawn
from hil.core.configure import controller_config_for
from hil.core.errors import BusError, RunFailed
from hil.core.plant import Plant, PlantConfig, plant_gauges
from hil.core.trajectory import torque_nm_of
from hil.logs.mcap_log import RunLog, read_run
from hil.nodes.controller_node import LOCKSTEP_SENSOR_TIMEOUT_S, ControllerNode
from hil.nodes.drives.profile import controller_link
from hil.rig.run import ephemeral_key
from hil.rig.scenario import scenario_from_dict

SAMPLES_TOPIC = "/identify/samples"
Q15_FULL = 32767
START_TIMEOUT_S = 30.0
WALL_PER_SIM = 10.0


class ExcitationController(SafetyCommands):
    """The commander behind the controller interface: torque only in RUN, every RUN step recorded; the mode
    commands are the controllers' own (``SafetyCommands`` on a ``SafetyMonitor``).

    config: the controller configuration of the rig (encoder resolution, gauges, period, torque limit).
    """

    def __init__(self, config: ControllerConfig, plan: ExcitationPlan) -> None:
        self.config = config
        self.commander = ExcitationCommander(plan)
        self.safety = SafetyMonitor()
        self.records: list[tuple[int, tuple[int, ...], float]] = []

    def step(self, measurement: Measurement) -> Command:
        """One sample: the excitation torque as Q15 of the limit (zero outside RUN or after the plan's end)."""
        state = self.safety.state
        if not self.safety.torque_allowed or self.commander.k >= self.commander.plan.samples:
            return Command(0, state)
        angle_rad = (measurement.encoder_counts + 0.5) * 2.0 * math.pi / self.config.encoder_counts_per_rev
        torque_nm = self.commander.step(angle_rad)
        q15 = max(-Q15_FULL - 1, min(Q15_FULL, round(torque_nm / self.config.torque_limit_nm * Q15_FULL)))
        self.records.append((measurement.encoder_counts, tuple(measurement.strain_adc), q15 / Q15_FULL * self.config.torque_limit_nm))
        return Command(q15, state)

    def reset(self) -> None:
        """Back to READY, the fault cleared."""
        self.safety.reset()

    def set_learning(self, enabled: bool) -> None:
        """Nothing to learn."""

    def telemetry(self) -> dict[str, float | int]:
        """State, fault code and the safety counters (the cost terms zero)."""
        return self.safety.counters() | {"cost_tip": 0.0, "cost_torque": 0.0, "cost_velocity": 0.0}

    def set_parameter(self, name: str, value: float) -> bool:
        """No run-time parameters: always False."""
        return False

    def reset_weights(self) -> bool:
        """No weights: always False."""
        return False

    @property
    def tripped(self) -> str:
        """Why the envelope stopped the experiment ('' when it did not)."""
        return self.commander.guard.reason


def rig_controller(config: PlantConfig, plan: ExcitationPlan) -> ExcitationController:
    """The commander for a rig built like ``config`` (its encoder, gauges, period and torque limit)."""
    return ExcitationController(controller_config_for(Plant(config)), plan)


def run_in_process(config: PlantConfig, plan: ExcitationPlan, samples: int | None = None) -> ExcitationController:
    """The experiment on ``Plant(config)`` without a bus (its first ``samples`` periods; default all of them); the
    controller holds the records."""
    plant = Plant(config)
    controller = ExcitationController(controller_config_for(plant), plan)
    controller.enable()
    for _ in range(plan.samples if samples is None else samples):
        sample = plant.sample()
        command = controller.step(Measurement(sample.encoder_counts, sample.strain_adc, 0))
        plant.advance(torque_nm_of(command, config.torque_limit_nm))
    return controller


def replica_of(config: PlantConfig) -> Replica:
    """``flexsim.identification.identify``'s twin experiments on the rig ``config`` describes (``Replica``; one per
    member of the intervals' ensemble): the same plant (integrator, encoder, actuator, torque limit, period, gauge
    positions) with the beam and torque-constant scale it is given (the fit's, or a truth drawn around it), ideal
    gauges (``realistic_sensors`` off: no noise, no offset; unit gain, no drift, no faults), run in process."""
    def replica(beam: BeamParams, torque_constant_scale: float, plan: ExcitationPlan, samples: int) -> Capture:
        twin = dataclasses.replace(config, beam=beam, torque_constant_scale=torque_constant_scale, realistic_sensors=False,
                                   gauge_gain_scale=1.0, gauge_offset_drift_counts_s=0.0, encoder_faults=(),
                                   strain_faults=(), actuator_faults=(), plant_changes=())
        return capture_in_process(twin, plan, samples)

    return replica


def capture_in_process(config: PlantConfig, plan: ExcitationPlan, samples: int | None = None) -> Capture:
    """The ``Capture`` of ``run_in_process``: hub angle [rad] from the encoder counts (mid-count), the gauge codes,
    the commanded torque [N*m], valid up to the guard's trip, with the rig's counts per strain and gauge positions."""
    controller = run_in_process(config, plan, samples)
    counts = np.array([r[0] for r in controller.records])
    return Capture(plan, (counts + 0.5) * 2.0 * math.pi / controller.config.encoder_counts_per_rev,
                   np.array([r[1] for r in controller.records], dtype=float),
                   np.array([r[2] for r in controller.records]), controller.commander.guard.tripped_at or len(counts),
                   plant_gauges(config)[0].counts_per_strain, config.gauge_xi)


def plant_scenario(config: PlantConfig, plan: ExcitationPlan, drive: str, node_id: int,
                   strain_offset_counts: float = 0.0) -> dict[str, Any]:
    """The scenario the plant process runs: the rig's beam and sensors, lock-step, the plan's duration."""
    plant = {name: getattr(config, name) for name in ("realistic_sensors", "torque_limit_nm", "torque_constant_scale",
                                                      "gauge_gain_scale", "gauge_offset_drift_counts_s", "seed",
                                                      "period_s")}
    plant["gauge_xi"] = list(config.gauge_xi)
    data: dict[str, Any] = {"name": "identify", "duration_s": plan.duration_s + plan.period_s, "timing": "lockstep",
                            "node_id": node_id, "tuned": False, "drive": {"profile": drive},
                            "beam": beam_table(config.beam), "plant": plant}
    if strain_offset_counts:
        data["fault"] = [{"kind": "bias", "sensor": "strain", "start_s": 0.0, "end_s": 1e9,
                          "magnitude": float(strain_offset_counts)}]
    return data


class _LoggedBus:
    """A bus whose every received and sent frame goes to the MCAP's ``/can/frames``."""

    def __init__(self, bus: can.BusABC, log: RunLog) -> None:
        self._bus, self._log = bus, log

    def recv(self, timeout: float | None = None) -> can.Message | None:
        frame = self._bus.recv(timeout=timeout)
        if frame is not None:
            self._log.log_can(frame, "rx")
        return frame

    def send(self, frame: can.Message, timeout: float | None = None) -> None:
        self._bus.send(frame, timeout=timeout)
        self._log.log_can(frame, "tx")


def run_over_bus(config: PlantConfig, plan: ExcitationPlan, spec: BusSpec, out_dir: Path, log: RunLog,
                 drive: str = "flexlink", node_id: int = 0, strain_offset_counts: float = 0.0,
                 key_file: Path | None = None) -> ExcitationController:
    """The experiment against the plant process of ``drive`` on ``spec`` (module docstring); frames to ``log``."""
    scenario_data = plant_scenario(config, plan, drive, node_id, strain_offset_counts)
    scenario = scenario_from_dict(scenario_data)
    controller = rig_controller(scenario.settings.plant, plan)
    with ExitStack() as stack:
        key_file = key_file if key_file is not None else stack.enter_context(ephemeral_key())
        key = load_key(key_file)
        try:
            spec = resolve_auto(spec, stack)
            raw = open_bus(spec)
        except can.CanError as err:
            raise BusError(str(err)) from err
        stack.callback(raw.shutdown)
        bus = _LoggedBus(raw, log)
        link = controller_link(scenario.drive, controller.config.encoder_counts_per_rev, controller.config.period_s,
                               controller.config.torque_limit_nm, lockstep=True)
        node = ControllerNode(controller, node_id, key=key, sensor_timeout_s=LOCKSTEP_SENSOR_TIMEOUT_S, drive=link)
        path = SendPath(bus, (), seed=0)
        scenario_path = out_dir / "plant-scenario.json"
        scenario_path.write_text(json.dumps(scenario_data, indent=1))
        with open(out_dir / "plant.log", "wb") as output:
            process = spawn([sys.executable, "-m", "hil", "plant", *spec.cli_args(), "--scenario", str(scenario_path),
                             "--key-file", str(key_file)], stdout=output, stderr=subprocess.STDOUT,
                            env=os.environ | {"PYTHONUNBUFFERED": "1"})
        stack.callback(_stop, process)
        _serve(node, bus, path, process, SecOcSender(key, node_id), Encoder(node_id),
               START_TIMEOUT_S + WALL_PER_SIM * plan.duration_s)
    return controller


def _serve(node: ControllerNode, bus: _LoggedBus, path: SendPath, process: subprocess.Popen[bytes],
           secoc: SecOcSender, encoder: Encoder, budget_s: float) -> None:
    """The node's I/O loop until the plant process ends; enable once the drive was heard."""
    deadline = time.monotonic() + budget_s
    enabled = False
    while process.poll() is None:
        if time.monotonic() > deadline:
            raise RunFailed(f"the plant process did not finish within {budget_s:.0f} s")
        frame = bus.recv(timeout=0.002)
        now_s = time.time()
        out = [] if frame is None else node.on_frame(frame, now_s)
        if not enabled and node.drive.heard:
            enabled = True
            mode = encoder.encode("ModeCommand", {"command": int(ModeCode.ENABLE)}, timestamp_s=now_s)
            for secured in secoc.secure("ModeCommand", mode, timestamp_s=now_s):
                out += node.on_frame(secured, now_s)
        out += node.poll(now_s)
        for answer in out:
            path.send(answer, now_s)
        path.release(now_s)


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def write_capture(log: RunLog, controller: ExcitationController, counts_per_strain: float,
                  gauge_xi: tuple[float, ...], extra: dict[str, Any]) -> None:
    """The controller's records on ``/identify/samples`` and the plan and sensor constants as metadata ``identify``."""
    period_ns = round(controller.commander.plan.period_s * 1e9)
    for k, (counts, strain, torque_nm) in enumerate(controller.records):
        log.log(SAMPLES_TOPIC, {"sample": k, "encoder_counts": counts, "strain_adc": list(strain),
                                "torque_nm": torque_nm}, log_time_ns=k * period_ns)
    plan = dataclasses.asdict(controller.commander.plan)
    guard = controller.commander.guard
    log.add_metadata("identify", {"plan": json.dumps(plan), "counts_per_strain": repr(counts_per_strain),
                                  "gauge_xi": json.dumps(list(gauge_xi)),
                                  "encoder_counts_per_rev": str(controller.config.encoder_counts_per_rev),
                                  "tripped_at": "" if guard.tripped_at is None else str(guard.tripped_at),
                                  "trip_reason": guard.reason, **{k: json.dumps(v) for k, v in extra.items()}})


def read_capture(path: Path) -> tuple[Capture, dict[str, str]]:
    """The capture of an ``identify.mcap`` (``write_capture``) and its metadata; ``RunFailed`` when it has none."""
    run = read_run(path)
    meta = run.metadata.get("identify")
    samples = run.messages.get(SAMPLES_TOPIC, [])
    if meta is None or not samples:
        raise RunFailed(f"{str(path)!r} holds no identification capture (no {SAMPLES_TOPIC} samples)")
    plan_values = json.loads(meta["plan"])
    plan = ExcitationPlan(**{k: tuple(v) if isinstance(v, list) else v for k, v in plan_values.items()})
    cpr = int(meta["encoder_counts_per_rev"])
    rows = [m.data for m in samples]
    hub = np.array([(r["encoder_counts"] + 0.5) * 2.0 * math.pi / cpr for r in rows])
    strain = np.array([r["strain_adc"] for r in rows], dtype=float)
    torque = np.array([r["torque_nm"] for r in rows])
    valid = len(rows) if not meta["tripped_at"] else min(int(meta["tripped_at"]), len(rows))
    capture = Capture(plan, hub, strain, torque, valid, float(meta["counts_per_strain"]),
                      tuple(json.loads(meta["gauge_xi"])))
    return capture, meta
