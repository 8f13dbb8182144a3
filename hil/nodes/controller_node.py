"""The controller node: the firmware model behind a thin CAN layer, as on the drive's MCU.

``ControllerNode`` is the pure core (frames in, frames out, time passed in, no I/O), the role
of the MCU's CAN receive interrupt feeding its control task:

- ``on_frame(frame, now_s)`` checks every frame with the protocol ``Decoder`` (id, length,
  E2E CRC and rolling counter; foreign, malformed and stale frames are counted and dropped).
  A complete sensor sample (SensorFrame, plus SensorStrain when the controller reads more than
  one gauge, both with the same counter) is turned into a ``Measurement`` with the last
  setpoint, ``controller.step()`` runs and the answer is one TorqueCommand carrying the
  sample counter it answers. Setpoint frames update the setpoint, ModeCommand frames call
  enable/disable/learning/reset. ParamCommand (``controller.set_parameter``) and ModeCommand
  reset_weights (``controller.reset_weights``) are answered at once with a ParamAck: accepted
  (applied before the next sample), refused (a parameter write outside INIT/READY, a weight
  reset in RUN, nothing to reset) or invalid (unknown id, value outside ``ControllerConfig``'s
  range, not a parameter of this controller); refused and invalid ones change nothing and
  are counted in ``param_refused`` (and ``refused``), accepted ones in ``param_accepted``.
- ``poll(now_s)`` does the periodic work: the sensor timeout (no sample for
  ``sensor_timeout_s`` while in RUN -> ``controller.on_sensor_timeout()``), the telemetry of
  the last step (TelemetryCost/Status/Timing, deferred so the torque frame leaves first; sent
  for every ``telemetry_every``-th step, ``telemetry_decimation``) and the heartbeat every
  ``HEARTBEAT_PERIOD_S`` (at once after a state change).

The sensor -> step -> torque path keeps to what the answer needs: a handler table built once
(no name formatting per frame), nothing appended per step (the step time waits in one slot
for the deferred telemetry, which records it), no telemetry read. ``receive_filters`` are the
ids the node consumes; the I/O loop opens its bus with them, so nothing else wakes it.

The decoder accepts only the controller's own messages, so PlantTruth* frames are ignored:
the controller never reads plant truth. ``now_s`` is on the clock of the frame timestamps
(``time.time()`` for SocketCAN and the UDS broker). ``run_controller`` is the I/O loop.

With a ``drive`` (a ``hil.nodes.drives.base.DriveLink``, e.g. the ``odrive`` profile) the hub
position comes from the drive's own feedback frames and the strain from the gauge node's
GaugeFrame, paired by their trigger counter (``GaugePairing``); the torque goes out in the
drive's protocol (plus a TorqueCommand as the run's record). Enable/disable also enable/disable
the drive; a drive-reported fault in RUN disables the controller (``drive_faults``), and a
controller FAULT (e.g. the sensor timeout when the gauge node is silent) disables the drive.
In a lock-step run the wall time between samples means nothing, so the node is built with
``LOCKSTEP_SENSOR_TIMEOUT_S`` (only a stalled plant trips it there).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from firmware_model.interface import Command, Controller, ControllerState, FaultCode, Measurement
from hil.can.contract import PARAM_NAMES, PARAM_SCALE, AckRequest, AckResult, ModeCode
from hil.can.fault_injection import SendPath
from hil.can.protocol import (
    PROTOCOL_VERSION,
    SAMPLE_COUNTER_MODULUS,
    DecodedFrame,
    Decoder,
    Encoder,
    SampleCounterTracker,
    codec,
    frame_id,
    receive_filters,
)
from hil.can.secoc import SECURED, Key, SecOcReceiver, sensor_auth_every
from hil.core.trajectory import torque_nm_of
from hil.nodes.drives.base import DriveLink, DriveSample, GaugePairing, GaugeSample
from hil.nodes.timing import Distribution

CONTROLLER_ACCEPTS = ("SensorFrame", "SensorStrain", "Setpoint", "ModeCommand", "ParamCommand", "HeartbeatPlant",
                      "SecOcAuth")
DRIVE_PROFILE_ACCEPTS = ("GaugeFrame", "Setpoint", "ModeCommand", "ParamCommand", "SecOcAuth")
MODE_EXPECTED = {ModeCode.ENABLE: (ControllerState.RUN,), ModeCode.DISABLE: (ControllerState.INIT, ControllerState.READY),
                 ModeCode.RESET: (ControllerState.INIT, ControllerState.READY)}
"""The states a ModeCommand must leave the controller in to be answered *accepted* (others: any state)."""
HEARTBEAT_PERIOD_S = 0.1
LOCKSTEP_SENSOR_TIMEOUT_S = 2.0
"""Sensor timeout on the wall clock in lock-step runs, where wall time between samples is arbitrary."""
COST_FULL_SCALE = 6.5535
COST_SIGNALS = {"cost_tip_error": "cost_tip", "cost_torque": "cost_torque", "cost_velocity": "cost_velocity"}
Q15_MAX, Q15_MIN = 32767, -32768
SENSOR_FAULT_BITS = 0x30
"""SensorFrame byte 1 bits 4, 5: encoder_fault, strain_fault (DBC start bits 12, 13)."""
TELEMETRY_DEFER_MAX_S = 0.0005
TELEMETRY_MIN_PERIOD_S = 0.008
"""Telemetry goes out at most this often (every step at the paper's 8 ms, every 8th at 1 ms)."""


def telemetry_decimation(period_s: float) -> int:
    """Steps per telemetry set: the smallest n with ``n * period_s >= TELEMETRY_MIN_PERIOD_S`` (1 at 8 ms)."""
    return max(1, math.ceil(TELEMETRY_MIN_PERIOD_S / period_s - 1e-9))


@dataclass
class ControllerNodeStats:
    """What the node saw besides the frame counters: steps, timeouts, host commands.

    refused: host commands not carried out (unknown ModeCommand codes and ``param_refused``).
    param_accepted / param_refused: ParamCommand and reset_weights commands applied / not.
    mode_accepted / mode_refused: other ModeCommands that left the controller in the state asked for / not.
    sensor_conflicts: second senders seen on the sensor ids (E2E ``conflicting``) -> FAULT.
    sensor_auth_failures: SecOcAuth of a sensor sample that authenticated nothing -> FAULT.
    sensor_faults: samples whose SensorFrame carried encoder_fault or strain_fault (not stepped).
    """

    steps: int = 0
    sensor_timeouts: int = 0
    refused: int = 0
    param_accepted: int = 0
    param_refused: int = 0
    mode_accepted: int = 0
    mode_refused: int = 0
    sensor_conflicts: int = 0
    sensor_auth_failures: int = 0
    sensor_faults: int = 0
    incomplete_samples: int = 0
    drive_faults: int = 0
    step_time_s: Distribution = field(default_factory=Distribution)
    harness_overruns: int = 0
    worst_gap_s: float = 0.0


class ControllerNode:
    """The pure core of the controller node (see the module docstring)."""

    def __init__(self, controller: Controller, node_id: int = 0, *, key: Key | None,
                 sensor_timeout_s: float | None = None, max_age_s: float | None = None,
                 clock: Callable[[], float] = time.perf_counter, drive: DriveLink | None = None) -> None:
        config = controller.config
        if drive is not None and config.gauge_count > 2:
            raise ValueError(f"gauge_count = {config.gauge_count} is not allowed with a drive profile; "
                             "the GaugeFrame carries 1 <= gauge_count <= 2")
        self.drive = drive
        self.pairing = GaugePairing()
        self.controller = controller
        self.gauge_count = config.gauge_count
        self.sensor_timeout_s = config.sensor_timeout_s if sensor_timeout_s is None else sensor_timeout_s
        self.encoder = Encoder(node_id)
        self.accepts = CONTROLLER_ACCEPTS if drive is None else DRIVE_PROFILE_ACCEPTS
        self.decoder = Decoder(node_id, self.accepts, max_age_s=max_age_s)
        self.node_id = node_id
        self.telemetry_every = telemetry_decimation(config.period_s)
        self.secoc = SecOcReceiver(key)
        self.auth_every = sensor_auth_every(config.period_s)
        self.stats = ControllerNodeStats()
        self.state = ControllerState.INIT
        self.learning_enabled = bool(config.learning_enabled)
        self.setpoint_counts = 0
        self.last_encoder_counts: int | None = None
        self._clock = clock
        self._samples = SampleCounterTracker()
        self._period_ms = config.period_s * 1e3
        self.resync_pending = False
        self.resyncs = 0
        self._sensor: DecodedFrame | None = None
        self._last_sensor_s: float | None = None
        self._pending_telemetry: tuple[int, float] | None = None
        self._next_heartbeat_s: float | None = None
        self._start_s: float | None = None
        self._handlers = {name: getattr(self, f"_on_{name}") for name in self.accepts}
        self._secured = {"ModeCommand": self._apply_mode, "ParamCommand": self._apply_param,
                         "Setpoint": self._apply_setpoint, "SensorFrame": self._sensor_authenticated}
        self._sensor_ids = {frame_id(name, node_id) for name in ("SensorFrame", "SensorStrain")}

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """python-can ``can_filters`` of the ids this node consumes (SensorStrain only with > 1 gauge;
        with a drive profile also the drive's own ids)."""
        names = [n for n in self.accepts if n != "SensorStrain" or self.gauge_count > 1]
        drive_filters = [] if self.drive is None else self.drive.receive_filters()
        return receive_filters(names, self.node_id) + drive_filters

    # -- receive path ---------------------------------------------------------------------
    def on_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """Handle one received frame; returns the frames to send at once (a torque command or nothing)."""
        self._start(now_s)
        if self.drive is not None and self.drive.owns(frame):
            return self._on_drive_frame(frame, now_s)
        conflicting = self.decoder.counters.conflicting
        decoded = self.decoder.decode(frame, now_s)
        if decoded is None:
            if self.decoder.counters.conflicting != conflicting and frame.arbitration_id in self._sensor_ids:
                self.stats.sensor_conflicts += 1
                return self._sensor_fault(now_s)
            return []
        return self._handlers[decoded.name](decoded, now_s)

    def _sensor_fault(self, now_s: float) -> list[can.Message]:
        """No trustworthy sensor sample (a second sender, a failed authenticator):
        FAULT as on a sensor timeout (fault code SENSOR_TIMEOUT), torque zero, the drive disabled."""
        self._sensor = None
        if self.state == ControllerState.FAULT:
            return []
        self.controller.on_sensor_timeout()
        self._set_state(ControllerState(int(self.controller.telemetry()["state"])))
        return [] if self.drive is None else self.drive.disable_frames(now_s)

    def _on_SensorFrame(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        if self._sensor is not None:
            self.stats.incomplete_samples += 1
        self._sensor = frame
        if frame.signals["encoder_fault"] or frame.signals["strain_fault"]:
            return self._flagged_sample(frame)
        return self._step(now_s, (), (frame,)) if self.gauge_count == 1 else []

    def _flagged_sample(self, frame: DecodedFrame) -> list[can.Message]:
        """The plant's sensor reported a fault: degrade — the sample is not stepped (the plant holds the last
        torque), and it does not count as fresh, so a fault that lasts faults the controller on the sensor timeout."""
        self.stats.sensor_faults += 1
        self._sensor = None
        if self._samples.update(int(frame.signals["counter"])) % self.auth_every == 0:
            self.secoc.offer("SensorFrame", [_raw(frame)])
        return []

    def _on_SensorStrain(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        if self._sensor is None or self._sensor.signals["counter"] != frame.signals["counter"]:
            self.stats.incomplete_samples += 1
            return []
        strain = tuple(int(frame.signals[f"strain_adc_{i}"]) for i in range(1, self.gauge_count))
        return self._step(now_s, strain, (self._sensor, frame))

    def _on_SecOcAuth(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        """Hand the secured message ``frame`` authenticates to its handler; a sensor sample it fails on faults."""
        verified = self.secoc.verify(frame)
        if verified is None:
            if self.secoc.rejected and int(frame.signals["secured_message"]) == SECURED["SensorFrame"]:
                self.stats.sensor_auth_failures += 1
                return self._sensor_fault(now_s)
            return []
        name, frames = verified
        return self._secured[name](frames, now_s)

    def _sensor_authenticated(self, frames: tuple[can.Message, ...], now_s: float) -> list[can.Message]:
        """An authenticated sensor sample without a fault flag: the sensor timeout counts from here."""
        if not frames[0].data[1] & SENSOR_FAULT_BITS:
            self._last_sensor_s = now_s
        return []

    def _on_drive_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        sample = self.drive.on_frame(frame, now_s)
        frames = self._check_drive_fault(now_s)
        if sample is not None:
            frames += self._drive_step(self.pairing.add_drive(sample), now_s)
        return frames

    def _on_GaugeFrame(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        signals = frame.signals
        gauge = GaugeSample((int(signals["strain_adc_0"]), int(signals["strain_adc_1"])), int(signals["sync_counter"]))
        return self._drive_step(self.pairing.add_gauge(gauge), now_s)

    def _drive_step(self, pair: tuple[DriveSample, GaugeSample] | None, now_s: float) -> list[can.Message]:
        if pair is None:
            return []
        drive, gauge = pair
        measurement = Measurement(encoder_counts=drive.encoder_counts, strain_adc=gauge.strain_adc[:self.gauge_count],
                                  setpoint_counts=self.setpoint_counts)
        command, unsent = self._run_step(measurement, drive.trigger_count, now_s)
        torque_nm = torque_nm_of(command, self.controller.config.torque_limit_nm)
        return [*self.drive.torque_frames(torque_nm, now_s), self._torque_frame(command, drive.trigger_count, now_s),
                *unsent]

    def _check_drive_fault(self, now_s: float) -> list[can.Message]:
        if self.drive.fault is None or self.state != ControllerState.RUN:
            return []
        self.controller.disable()
        self.stats.drive_faults += 1
        self._set_state(ControllerState(int(self.controller.telemetry()["state"])))
        return self.drive.disable_frames(now_s)

    def _on_HeartbeatPlant(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        """After a host reset, take the plant's sample number from its uptime (plant time, ms)."""
        if self.resync_pending:
            self._samples.value = round(int(frame.signals["uptime_ms"]) / self._period_ms) % SAMPLE_COUNTER_MODULUS
            self.resync_pending = False
            self.resyncs += 1
        return []

    def _on_Setpoint(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        self.secoc.offer("Setpoint", [_raw(frame)])
        return []

    def _on_ModeCommand(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        self.secoc.offer("ModeCommand", [_raw(frame)])
        return []

    def _on_ParamCommand(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:  # noqa: N802
        self.secoc.offer("ParamCommand", [_raw(frame)])
        return []

    def _apply_setpoint(self, frames: tuple[can.Message, ...], now_s: float) -> list[can.Message]:
        self.setpoint_counts = int(codec("Setpoint").decode(bytes(frames[0].data))["tip_setpoint_counts"])
        return []

    def _apply_mode(self, frames: tuple[can.Message, ...], now_s: float) -> list[can.Message]:
        """An authenticated ModeCommand: carried out and answered with a ParamAck (request 3, or 2 for reset_weights)."""
        command = int(codec("ModeCommand").decode(bytes(frames[0].data))["command"])
        controller = self.controller
        drive_frames: list[can.Message] = []
        if command == ModeCode.ENABLE:
            controller.enable()
            self._last_sensor_s = now_s
            if self.drive is not None:
                drive_frames = self.drive.enable_frames(now_s)
        elif command == ModeCode.DISABLE:
            controller.disable()
            if self.drive is not None:
                drive_frames = self.drive.disable_frames(now_s)
        elif command in (ModeCode.LEARNING_ON, ModeCode.LEARNING_OFF):
            self.learning_enabled = command == ModeCode.LEARNING_ON
            controller.set_learning(self.learning_enabled)
        elif command == ModeCode.RESET:
            controller.reset()
            self._resync()
        elif command == ModeCode.RESET_WEIGHTS:
            result = AckResult.ACCEPTED if controller.reset_weights() else AckResult.REFUSED
            return [self._param_ack(AckRequest.RESET_WEIGHTS, 0, 0, result, now_s)]
        else:
            self.stats.refused += 1
            self.stats.mode_refused += 1
            return [self._ack(AckRequest.MODE_COMMAND, command, int(self.state), AckResult.INVALID, now_s)]
        self._set_state(ControllerState(int(controller.telemetry()["state"])))
        accepted = self.state in MODE_EXPECTED.get(command, tuple(ControllerState))
        if accepted:
            self.stats.mode_accepted += 1
        else:
            self.stats.mode_refused += 1
        result = AckResult.ACCEPTED if accepted else AckResult.REFUSED
        return [*drive_frames, self._ack(AckRequest.MODE_COMMAND, command, int(self.state), result, now_s)]

    def _resync(self) -> None:
        """Forget the sample counter and the sensor frames' rolling-counter history: the next sample counts afresh.

        The host's explicit ``reset`` is the only path here (a plant restart or a gap of 16 samples
        or more leaves the 4-bit rolling counter ambiguous). The next HeartbeatPlant (its uptime is
        plant time, so ``uptime_ms / period`` is the sample it goes out with) seeds the full sample
        counter; until then the counter restarts from the rolling counter (right after a plant
        restart). To be authenticated with the bus security work: a forged reset must not resync
        the loop.
        """
        self._samples = SampleCounterTracker()
        self._sensor = None
        self.decoder.forget_counters()
        self.secoc.forget("SensorFrame")
        self.resync_pending = True

    def _apply_param(self, frames: tuple[can.Message, ...], now_s: float) -> list[can.Message]:
        """An authenticated ParamCommand: applied (INIT/READY) or not, answered with a ParamAck (request 1)."""
        signals = codec("ParamCommand").decode(bytes(frames[0].data))
        param_id, raw = int(signals["param_id"]), int(signals["param_value"])
        name = PARAM_NAMES.get(param_id)
        result = AckResult.INVALID
        if name is not None:
            try:
                result = AckResult.ACCEPTED if self.controller.set_parameter(name, raw * PARAM_SCALE) else AckResult.REFUSED
            except ValueError:
                result = AckResult.INVALID
        return [self._param_ack(AckRequest.PARAM_COMMAND, param_id, raw, result, now_s)]

    def _param_ack(self, request: int, param_id: int, raw_value: int, result: int, now_s: float) -> can.Message:
        """Count the outcome of a parameter or weight command and build its ParamAck."""
        if result == AckResult.ACCEPTED:
            self.stats.param_accepted += 1
        else:
            self.stats.param_refused += 1
            self.stats.refused += 1
        return self._ack(request, param_id, raw_value, result, now_s)

    def _ack(self, request: int, param_id: int, raw_value: int, result: int, now_s: float) -> can.Message:
        return self.encoder.encode("ParamAck", {"request": request, "param_id": param_id, "result": result,
                                                "param_value": raw_value}, timestamp_s=now_s)

    def _step(self, now_s: float, extra_strain: tuple[int, ...], frames: tuple[DecodedFrame, ...]) -> list[can.Message]:
        """Step on a complete sensor sample at once; the sample waits for its authenticator when it is due one
        (one in ``auth_every``), which comes after the torque answer (``docs/security.md``)."""
        sensor, self._sensor = self._sensor, None
        signals = sensor.signals
        measurement = Measurement(
            encoder_counts=int(signals["encoder_counts"]),
            strain_adc=(int(signals["strain_adc_0"]), *extra_strain),
            setpoint_counts=self.setpoint_counts,
        )
        sample_counter = self._samples.update(int(signals["counter"]))
        if sample_counter % self.auth_every == 0:
            self.secoc.offer("SensorFrame", [_raw(f) for f in frames])
        command, unsent = self._run_step(measurement, sample_counter, now_s)
        return [self._torque_frame(command, sample_counter, now_s), *unsent]

    def _run_step(self, measurement: Measurement, sample_counter: int, now_s: float) -> tuple[Command, list[can.Message]]:
        """One controller step, timed; its command and the previous step's telemetry when no poll came
        in between (sent after the torque frame). This step's telemetry goes out at the next poll."""
        started = self._clock()
        command = self.controller.step(measurement)
        step_time_s = self._clock() - started
        if self.drive is not None:  # the drive's frames carry no authenticator: any sample is fresh
            self._last_sensor_s = now_s
        self.last_encoder_counts = measurement.encoder_counts
        self.stats.steps += 1
        unsent = self._telemetry_frames(now_s)
        self._pending_telemetry = (sample_counter, step_time_s)
        self._set_state(command.state)
        return command, unsent

    def _torque_frame(self, command: Command, sample_counter: int, now_s: float) -> can.Message:
        fault = FaultCode.NONE
        if command.state == ControllerState.FAULT:
            fault = FaultCode(int(self.controller.telemetry()["fault_code"]))
        return self.encoder.encode("TorqueCommand", {
            "controller_state": int(command.state),
            "torque_q15": command.torque_q15,
            "sample_counter": sample_counter % SAMPLE_COUNTER_MODULUS,
            "fault_code": int(fault),
            "learning_enabled": int(self.learning_enabled),
            "torque_saturated": int(command.torque_q15 in (Q15_MAX, Q15_MIN)),
        }, timestamp_s=now_s)

    # -- periodic path --------------------------------------------------------------------
    def poll(self, now_s: float) -> list[can.Message]:
        """Sensor timeout, deferred telemetry and heartbeat due at ``now_s``."""
        self._start(now_s)
        frames = self._check_sensor_timeout(now_s)
        frames += self._telemetry_frames(now_s)
        if self.drive is not None:
            frames += self.drive.poll(now_s)
            frames += self._check_drive_fault(now_s)  # a fault the link found on its clock (a lost heartbeat)
        if now_s >= self._next_heartbeat_s:
            frames.append(self._heartbeat(now_s))
        return frames

    def _check_sensor_timeout(self, now_s: float) -> list[can.Message]:
        """The sensor timeout in RUN: FAULT (and, with a drive, the drive disabled)."""
        if self.state != ControllerState.RUN or self._last_sensor_s is None:
            return []
        if now_s - self._last_sensor_s < self.sensor_timeout_s:
            return []
        self.controller.on_sensor_timeout()
        self.stats.sensor_timeouts += 1
        self._set_state(ControllerState(int(self.controller.telemetry()["state"])))
        return [] if self.drive is None else self.drive.disable_frames(now_s)

    def _telemetry_frames(self, now_s: float) -> list[can.Message]:
        if self._pending_telemetry is None:
            return []
        sample_counter, step_time_s = self._pending_telemetry
        self._pending_telemetry = None
        self.stats.step_time_s.add(step_time_s)
        if (self.stats.steps - 1) % self.telemetry_every:
            return []
        t = self.controller.telemetry()
        encode = self.encoder.encode
        cost = {signal: min(COST_FULL_SCALE, max(0.0, float(t[key])))
                for signal, key in COST_SIGNALS.items()}
        return [
            encode("TelemetryCost", {k: round(v * 1e4) for k, v in cost.items()}, timestamp_s=now_s),
            encode("TelemetryStatus", {
                "controller_state": int(t["state"]), "fault_code": int(t["fault_code"]),
                "learning_enabled": int(self.learning_enabled),
                "weight_checksum": int(t.get("weight_crc32", 0)) & 0xFFFFFFFF,
                "torque_saturation_count": int(t["torque_clamps"]) % 256,
            }, timestamp_s=now_s),
            encode("TelemetryTiming", {
                "step_time_us": min(65535, round(step_time_s * 1e6)),
                "sample_counter": sample_counter % SAMPLE_COUNTER_MODULUS,
                "arithmetic_saturation_count": int(t["saturations"]) % 65536,
            }, timestamp_s=now_s),
        ]

    def _heartbeat(self, now_s: float) -> can.Message:
        self._next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
        uptime_ms = round((now_s - self._start_s) * 1e3) & 0xFFFFFFFF
        return self.encoder.encode("HeartbeatController", {
            "node_state": int(self.state), "protocol_version": PROTOCOL_VERSION, "uptime_ms": uptime_ms,
        }, timestamp_s=now_s)

    def _set_state(self, state: ControllerState) -> None:
        if state != self.state:
            self.state = state
            self._next_heartbeat_s = self._start_s  # announce the change at the next poll

    def _start(self, now_s: float) -> None:
        if self._start_s is None:
            self._start_s = now_s
            self._next_heartbeat_s = now_s

    def note_gap(self, gap_s: float) -> None:
        """The I/O loop did not run for ``gap_s`` [s]: beyond the sensor timeout that is a harness overrun.

        The loop wakes at least every few ms, so such a gap means this process was not scheduled (a host
        stall): the sensor timeout it causes says nothing about the controller.
        """
        self.stats.worst_gap_s = max(self.stats.worst_gap_s, gap_s)
        if gap_s > self.sensor_timeout_s:
            self.stats.harness_overruns += 1

    def counters(self) -> dict[str, int]:
        """Frame counters of both directions: received/dropped/... from the decoder, sent from the encoder,
        and the SecOC outcomes (authenticated, unauthenticated, unanswered)."""
        return {**self.decoder.counters.as_dict(), "sent": self.encoder.counters.sent,
                **dataclasses.asdict(self.secoc.stats)}


def _raw(frame: DecodedFrame) -> can.Message:
    """The frame as it came off the bus (id and bytes, what a MAC covers)."""
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False,
                       timestamp=frame.timestamp_s)


def telemetry_defer_s(period_s: float) -> float:
    """How long the loop waits after a torque answer before the periodic work: ``min(0.5 ms, period / 4)``."""
    return min(TELEMETRY_DEFER_MAX_S, period_s / 4)


def run_controller(node: ControllerNode, bus: can.BusABC, path: SendPath, should_stop: Callable[[], bool],
                   clock_s: Callable[[], float], idle_timeout_s: float = 0.002) -> None:
    """The I/O loop: receive (blocking up to ``idle_timeout_s``), feed the core, send its answers.

    The receive wakes in time for the drive link's next periodic frame (``poll_due_s``: the cia402
    master's SYNC). After a frame that was answered (a torque command) the periodic work waits until
    no frame came for ``telemetry_defer_s`` (frames without an answer, such as the sample's SecOcAuth,
    extend the wait) or the next answer is out, so the plant gets the torque frame, and the CPU,
    before the telemetry is built. Frames go out through ``path`` (fault
    injection on the node clock ``clock_s()``); the loop returns when ``should_stop()`` is true.
    """
    defer_s = telemetry_defer_s(node.controller.config.period_s)
    deferring = False
    last_s = time.monotonic()
    while not should_stop():
        timeout_s = defer_s if deferring else idle_timeout_s
        due_s = None if node.drive is None else node.drive.poll_due_s()
        if due_s is not None:  # wake for the drive link's next periodic frame (a master's SYNC)
            timeout_s = min(timeout_s, max(0.0, due_s - time.time()))
        frame = bus.recv(timeout=timeout_s)
        node.note_gap(time.monotonic() - last_s)
        last_s = time.monotonic()
        now_s = time.time()
        answered = False
        if frame is not None:
            for answer in node.on_frame(frame, now_s):
                path.send(answer, clock_s())
                answered = True
        if frame is not None and deferring and not answered:
            pass  # a frame of the burst after the answer (e.g. the sample's SecOcAuth): keep waiting
        elif answered and not deferring:
            deferring = True  # the torque answer is out: the periodic work waits
        else:
            deferring = answered  # quiet for defer_s, or the next answer is out: the periodic work now
            for out in node.poll(now_s):
                path.send(out, clock_s())
        path.release(clock_s())


def controller_report(node: ControllerNode, path: SendPath) -> dict[str, object]:
    """What the orchestrator needs from the controller process: counters, timeouts, final state."""
    stats = node.stats
    telemetry = node.controller.telemetry()
    return {
        "counters": node.counters(),
        "send_path": path.stats(),
        "steps": stats.steps,
        "sensor_timeouts": stats.sensor_timeouts,
        "refused": stats.refused,
        "param_accepted": stats.param_accepted,
        "param_refused": stats.param_refused,
        "mode_accepted": stats.mode_accepted,
        "mode_refused": stats.mode_refused,
        "sensor_conflicts": stats.sensor_conflicts,
        "sensor_auth_failures": stats.sensor_auth_failures,
        "sensor_faults": stats.sensor_faults,
        "unauthenticated_by_message": dict(node.secoc.unauthenticated_by),
        "incomplete_samples": stats.incomplete_samples,
        "drive": None if node.drive is None else node.drive.profile,
        "drive_faults": stats.drive_faults,
        "unpaired_samples": node.pairing.unpaired,
        "resyncs": node.resyncs,
        "harness_overruns": stats.harness_overruns,
        "worst_gap_s": stats.worst_gap_s,
        "step_time_s": stats.step_time_s.summary(),
        "state": ControllerState(int(telemetry["state"])).name,
        "fault_code": FaultCode(int(telemetry["fault_code"])).name,
    }
