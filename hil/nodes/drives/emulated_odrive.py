"""The ``odrive`` profile, plant side: the beam behind an emulated ODrive (CANSimple 0.6.x) and a
separate emulated gauge node (strain amplifier with CAN output).

Per sample k the emulated ODrive sends Get_Encoder_Estimates (position = encoder counts /
counts_per_rev [rev] and velocity = the counts' difference over one period [rev/s], both float32)
and the gauge node, triggered by that frame, sends GaugeFrame (``sync_counter`` = the number of
estimates frames sent before it, mod 256; gauges 0 and 1). The ODrive applies the float32
Set_Input_Torque at once (here: for the rest of the period, as the flexlink plant does), only in
CLOSED_LOOP_CONTROL after Set_Controller_Mode TORQUE_CONTROL; every Set_Input_Torque feeds its
watchdog; the latest one wins (CANSimple carries no sample counter, so a late torque cannot be
told from a fresh one). Watchdog expiry (no Set_Input_Torque for ``watchdog_timeout_s`` of plant time): zero
torque, ``Axis_Error`` WATCHDOG_TIMER_EXPIRED, state IDLE, Heartbeat at once, latched for the run.
``drive_fault_at_s`` injects a drive fault (DRV_FAULT, IDLE, zero torque) at that plant time.
The Heartbeat (Axis_Error, Axis_State) goes out every 100 ms beside HeartbeatPlant; a Get_Version
RTR is answered (firmware 0.6.10) with the next status frames. Samples start
once the axis is in closed loop, whoever asked for it, so the node also serves as a standalone
emulated ODrive for any CANSimple client (``flexlink plant --drive odrive``).
"""

from __future__ import annotations

import struct

import can

from hil.can.contract import SYNC_COUNTER_MODULUS
from hil.can.protocol import receive_filters
from hil.can.secoc import Key
from hil.core.plant import Plant, SensorSample
from hil.core.reference import Reference
from hil.core.trajectory import Q15_ONE
from hil.nodes.drives import cansimple
from hil.nodes.plant_node import WATCHDOG_TIMEOUT_S, PlantNode
from hil.nodes.step_log import StepLog

FIRMWARE_VERSION = (0, 6, 10)
"""The firmware the emulation answers Get_Version with (the CANSimple layout it speaks)."""


