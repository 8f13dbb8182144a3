"""The ``odrive`` profile, controller side: an ODrive (CANSimple 0.6.x) as the drive.

Enable: Clear_Errors, Set_Controller_Mode (TORQUE_CONTROL, PASSTHROUGH), then Set_Axis_State
CLOSED_LOOP_CONTROL. An axis error still reported by a Heartbeat more than ``ENABLE_TIMEOUT_S``
after the Clear_Errors, or an axis not in closed loop by then, is a drive fault whose one line says
which (an error that persists: the ODrive latched it and wants its cause fixed or a reboot).

Each Get_Encoder_Estimates frame the ODrive streams (every ``encoder_msg_rate_ms``, set to the
control period) is one feedback sample: position [motor rev, float32] -> hub encoder counts
``round(pos_rev / N * counts_per_rev)`` (``Gear``, N motor revolutions per hub revolution), its
trigger count = the number of such frames seen, re-based on the gauge node's count at the first pair
(``AligningPairing``: an ODrive streams from power-up and its gauge node counts from there, so the
count a master sees first is arbitrary; a later run of the master pairs the same way). The answer is
one Set_Input_Torque [N*m, float32, motor side: ``Gear.drive_torque_nm``], which the ODrive applies at
once and which also feeds its watchdog. A Heartbeat with ``Axis_Error != 0``, or an axis that leaves
CLOSED_LOOP_CONTROL after reaching it, is a drive fault.

Disable is a controlled stop with what an ODrive offers: Set_Input_Torque 0, Set_Controller_Mode
VELOCITY_CONTROL (passthrough) and Set_Input_Vel 0 (the ODrive's own velocity loop brakes the motor
within its own current limit; one Set_Input_Vel 0 per feedback sample feeds its watchdog), until the
hub rate from Vel_Estimate stays below ``STANDSTILL_RAD_S`` for ``STANDSTILL_SAMPLES`` samples or
``STOP_TIMEOUT_S`` passed; then Set_Axis_State IDLE (``stopped``). An axis that never reached closed
loop goes to IDLE at once. The strain comes from the gauge node (``hil.nodes.drives.gauge_node``).
"""

from __future__ import annotations

import math

import can

from hil.can.contract import SYNC_COUNTER_MODULUS
from hil.nodes.drives import cansimple
from hil.nodes.drives.base import LinkStats, Gear
from hil.nodes.drives.gauge_node import DriveSample, GaugedDriveLink, GaugePairing, GaugeSample

TRIGGER_MODULUS = 1 << 16
ENABLE_TIMEOUT_S = 0.5
"""How long after Clear_Errors an axis error may still be reported, and the axis may take to reach closed loop [s]."""
STOP_TIMEOUT_S = 1.0
"""The longest controlled stop before IDLE [s]."""
STANDSTILL_RAD_S = 0.02
"""Hub rate [rad/s] below which the hub counts as standing still."""
STANDSTILL_SAMPLES = 3
AXIS_ERROR_NAMES = {name.removeprefix("AXIS_ERROR_"): getattr(cansimple, name) for name in dir(cansimple)
                    if name.startswith("AXIS_ERROR_") and name != "AXIS_ERROR_NONE"}
"""The Axis_Error bits the profile knows by name (ODrive 0.6's ``ODriveError``)."""


def axis_error_text(axis_error: int) -> str:
    """``0x01000000 (WATCHDOG_TIMER_EXPIRED)``: the code and the names of its known bits."""
    names = [name for name, bit in sorted(AXIS_ERROR_NAMES.items(), key=lambda kv: kv[1]) if axis_error & bit]
    return f"0x{axis_error:08X}" + (f" ({', '.join(names)})" if names else "")


