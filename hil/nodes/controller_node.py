"""The controller node: the firmware model behind a thin CAN layer, as on the drive's MCU.

``ControllerNode`` is the pure core (frames in, frames out, time passed in, no I/O), the role
of the MCU's CAN receive interrupt feeding its control task:

- ``on_frame(frame, now_s)``: a frame of the drive profile goes to the node's ``drive``
  (``hil.nodes.drives.base.DriveLink``; default the ``flexlink`` profile's own sensor frames,
  ``hil.nodes.drives.flexlink``), which answers with a ``LinkEvent``. A complete sample is turned
  into a ``Measurement`` with the last setpoint, ``controller.step()`` runs and the answer is the
  drive's torque frames (none for flexlink) and one TorqueCommand carrying the sample counter it
  answers. Every other frame is checked by the protocol ``Decoder`` (id, length, E2E CRC and
  rolling counter; foreign, malformed and stale frames are counted and dropped) and dispatched
  through a table built from the DBC: the host's messages (the DBC's Host -> Controller ones). Setpoint,
  ModeCommand and ParamCommand wait for their SecOcAuth; authenticated, Setpoint frames update the
  setpoint, ModeCommand frames call enable/disable/learning/reset. ParamCommand
  (``controller.set_parameter``) and ModeCommand reset_weights (``controller.reset_weights``) are
  answered at once with a ParamAck: accepted (applied before the next sample), refused (a parameter
  write outside INIT/READY, a weight reset in RUN, nothing to reset) or invalid (unknown id, value
  outside ``ControllerConfig``'s range, not a parameter of this controller); refused and invalid ones
  change nothing and are counted in ``param_refused`` (and ``refused``), accepted ones in
  ``param_accepted``.
- ``poll(now_s)`` does the periodic work: the sensor timeout (no fresh sample for
  ``sensor_timeout_s`` while in RUN -> ``controller.on_sensor_timeout()``; from an enable until the first fresh
  sample at least ``STARTUP_SENSOR_TIMEOUT_S``, the start-up grace), the telemetry of
  the last step (TelemetryCost/Status/Timing, deferred so the torque frame leaves first; sent
  for every ``telemetry_every``-th step, ``telemetry_decimation``; a host ModeCommand arriving before the poll
  sends it first, so it reports the step's state), the drive's periodic frames
  and the heartbeat every ``HEARTBEAT_PERIOD_S`` (at once after a state change).

The sensor -> step -> torque path keeps to what the answer needs: handler tables built once
(no name formatting per frame), nothing appended per step (the step time waits in one slot
for the deferred telemetry, which records it), no telemetry read; the TorqueCommand's SecOcAuth is built
after the torque frame is sent (``answer`` then ``follow_up``: the plant checks it after applying the torque,
``docs/security.md``). ``receive_filters`` are the
ids the node consumes; the I/O loop opens its bus with them, so nothing else wakes it.

The decoder accepts only the host's messages and the drive profile's, so PlantTruth* frames are
ignored: the controller never reads plant truth. ``now_s`` is on the clock of the frame timestamps
(``time.time()`` for SocketCAN and the UDS broker). ``run_controller`` is the I/O loop.

Enable/disable also enable/disable the drive; a drive-reported fault in RUN disables the
controller (``drive_faults``), and a controller FAULT (the sensor timeout, an untrusted sample)
disables the drive. Every TorqueCommand carries the stop the drive is to execute (protocol version 4,
``stop_request_of``: NONE in RUN, ``STOP_REQUEST`` = SS2 otherwise, ``docs/safety.md``); in the flexlink
profile a fault that leaves the controller without samples to answer (the sensor timeout, an untrusted
sample) sends one at once (``_stop_frames``); after the host's disable the next answer carries it. In a lock-step run the wall time
between samples means nothing, so the node
is built with ``LOCKSTEP_SENSOR_TIMEOUT_S`` (only a stalled plant trips it there).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from typing import Protocol

import can

from firmware_model.interface import Command, Controller, ControllerState, Measurement
from hil.can.contract import (
    HEARTBEAT_PERIOD_S,
    PARAM_NAMES,
    PARAM_SCALE,
    AckRequest,
    AckResult,
    FaultCode,
    ModeCode,
    NodeState,
    StopRequest,
)
from hil.can.fault_injection import SendPath
from hil.can.protocol import (
    PROTOCOL_VERSION,
    SAMPLE_COUNTER_MODULUS,
    DecodedFrame,
    Decoder,
    Encoder,
    codec,
    messages_between,
    receive_filters,
)
from hil.can.freshness_store import NvmCounter
from hil.can.secoc import AUTH_MESSAGE, SECURED, SYNC_MESSAGE, Key, SecOcReceiver, SecOcSender, torque_auth_every
from hil.core.trajectory import torque_nm_of
from hil.nodes.drives.base import DriveLink, LinkEvent, NodeContext, Sample
from hil.nodes.drives.flexlink import FlexlinkLink
from hil.nodes.timing import Distribution

HOST_MESSAGES = messages_between("Host", "Controller")
"""The host's messages the controller reads (ModeCommand, Setpoint, ParamCommand, SecOcAuth)."""
MODE_EXPECTED = {ModeCode.ENABLE: (ControllerState.RUN,), ModeCode.DISABLE: (ControllerState.INIT, ControllerState.READY),
                 ModeCode.RESET: (ControllerState.INIT, ControllerState.READY)}