def float32(value: float) -> float:
    """``value`` rounded to IEEE-754 single precision (what a float32 CAN signal carries)."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


class EmulatedODrivePlant(PlantNode):
    """The plant node in the ``odrive`` profile (see the module docstring)."""

    def __init__(self, plant: Plant, reference: Reference, node_id: int = 0, odrive_node_id: int = 1,
                 watchdog_timeout_s: float = WATCHDOG_TIMEOUT_S, drive_fault_at_s: float | None = None,
                 stream_idle: bool = False, log: StepLog | None = None, *, key: Key) -> None:
        super().__init__(plant, reference, node_id, watchdog_timeout_s, log, key=key)
        cansimple.check_node_id(odrive_node_id)
        if len(plant.config.gauge_xi) > 2:
            raise ValueError(f"gauge_xi has {len(plant.config.gauge_xi)} gauges; the GaugeFrame of the odrive "
                             "profile carries at most 2")
        self.decoder.accept = {name: msg for name, msg in self.decoder.accept.items() if name == "HeartbeatController"}
        self.odrive_node_id = odrive_node_id
        self.drive_fault_at_s = drive_fault_at_s
        self.stream_idle = stream_idle
        self.axis_state = cansimple.AXIS_STATE_IDLE
        self.axis_error = cansimple.AXIS_ERROR_NONE
        self.control_mode: int | None = None
        self.input_mode: int | None = None
        self.estimates_sent = 0
        self.torque_ignored = 0
        self._last_counts: int | None = None
        self.pending: list[can.Message] = []

    @property
    def closed_loop(self) -> bool:
        """True in CLOSED_LOOP_CONTROL."""
        return self.axis_state == cansimple.AXIS_STATE_CLOSED_LOOP

    @property
    def ready_to_sample(self) -> bool:
        """The axis in closed loop (any client, the flexlink controller or a third party's, enabled it);
        at once with ``stream_idle`` (estimates and heartbeats from power-up, as a real ODrive)."""
        return self.stream_idle or self.closed_loop

    @property
    def awaiting_torque(self) -> bool:
        """Only an axis in closed loop takes a torque."""
        return super().awaiting_torque and self.closed_loop

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """HeartbeatController of the flexlink node id and every CANSimple id of this ODrive's axis."""
        own = {"can_id": cansimple.arbitration_id(self.odrive_node_id, 0), "can_mask": cansimple.NODE_ID_MASK,
               "extended": False}
        return [*receive_filters(("HeartbeatController",), self.node_id), own]

    def on_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """CANSimple commands to this ODrive; the flexlink frames to the base node."""
        if cansimple.is_version_request(self.odrive_node_id, frame):
            self.pending.append(cansimple.version(self.odrive_node_id, FIRMWARE_VERSION, timestamp_s=now_s))
            return []
        decoded = cansimple.decode(self.odrive_node_id, frame)
        if decoded is None:
            return super().on_frame(frame, now_s)
        if decoded.cmd == cansimple.CMD_SET_CONTROLLER_MODE:
            self.control_mode, self.input_mode = int(decoded.values[0]), int(decoded.values[1])
        elif decoded.cmd == cansimple.CMD_SET_AXIS_STATE:
            self._request_state(int(decoded.values[0]))
        elif decoded.cmd == cansimple.CMD_CLEAR_ERRORS and not self.tripped:
            self.axis_error = cansimple.AXIS_ERROR_NONE
        elif decoded.cmd == cansimple.CMD_SET_INPUT_TORQUE:
            self._on_torque(float(decoded.values[0]), now_s)
        return []

    def _request_state(self, state: int) -> None:
        if state == cansimple.AXIS_STATE_CLOSED_LOOP:
            torque_mode = self.control_mode == cansimple.CONTROL_MODE_TORQUE
            if torque_mode and self.axis_error == cansimple.AXIS_ERROR_NONE:
                self.axis_state = state
        elif state == cansimple.AXIS_STATE_IDLE:
            self.axis_state = state
            self.command_q15, self.command_nm = 0, 0.0

    def _on_torque(self, torque_nm: float, now_s: float) -> None:
        """The latest Set_Input_Torque wins (CANSimple has no sample counter); it feeds the watchdog."""
        if not self.closed_loop or self.tripped:
            self.torque_ignored += 1
            return
        limit = self.plant.config.torque_limit_nm
        q15 = max(-Q15_ONE, min(Q15_ONE - 1, round(torque_nm / limit * Q15_ONE)))
        if self.in_sample:
            self.accept_answer(q15, float32(torque_nm), now_s)
        else:  # between samples: applied from the next period on
            self.command_q15, self.command_nm = q15, float32(torque_nm)
            self._last_valid_s = self.time_s

    def begin_sample(self, now_s: float, lateness_s: float | None = None) -> list[can.Message]:
        """A drive fault due at this plant time first, then the base node's sample."""
        frames = []
        if self.drive_fault_at_s is not None and self.time_s >= self.drive_fault_at_s - 1e-9 and self.closed_loop:
            self.axis_error |= cansimple.AXIS_ERROR_DRV_FAULT
            self.axis_state = cansimple.AXIS_STATE_IDLE
            self.command_q15, self.command_nm = 0, 0.0
            frames.append(self._odrive_heartbeat(now_s))
        return frames + super().begin_sample(now_s, lateness_s)

    def _sensor_frames(self, sample: SensorSample, k: int, now_s: float) -> list[can.Message]:
        """Get_Encoder_Estimates and the gauge node's GaugeFrame; nothing when a sensor dropped out (as before
        the flexlink profile's fault flags: the ODrive's frames have none for the strain gauges)."""
        if not sample.complete:
            return []
        cpr = self.plant.encoder.counts_per_rev
        counts = sample.encoder_counts
        previous = counts if self._last_counts is None else self._last_counts
        self._last_counts = counts
        velocity = (counts - previous) / cpr / self.plant.config.period_s
        estimates = cansimple.encoder_estimates(self.odrive_node_id, counts / cpr, velocity, now_s)
        strain = (*sample.strain_adc, 0)[:2]
        gauge = self.encoder.encode("GaugeFrame", {
            "sync_counter": self.estimates_sent % SYNC_COUNTER_MODULUS, "strain_adc_0": strain[0],
            "strain_adc_1": strain[1], "strain_fault": 0}, timestamp_s=now_s)
        self.estimates_sent += 1
        return [estimates, gauge]

    def end_sample(self) -> list[can.Message]:
        """As the base node; the watchdog runs only in closed loop (an idle ODrive needs no torque)."""
        if not self.closed_loop and not self.tripped:
            self._last_valid_s = self.time_s
        return super().end_sample()

    def on_watchdog_trip(self) -> None:
        """The ODrive's own reaction: WATCHDOG_TIMER_EXPIRED, IDLE."""
        self.axis_error |= cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
        self.axis_state = cansimple.AXIS_STATE_IDLE

    def status_frames(self, now_s: float) -> list[can.Message]:
        """HeartbeatPlant, the ODrive's Heartbeat and any Get_Version answer due."""
        answers, self.pending = self.pending, []
        return [*super().status_frames(now_s), self._odrive_heartbeat(now_s), *answers]

    def _odrive_heartbeat(self, now_s: float) -> can.Message:
        return cansimple.heartbeat(self.odrive_node_id, self.axis_error, self.axis_state, now_s)