class AligningPairing(GaugePairing):
    """``GaugePairing`` whose drive trigger count is re-based on the gauge node's at the first pair.

    Until aligned, a GaugeFrame that arrives while a drive sample waits is that sample's partner (the gauge
    node triggers on the drive's frame, so its frame follows it): the link's count is shifted to the
    gauge's ``sync_counter``; a GaugeFrame waiting when a drive sample arrives is an older trigger's and is
    dropped uncounted. ``unaligned()`` starts over (an enable, the host's reset).
    """

    def __init__(self, stats: LinkStats, link: ODriveLink) -> None:
        super().__init__(stats)
        self.link = link
        self.aligned = False

    def unaligned(self) -> None:
        """Align again at the next pair."""
        self.aligned, self.drive, self.gauge = False, None, None

    def add_drive(self, sample: DriveSample) -> tuple[DriveSample, GaugeSample] | None:
        if not self.aligned:
            self.gauge = None
        return super().add_drive(sample)

    def add_gauge(self, sample: GaugeSample) -> tuple[DriveSample, GaugeSample] | None:
        if not self.aligned and self.drive is not None:
            offset = (sample.sync_counter - self.drive.trigger_count) % SYNC_COUNTER_MODULUS
            self.link.estimates += offset
            self.drive = DriveSample(self.drive.encoder_counts, (self.drive.trigger_count + offset) % TRIGGER_MODULUS)
            self.aligned = True
        return super().add_gauge(sample)


