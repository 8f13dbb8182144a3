"""The ``odrive`` profile, plant side: the beam behind an emulated ODrive (CANSimple, firmware 0.6.10
layout) and a separate emulated gauge node (strain amplifier with CAN output).

Per sample k the emulated ODrive sends Get_Encoder_Estimates (position = encoder counts /
counts_per_rev + the Set_Absolute_Position offset [rev] and velocity = the counts' difference over
one period [rev/s], both float32) and the gauge node, triggered by that frame, sends GaugeFrame
(``sync_counter`` = the number of estimates frames sent before it, mod 256; gauges 0 and 1).

The axis follows the firmware (``Firmware/MotorControl/axis.cpp``, ``controller.cpp``,
``communication/can/can_simple.cpp`` of ODrive's open firmware; error and result numbers of the
0.6.10 DBC):

* Set_Axis_State CLOSED_LOOP_CONTROL enters closed loop in whatever control mode is set, before or
  after Set_Controller_Mode (ODrive's own CAN example requests closed loop first); with an active
  error it stays IDLE (Procedure_Result DISARMED). IDLE disarms. Any other state (the calibration,
  homing and lock-in procedures the emulation does not run, or no state at all) is answered as the
  firmware answers a state it cannot enter: IDLE, Procedure_Result INVALID_STATE.
* The controller runs once per plant period on the period's estimates: TORQUE_CONTROL,
  VELOCITY_CONTROL (``vel_gain`` * velocity error + the integrator + torque feed-forward) and
  POSITION_CONTROL (``pos_gain`` * position error added to the velocity setpoint); input modes
  PASSTHROUGH, VEL_RAMP (``vel_ramp_rate``), TORQUE_RAMP (``torque_ramp_rate``), INACTIVE; the
  velocity limit clamps the setpoint, and in torque control the torque (the firmware's
  ``enable_torque_mode_vel_limit``); beyond 1.2 x the limit the axis disarms with
  VELOCITY_LIMIT_VIOLATION. A mode the emulation does not run (VOLTAGE_CONTROL, POS_FILTER,
  MIX_CHANNELS, TRAP_TRAJ, MIRROR, TUNING, or no mode at all) disarms the axis in closed loop with
  BAD_CONFIG. The torque is clamped to ``torque_limit_nm``. In TORQUE_CONTROL + PASSTHROUGH the
  latest Set_Input_Torque [float32 N*m] is applied for the rest of the period (CANSimple carries no
  sample counter, so a late torque cannot be told from a fresh one).
* The watchdog is fed by every frame addressed to the axis (as ``can_simple.cpp`` does) and runs in
  closed loop: no frame for ``watchdog_timeout_s`` of plant time disarms the axis to IDLE with
  WATCHDOG_TIMER_EXPIRED (zero torque: the motor coasts, STO-like; the firmware has no braking
  reaction; the plant node records it as an STO, ``fault_stop``, and so every disarm by an error:
  cause "drive"). Estop: ESTOP_REQUESTED, IDLE. ``drive_fault_at_s`` injects DRV_FAULT (IDLE, zero
  torque) at that plant time. Clear_Errors clears every error (the watchdog re-armed); closed loop
  can then be requested again.

The Heartbeat (Axis_Error, Axis_State, Procedure_Result) goes out every 100 ms beside
HeartbeatPlant and at once when an error disarms the axis; RTR requests of Get_Version (firmware
0.6.10), Get_Encoder_Estimates, Get_Error and Get_Torques are answered with the next status
frames. Samples start once the axis is in closed loop, whoever asked for it (with ``stream_idle``: from power-up, as a real ODrive streams), so the node
also serves as a standalone emulated ODrive for any CANSimple client (``flexlink plant --drive
odrive``). In lock-step the plant waits for each sample's Set_Input_Torque in TORQUE_CONTROL only
(in velocity or position control the drive's own loop needs no input per sample, so none is awaited).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import can

from flexsim.stop_functions import StopFunction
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
OVERSPEED_TOLERANCE = 1.2
"""The firmware's ``vel_limit_tolerance``: beyond this multiple of the velocity limit the axis disarms."""
INTEGRATOR_DECAY = 0.99
"""The firmware's decay of the velocity integrator while the torque is limited (per control period)."""
_RUN_CONTROL_MODES = (cansimple.CONTROL_MODE_TORQUE, cansimple.CONTROL_MODE_VELOCITY, cansimple.CONTROL_MODE_POSITION)
_RUN_INPUT_MODES = (cansimple.INPUT_MODE_INACTIVE, cansimple.INPUT_MODE_PASSTHROUGH, cansimple.INPUT_MODE_VEL_RAMP,
                    cansimple.INPUT_MODE_TORQUE_RAMP)


