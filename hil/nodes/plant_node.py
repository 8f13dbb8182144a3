"""The plant node: the beam with its emulated strain gauge, hub encoder and actuator on CAN.

``PlantNode`` is the pure core (frames in, frames out, no I/O; wall time passed in for the
round-trip statistics only). Its clock is the plant's simulated time ``k * period``: in a
real-time run that is the deadline schedule, in a lock-step run it is the only clock there is.
Per sample k:

1. ``begin_sample(now_s)`` samples the sensors and returns the frames the controller needs
   for sample k, in order: Setpoint (when the reference's encoder-count value changes and every
   ``SETPOINT_PERIOD_S``; only the first sample's: every later one is sent a period ahead, at the end of
   sample k - 1, so it is off the sensor -> torque path) and SensorFrame (+ SensorStrain with more than
   one gauge; rolling counter = k mod 16). A sensor dropout sends no sensor frame (as a drive would see a
   missing sample). Nothing else goes out before the torque answer.

   *Why the plant sends the setpoint:* the reference is a function of simulated time and only
   the plant knows it (in lock-step it is the only clock). Sending Setpoint k ahead of
   SensorFrame k on the same ordered bus gives the controller exactly the measurement
   ``ClosedLoop`` builds, so a lock-step run reproduces the in-process loop bit for bit. Setpoint k is
   known when sample k - 1 ends (plant time), so it goes out with that sample's deferred frames, still
   ahead of SensorFrame k.
   The frames use the Host's message (id 0x6A8 + node id), the plant acting as the host's
   setpoint generator.
2. ``on_frame(frame, now_s)`` takes the TorqueCommand answering sample k (its
   ``sample_counter`` must equal k mod 65536) and the controller's heartbeat; everything else is
   counted by the ``Decoder``. A RUN answer to an earlier sample that ended without it (the controller
   alive but late: a host stall), newer than every answer taken and within the watchdog horizon, is
   *late* (``late_torque``): its sample stays unanswered, but it is the command held from then on and
   feeds the watchdog, as a drive applies the newest command it receives; any other older answer is
   ``stale_torque`` and dropped.
3. ``end_sample()`` applies the torque through the actuator and advances one period. Without
   an answer the newest valid command is held; the drive-style watchdog trips when no valid
   torque command came for ``watchdog_timeout_s`` of plant time (a late answer counts from the
   time of the sample it answers): the plant's own stop
   (``fault_stop``, SS2 on its encoder, ``docs/safety.md``) from then on,
   node state FAULT in HeartbeatPlant (sent at once), latched until the host re-enables the
   controller: its heartbeat reporting a state other than RUN after the trip (the host's reset)
   and then RUN again (the host's enable) re-arms the watchdog (``rearms``) and sends a heartbeat
   with the next sample, whose uptime (plant time) lets the controller resync its sample counter.
   It returns the deferred frames of sample k: the debug frames PlantTruthAngles (every sample)
   and one PlantTruthModal per mode (``modal_coordinates``; every ``modal_every``-th sample,
   ``truth_decimation``; log only, the controller never reads them) and, when due,
   HeartbeatPlant, then the next sample's Setpoint when due (1.).

*Stops* (protocol version 4, ``hil.nodes.safe_stop``): a TorqueCommand's ``stop_request``, the
watchdog, a second sender and ``finish_run`` (the end of the run) start a stop function that
replaces the command from the sample it starts with; each stop's truth record is in the summary.

``receive_filters()`` are the ids the node consumes (TorqueCommand, HeartbeatController of
its node id); the plant CLI opens its bus with them.

``run_realtime`` and ``run_lockstep`` are the two I/O loops.

*The plant knows its own lateness.* A real-time loop passes each sample's lateness to
``begin_sample``. A sample that starts more than ``watchdog_timeout_s`` late is a *harness
overrun*: the host (this process, the machine) stalled beyond the watchdog horizon, so the
samples it could not send on time say nothing about the controller. ``harness_overruns``
counts such stalls (one per stretch of late samples). A watchdog trip within one horizon of a
sample that started more than a period late is caused by the harness (``harness_trips``); any
other trip is the controller's (it went silent or answered too late). The orchestrator marks a
run with a harness overrun *invalid* (exit 3), not failed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import can
import numpy as np

from firmware_model.interface import Command, ControllerState
from flexsim.stop_functions import StopFunction, StopSettings
from hil.can.contract import HEARTBEAT_PERIOD_S, NodeState, StopRequest
from hil.can.e2e import COUNTER_MODULUS
from hil.can.fault_injection import SendPath
from hil.can.protocol import (
    BASE_ID_MASK,
    PROTOCOL_VERSION,
    SAMPLE_COUNTER_MODULUS,
    DecodedFrame,
    Decoder,
    Encoder,
    codec,
    frame_id,
    receive_filters,
)
from hil.can.freshness_store import NvmCounter
from hil.can.secoc import (
    AUTH_MESSAGE,
    SECURED_NAMES,
    SYNC_MESSAGE,
    Key,
    SecOcReceiver,
    SecOcSender,
    sensor_auth_every,
    torque_auth_every,
)
from hil.core.plant import Plant, SensorSample
from hil.core.reference import Reference
from hil.core.trajectory import setpoint_counts, torque_nm_of
from hil.nodes.safe_stop import SafeStop, q15_of
from hil.nodes.step_log import StepLog
from hil.nodes.timing import SPIN_MARGIN_S, Distribution, LatenessStats, scaled_to_period, wait_until

PLANT_ACCEPTS = ("TorqueCommand", "HeartbeatController", AUTH_MESSAGE)
WATCHDOG_TIMEOUT_S = 0.05
SETPOINT_PERIOD_S = 0.1
TRUTH_LIMIT_RAD = 8.388607
LOCKSTEP_TORQUE_TIMEOUT_S = 0.5
REALTIME_START_DELAY_S = 0.005
"""The first sample's deadline after the controller reports RUN, at 8 ms (scaled to the period: the controller's
sensor timeout, counted from its enable, is too: 6.25 ms at 1 ms)."""
SENSOR_BASE_IDS = (frame_id("SensorFrame"), frame_id("SensorStrain"))
EPS_S = 1e-9
PLANT_FAULT_STOP = StopFunction.SS2
"""The stop the plant executes on its own encoder when its watchdog trips or a second sender drives TorqueCommand
(``docs/safety.md``: SS2, the hold keeps the frictionless hub from drifting with the ringing beam)."""
LATCHED_CAUSES = ("watchdog", "conflict", "unauthenticated")
"""Stops of the plant's own latch: they last while ``tripped``."""
END_OF_RUN_STOP = StopFunction.SS2
"""The stop at the end of a run (its steps done, SIGTERM, the orchestrator's Ctrl-C)."""
END_OF_RUN_STOP_S = 3.0
"""Plant time [s] the end-of-run stop is followed after the last step (``finish_run``)."""
DRAIN_MAX_FRAMES = 64
"""At most this many waiting frames are taken at a deadline before the sample ends (``drain``): a flood cannot hold
the loop."""
MODAL_MIN_PERIOD_S = 0.008
"""PlantTruthModal frames go out at most this often (every sample at 8 ms, every 8th at 1 ms)."""