class ODriveLink(GaugedDriveLink):
    """Controller side of one ODrive axis (see the module docstring)."""

    profile = "odrive"

    def __init__(self, node_id: int, counts_per_rev: int, gear: Gear = Gear()) -> None:
        super().__init__()
        cansimple.check_node_id(node_id)
        if not isinstance(counts_per_rev, int) or not 1 <= counts_per_rev <= 1 << 24:
            raise ValueError(f"counts_per_rev = {counts_per_rev!r} is not allowed; allowed 1 <= counts_per_rev <= 2**24")
        self.node_id = node_id
        self.counts_per_rev = counts_per_rev
        self.gear = gear
        self.pairing = AligningPairing(self.stats, self)
        self.axis_error = cansimple.AXIS_ERROR_NONE
        self.axis_state: int | None = None
        self.estimates = 0
        self.hub_rate_rad_s = 0.0
        """The hub rate of the last Get_Encoder_Estimates [rad/s] (Vel_Estimate / N)."""
        self._enabled = False
        self._enable_s: float | None = None
        self._reached_closed_loop = False
        self._fault: str | None = None
        self._stop_start_s: float | None = None
        self._still = 0
        self._stop_detail: str | None = None

    def owns_drive(self, frame: can.Message) -> bool:
        """Every standard frame whose id is ``node_id << 5 | cmd``."""
        return not frame.is_extended_id and cansimple.split_id(frame.arbitration_id)[0] == self.node_id

    def drive_filters(self) -> list[dict[str, int | bool]]:
        """One filter: the 32 command ids ``node_id << 5 | cmd`` of this axis."""
        return [{"can_id": cansimple.arbitration_id(self.node_id, 0), "can_mask": cansimple.NODE_ID_MASK,
                 "extended": False}]

    def on_drive_frame(self, frame: can.Message, now_s: float) -> DriveSample | None:
        """Heartbeat -> state and fault; Get_Encoder_Estimates -> a ``DriveSample`` (and the stop's standstill)."""
        decoded = cansimple.decode(self.node_id, frame)
        if decoded is None:
            return None
        if decoded.cmd == cansimple.CMD_HEARTBEAT:
            self._on_heartbeat(int(decoded.values[0]), int(decoded.values[1]), now_s)
            return None
        if decoded.cmd == cansimple.CMD_GET_ENCODER_ESTIMATES:
            pos_rev, vel_rev_s = float(decoded.values[0]), float(decoded.values[1])
            self.hub_rate_rad_s = self.gear.hub_of_motor(vel_rev_s) * 2.0 * math.pi
            if self._stop_start_s is not None:
                self._still = self._still + 1 if abs(self.hub_rate_rad_s) < STANDSTILL_RAD_S else 0
            counts = round(self.gear.hub_of_motor(pos_rev) * self.counts_per_rev)
            sample = DriveSample(counts, self.estimates % TRIGGER_MODULUS)
            self.estimates += 1
            return sample
        return None

    def _on_heartbeat(self, axis_error: int, axis_state: int, now_s: float) -> None:
        self.axis_error, self.axis_state = axis_error, axis_state
        if not self._enabled or self._fault is not None:
            return
        if axis_state == cansimple.AXIS_STATE_CLOSED_LOOP and axis_error == cansimple.AXIS_ERROR_NONE:
            self._reached_closed_loop = True
        if self._reached_closed_loop:
            if axis_error != cansimple.AXIS_ERROR_NONE:
                self._fault = f"axis_error 0x{axis_error:08X}"
            elif axis_state != cansimple.AXIS_STATE_CLOSED_LOOP:
                self._fault = f"axis left closed loop (state {axis_state})"
        else:
            self._check_enable(now_s)

    def _check_enable(self, now_s: float) -> None:
        """Before closed loop: an error that outlives the Clear_Errors, or no closed loop, in ``ENABLE_TIMEOUT_S``."""
        if self._enable_s is None or now_s - self._enable_s <= ENABLE_TIMEOUT_S:
            return
        if self.axis_error != cansimple.AXIS_ERROR_NONE:
            self._fault = (f"axis_error {axis_error_text(self.axis_error)} persists {ENABLE_TIMEOUT_S:g} s after "
                           "Clear_Errors (the ODrive latched it: fix its cause or reboot the ODrive)")
        else:
            self._fault = (f"axis not in closed loop {ENABLE_TIMEOUT_S:g} s after the request (state "
                           f"{self.axis_state}; check the ODrive's calibration and configuration)")

    def reset(self) -> None:
        """The host's reset: pair afresh."""
        self.pairing.unaligned()

    def enable_frames(self, now_s: float) -> list[can.Message]:
        """Clear errors, torque control + passthrough, closed loop."""
        self._enabled, self._reached_closed_loop, self._fault, self._enable_s = True, False, None, now_s
        self._stop_start_s = None
        self.pairing.unaligned()
        return [cansimple.clear_errors(self.node_id, now_s),
                cansimple.set_controller_mode(self.node_id, timestamp_s=now_s),
                cansimple.set_axis_state(self.node_id, cansimple.AXIS_STATE_CLOSED_LOOP, now_s)]

    def disable_frames(self, now_s: float) -> list[can.Message]:
        """The controlled stop (module docstring): zero torque, velocity control, velocity 0; IDLE at once
        when the axis never reached closed loop. Nothing while a stop runs."""
        if self._stop_start_s is not None:
            return []
        was_enabled, self._enabled = self._enabled, False
        if not (was_enabled and self._reached_closed_loop and self._fault is None):
            return [cansimple.set_input_torque(self.node_id, 0.0, now_s),
                    cansimple.set_axis_state(self.node_id, cansimple.AXIS_STATE_IDLE, now_s)]
        self._stop_start_s, self._still, self._stop_detail = now_s, 0, None
        return [cansimple.set_input_torque(self.node_id, 0.0, now_s),
                cansimple.set_controller_mode(self.node_id, cansimple.CONTROL_MODE_VELOCITY, timestamp_s=now_s),
                cansimple.set_input_vel(self.node_id, 0.0, 0.0, now_s)]

    def torque_frames(self, torque_nm: float, now_s: float) -> list[can.Message]:
        """One Set_Input_Torque of the drive torque; during the stop one Set_Input_Vel 0 instead."""
        if self._stop_start_s is not None:
            return [cansimple.set_input_vel(self.node_id, 0.0, 0.0, now_s)]
        return [cansimple.set_input_torque(self.node_id, self.gear.drive_torque_nm(torque_nm), now_s)]

    def poll(self, now_s: float) -> list[can.Message]:
        """The end of the controlled stop (IDLE); the ODrive streams the rest on its own."""
        if self._stop_start_s is None:
            return []
        elapsed_s = now_s - self._stop_start_s
        if self._still >= STANDSTILL_SAMPLES:
            self._stop_detail = (f"standstill (|hub rate| < {STANDSTILL_RAD_S:g} rad/s) after {elapsed_s:.3f} s, "
                                 "then IDLE")
        elif elapsed_s >= STOP_TIMEOUT_S or self._fault is not None or self.axis_error != cansimple.AXIS_ERROR_NONE:
            self._stop_detail = (f"no standstill within {elapsed_s:.3f} s (hub rate {self.hub_rate_rad_s:.3f} rad/s, "
                                 f"axis_error 0x{self.axis_error:08X}), IDLE")
        else:
            return []
        self._stop_start_s = None
        return [cansimple.set_axis_state(self.node_id, cansimple.AXIS_STATE_IDLE, now_s)]

    @property
    def stopped(self) -> bool:
        """False while the controlled stop runs."""
        return self._stop_start_s is None

    @property
    def stop_detail(self) -> str | None:
        """How the last controlled stop ended."""
        return self._stop_detail

    @property
    def heard(self) -> bool:
        """True once a Heartbeat of this axis arrived."""
        return self.axis_state is not None

    @property
    def fault(self) -> str | None:
        """The fault the ODrive reported since the last enable."""
        return self._fault
