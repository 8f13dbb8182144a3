"""The ``odrive`` profile, controller side: an ODrive (CANSimple 0.6.x) as the drive.

Enable: Set_Controller_Mode (TORQUE_CONTROL, PASSTHROUGH), then Set_Axis_State
CLOSED_LOOP_CONTROL. Each Get_Encoder_Estimates frame the ODrive streams (every
``encoder_msg_rate_ms``, set to the control period) is one feedback sample: position [rev, float32]
-> hub encoder counts ``round(pos_rev * counts_per_rev)`` (exact for |counts| < 2**23), its
trigger count = the number of such frames seen. The answer is one Set_Input_Torque [N*m, float32],
which the ODrive applies at once and which also feeds its watchdog. A Heartbeat with
``Axis_Error != 0``, or an axis that leaves CLOSED_LOOP_CONTROL after reaching it, is a drive
fault. Disable: Set_Input_Torque 0, Set_Axis_State IDLE. The strain comes from the gauge node
(``hil.nodes.drives.gauge_node``).
"""

from __future__ import annotations

import can

from hil.nodes.drives import cansimple
from hil.nodes.drives.gauge_node import DriveSample, GaugedDriveLink

TRIGGER_MODULUS = 1 << 16


class ODriveLink(GaugedDriveLink):
    """Controller side of one ODrive axis (see the module docstring)."""

    profile = "odrive"

    def __init__(self, node_id: int, counts_per_rev: int) -> None:
        super().__init__()
        cansimple.check_node_id(node_id)
        if not isinstance(counts_per_rev, int) or not 1 <= counts_per_rev <= 1 << 24:
            raise ValueError(f"counts_per_rev = {counts_per_rev!r} is not allowed; allowed 1 <= counts_per_rev <= 2**24")
        self.node_id = node_id
        self.counts_per_rev = counts_per_rev
        self.axis_error = cansimple.AXIS_ERROR_NONE
        self.axis_state: int | None = None
        self.estimates = 0
        self._enabled = False
        self._reached_closed_loop = False
        self._fault: str | None = None

    def owns_drive(self, frame: can.Message) -> bool:
        """Every standard frame whose id is ``node_id << 5 | cmd``."""
        return not frame.is_extended_id and cansimple.split_id(frame.arbitration_id)[0] == self.node_id

    def drive_filters(self) -> list[dict[str, int | bool]]:
        """One filter: the 32 command ids ``node_id << 5 | cmd`` of this axis."""
        return [{"can_id": cansimple.arbitration_id(self.node_id, 0), "can_mask": cansimple.NODE_ID_MASK,
                 "extended": False}]

    def on_drive_frame(self, frame: can.Message, now_s: float) -> DriveSample | None:
        """Heartbeat -> state and fault; Get_Encoder_Estimates -> a ``DriveSample``."""
        decoded = cansimple.decode(self.node_id, frame)
        if decoded is None:
            return None
        if decoded.cmd == cansimple.CMD_HEARTBEAT:
            self._on_heartbeat(int(decoded.values[0]), int(decoded.values[1]))
            return None
        if decoded.cmd == cansimple.CMD_GET_ENCODER_ESTIMATES:
            counts = round(float(decoded.values[0]) * self.counts_per_rev)
            sample = DriveSample(counts, self.estimates % TRIGGER_MODULUS)
            self.estimates += 1
            return sample
        return None

    def _on_heartbeat(self, axis_error: int, axis_state: int) -> None:
        self.axis_error, self.axis_state = axis_error, axis_state
        if not self._enabled or self._fault is not None:
            return
        if axis_state == cansimple.AXIS_STATE_CLOSED_LOOP:
            self._reached_closed_loop = True
        if axis_error != cansimple.AXIS_ERROR_NONE:
            self._fault = f"axis_error 0x{axis_error:08X}"
        elif self._reached_closed_loop and axis_state != cansimple.AXIS_STATE_CLOSED_LOOP:
            self._fault = f"axis left closed loop (state {axis_state})"

    def enable_frames(self, now_s: float) -> list[can.Message]:
        """Clear errors, torque control + passthrough, closed loop."""
        self._enabled, self._reached_closed_loop, self._fault = True, False, None
        return [cansimple.clear_errors(self.node_id, now_s),
                cansimple.set_controller_mode(self.node_id, timestamp_s=now_s),
                cansimple.set_axis_state(self.node_id, cansimple.AXIS_STATE_CLOSED_LOOP, now_s)]

    def disable_frames(self, now_s: float) -> list[can.Message]:
        """Zero torque, then IDLE."""
        self._enabled = False
        return [cansimple.set_input_torque(self.node_id, 0.0, now_s),
                cansimple.set_axis_state(self.node_id, cansimple.AXIS_STATE_IDLE, now_s)]

    def torque_frames(self, torque_nm: float, now_s: float) -> list[can.Message]:
        """One Set_Input_Torque."""
        return [cansimple.set_input_torque(self.node_id, torque_nm, now_s)]

    def poll(self, now_s: float) -> list[can.Message]:
        """Nothing: the ODrive streams its estimates and heartbeat on its own."""
        return []

    @property
    def heard(self) -> bool:
        """True once a Heartbeat of this axis arrived."""
        return self.axis_state is not None

    @property
    def fault(self) -> str | None:
        """The fault the ODrive reported since the last enable."""
        return self._fault