def truth_decimation(period_s: float) -> int:
    """Samples per set of PlantTruthModal frames: smallest n with ``n * period_s >= MODAL_MIN_PERIOD_S``."""
    return max(1, math.ceil(MODAL_MIN_PERIOD_S / period_s - 1e-9))


def _requests_stop(data: bytes) -> bool:
    """True when the TorqueCommand payload ``data`` is a stop (a stop request, or a controller out of RUN)."""
    signals = codec("TorqueCommand").decode(data)
    return int(signals["stop_request"]) != StopRequest.NONE or int(signals["controller_state"]) != NodeState.RUN


class PlantNode:
    """The pure core of the plant node (see the module docstring).

    ``fault_stop`` and ``end_of_run_stop`` are the stop functions of the plant's own fault reactions (watchdog,
    second sender) and of the end of the run. A drive profile (subclass) states its own; one that states none
    keeps STO, torque off, as before protocol version 4 (``__init_subclass__``).
    """

    fault_stop: StopFunction = PLANT_FAULT_STOP
    end_of_run_stop: StopFunction = END_OF_RUN_STOP

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        for name in ("fault_stop", "end_of_run_stop"):
            if name not in cls.__dict__:
                setattr(cls, name, StopFunction.STO)

    def __init__(self, plant: Plant, reference: Reference, node_id: int = 0,
                 watchdog_timeout_s: float = WATCHDOG_TIMEOUT_S, log: StepLog | None = None, *, key: Key,
                 stop_settings: StopSettings | None = None, freshness: NvmCounter | None = None) -> None:
        """``freshness``: the last trip of the controller seen, in NVM (``hil.can.freshness_store``; None: kept in
        RAM from 0): a trip sync below it is a replay."""
        if not plant.config.period_s <= watchdog_timeout_s <= 10.0:
            raise ValueError(f"watchdog_timeout_s = {watchdog_timeout_s!r} is out of range; "
                             f"allowed {plant.config.period_s} <= watchdog_timeout_s <= 10")
        self.plant = plant
        self.reference = reference
        self.watchdog_timeout_s = watchdog_timeout_s
        self.encoder = Encoder(node_id)
        self.decoder = Decoder(node_id, PLANT_ACCEPTS)
        self.freshness = freshness
        trip = 0 if freshness is None else freshness.value
        self.secoc = SecOcSender(key, node_id, trip)
        self.torque_secoc = SecOcReceiver(key, trip)
        self.torque_auth_every = torque_auth_every(plant.config.period_s)
        self.torque_auth_failures = 0
        self.torque_auth_missing = 0
        self._unverified: tuple[int, bytes, int] | None = None
        """(sample_counter, bytes, the sample it was taken in) of the RUN answer taken whose SecOcAuth has not come
        yet: it must come before the end of the sample after the one it was taken in."""
        self.auth_every = sensor_auth_every(plant.config.period_s)
        self.auth_after_send = False
        """True (the real-time loop): ``begin_sample`` keeps an authenticated sample's SecOcAuth back for
        ``sample_auth``, so the sensor frames leave before their MAC is computed (the controller checks it after its
        torque answer, ``docs/security.md``); the frames on the bus and their order stay the same."""
        self._held_auth: tuple[list[can.Message], int, float] | None = None
        self.node_id = node_id
        self.conflicts = 0
        self.torque_outside_run = 0
        self.sensor_fault_frames = 0
        self.modal_every = truth_decimation(plant.config.period_s)
        self.log = StepLog() if log is None else log
        self.safe_stop = SafeStop(plant, stop_settings)
        self._pending_stop: tuple[str, StopFunction] | None = None
        self.roundtrip_s = Distribution()
        self.command_q15 = 0
        self.command_nm = 0.0
        self.tripped = False
        self.watchdog_trips = 0
        self.stale_torque = 0
        self.late_torque = 0
        self._late: tuple[int, float, float] | None = None
        """(Q15, N*m, plant time of the sample it answers [s]) of the newest late answer taken in this sample."""
        self.controller_state: int | None = None
        self.rearms = 0
        self._rearm_seen_stop = False
        self.harness_overruns = 0
        self.harness_trips = 0
        self.worst_lateness_s = 0.0
        self._late_sample_s: float | None = None
        self._overrunning = False
        self._sample: SensorSample | None = None
        self._sample_reference_rad = 0.0
        self._awaiting = False
        self._answer: tuple[int, float] | None = None
        self._applied: tuple[int, bytes] | None = None  # (sample_counter, bytes) of the last torque frame taken
        self._sent_s = 0.0
        self._roundtrip_s: float | None = None
        self._lateness_s: float | None = None
        self._last_valid_s = 0.0
        self._setpoint: int | None = None
        self._setpoint_sent_s = 0.0
        self._next_heartbeat_s = 0.0
        self.plant_changes: list[dict[str, float | int | bool]] = []  # AppliedChange records + the sample's wall_s

    @property
    def time_s(self) -> float:
        """Plant (simulated) time [s]."""
        return self.plant.time_s

    @property
    def in_sample(self) -> bool:
        """True between ``begin_sample`` and ``end_sample``."""
        return self._sample is not None

    @property
    def awaiting_torque(self) -> bool:
        """True while the torque answer to the current sample has not arrived (and will be used)."""
        return self._awaiting and not self.tripped

    @property
    def node_state(self) -> NodeState:
        """HeartbeatPlant node_state: INIT before the first sample, RUN, FAULT once the watchdog tripped."""
        if self.tripped:
            return NodeState.FAULT
        return NodeState.RUN if self.plant.periods or self.in_sample else NodeState.INIT

    @property
    def answered(self) -> bool:
        """True when the torque answer to the current sample has arrived."""
        return self._answer is not None

    @property
    def ready_to_sample(self) -> bool:
        """True once the controller reports RUN (a drive profile adds its own enable condition)."""
        return self.controller_state == NodeState.RUN

    def begin_sample(self, now_s: float, lateness_s: float | None = None) -> list[can.Message]:
        """Sample the sensors at the current plant time; the frames to send for this sample.

        ``lateness_s``: how late the real-time loop started this sample (recorded with it).
        """
        if self.in_sample:
            raise RuntimeError("begin_sample called twice without end_sample")
        applied = len(self.plant.changes_applied)
        sample = self._sample = self.plant.sample()
        self.plant_changes.extend(change.record() | {"wall_s": now_s} for change in self.plant.changes_applied[applied:])
        t, k = sample.time_s, self.plant.periods
        self._sample_reference_rad = self.reference.angle_rad(t)
        self._answer = self._roundtrip_s = None
        self._sent_s = now_s
        self._lateness_s = lateness_s
        self._check_lateness(t, lateness_s)
        frames = self._setpoint_frames(self._sample_reference_rad, t, now_s)
        self._awaiting = sample.complete and not self.tripped
        frames.extend(self._sensor_frames(sample, k, now_s))
        return frames

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """python-can ``can_filters`` of the ids this node consumes."""
        return receive_filters(PLANT_ACCEPTS, self.node_id)

    def on_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """Handle one received frame (the plant never answers a frame directly).

        A TorqueCommand is applied only when its ``controller_state`` is RUN and it requests no stop. A
        stop request (any state; ``stop_request`` NONE outside RUN is STO) starts that stop on the
        plant's encoder with the sample (``docs/safety.md``); a non-zero torque outside RUN is counted in
        ``torque_outside_run``; the controller's next RUN answer ends the stop. Two different frames
        for one sample (E2E ``conflicting``, or a second answer to the answered sample, a stop after a stop
        excepted: ``_on_stop_request``) are a second sender: the plant's own stop (``fault_stop``), latched like a
        watchdog trip (``conflicts``).
        """
        conflicting = self.decoder.counters.conflicting
        decoded = self.decoder.decode(frame, now_s)
        if decoded is None:
            if self.decoder.counters.conflicting != conflicting:
                self._latch_conflict()
            return []
        if decoded.out_of_range:  # e.g. a node_state or controller_state no controller sends: counted, not used
            return []
        if decoded.name == "HeartbeatController":
            self.controller_state = int(decoded.signals["node_state"])
            self.torque_secoc.offer(SYNC_MESSAGE, [frame])
            return []
        if decoded.name == AUTH_MESSAGE:
            self._on_auth(decoded)
            return []
        counter = int(decoded.signals["sample_counter"])
        self.torque_secoc.offer("TorqueCommand", [frame])  # due one, or a stop sent at once: it may come
        if self._on_stop_request(decoded.signals, counter, decoded.data, now_s):
            return []
        if self._applied is not None and counter == self._applied[0]:
            if decoded.data != self._applied[1]:
                self._latch_conflict()
            else:
                self.stale_torque += 1
            return []
        in_time = self._awaiting and counter == self.plant.periods % SAMPLE_COUNTER_MODULUS
        if not in_time and not self._is_late_answer(counter):
            self.stale_torque += 1
            return []
        if self._unverified is not None:  # the answer before came without its authenticator
            self._latch_unauthenticated(missing=True)
            return []
        q15 = int(decoded.signals["torque_q15"])
        torque_nm = torque_nm_of(Command(q15, ControllerState.RUN), self.plant.config.torque_limit_nm)
        self._applied = (counter, decoded.data)
        if counter % self.torque_auth_every == 0:
            self._unverified = (counter, decoded.data, self.plant.periods)
        if not in_time:
            self._take_late(counter, q15, torque_nm)
            return []
        if self.safe_stop.active and not self.tripped:
            self.safe_stop.end(self.time_s)  # the controller is in RUN again (the host's enable): its stop ends
        self.accept_answer(q15, torque_nm, now_s)
        return []

    def _is_late_answer(self, counter: int) -> bool:
        """True for a RUN answer to a sample that already ended, newer than every answer taken and not older than
        the watchdog horizon: the controller is alive, only late (``_take_late``)."""
        if self.tripped:
            return False
        periods, modulus = self.plant.periods, SAMPLE_COUNTER_MODULUS
        age = (periods - counter) % modulus
        newer = self._applied is None or 0 < (counter - self._applied[0]) % modulus < (periods - self._applied[0]) % modulus
        return newer and 0 < age * self.plant.config.period_s <= self.watchdog_timeout_s + EPS_S

    def _take_late(self, counter: int, q15: int, torque_nm: float) -> None:
        """A late answer (``_is_late_answer``): the sample it answers stays unanswered, but, as a drive applies the
        newest command it received, it is the command held from the current sample on (unless the sample's own
        answer comes) and it feeds the watchdog with the time of the sample it answers (``late_torque``). A stop in
        progress is not ended by it."""
        self.late_torque += 1
        age = (self.plant.periods - counter) % SAMPLE_COUNTER_MODULUS
        self._late = (q15, torque_nm, self.plant.time_s - age * self.plant.config.period_s)

    def _on_stop_request(self, signals: dict, counter: int, data: bytes, now_s: float) -> bool:
        """A TorqueCommand with a stop request (protocol version 4): the stop starts with the sample; True when taken.

        A controller not in RUN that requests nothing gets STO (zero torque, as version 3). The request answers the
        current sample when it names it; any other is obeyed too and counted in ``stale_torque``. A request for a
        sample a different RUN frame already answered is a second sender as well (a forged RUN answer ahead of it must
        not end the stop): the plant's own latch. A request for a sample a stop already answered is the controller's
        next state (its sensor timeout's stop, then the host's reset's, both naming the sample after the last one
        answered while the plant stalled): obeyed, counted in ``stale_torque``, no latch; a stop gains a second
        sender nothing, as one naming any other sample is obeyed too.
        """
        request = int(signals["stop_request"])
        state = int(signals["controller_state"])
        if request == StopRequest.NONE and state == NodeState.RUN:
            return False
        if state != NodeState.RUN:
            self.torque_outside_run += int(signals["torque_q15"]) != 0
        if self._applied is not None and counter == self._applied[0] and data != self._applied[1] \
                and not _requests_stop(self._applied[1]):
            self._latch_conflict()  # a different RUN answer to the answered sample came first: a second sender
        function = StopFunction(request) if request != StopRequest.NONE else StopFunction.STO
        cause = {NodeState.FAULT: "controller_fault", NodeState.RUN: "controller_request"}.get(state, "host_disable")
        self.request_stop(cause, function)
        if self._awaiting and counter == self.plant.periods % SAMPLE_COUNTER_MODULUS:
            self._applied = (counter, data)
            self.accept_answer(0, 0.0, now_s)
        else:
            self.stale_torque += 1  # obeyed all the same
        return True

    def request_stop(self, cause: str, function: StopFunction) -> None:
        """Start ``function`` for ``cause`` (``hil.nodes.safe_stop.CAUSES``) with the current or next sample (the
        hook a drive profile uses for its own stop reactions)."""
        if self._pending_stop is None or function == StopFunction.STO:
            self._pending_stop = (cause, function)

    def _latch_conflict(self) -> None:
        """A second sender on the torque id: zero torque now, latched as a watchdog trip, FAULT announced."""
        self.conflicts += 1
        self._latch("conflict")

    def _latch(self, cause: str) -> None:
        """The plant's own stop for ``cause`` (``LATCHED_CAUSES``): zero torque now, latched, FAULT announced."""
        if not self.tripped:
            self.tripped = True
            self._rearm_seen_stop = False
            self.command_q15, self.command_nm = 0, 0.0
            self._awaiting = False
            self._answer = None
            self._next_heartbeat_s = 0.0
            self.request_stop(cause, self.fault_stop)

    def accept_answer(self, torque_q15: int, torque_nm: float, now_s: float) -> None:
        """The torque answering the current sample: Q15 (logged) and N*m (applied at ``end_sample``)."""
        self._awaiting = False
        self._answer = (torque_q15, torque_nm)
        self._roundtrip_s = now_s - self._sent_s

    def _on_auth(self, auth: DecodedFrame) -> None:
        """A SecOcAuth of the controller (protocol version 5): of a TorqueCommand or of the trip sync.

        An authenticated torque frame clears the applied answer waiting for it and, while the latch holds, is
        the controller's state the re-arm follows; one that authenticates none of the frames waiting is the
        plant's own stop (``torque_auth_failures``). An authenticated trip sync moves every stream to its trip
        (kept in ``freshness``). SecOcAuth frames of the host's messages are not the plant's (ignored).
        """
        name = SECURED_NAMES.get(int(auth.signals["secured_message"]))
        if name not in ("TorqueCommand", SYNC_MESSAGE):
            return
        verified = self.torque_secoc.verify(auth)
        if verified is None:
            if self.torque_secoc.rejected and name == "TorqueCommand":
                self.torque_auth_failures += 1
                self._latch_unauthenticated()
            return
        if name == SYNC_MESSAGE:
            self._follow_trip(self.torque_secoc.synced_trip)
            return
        data = bytes(verified[1][0].data)
        if self._unverified is not None and self._unverified[1] == data:
            self._unverified = None
        self._follow_recovery(int(codec("TorqueCommand").decode(data)["controller_state"]))

    def _follow_trip(self, trip: int) -> None:
        """The controller's trip (an authenticated sync): the plant's streams and its own FVs move to it."""
        if self.freshness is not None:
            self.freshness.raise_to(trip)
        self.secoc.set_trip(trip)
        self.torque_secoc.set_trip(trip)

    def _latch_unauthenticated(self, missing: bool = False) -> None:
        """A TorqueCommand that should be authenticated and is not (``missing``: its SecOcAuth never came before
        the next answer or the end of the next sample; else it failed): the plant's own stop, latched."""
        self.torque_auth_missing += missing
        self._unverified = None
        self._latch("unauthenticated")

    def _follow_recovery(self, state: int) -> None:
        """Re-arm the latch once the controller's *authenticated* answers went through a non-RUN state back to RUN
        (protocol version 5; before it the unauthenticated heartbeat re-armed, which a forger could send)."""
        if not self.tripped:
            return
        if state != NodeState.RUN:
            self._rearm_seen_stop = True
        elif self._rearm_seen_stop:
            self.tripped = self._rearm_seen_stop = False
            self.safe_stop.end(self.time_s)
            self._pending_stop = None
            self._last_valid_s = self.time_s
            self._next_heartbeat_s = 0.0  # announce RUN with the next sample: its uptime resyncs the controller
            self.rearms += 1

    def end_sample(self) -> list[can.Message]:
        """Apply the torque and advance one period; the deferred frames of the sample (module docstring).

        A heartbeat announcing a watchdog trip comes first.
        """
        if not self.in_sample:
            raise RuntimeError("end_sample called without begin_sample")
        sample, self._sample = self._sample, None
        k, now_s = self.plant.periods, self._sent_s
        if self._unverified is not None and self._unverified[2] != k:
            self._latch_unauthenticated(missing=True)  # an answer taken before this sample: its authenticator never came
        answered = self._answer is not None and not self.tripped
        late, self._late = self._late, None
        frames = []
        if answered:
            self.command_q15, self.command_nm = self._answer
            self._last_valid_s = sample.time_s
        elif late is not None and not self.tripped:  # the newest command is held; the watchdog counts from its sample
            self.command_q15, self.command_nm, self._last_valid_s = late
        if not self.tripped and sample.time_s - self._last_valid_s >= self.watchdog_timeout_s - EPS_S:
            self.tripped = True
            self.watchdog_trips += 1
            late_s = self._late_sample_s
            self.harness_trips += late_s is not None and sample.time_s - late_s <= self.watchdog_timeout_s + EPS_S
            self.command_q15, self.command_nm = 0, 0.0
            self.request_stop("watchdog", self.fault_stop)
            self.on_watchdog_trip()
            frames.extend(self.status_frames(self._sent_s))
        self._execute_stop(sample)
        applied = self.plant.advance(self.command_nm)
        self._record(sample, applied, answered, self._lateness_s)
        self._awaiting = False
        frames.append(self._truth_frame(sample, k, now_s))
        if k % self.modal_every == 0:
            frames.extend(self._modal_frames(sample, k, now_s))
        if sample.time_s >= self._next_heartbeat_s - EPS_S:
            frames.extend(self.status_frames(now_s))
        t = self.plant.time_s  # the next sample's: its Setpoint goes now, off its sensor -> torque path
        frames.extend(self._setpoint_frames(self.reference.angle_rad(t), t, now_s))
        return frames

    def _execute_stop(self, sample: SensorSample) -> None:
        """Start a pending stop with ``sample`` and, while a stop runs, replace the command by its torque.

        A stop of the plant's own latch (watchdog, second sender) ends when the latch is cleared, however a drive
        profile clears it (its fault reset sets ``tripped`` False)."""
        if self.safe_stop.cause in LATCHED_CAUSES and not self.tripped:
            self.safe_stop.end(sample.time_s)
        if self._pending_stop is not None:
            self.safe_stop.start(*self._pending_stop, sample)
            self._pending_stop = None
        torque_nm = self.safe_stop.torque_nm(sample)
        if torque_nm is not None:
            self.command_nm = torque_nm
            self.command_q15 = q15_of(torque_nm, self.plant.config.torque_limit_nm)

    def finish_run(self, duration_s: float = END_OF_RUN_STOP_S) -> None:
        """The end of the run: the drive executes ``end_of_run_stop`` (unless a stop already runs) for ``duration_s``
        of plant time, on its own, sending nothing and logging no step (the run's record ends at its last
        step; the stop's figures go to the summary)."""
        if self.in_sample:
            raise RuntimeError("finish_run called inside a sample")
        for _ in range(round(duration_s / self.plant.config.period_s)):
            sample = self.plant.sample()
            if not self.safe_stop.active and self._pending_stop is None:
                self.request_stop("end_of_run", self.end_of_run_stop)
            self._execute_stop(sample)
            self.plant.advance(self.command_nm)

    def _check_lateness(self, time_s: float, lateness_s: float | None) -> None:
        """Count a harness overrun when a sample starts more than the watchdog horizon late."""
        if lateness_s is None:
            return
        self.worst_lateness_s = max(self.worst_lateness_s, lateness_s)
        if lateness_s > self.plant.config.period_s:
            self._late_sample_s = time_s
        if lateness_s > self.watchdog_timeout_s:
            self.harness_overruns += not self._overrunning
            self._overrunning = True
        elif lateness_s <= self.plant.config.period_s:
            self._overrunning = False

    def _record(self, sample: SensorSample, applied_nm: float, answered: bool, lateness_s: float | None) -> None:
        roundtrip_s = self._roundtrip_s if answered else None
        if roundtrip_s is not None:
            self.roundtrip_s.add(roundtrip_s)
        self.log.append(sample=self.plant.periods - 1, wall_s=self._sent_s, time_s=sample.time_s,
                        reference_rad=self._sample_reference_rad, tip_rad=sample.tip_angle_rad,
                        hub_rad=sample.hub_angle_rad, torque_q15=self.command_q15, applied_torque_nm=applied_nm,
                        answered=answered, roundtrip_s=roundtrip_s, lateness_s=lateness_s, watchdog=self.tripped)

    def _setpoint_frames(self, reference_rad: float, t: float, now_s: float) -> list[can.Message]:
        """Setpoint + its SecOcAuth for plant time ``t`` when its value changed or ``SETPOINT_PERIOD_S`` passed."""
        value = setpoint_counts(reference_rad, self.plant.encoder.counts_per_rev)
        if value == self._setpoint and t - self._setpoint_sent_s < SETPOINT_PERIOD_S - EPS_S:
            return []
        self._setpoint, self._setpoint_sent_s = value, t
        frame = self.encoder.encode("Setpoint", {"tip_setpoint_counts": value}, timestamp_s=now_s)
        return self.secoc.secure("Setpoint", frame, timestamp_s=now_s)

    def _sensor_frames(self, sample: SensorSample, k: int, now_s: float) -> list[can.Message]:
        """SensorFrame (+ SensorStrain) of sample k, and its SecOcAuth (FV = k) when k is an authenticated sample.

        A sensor that dropped out sets its fault flag (``encoder_fault``, ``strain_fault``) with a reading of 0
        and SensorStrain is left out; the controller does not step on such a sample.
        """
        counter = k % COUNTER_MODULUS
        saturated = self.actuator_saturated()
        encoder_fault = sample.encoder_counts is None
        strain_fault = any(code is None for code in sample.strain_adc)
        self.sensor_fault_frames += encoder_fault or strain_fault
        frames = [self.encoder.encode("SensorFrame", {
            "encoder_counts": sample.encoder_counts or 0, "strain_adc_0": sample.strain_adc[0] or 0,
            "actuator_saturated": int(saturated), "encoder_fault": int(encoder_fault), "strain_fault": int(strain_fault),
        }, counter=counter, timestamp_s=now_s)]
        if len(sample.strain_adc) > 1 and not strain_fault:
            extra = {f"strain_adc_{i}": code for i, code in enumerate(sample.strain_adc) if i > 0}
            frames.append(self.encoder.encode("SensorStrain", extra, counter=counter, timestamp_s=now_s))
        if k % self.auth_every == 0:
            self._held_auth = (list(frames), k, now_s)
            if not self.auth_after_send:
                frames += self.sample_auth()
        return frames

    def sample_auth(self) -> list[can.Message]:
        """The SecOcAuth of the sample ``begin_sample`` began (FV = k), built now; [] when it has none or it was
        sent (with ``auth_after_send`` False ``begin_sample`` returns it behind the sensor frames)."""
        held, self._held_auth = self._held_auth, None
        if held is None:
            return []
        frames, k, now_s = held
        return [self.secoc.authenticate("SensorFrame", frames, fv=self.secoc.trip_fv(k), timestamp_s=now_s)]

    def _truth_frame(self, sample: SensorSample, k: int, now_s: float) -> can.Message:
        def clamp(angle: float) -> float:
            return max(-TRUTH_LIMIT_RAD, min(TRUTH_LIMIT_RAD, angle))

        return self.encoder.encode("PlantTruthAngles", {
            "sample_counter": k % SAMPLE_COUNTER_MODULUS, "tip_angle_rad": clamp(sample.tip_angle_rad),
            "hub_angle_rad": clamp(sample.hub_angle_rad),
        }, scaling=True, timestamp_s=now_s)

    def _modal_frames(self, sample: SensorSample, k: int, now_s: float) -> list[can.Message]:
        """One PlantTruthModal per mode: mode_index i = 1..n carries phi_i [m] as float32."""
        counter = k % SAMPLE_COUNTER_MODULUS
        return [self.encoder.encode("PlantTruthModal", {
            "sample_counter": counter, "mode_index": i, "modal_coordinate": q_m,
        }, timestamp_s=now_s) for i, q_m in enumerate(modal_coordinates(sample.state), start=1)]

    def actuator_saturated(self) -> bool:
        """True when the actuator applied less torque than commanded (its limit)."""
        return abs(self.plant.applied_torque_nm) < abs(self.command_nm) - 1e-12

    def on_watchdog_trip(self) -> None:
        """Called once when the torque watchdog trips (a drive profile records its own fault)."""

    def status_frames(self, now_s: float) -> list[can.Message]:
        """The periodic status frames: HeartbeatPlant (a drive profile adds the drive's own)."""
        return [self.heartbeat(now_s)]

    def heartbeat(self, now_s: float) -> can.Message:
        """A HeartbeatPlant frame with the current node state."""
        t = self.time_s
        self._next_heartbeat_s = t + HEARTBEAT_PERIOD_S
        return self.encoder.encode("HeartbeatPlant", {
            "node_state": int(self.node_state), "protocol_version": PROTOCOL_VERSION,
            "uptime_ms": round(t * 1e3) & 0xFFFFFFFF,
        }, timestamp_s=now_s)

    def counters(self) -> dict[str, int]:
        """Frame counters: received/dropped/... from the decoder, sent from the encoder."""
        return {**self.decoder.counters.as_dict(), "sent": self.encoder.counters.sent}

    def summary(self) -> dict[str, object]:
        """Watchdog, stale answers and the round-trip statistics of the run so far."""
        return {"watchdog_trips": self.watchdog_trips, "stale_torque": self.stale_torque, "late_torque": self.late_torque,
                "conflicts": self.conflicts, "torque_outside_run": self.torque_outside_run,
                "torque_auth_failures": self.torque_auth_failures, "torque_auth_missing": self.torque_auth_missing,
                "trip": self.secoc.trip, "sync_refused": self.torque_secoc.unauthenticated_by[SYNC_MESSAGE],
                "sensor_fault_frames": self.sensor_fault_frames,
                "roundtrip_s": self.roundtrip_s.summary(), "steps": self.log.steps,
                "rearms": self.rearms, "harness_overruns": self.harness_overruns, "harness_trips": self.harness_trips,
                "worst_lateness_s": self.worst_lateness_s, "watchdog_timeout_s": self.watchdog_timeout_s,
                "plant_changes": self.plant_changes, **self.safe_stop.summary()}


