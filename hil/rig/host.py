"""The orchestrator's host on the bus: enable/disable and the scenario's parameter commands.

``Host`` follows the controller's heartbeat, the plant's samples (its truth frames) and the
ParamAck answers, and decides what to send: enable once both nodes are up (after the
``before_enable`` commands), disable at a timed command's sample, the commands one ParamAck at
a time, enable again, disable after the plant's last sample. With the scenario's ``recover``,
a FAULT in either node's heartbeat is answered with ModeCommand reset and, once the controller
reports INIT/READY, enable: the controller resyncs its sample counter from the plant's next
heartbeat and the plant re-arms its watchdog (``hil.nodes``). This is the one resync path,
an authenticated host command.

Every ModeCommand and ParamCommand goes out with its SecOcAuth (``hil.can.secoc``). Every
ModeCommand is answered by a ParamAck (request 3, or 2 for reset_weights) carrying the state the
controller is in after it; the host tracks the latest one: without an answer within
``MODE_ACK_TIMEOUT_S`` it sends it again (a new freshness value), up to ``MODE_TRIES`` times, and
then records a failure, as it does for a disable answered with the controller still in RUN
(``mode_commands()``, a pass criterion).
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from typing import Any

import can

from hil.can.contract import AckRequest, AckResult, ModeCode
from hil.can.protocol import Decoder, Encoder, SampleUnwrapper, frame_id
from hil.can.secoc import Key, SecOcSender, TripFollower
from hil.rig.scenario import RESET_WEIGHTS, HostCommand, Scenario

STATE_INIT, STATE_READY, STATE_FAULT = 0, 1, 3
ENABLE_RETRY_S = 1.0
RESET_RETRY_S = 0.2
"""Resend reset while a node still reports FAULT this long after it (a stopped controller drops a stale one)."""
ACK_TIMEOUT_S = 1.0
HOST_DISCARD_S = 0.1
ACK_RESULTS = {result: result.name.lower() for result in AckResult}
UNANSWERED = "unanswered"
MODE_ACK_TIMEOUT_S = 0.25
MODE_TRIES = 4
STATE_RUN = 2


@dataclasses.dataclass
class Host:
    """The orchestrator's side of the bus: ModeCommand enable/disable and the scenario's host commands.

    Enables the controller when its heartbeat shows it is not running yet (after the
    ``before_enable`` commands), and disables it when the plant's last sample goes by, so the
    end of the run is not a sensor timeout. The firmware takes parameter writes only in
    INIT/READY, so at the first plant sample at or after a timed command's ``at_s`` the host
    sends disable, the commands due (one at a time: each waits for its ParamAck, or
    ``ACK_TIMEOUT_S``), then enable; the controller answers the samples in between with zero
    torque. Frames go out on ``bus``, the host's own connection (``direction`` recognises
    them when the tap receives them); what arrives on it is discarded.
    """

    scenario: Scenario
    bus: can.BusABC
    encoder: Encoder
    ids: dict[str, int]
    commands: deque[HostCommand]
    last_sample: int
    acks: Decoder
    samples: SampleUnwrapper = dataclasses.field(default_factory=SampleUnwrapper)
    state: int | None = None
    enabled_at: float | None = None
    stopped: bool = False
    paused: bool = False
    plant_alive: bool = False
    outstanding: tuple[HostCommand, float, int | None] | None = None
    results: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    in_flight: deque[tuple[int, bytes]] = dataclasses.field(default_factory=deque)
    discarded_at: float = 0.0
    recovering: bool = False
    reset_at: float = 0.0
    recoveries: int = 0
    secoc: SecOcSender | None = None
    trip: TripFollower | None = None
    mode_outstanding: tuple[int, float, int] | None = None
    mode_counts: dict[str, int] = dataclasses.field(default_factory=lambda: {
        "sent": 0, "accepted": 0, "refused": 0, "invalid": 0, "retries": 0, "superseded": 0, "unanswered": 0})
    mode_failures: list[str] = dataclasses.field(default_factory=list)
    frames_sent: int = 0
    """Frames this host put on the bus (each comes back to the tap as ``tx``)."""

    @classmethod
    def for_scenario(cls, scenario: Scenario, bus: can.BusABC, key: Key) -> Host:
        """The host of ``scenario``'s node id, sending on ``bus``, authenticating with ``key``."""
        node_id = scenario.node_id
        names = ("HeartbeatController", "HeartbeatPlant", "PlantTruthAngles", "ParamAck", "SecOcAuth")
        settings = scenario.settings
        secoc = SecOcSender(key, node_id)
        return cls(scenario, bus, Encoder(node_id), {name: frame_id(name, node_id) for name in names},
                   deque(scenario.parameters), round(settings.duration_s / settings.plant.period_s) - 1,
                   Decoder(node_id, ("ParamAck",)), secoc=secoc, trip=TripFollower(key, secoc, node_id))

    # -- what the tap hands over ----------------------------------------------------------------
    def direction(self, frame: can.Message) -> str:
        """``tx`` for the next frame this host sent (coming back over the bus), else ``rx``."""
        if self.in_flight and self.in_flight[0] == (frame.arbitration_id, bytes(frame.data)):
            self.in_flight.popleft()
            return "tx"
        return "rx"

    def on_frame(self, frame: can.Message) -> None:
        """Follow the heartbeats, the plant's samples and the ParamAck answers; act on them (and the controller's
        trip sync: the host's FVs lie in the controller's trip, protocol version 5)."""
        frame_id_, ids = frame.arbitration_id, self.ids
        if self.trip is not None and frame_id_ in (ids["HeartbeatController"], ids["SecOcAuth"]):
            self.trip.on_frame(frame)
        if frame_id_ == ids["HeartbeatPlant"]:
            self.plant_alive = True
            self._recover_from(frame)
        elif frame_id_ == ids["HeartbeatController"] and len(frame.data) == 8:
            self.state = frame.data[2]
            self._recover_from(frame)
        elif frame_id_ == ids["PlantTruthAngles"] and len(frame.data) == 8 and not self.stopped:
            if self.samples.update(int.from_bytes(frame.data[:2], "little")) >= self.last_sample:
                self.stopped = True
                self.send_mode(ModeCode.DISABLE)
        elif frame_id_ == ids["ParamAck"] and (ack := self.acks.decode(frame)) is not None:
            self._on_ack(ack.signals)
        else:
            return
        self._advance()

    def poll(self) -> None:
        """Give up on an answer after ``ACK_TIMEOUT_S``; resend an unanswered ModeCommand or record its
        failure; discard what arrived on the host's bus."""
        now = time.monotonic()
        if self.outstanding is not None and now - self.outstanding[1] > ACK_TIMEOUT_S:
            self._record(UNANSWERED)
            self._advance()
        if self.mode_outstanding is not None and now - self.mode_outstanding[1] > MODE_ACK_TIMEOUT_S:
            command, _, tries = self.mode_outstanding
            if tries >= MODE_TRIES:
                self.mode_outstanding = None
                self.mode_counts["unanswered"] += 1
                self.mode_failures.append(f"ModeCommand {ModeCode(command).name.lower()} unanswered after {tries} tries")
            else:
                self.mode_counts["retries"] += 1
                self._send_mode(command, tries + 1)
        if now - self.discarded_at > HOST_DISCARD_S:
            self.discarded_at = now
            while self.bus.recv(timeout=0.0) is not None:
                pass

    # -- decisions -----------------------------------------------------------------------------
    def _recover_from(self, heartbeat: can.Message) -> None:
        """With ``recover``: reset on a node's FAULT heartbeat, enable once the controller is back in INIT/READY."""
        if not self.scenario.recover or self.stopped or self.enabled_at is None or len(heartbeat.data) != 8:
            return
        if self.recovering and heartbeat.arbitration_id == self.ids["HeartbeatController"] \
                and self.state in (STATE_INIT, STATE_READY):
            self.recovering = False
            self.recoveries += 1
            self.send_mode(ModeCode.ENABLE)
            self.enabled_at = time.monotonic()
        elif heartbeat.data[2] == STATE_FAULT and (not self.recovering or
                                                   time.monotonic() - self.reset_at > RESET_RETRY_S):
            self.recovering = True
            self.reset_at = time.monotonic()
            self.send_mode(ModeCode.RESET)

    def _advance(self) -> None:
        """Send what is due: the next host command (disabling first when running), else enable."""
        if self.stopped or self.outstanding is not None or not self.plant_alive:
            return
        due = self._due()
        if due is not None:
            if self.enabled_at is not None and not self.paused:
                self.send_mode(ModeCode.DISABLE)
                self.paused = True
            self._send_command(due)
        elif not self.recovering and (self.paused or (self.state in (STATE_INIT, STATE_READY) and self._enable_waiting())):
            self.paused = False
            self.send_mode(ModeCode.ENABLE)
            self.enabled_at = time.monotonic()

    def _due(self) -> HostCommand | None:
        """The next command if it is due: before enable once the controller is up, else at its sample."""
        if not self.commands:
            return None
        command = self.commands[0]
        if command.at_s is None:
            return command if self.state in (STATE_INIT, STATE_READY) else None
        due_sample = round(command.at_s / self.scenario.settings.plant.period_s)
        return command if self.enabled_at is not None and self.samples.value >= due_sample else None

    def _enable_waiting(self) -> bool:
        return self.enabled_at is None or time.monotonic() - self.enabled_at > ENABLE_RETRY_S

    # -- frames out ----------------------------------------------------------------------------
    @property
    def awaiting_mode_ack(self) -> bool:
        """True while the latest ModeCommand has neither been answered nor given up on."""
        return self.mode_outstanding is not None

    def send_mode(self, command: int) -> None:
        """Send one authenticated ModeCommand and wait for its answer (an earlier one still waiting is superseded)."""
        if self.mode_outstanding is not None:
            self.mode_counts["superseded"] += 1
        self.mode_counts["sent"] += 1
        self._send_mode(command, 1)

    def _send_mode(self, command: int, tries: int) -> None:
        self.mode_outstanding = (int(command), time.monotonic(), tries)
        self._send_secured("ModeCommand", self.encoder.encode("ModeCommand", {"command": command}, timestamp_s=time.time()))

    def _send_command(self, command: HostCommand) -> None:
        if command.name == RESET_WEIGHTS:
            self.send_mode(ModeCode.RESET_WEIGHTS)
        else:
            frame = self.encoder.encode("ParamCommand", {"param_id": command.param_id,
                                                         "param_value": command.raw_value}, timestamp_s=time.time())
        self.commands.popleft()
        self.outstanding = (command, time.monotonic(), None if command.at_s is None else self.samples.value)
        if command.name != RESET_WEIGHTS:
            self._send_secured("ParamCommand", frame)

    def _send_secured(self, name: str, frame: can.Message) -> None:
        for out in self.secoc.secure(name, frame, timestamp_s=frame.timestamp):
            self._send(out)

    def _send(self, frame: can.Message) -> None:
        self.in_flight.append((frame.arbitration_id, bytes(frame.data)))
        self.bus.send(frame)
        self.frames_sent += 1

    # -- answers -------------------------------------------------------------------------------
    def _on_ack(self, signals: dict[str, int]) -> None:
        """Record the answer to the outstanding command (answers to other senders' commands are ignored)."""
        self._on_mode_ack(signals)
        if self.outstanding is None:
            return
        command = self.outstanding[0]
        request = AckRequest.RESET_WEIGHTS if command.name == RESET_WEIGHTS else AckRequest.PARAM_COMMAND
        if (signals["request"], signals["param_id"], signals["param_value"]) == \
                (request, command.param_id, command.raw_value):
            self._record(ACK_RESULTS.get(int(signals["result"]), f"result {signals['result']}"))

    def _on_mode_ack(self, signals: dict[str, int]) -> None:
        """The answer to the latest ModeCommand: counted; a disable that leaves the controller in RUN is a failure."""
        if self.mode_outstanding is None:
            return
        command = self.mode_outstanding[0]
        request = AckRequest.RESET_WEIGHTS if command == ModeCode.RESET_WEIGHTS else AckRequest.MODE_COMMAND
        expected_id = 0 if command == ModeCode.RESET_WEIGHTS else command
        if (signals["request"], signals["param_id"]) != (request, expected_id):
            return
        self.mode_outstanding = None
        result = ACK_RESULTS.get(int(signals["result"]), "invalid")
        self.mode_counts[result] += 1
        if command == ModeCode.DISABLE and signals["param_value"] == STATE_RUN:
            self.mode_failures.append("ModeCommand disable answered with the controller still in RUN")

    def mode_commands(self) -> dict[str, Any]:
        """The summary's ``mode_commands``: counts by answer, retries, and the failures (unanswered, state not following)."""
        return {**self.mode_counts, "failures": list(self.mode_failures)}

    def _record(self, result: str) -> None:
        command, _, sample = self.outstanding
        self.outstanding = None
        self.results.append({"command": command.describe(), "name": command.name, "value": command.value,
                             "at_s": command.at_s, "sample": sample, "result": result})

    def parameters(self) -> dict[str, Any]:
        """The summary's ``parameters``: counts by answer, commands never sent, and each command."""
        counts = {key: sum(r["result"] == key for r in self.results)
                  for key in (*ACK_RESULTS.values(), UNANSWERED)}
        return {"sent": len(self.results), **counts, "not_sent": len(self.commands), "commands": self.results}