"""The states a ModeCommand must leave the controller in to be answered *accepted* (others: any state)."""
LOCKSTEP_SENSOR_TIMEOUT_S = 2.0
"""Sensor timeout on the wall clock in lock-step runs, where wall time between samples is arbitrary."""
STARTUP_SENSOR_TIMEOUT_S = 0.05
"""The start-up grace [s]: from an enable until the first fresh (authenticated) sample the sensor timeout is at least
this, the paper's 50 ms, whatever the period. The plant starts sampling only once the controller's RUN heartbeat
reached it (``hil.nodes.plant_node.wait_for_controller``) and the first sample's authenticator is checked after the
first step: at 1 ms that start-up alone can take most of the scaled 6.25 ms timeout on a loaded host. A plant that
never starts still faults the controller within this time of the enable; once a fresh sample came, a sensor loss
faults it within ``sensor_timeout_s``."""
COST_FULL_SCALE = 6.5535
COST_SIGNALS = {"cost_tip_error": "cost_tip", "cost_torque": "cost_torque", "cost_velocity": "cost_velocity"}
Q15_MAX, Q15_MIN = 32767, -32768
STOP_REQUEST = StopRequest.SS2
"""The stop the controller asks of the drive in every state but RUN (protocol version 4, ``docs/safety.md``):
SS2, brake to standstill on the drive's encoder and hold; SS1's torque off after standstill lets the ringing,
frictionless arm drift away."""
POLL_DRAIN_MAX_FRAMES = 64
"""At most this many waiting frames are taken before the periodic work (``_take_waiting``): a flood cannot hold the
loop."""
TELEMETRY_DEFER_MAX_S = 0.0005
TELEMETRY_MIN_PERIOD_S = 0.008
"""Telemetry goes out at most this often (every step at the paper's 8 ms, every 8th at 1 ms)."""
SYNC_EVERY_HEARTBEATS = 10
"""The first two heartbeats (an E2E receiver takes a restarted sender's counter from its second frame) and every
this-many-th one carry the trip sync's SecOcAuth (once a second; protocol version 5)."""


def stop_request_of(state: ControllerState) -> StopRequest:
    """TorqueCommand ``stop_request`` for a controller in ``state``: NONE in RUN, ``STOP_REQUEST`` otherwise."""
    return StopRequest.NONE if state == ControllerState.RUN else STOP_REQUEST


def telemetry_decimation(period_s: float) -> int:
    """Steps per telemetry set: the smallest n with ``n * period_s >= TELEMETRY_MIN_PERIOD_S`` (1 at 8 ms)."""
    return max(1, math.ceil(TELEMETRY_MIN_PERIOD_S / period_s - 1e-9))