def float32(value: float) -> float:
    """``value`` rounded to IEEE-754 single precision (what a float32 CAN signal carries)."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


@dataclass
class ControllerConfig:
    """The emulated axis' ``controller.config`` (ODrive units: turns of the motor, here the hub).

    vel_gain [N*m/(rev/s)], vel_integrator_gain [N*m/rev], pos_gain [(rev/s)/rev], vel_limit [rev/s],
    vel_ramp_rate [rev/s^2], torque_ramp_rate [N*m/s] (the last four the firmware's defaults),
    enable_torque_mode_vel_limit (firmware default). The velocity gains are tuned for the default beam at the
    8 ms control period of the emulation (which replaces the firmware's 8 kHz loop): the root-locus optimum of
    ``flexsim.stop_functions`` (Kv 0.16 N*m*s/rad, Kp 0.6 N*m/rad: the fastest decay of the beam's first mode
    through collocated hub feedback) in turns, x 2 pi.
    """

    vel_gain: float = 2 * math.pi * 0.16
    vel_integrator_gain: float = 2 * math.pi * 0.6
    pos_gain: float = 20.0
    vel_limit: float = 2.0
    vel_ramp_rate: float = 1.0
    torque_ramp_rate: float = 0.01
    enable_torque_mode_vel_limit: bool = True


class EmulatedODrivePlant(PlantNode):
    """The plant node in the ``odrive`` profile (see the module docstring)."""

    fault_stop = StopFunction.STO
    """The firmware's watchdog reaction: IDLE, the motor coasts (no braking reaction in the firmware)."""

    def __init__(self, plant: Plant, reference: Reference, node_id: int = 0, odrive_node_id: int = 1,
                 watchdog_timeout_s: float = WATCHDOG_TIMEOUT_S, drive_fault_at_s: float | None = None,
                 stream_idle: bool = False, log: StepLog | None = None, *, key: Key,
                 controller: ControllerConfig | None = None) -> None:
        super().__init__(plant, reference, node_id, watchdog_timeout_s, log, key=key)
        cansimple.check_node_id(odrive_node_id)
        if len(plant.config.gauge_xi) > 2:
            raise ValueError(f"gauge_xi has {len(plant.config.gauge_xi)} gauges; the GaugeFrame of the odrive "
                             "profile carries at most 2")
        self.decoder.accept = {name: msg for name, msg in self.decoder.accept.items() if name == "HeartbeatController"}
        self.odrive_node_id = odrive_node_id
        self.drive_fault_at_s = drive_fault_at_s
        self.stream_idle = stream_idle
        self.config = ControllerConfig() if controller is None else controller
        self.torque_limit_nm = plant.config.torque_limit_nm
        self.axis_state = cansimple.AXIS_STATE_IDLE
        self.axis_error = cansimple.AXIS_ERROR_NONE
        self.procedure_result = cansimple.PROCEDURE_RESULT_SUCCESS
        self.disarm_reason = cansimple.AXIS_ERROR_NONE
        self.control_mode = cansimple.CONTROL_MODE_POSITION  # the firmware's default configuration
        self.input_mode = cansimple.INPUT_MODE_PASSTHROUGH
        self.input_pos_rev = self.input_vel_rev_s = self.input_torque_nm = 0.0
        self.pos_setpoint_rev = self.vel_setpoint_rev_s = self.torque_setpoint_nm = 0.0
        self.vel_integrator_nm = 0.0
        self.pos_estimate_rev = self.vel_estimate_rev_s = 0.0
        self.pos_offset_rev = 0.0
        self.estimates_sent = 0
        self.torque_ignored = 0
        self._last_counts: int | None = None
        self._answer_s = self._now_s = 0.0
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
        """Only an axis in closed loop torque control takes a torque per sample."""
        return super().awaiting_torque and self.closed_loop and self.control_mode == cansimple.CONTROL_MODE_TORQUE

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """HeartbeatController of the flexlink node id and every CANSimple id of this ODrive's axis."""
        own = {"can_id": cansimple.arbitration_id(self.odrive_node_id, 0), "can_mask": cansimple.NODE_ID_MASK,
               "extended": False}
        return [*receive_filters(("HeartbeatController",), self.node_id), own]

    def on_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """CANSimple frames to this ODrive (each feeds the watchdog); the flexlink frames to the base node."""
        self._now_s = now_s
        request = cansimple.requested(self.odrive_node_id, frame)
        if request is not None:
            self._feed()
            self._answer_request(request, now_s)
            return []
        decoded = cansimple.decode(self.odrive_node_id, frame)
        if decoded is None:
            return super().on_frame(frame, now_s)
        self._feed()
        handler = self._HANDLERS.get(decoded.cmd)
        if handler is not None:
            handler(self, decoded.values)
        if decoded.cmd == cansimple.CMD_SET_INPUT_TORQUE:
            self._on_torque(now_s)
        return []

    def _answer_request(self, cmd: int, now_s: float) -> None:
        """An RTR request, answered with the next status frames as the firmware answers it: Get_Version,
        Get_Encoder_Estimates, Get_Error (active errors, the error that disarmed), Get_Torques (target = the
        torque commanded, estimate = the actuator's). The electrical ones (Get_Iq, Get_Temperature,
        Get_Bus_Voltage_Current) have no model here and stay unanswered."""
        node = self.odrive_node_id
        answers = {
            cansimple.CMD_GET_VERSION: lambda: cansimple.version(node, FIRMWARE_VERSION, timestamp_s=now_s),
            cansimple.CMD_GET_ENCODER_ESTIMATES: lambda: cansimple.encoder_estimates(
                node, self.pos_estimate_rev, self.vel_estimate_rev_s, now_s),
            cansimple.CMD_GET_ERROR: lambda: cansimple.get_error(node, self.axis_error, self.disarm_reason, now_s),
            cansimple.CMD_GET_TORQUES: lambda: cansimple.torques(node, self.command_nm, self.plant.applied_torque_nm,
                                                                 now_s),
        }
        if cmd in answers:
            self.pending.append(answers[cmd]())

    def _feed(self) -> None:
        """Every frame addressed to the axis feeds its watchdog (``can_simple.cpp``: ``watchdog_feed()``)."""
        if not self.tripped:
            self._last_valid_s = self.time_s

    # -- the CANSimple commands -----------------------------------------------------------------
    def _set_controller_mode(self, values: tuple) -> None:
        self.control_mode, self.input_mode = int(values[0]), int(values[1])
        if self.control_mode == cansimple.CONTROL_MODE_POSITION:  # the firmware's control_mode_updated()
            self.pos_setpoint_rev = self.input_pos_rev = self.pos_estimate_rev

    def _set_input_pos(self, values: tuple) -> None:
        self.input_pos_rev = float(values[0])
        self.input_vel_rev_s, self.input_torque_nm = values[1] * 0.001, values[2] * 0.001

    def _set_input_vel(self, values: tuple) -> None:
        self.input_vel_rev_s, self.input_torque_nm = float(values[0]), float(values[1])

    def _set_input_torque(self, values: tuple) -> None:
        self.input_torque_nm = float32(float(values[0]))

    def _set_limits(self, values: tuple) -> None:
        self.config.vel_limit = float(values[0])

    def _set_vel_gains(self, values: tuple) -> None:
        self.config.vel_gain, self.config.vel_integrator_gain = float(values[0]), float(values[1])

    def _set_absolute_position(self, values: tuple) -> None:
        self.pos_offset_rev += float(values[0]) - self.pos_estimate_rev
        self.pos_estimate_rev = float(values[0])

    def _clear_errors(self, values: tuple) -> None:
        """Every error cleared, the watchdog re-armed (the firmware's ``odrv.clear_errors()``)."""
        self.axis_error = self.disarm_reason = cansimple.AXIS_ERROR_NONE
        self.procedure_result = cansimple.PROCEDURE_RESULT_SUCCESS
        if self.tripped:
            self.tripped = False
            self._last_valid_s = self.time_s

    def _estop(self, values: tuple) -> None:
        self._disarm(cansimple.AXIS_ERROR_ESTOP_REQUESTED)

    def _set_axis_state(self, values: tuple) -> None:
        state = int(values[0])
        if state == cansimple.AXIS_STATE_CLOSED_LOOP:
            if self.axis_error != cansimple.AXIS_ERROR_NONE or self.tripped:
                self._idle(cansimple.PROCEDURE_RESULT_DISARMED)
            elif not self.closed_loop:
                self.safe_stop.end(self.time_s)  # re-armed: the torque-off of a disarm (if any) ends
                self.axis_state = state
                self.procedure_result = cansimple.PROCEDURE_RESULT_SUCCESS
                self.vel_setpoint_rev_s = self.torque_setpoint_nm = self.vel_integrator_nm = 0.0
                self.pos_setpoint_rev = self.input_pos_rev = self.pos_estimate_rev
                self._last_valid_s = self.time_s  # the firmware feeds the watchdog on entering closed loop
        elif state == cansimple.AXIS_STATE_IDLE:
            self._idle(cansimple.PROCEDURE_RESULT_SUCCESS)
        else:
            self._idle(cansimple.PROCEDURE_RESULT_INVALID_STATE)

    _HANDLERS = {cansimple.CMD_SET_CONTROLLER_MODE: _set_controller_mode, cansimple.CMD_SET_INPUT_POS: _set_input_pos,
                 cansimple.CMD_SET_INPUT_VEL: _set_input_vel, cansimple.CMD_SET_INPUT_TORQUE: _set_input_torque,
                 cansimple.CMD_SET_LIMITS: _set_limits, cansimple.CMD_SET_VEL_GAINS: _set_vel_gains,
                 cansimple.CMD_SET_ABSOLUTE_POSITION: _set_absolute_position, cansimple.CMD_CLEAR_ERRORS: _clear_errors,
                 cansimple.CMD_ESTOP: _estop, cansimple.CMD_SET_AXIS_STATE: _set_axis_state}

    def _idle(self, result: int) -> None:
        self.axis_state = cansimple.AXIS_STATE_IDLE
        self.procedure_result = result
        self.command_q15, self.command_nm = 0, 0.0

    def _disarm(self, error: int) -> None:
        """An error: the axis disarms to IDLE (zero torque) and says so with a Heartbeat at once."""
        was_armed = self.closed_loop
        self.axis_error |= error
        self.disarm_reason = error if was_armed else self.disarm_reason
        self._idle(cansimple.PROCEDURE_RESULT_DISARMED if was_armed else self.procedure_result)
        if was_armed:
            self.request_stop("drive", StopFunction.STO)
        self.pending.append(self._odrive_heartbeat(self._now_s))

    def _on_torque(self, now_s: float) -> None:
        """A Set_Input_Torque in torque control answers the current sample (the torque is computed at its end)."""
        if not self.closed_loop or self.tripped:
            self.torque_ignored += 1
            return
        if self.in_sample and self.awaiting_torque:
            self._answer_s = now_s
            self.accept_answer(0, 0.0, now_s)

    # -- the controller (controller.cpp ``Controller::update``, once per plant period) ------------
    def _control_torque_nm(self) -> float | None:
        """The torque of this period [N*m]; None when the axis has to disarm (mode it does not run, overspeed)."""
        c, period_s, limit = self.config, self.plant.config.period_s, self.torque_limit_nm
        if self.control_mode not in _RUN_CONTROL_MODES or self.input_mode not in _RUN_INPUT_MODES:
            self._disarm(cansimple.AXIS_ERROR_BAD_CONFIG)
            return None
        if self.input_mode == cansimple.INPUT_MODE_PASSTHROUGH:
            self.pos_setpoint_rev, self.vel_setpoint_rev_s = self.input_pos_rev, self.input_vel_rev_s
            self.torque_setpoint_nm = self.input_torque_nm
        elif self.input_mode == cansimple.INPUT_MODE_VEL_RAMP:
            step = _clamp(self.input_vel_rev_s - self.vel_setpoint_rev_s, period_s * c.vel_ramp_rate)
            self.vel_setpoint_rev_s += step
            self.torque_setpoint_nm = 0.0  # step / period * inertia, with the firmware's default inertia 0
        elif self.input_mode == cansimple.INPUT_MODE_TORQUE_RAMP:
            self.torque_setpoint_nm += _clamp(self.input_torque_nm - self.torque_setpoint_nm,
                                              period_s * c.torque_ramp_rate)
        self.vel_setpoint_rev_s = _clamp(self.vel_setpoint_rev_s, c.vel_limit)
        self.torque_setpoint_nm = _clamp(self.torque_setpoint_nm, limit)
        vel_des = self.vel_setpoint_rev_s
        if self.control_mode == cansimple.CONTROL_MODE_POSITION:
            vel_des += c.pos_gain * (self.pos_setpoint_rev - self.pos_estimate_rev)
        vel_des = _clamp(vel_des, c.vel_limit)
        vel = self.vel_estimate_rev_s
        if abs(vel) > OVERSPEED_TOLERANCE * c.vel_limit:
            self._disarm(cansimple.AXIS_ERROR_VELOCITY_LIMIT_VIOLATION)
            return None
        torque = self.torque_setpoint_nm
        v_err = vel_des - vel
        if self.control_mode != cansimple.CONTROL_MODE_TORQUE:
            torque += c.vel_gain * v_err + self.vel_integrator_nm
        elif c.enable_torque_mode_vel_limit:
            torque = min(max(torque, (-c.vel_limit - vel) * c.vel_gain), (c.vel_limit - vel) * c.vel_gain)
        limited = abs(torque) > limit
        torque = _clamp(torque, limit)
        if self.control_mode == cansimple.CONTROL_MODE_TORQUE:
            self.vel_integrator_nm = 0.0
        elif limited:
            self.vel_integrator_nm *= INTEGRATOR_DECAY
        else:
            self.vel_integrator_nm += c.vel_integrator_gain * period_s * v_err
        return torque

    def _q15(self, torque_nm: float) -> int:
        return max(-Q15_ONE, min(Q15_ONE - 1, round(torque_nm / self.plant.config.torque_limit_nm * Q15_ONE)))

    # -- the sample --------------------------------------------------------------------------------
    def begin_sample(self, now_s: float, lateness_s: float | None = None) -> list[can.Message]:
        """A drive fault due at this plant time first, then the base node's sample."""
        self._now_s = now_s
        frames = []
        if self.drive_fault_at_s is not None and self.time_s >= self.drive_fault_at_s - 1e-9 and self.closed_loop:
            self.axis_error |= cansimple.AXIS_ERROR_DRV_FAULT
            self.disarm_reason = cansimple.AXIS_ERROR_DRV_FAULT
            self._idle(cansimple.PROCEDURE_RESULT_DISARMED)
            self.request_stop("drive", StopFunction.STO)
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
        self.vel_estimate_rev_s = float32((counts - previous) / cpr / self.plant.config.period_s)
        self.pos_estimate_rev = float32(counts / cpr + self.pos_offset_rev)
        estimates = cansimple.encoder_estimates(self.odrive_node_id, self.pos_estimate_rev, self.vel_estimate_rev_s,
                                                now_s)
        strain = (*sample.strain_adc, 0)[:2]
        gauge = self.encoder.encode("GaugeFrame", {
            "sync_counter": self.estimates_sent % SYNC_COUNTER_MODULUS, "strain_adc_0": strain[0],
            "strain_adc_1": strain[1], "strain_fault": 0}, timestamp_s=now_s)
        self.estimates_sent += 1
        return [estimates, gauge]

    def end_sample(self) -> list[can.Message]:
        """The controller's torque of the period, then the base node's end; the watchdog runs only in closed loop
        (an idle ODrive needs no input)."""
        torque = self._control_torque_nm() if self.closed_loop and not self.tripped else None
        if torque is not None:
            if self.answered:
                self.accept_answer(self._q15(torque), torque, self._answer_s)
            else:
                self.command_q15, self.command_nm = self._q15(torque), torque
        elif not self.closed_loop and not self.tripped:
            self._last_valid_s = self.time_s
        return [*self._take_pending(), *super().end_sample()]

    def on_watchdog_trip(self) -> None:
        """The ODrive's own reaction: WATCHDOG_TIMER_EXPIRED, IDLE (the Heartbeat follows with the status frames)."""
        self.axis_error |= cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
        self.disarm_reason = cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
        self._idle(cansimple.PROCEDURE_RESULT_DISARMED)

    def summary(self) -> dict[str, object]:
        """The base node's summary and the axis' own state and counters (``drive``)."""
        return {**super().summary(), "drive": {
            "axis_state": self.axis_state, "axis_error": self.axis_error, "disarm_reason": self.disarm_reason,
            "procedure_result": self.procedure_result, "control_mode": self.control_mode,
            "input_mode": self.input_mode, "torque_ignored": self.torque_ignored}}

    def status_frames(self, now_s: float) -> list[can.Message]:
        """HeartbeatPlant, the ODrive's Heartbeat and any RTR answers due."""
        answers = self._take_pending()
        return [*super().status_frames(now_s), self._odrive_heartbeat(now_s), *answers]

    def _take_pending(self) -> list[can.Message]:
        answers, self.pending = self.pending, []
        return answers

    def _odrive_heartbeat(self, now_s: float) -> can.Message:
        return cansimple.heartbeat(self.odrive_node_id, self.axis_error, self.axis_state, now_s, self.procedure_result)


def _clamp(value: float, bound: float) -> float:
    return max(-bound, min(bound, value))