def modal_coordinates(state: np.ndarray) -> list[float]:
    """The modal coordinates phi_1..phi_n [m] of a plant state ``(theta, phi_1..phi_n, rates...)``."""
    return [float(q) for q in state[1:len(state) // 2]]


def is_sensor_frame(frame: can.Message) -> bool:
    """True for SensorFrame/SensorStrain of any node id."""
    return frame.arbitration_id & BASE_ID_MASK in SENSOR_BASE_IDS


def send_sample(node: PlantNode, path: SendPath, frames: list[can.Message]) -> bool:
    """Send ``frames`` through the fault-injecting ``path`` in one ``send_many`` (one burst record on the UDS
    transport, frame by frame on a CAN bus), then the delayed frames due; True when every sensor frame left intact."""
    delivered = path.send_many(frames, node.time_s)
    path.release(node.time_s)
    return all(ok or not is_sensor_frame(frame) for frame, ok in zip(frames, delivered))


def receive(node: PlantNode, bus: can.BusABC, timeout_s: float) -> bool:
    """Feed at most one received frame (waiting up to ``timeout_s``) to the core; True when one came."""
    frame = bus.recv(timeout=max(0.0, timeout_s))
    if frame is not None:
        node.on_frame(frame, time.time())
    return frame is not None


def drain(node: PlantNode, bus: can.BusABC, max_frames: int = DRAIN_MAX_FRAMES) -> None:
    """Feed the frames already waiting (at most ``max_frames``) to the core, without waiting for more."""
    for _ in range(max_frames):
        if not receive(node, bus, 0.0):
            return


def wait_for_controller(node: PlantNode, bus: can.BusABC, path: SendPath, timeout_s: float) -> bool:
    """Send the INIT heartbeat and receive until the controller's heartbeat reports RUN; False after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    next_heartbeat = time.monotonic()
    while not node.ready_to_sample:
        now = time.monotonic()
        if now >= deadline:
            return False
        if now >= next_heartbeat:
            for frame in node.status_frames(time.time()):
                path.send(frame, node.time_s)
            next_heartbeat = now + HEARTBEAT_PERIOD_S
        receive(node, bus, min(deadline, next_heartbeat) - now)
    return True


def run_realtime(node: PlantNode, bus: can.BusABC, path: SendPath, steps: int,
                 should_stop: Callable[[], bool]) -> LatenessStats:
    """Real-time loop: sample k goes out at deadline ``start + k T`` of ``time.monotonic()``.

    Between deadlines the loop receives (spinning for the last ``SPIN_MARGIN_S`` scaled to the
    period); the answer to sample k advances the plant at once and sends its deferred truth
    frames, so at the next deadline only sampling and sending the sensor frames remain (one burst record on the UDS
    transport), and the sample's SecOcAuth is built after they left (``auth_after_send``) and sent behind them. A sample still unanswered at the
    next deadline is ended there (hold or watchdog), after the frames already waiting are taken (``drain``, as a
    drive's receive interrupt runs before its control task): when the plant itself ran late, an answer or the
    SecOcAuth of the last answer that came in the meantime counts (the lateness is recorded), instead of a missing
    authenticator latching the plant's stop.
    """
    period_s = node.plant.config.period_s
    spin_margin_s = scaled_to_period(SPIN_MARGIN_S, period_s)
    stats = LatenessStats(period_s)
    node.auth_after_send = True

    def idle(timeout_s: float) -> None:
        receive(node, bus, timeout_s)
        if node.in_sample and node.answered:
            _end(node, path)

    start_s = time.monotonic() + scaled_to_period(REALTIME_START_DELAY_S, period_s)  # inside the sensor timeout at 1 ms
    for k in range(steps + 1):
        deadline_s = start_s + k * period_s
        now = wait_until(deadline_s, idle, spin_margin_s)
        if node.in_sample:
            drain(node, bus)
            _end(node, path)
        if k == steps or should_stop():
            break
        stats.record(now - deadline_s)
        path.send_many(node.begin_sample(time.time(), now - deadline_s), node.time_s)  # one burst on the UDS transport
        send_sample(node, path, node.sample_auth())  # its MAC after the send, then the delayed frames due
    return stats


def _end(node: PlantNode, path: SendPath) -> None:
    path.send_many(node.end_sample(), node.time_s)


def run_lockstep(node: PlantNode, bus: can.BusABC, path: SendPath, steps: int, should_stop: Callable[[], bool],
                 torque_timeout_s: float = LOCKSTEP_TORQUE_TIMEOUT_S) -> None:
    """Lock-step loop: advance one period as soon as the answer to the sample arrived.

    Waits at most ``torque_timeout_s`` of wall time per sample, and not at all when no answer
    can come (sensor dropout, a sensor frame the fault injector dropped or corrupted, or a
    tripped watchdog). Plant time, not wall time, drives the watchdog, so the run is reproducible.
    A sample's deferred frames (``end_sample``) go out with the next sample's in one write (one burst record on
    the UDS transport: one datagram a sample), in the order they would go one by one; the last sample's at the end.
    """
    deferred: list[can.Message] = []
    for _ in range(steps):
        if should_stop():
            break
        answerable = send_sample(node, path, deferred + node.begin_sample(time.time()))
        deadline_s = time.monotonic() + torque_timeout_s
        while answerable and node.awaiting_torque and (remaining := deadline_s - time.monotonic()) > 0:
            receive(node, bus, remaining)
        deferred = node.end_sample()
    send_sample(node, path, deferred)


def plant_report(node: PlantNode, path: SendPath, lateness: LatenessStats | None) -> dict[str, object]:
    """Everything the orchestrator needs from the plant process: counters, timing, where its step log is.

    The per-step records are in the node's ``StepLog`` file (``step_log``; None: kept in RAM).
    """
    node.log.flush()
    return {
        "step_log": None if node.log.path is None else str(node.log.path),
        "counters": node.counters(),
        "send_path": path.stats(),
        "lateness": None if lateness is None else lateness.summary(),
        **node.summary(),
    }