@dataclass
class ControllerNodeStats:
    """What the node saw besides the frame counters and its drive link's ``LinkStats``.

    steps: controller steps. sensor_timeouts: sensor timeouts in RUN.
    run_ends: sensor timeouts after the run's last sample was answered (``last_sample``): the end of the run, READY.
    refused: host commands not carried out (unknown ModeCommand codes and ``param_refused``).
    param_accepted / param_refused: ParamCommand and reset_weights commands applied / not.
    mode_accepted / mode_refused: other ModeCommands that left the controller in the state asked for / not.
    drive_faults: drive-reported faults in RUN (the controller disabled).
    step_time_s: ``controller.step()`` durations [s]. harness_overruns, worst_gap_s: ``note_gap``.
    """

    steps: int = 0
    sensor_timeouts: int = 0
    run_ends: int = 0
    refused: int = 0
    param_accepted: int = 0
    param_refused: int = 0
    mode_accepted: int = 0
    mode_refused: int = 0
    drive_faults: int = 0
    step_time_s: Distribution = field(default_factory=Distribution)
    harness_overruns: int = 0
    worst_gap_s: float = 0.0


class ControllerNode:
    """The pure core of the controller node (see the module docstring)."""

    def __init__(self, controller: Controller, node_id: int = 0, *, key: Key | None,
                 sensor_timeout_s: float | None = None, max_age_s: float | None = None,
                 clock: Callable[[], float] = time.perf_counter, drive: DriveLink | None = None,
                 freshness: NvmCounter | None = None, last_sample: int | None = None) -> None:
        """``drive``: the drive profile's link (default a ``FlexlinkLink``); ``key``: the SecOC key (None
        trusts every MAC, for an offline replay only, and sends no authenticators); ``max_age_s``: frames older
        than this at their check are stale [s] (SecOcAuth excepted: it is checked after the step on the sample it
        follows, and a stale sample leaves it nothing to authenticate); ``clock``: times ``controller.step()`` [s]; ``freshness``: the
        trip counter in NVM (``hil.can.freshness_store``), advanced here, once per start (None: trip 0);
        ``last_sample``: the run's last sample number (None: no end): once it was answered the sensor timeout ends
        the run instead of faulting (``_check_sensor_timeout``)."""
        config = controller.config
        self.drive = drive or FlexlinkLink()
        self.controller = controller
        self.sensor_timeout_s = config.sensor_timeout_s if sensor_timeout_s is None else sensor_timeout_s
        self.last_sample = last_sample
        self.encoder = Encoder(node_id)
        self.accepts = HOST_MESSAGES + self.drive.messages
        self.decoder = Decoder(node_id, self.accepts, max_age_s=max_age_s, ageless=(AUTH_MESSAGE,))
        self.node_id = node_id
        self.telemetry_every = telemetry_decimation(config.period_s)
        self.trip = 0 if freshness is None else freshness.advance()
        self.secoc = SecOcReceiver(key, self.trip)
        self.authenticator = None if key is None else SecOcSender(key, node_id, self.trip)
        self.torque_auth_every = torque_auth_every(config.period_s)
        self._heartbeats = 0
        self.drive.attach(NodeContext(node_id, self.decoder, self.secoc, config.gauge_count, config.period_s))
        self.stats = ControllerNodeStats()
        self.state = ControllerState.INIT
        self.learning_enabled = bool(config.learning_enabled)
        self.setpoint_counts = 0
        self.last_encoder_counts: int | None = None
        self._last_sample_counter = 0
        self._stop_named: int | None = None
        """The sample the last stop sent at once named (``_stop_frames``), until the next step."""
        self._clock = clock
        self._last_sensor_s: float | None = None
        self._fresh_since_enable = False
        """True once a fresh sample came after the last enable (the start-up grace is over)."""
        self._pending_telemetry: tuple[int, int, float] | None = None
        """(step number from 1, sample counter, step time [s]) of the step whose telemetry is not sent yet."""
        self._unsent_auth: can.Message | None = None
        """The TorqueCommand of the last answer whose SecOcAuth ``follow_up`` builds."""
        self._follow_up: list[can.Message] = []
        """The previous step's telemetry the last answer left for ``follow_up``."""
        self._next_heartbeat_s: float | None = None
        self._start_s: float | None = None
        self._handlers = {name: self._on_secured for name in HOST_MESSAGES if name in SECURED}
        self._handlers[AUTH_MESSAGE] = self._on_auth
        self._apply = {"ModeCommand": self._apply_mode, "ParamCommand": self._apply_param,
                       "Setpoint": self._apply_setpoint}
        self._link_secured = {SECURED[name] for name in self.drive.secured}

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """python-can ``can_filters`` of the ids this node consumes: the host's messages and the drive link's."""
        return receive_filters(HOST_MESSAGES, self.node_id) + self.drive.receive_filters()

    @property
    def period_s(self) -> float:
        """The control period [s]."""
        return self.controller.config.period_s

    def poll_due_s(self) -> float | None:
        """When the drive link's next periodic frame is due (``time.time()`` clock [s]), None if it has none."""
        return self.drive.poll_due_s()

    # -- receive path ---------------------------------------------------------------------
    def on_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """Handle one received frame; returns the frames to send at once (a torque command and its authenticator,
        or nothing): ``answer`` then ``follow_up``."""
        return self.answer(frame, now_s) + self.follow_up(now_s)

    def answer(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """Handle one received frame; the frames its answer needs at once (the torque command of a sample).

        What the answer does not need waits for ``follow_up``, which the caller sends right behind them (the I/O
        loop after the send, ``on_frame`` in one list): the TorqueCommand's SecOcAuth and the telemetry of the
        previous step when no poll came in between.
        """
        self._start(now_s)
        if self.drive.owns(frame):
            event = self.drive.on_frame(frame, now_s)
            return self._check_drive_fault(now_s) + self._on_event(event, now_s)
        decoded = self.decoder.decode(frame, now_s)
        return [] if decoded is None else self._handlers[decoded.name](decoded, now_s)

    def _on_event(self, event: LinkEvent, now_s: float) -> list[can.Message]:
        """What the drive link made of a frame: a sample to step on, a fresh sensor, or an untrusted one."""
        if event.untrusted:
            return self._sensor_fault(now_s)
        if event.fresh:
            self._last_sensor_s = now_s
            self._fresh_since_enable = True
        return [] if event.sample is None else self._step(event.sample, now_s)

    def _sensor_fault(self, now_s: float) -> list[can.Message]:
        """No trustworthy sensor sample (a second sender, a failed authenticator):
        FAULT as on a sensor timeout (fault code SENSOR_TIMEOUT), torque zero, the drive disabled."""
        if self.state == ControllerState.FAULT:
            return []
        self.controller.on_sensor_timeout()
        self._set_state(ControllerState(int(self.controller.telemetry()["state"])))
        return self._stop_frames(now_s)

    def _stop_frames(self, now_s: float) -> list[can.Message]:
        """The drive's disable frames and, where the TorqueCommand is the drive's command, one at once that carries
        the stop request of the controller's state (``stop_request_of``), naming the sample after the last one
        answered (the first the new state applies to; the plant obeys a stop request whatever sample it names). Stops
        with no sample in between (the sensor timeout's, then the host's reset's while the plant stalls) name the same
        sample: the plant takes a stop after a stop as the controller's next state. That sample, when it is the next
        one stepped (after a stall: it was on its way, or the stalled plant sends it late), gets no TorqueCommand of its
        own in any state (``_step``): the plant may have taken the stop as its answer, and a different RUN answer to it
        would be the plant's "second sender" latch."""
        frames = self.drive.disable_frames(now_s)
        if self.drive.stops_by_torque_command:
            state = ControllerState(int(self.controller.telemetry()["state"]))
            self._stop_named = (self._last_sample_counter + 1) % SAMPLE_COUNTER_MODULUS
            frames += self._stop_torque_frames(Command(0, state), self._stop_named, now_s)
        return frames

    def _check_drive_fault(self, now_s: float) -> list[can.Message]:
        if self.drive.fault is None or self.state != ControllerState.RUN:
            return []
        self.controller.disable()
        self.stats.drive_faults += 1
        self._set_state(ControllerState(int(self.controller.telemetry()["state"])))
        return self._stop_frames(now_s)

    def _on_secured(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:
        """A host command: it waits for its authenticator."""
        self.secoc.offer(frame.name, [frame.raw()])
        return []

    def _on_auth(self, frame: DecodedFrame, now_s: float) -> list[can.Message]:
        """Hand the secured message ``frame`` authenticates to its handler (the drive link's own to the link)."""
        if int(frame.signals["secured_message"]) in self._link_secured:
            return self._on_event(self.drive.on_auth(frame, now_s), now_s)
        verified = self.secoc.verify(frame)
        if verified is None:
            return []
        name, frames = verified
        return self._apply[name](frames, now_s)

    def _apply_setpoint(self, frames: tuple[can.Message, ...], now_s: float) -> list[can.Message]:
        self.setpoint_counts = int(codec("Setpoint").decode(bytes(frames[0].data))["tip_setpoint_counts"])
        return []

    def _apply_mode(self, frames: tuple[can.Message, ...], now_s: float) -> list[can.Message]:
        """An authenticated ModeCommand: the last step's telemetry first, if not sent yet (it reports the state that
        step left, whenever the command comes: the image's ``apply_mode`` does the same), then ``_carry_out_mode``."""
        return self._telemetry_frames(now_s) + self._carry_out_mode(frames, now_s)

    def _carry_out_mode(self, frames: tuple[can.Message, ...], now_s: float) -> list[can.Message]:
        """A ModeCommand carried out and answered with a ParamAck (request 3, or 2 for reset_weights)."""
        command = int(codec("ModeCommand").decode(bytes(frames[0].data))["command"])
        controller = self.controller
        drive_frames: list[can.Message] = []
        if command == ModeCode.ENABLE:
            controller.enable()
            self._last_sensor_s, self._fresh_since_enable = now_s, False
            drive_frames = self.drive.enable_frames(now_s)
        elif command == ModeCode.DISABLE:
            controller.disable()
            drive_frames = self.drive.disable_frames(now_s)  # the next answer carries the stop request
        elif command in (ModeCode.LEARNING_ON, ModeCode.LEARNING_OFF):
            self.learning_enabled = command == ModeCode.LEARNING_ON
            controller.set_learning(self.learning_enabled)
        elif command == ModeCode.RESET:
            controller.reset()
            self._resync()
            # the stop at once, authenticated: the non-RUN answer a latched plant re-arms after (protocol version 5)
            drive_frames = self._stop_frames(now_s) if self.drive.stops_by_torque_command else []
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
        """The host's reset, authenticated like every ModeCommand: forget the rolling-counter history of
        every E2E stream and the drive link's sample history, so the next sample counts afresh.

        The host's explicit reset is the only path here (a plant restart or a gap of 16 samples or more
        leaves the 4-bit rolling counter ambiguous); a forged reset is not authenticated and never gets here.
        """
        self.decoder.forget_counters()
        self.drive.reset()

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

    def _step(self, sample: Sample, now_s: float) -> list[can.Message]:
        """Step on a complete sample at once: the drive's torque frames, then the TorqueCommand answering it."""
        measurement = Measurement(encoder_counts=sample.encoder_counts - self.drive.encoder_zero_counts,
                                  strain_adc=sample.strain_adc,
                                  setpoint_counts=self.setpoint_counts)
        command, self._follow_up = self._run_step(measurement, sample.sample_counter, now_s)
        torque_nm = torque_nm_of(command, self.controller.config.torque_limit_nm)
        named, self._stop_named = self._stop_named, None
        if sample.sample_counter == named:
            return self.drive.torque_frames(torque_nm, now_s)  # the stop sent at once answered it
        frame = self._torque_frame(command, sample.sample_counter, now_s)
        if self._torque_auth_due(sample.sample_counter):
            self._unsent_auth = frame
        return [*self.drive.torque_frames(torque_nm, now_s), frame]

    def follow_up(self, now_s: float) -> list[can.Message]:
        """What the last ``answer`` left to send behind it: its TorqueCommand's SecOcAuth (protocol version 5), then
        the previous step's telemetry when no poll came in between (``_run_step``); [] when nothing waits."""
        frames, self._follow_up = self._follow_up, []
        if self._unsent_auth is not None:
            frames.insert(0, self.authenticator.authenticate("TorqueCommand", [self._unsent_auth], timestamp_s=now_s))
            self._unsent_auth = None
        return frames

    def _run_step(self, measurement: Measurement, sample_counter: int, now_s: float) -> tuple[Command, list[can.Message]]:
        """One controller step, timed; its command and the previous step's telemetry when no poll came
        in between (built before this step, so it reports the step it names; sent after the torque
        frame). This step's telemetry goes out at the next poll."""
        unsent = self._telemetry_frames(now_s)
        started = self._clock()
        command = self.controller.step(measurement)
        step_time_s = self._clock() - started
        self.last_encoder_counts = measurement.encoder_counts
        self._last_sample_counter = sample_counter
        self.stats.steps += 1
        self._pending_telemetry = (self.stats.steps, sample_counter, step_time_s)
        self._set_state(command.state)
        return command, unsent

    def _stop_torque_frames(self, command: Command, sample_counter: int, now_s: float) -> list[can.Message]:
        """A stop sent at once: the TorqueCommand and its SecOcAuth right behind it (protocol version 5)."""
        frame = self._torque_frame(command, sample_counter, now_s)
        if self.authenticator is None:
            return [frame]
        return [frame, self.authenticator.authenticate("TorqueCommand", [frame], timestamp_s=now_s)]

    def _torque_auth_due(self, sample_counter: int) -> bool:
        """True when the answer to ``sample_counter`` carries a SecOcAuth: one in ``torque_auth_every``, with a key,
        in the flexlink profile (in the others the TorqueCommand is the run's record, not the drive's command)."""
        return (self.authenticator is not None and self.drive.stops_by_torque_command
                and (sample_counter % SAMPLE_COUNTER_MODULUS) % self.torque_auth_every == 0)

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
            "stop_request": int(stop_request_of(command.state)),
        }, timestamp_s=now_s)

    # -- periodic path --------------------------------------------------------------------
    def poll(self, now_s: float) -> list[can.Message]:
        """Sensor timeout, deferred telemetry and heartbeat due at ``now_s``."""
        self._start(now_s)
        frames = self._telemetry_frames(now_s)  # the last step's, before a timeout changes the state
        frames += self._check_sensor_timeout(now_s)
        frames += self.drive.poll(now_s)
        frames += self._check_drive_fault(now_s)  # a fault the link found on its clock (a lost heartbeat)
        if now_s >= self._next_heartbeat_s:
            frames += self._heartbeat_frames(now_s)
        return frames

    def _heartbeat_frames(self, now_s: float) -> list[can.Message]:
        """The heartbeat; the first two and every ``SYNC_EVERY_HEARTBEATS``-th with the trip sync's SecOcAuth."""
        frame = self._heartbeat(now_s)
        self._heartbeats += 1
        if self.authenticator is None or ((self._heartbeats - 1) % SYNC_EVERY_HEARTBEATS and self._heartbeats != 2):
            return [frame]
        return [frame, self.authenticator.authenticate(SYNC_MESSAGE, [frame], timestamp_s=now_s)]

    def _check_sensor_timeout(self, now_s: float) -> list[can.Message]:
        """The sensor timeout in RUN (the start-up grace until the first fresh sample): FAULT, the drive disabled.

        After the run's last sample (``last_sample`` answered) the samples end because the run did: the same stop,
        at the same time, but as the host's disable would do it (READY, ``run_ends``), not a sensor fault; the host's
        own disable, when it comes later, finds the controller READY. A loss before that sample still faults."""
        if self.state != ControllerState.RUN or self._last_sensor_s is None:
            return []
        if now_s - self._last_sensor_s < self.sensor_timeout_now_s:
            return []
        if self.last_sample is not None and self._last_sample_counter == self.last_sample:
            self.controller.disable()
            self.stats.run_ends += 1
            self._set_state(ControllerState(int(self.controller.telemetry()["state"])))
            return self._stop_frames(now_s)
        self.controller.on_sensor_timeout()
        self.stats.sensor_timeouts += 1
        self._set_state(ControllerState(int(self.controller.telemetry()["state"])))
        return self._stop_frames(now_s)

    @property
    def sensor_timeout_now_s(self) -> float:
        """The sensor timeout in force [s]: ``sensor_timeout_s``, or the start-up grace until the first fresh sample
        after an enable (``STARTUP_SENSOR_TIMEOUT_S`` when longer)."""
        if self._fresh_since_enable:
            return self.sensor_timeout_s
        return max(self.sensor_timeout_s, STARTUP_SENSOR_TIMEOUT_S)

    def _telemetry_frames(self, now_s: float) -> list[can.Message]:
        if self._pending_telemetry is None:
            return []
        step, sample_counter, step_time_s = self._pending_telemetry
        self._pending_telemetry = None
        self.stats.step_time_s.add(step_time_s)
        if (step - 1) % self.telemetry_every:
            return []
        t = self.controller.telemetry()
        encode = self.encoder.encode
        cost = {signal: min(COST_FULL_SCALE, max(0.0, float(t[key])))
                for signal, key in COST_SIGNALS.items()}
        return [
            encode("TelemetryCost", {k: round(v * 1e4) for k, v in cost.items()}, timestamp_s=now_s),
            encode("TelemetryStatus", {
                "controller_state": int(t["state"]), "fault_code": int(t["fault_code"]),
                "learning_enabled": int(t.get("learning_enabled", self.learning_enabled)),  # a supervisor freeze shows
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
            "node_state": int(NodeState(self.state)), "protocol_version": PROTOCOL_VERSION, "uptime_ms": uptime_ms,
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
        """Frame counters of both directions: received/dropped/... from the decoder, sent from the encoders (the
        node's SecOcAuth frames included), and the SecOC outcomes (authenticated, unauthenticated, unanswered)."""
        sent = self.encoder.counters.sent + (0 if self.authenticator is None else self.authenticator.encoder.counters.sent)
        return {**self.decoder.counters.as_dict(), "sent": sent,
                **asdict(self.secoc.stats)}


class LoopNode(Protocol):
    """What ``run_controller`` needs of a node (``ControllerNode``, ``hil.nodes.pil_node.PilNode``)."""

    period_s: float

    def poll_due_s(self) -> float | None: ...

    def answer(self, frame: can.Message, now_s: float) -> list[can.Message]: ...

    def follow_up(self, now_s: float) -> list[can.Message]: ...

    def poll(self, now_s: float) -> list[can.Message]: ...

    def note_gap(self, gap_s: float) -> None: ...


def telemetry_defer_s(period_s: float) -> float:
    """How long the loop waits after a torque answer before the periodic work: ``min(0.5 ms, period / 4)``."""
    return min(TELEMETRY_DEFER_MAX_S, period_s / 4)


def run_controller(node: LoopNode, bus: can.BusABC, path: SendPath, should_stop: Callable[[], bool],
                   clock_s: Callable[[], float], idle_timeout_s: float = 0.002, *, torque_first: bool = True) -> None:
    """The I/O loop: receive (blocking up to ``idle_timeout_s``), feed the core, send its answer, then what the
    answer left behind it (``follow_up``: the torque's SecOcAuth), so the torque frame leaves first. What one frame
    or wake-up leaves to send after the answer — the SecOcAuth, the telemetry, the periodic frames — goes out in one
    ``send_many`` (one burst record on the UDS transport, frame by frame on a CAN bus).

    ``torque_first`` (real time; always on a CAN bus): the torque frame is sent alone, before its SecOcAuth's MAC is
    computed — on the round trip's path. False (lock-step over the UDS transport): the answer and what follows it
    leave in ONE burst — one datagram and one wake-up of the plant a sample, which a lock-step run waits for; there
    the MAC computed first costs less than the second datagram's send and wake-ups (``docs/protocol.md``).

    The receive wakes in time for the drive link's next periodic frame (``poll_due_s``: the cia402
    master's SYNC). After a frame that was answered (a torque command) the periodic work waits until
    no frame came for ``telemetry_defer_s`` (lock-step: ``idle_timeout_s``, so that a plant slower than that
    deferral does not cost a datagram more a sample; frames without an answer, such as the sample's SecOcAuth,
    extend the wait) or the next answer is out, so the plant gets the torque frame, and the CPU,
    before the telemetry is built. In real time, before the periodic work, the frames already waiting are taken
    (``_take_waiting``: the sensor timeout is judged on every frame that came; a lock-step sample's frames come in
    one burst after its answer, and its wall-clock timeout is seconds). Frames go out through ``path`` (fault
    injection on the node clock ``clock_s()``); the loop returns when ``should_stop()`` is true.
    """
    defer_s = telemetry_defer_s(node.period_s) if torque_first else idle_timeout_s
    deferring = False
    last_s = time.monotonic()
    while not should_stop():
        timeout_s = defer_s if deferring else idle_timeout_s
        due_s = node.poll_due_s()
        if due_s is not None:  # wake for the drive link's next periodic frame (a master's SYNC)
            timeout_s = min(timeout_s, max(0.0, due_s - time.time()))
        frame = bus.recv(timeout=timeout_s)
        node.note_gap(time.monotonic() - last_s)
        last_s = time.monotonic()
        now_s = time.time()
        out = [] if frame is None else node.answer(frame, now_s)
        answered = bool(out)
        if out and (torque_first or not path.bursts):  # the torque frame leaves before its SecOcAuth is computed
            path.send_many(out, clock_s())
            out = []
        if frame is not None:
            out = out + node.follow_up(now_s)
        if frame is not None and deferring and not answered:
            pass  # a frame of the burst after the answer (e.g. the sample's SecOcAuth): keep waiting
        elif answered and not deferring:
            deferring = True  # the torque answer is out: the periodic work waits
        else:
            deferring = answered  # quiet for defer_s, or the next answer is out: the periodic work now
            if frame is not None and torque_first:  # real time: frames may wait behind it (a stall): take them first
                if answered:  # an answer never waits behind the frames queued after it
                    path.send_many(out, clock_s())
                    out = []
                out = out + _take_waiting(node, bus)
                now_s = time.time()
            out = out + node.poll(now_s)
        if out:
            path.send_many(out, clock_s())  # one burst record on the UDS transport
        path.release(clock_s())


def _take_waiting(node: LoopNode, bus: can.BusABC, max_frames: int = POLL_DRAIN_MAX_FRAMES) -> list[can.Message]:
    """Feed the frames already waiting (at most ``max_frames``, without waiting for more) to the core and return what
    it answers (each answer followed by its authenticator), so the periodic work (the sensor timeout) judges every
    frame that came, as a drive's receive interrupt runs before its control task: after a host stall the fresh
    samples and authenticators queued behind the stale ones keep the controller in RUN, a sensor that really went
    silent still times out. The caller sends the answers with the periodic work's frames (one burst on the UDS
    transport)."""
    out: list[can.Message] = []
    for _ in range(max_frames):
        frame = bus.recv(timeout=0.0)
        if frame is None:
            return out
        now_s = time.time()
        out += node.answer(frame, now_s)
        out += node.follow_up(now_s)
    return out


SUPERVISOR_COUNTERS = ("freezes", "fallbacks", "crc_mismatches")
"""The learning supervisor's counters in the report (``supervisor_<name>`` telemetry; 0 for the baseline)."""


def controller_report(node: ControllerNode, path: SendPath) -> dict[str, object]:
    """What the orchestrator needs from the controller process: counters, the node's and its drive link's
    stats (a ``Distribution`` as its summary), the final state and fault code, the learning supervisor's
    counters."""
    telemetry = node.controller.telemetry()
    return {
        "counters": node.counters(),
        "send_path": path.stats(),
        **_stats_dict(node.stats),
        **_stats_dict(node.drive.stats),
        "unauthenticated_by_message": dict(node.secoc.unauthenticated_by),
        "trip": node.trip,
        "drive": node.drive.profile,
        "state": NodeState(int(telemetry["state"])).name,
        "fault_code": FaultCode(int(telemetry["fault_code"])).name,
        "supervisor": {name: int(telemetry.get(f"supervisor_{name}", 0)) for name in SUPERVISOR_COUNTERS},
    }


def _stats_dict(stats: object) -> dict[str, object]:
    """The fields of a stats dataclass, a ``Distribution`` as its ``summary()``."""
    values = {f.name: getattr(stats, f.name) for f in fields(stats)}
    return {name: v.summary() if isinstance(v, Distribution) else v for name, v in values.items()}
