"""ODrive CANSimple, firmware 0.6.x layout: the frames the ``odrive`` profile exchanges.

11-bit id = ``node_id << 5 | cmd``; little-endian payloads; the layout of ODrive's own
``odrive-cansimple-0.6.10.dbc`` (``tests/nodes/test_cansimple.py`` checks every frame built
here against that DBC, as shipped in the ``odrive-can`` package):

| cmd | message | direction | payload |
|---|---|---|---|
| 0x00 | Get_Version | ODrive -> (on an RTR request) | Protocol_Version u8 @0, Hw major/minor/variant u8 @8/16/24, Fw major/minor/revision/unreleased u8 @32/40/48/56 |
| 0x01 | Heartbeat | ODrive -> | Axis_Error u32 @0, Axis_State u8 @32, Procedure_Result u8 @40, Trajectory_Done bit @48 |
| 0x02 | Estop | -> ODrive | (no payload) |
| 0x03 | Get_Error | ODrive -> (on an RTR request) | Active_Errors u32 @0, Disarm_Reason u32 @32 |
| 0x07 | Set_Axis_State | -> ODrive | Axis_Requested_State u32 @0 (1 IDLE, 8 CLOSED_LOOP_CONTROL) |
| 0x09 | Get_Encoder_Estimates | ODrive -> (cyclic) | Pos_Estimate float32 @0 [rev], Vel_Estimate float32 @32 [rev/s] |
| 0x0B | Set_Controller_Mode | -> ODrive | Control_Mode u32 @0 (1 TORQUE, 2 VELOCITY, 3 POSITION), Input_Mode u32 @32 (1 PASSTHROUGH, 2 VEL_RAMP, 6 TORQUE_RAMP) |
| 0x0C | Set_Input_Pos | -> ODrive | Input_Pos float32 @0 [rev], Vel_FF i16 @32 [0.001 rev/s], Torque_FF i16 @48 [0.001 N*m] |
| 0x0D | Set_Input_Vel | -> ODrive | Input_Vel float32 @0 [rev/s], Input_Torque_FF float32 @32 [N*m] |
| 0x0E | Set_Input_Torque | -> ODrive | Input_Torque float32 @0 [N*m] |
| 0x0F | Set_Limits | -> ODrive | Velocity_Limit float32 @0 [rev/s], Current_Limit float32 @32 [A] |
| 0x18 | Clear_Errors | -> ODrive | Identify u8 @0 (1 byte) |
| 0x19 | Set_Absolute_Position | -> ODrive | Position float32 @0 [rev] |
| 0x1B | Set_Vel_Gains | -> ODrive | Vel_Gain float32 @0 [N*m/(rev/s)], Vel_Integrator_Gain float32 @32 [N*m/rev] |
| 0x1C | Get_Torques | ODrive -> (on an RTR request) | Torque_Target float32 @0 [N*m], Torque_Estimate float32 @32 [N*m] |

Get_Encoder_Estimates is also answered on its RTR request.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import can

CMD_GET_VERSION = 0x00
CMD_HEARTBEAT = 0x01
CMD_ESTOP = 0x02
CMD_GET_ERROR = 0x03
CMD_SET_AXIS_STATE = 0x07
CMD_GET_ENCODER_ESTIMATES = 0x09
CMD_SET_CONTROLLER_MODE = 0x0B
CMD_SET_INPUT_POS = 0x0C
CMD_SET_INPUT_VEL = 0x0D
CMD_SET_INPUT_TORQUE = 0x0E
CMD_SET_LIMITS = 0x0F
CMD_CLEAR_ERRORS = 0x18
CMD_SET_ABSOLUTE_POSITION = 0x19
CMD_SET_VEL_GAINS = 0x1B
CMD_GET_TORQUES = 0x1C

AXIS_STATE_UNDEFINED = 0
AXIS_STATE_IDLE = 1
AXIS_STATE_CLOSED_LOOP = 8
CONTROL_MODE_VOLTAGE = 0
CONTROL_MODE_TORQUE = 1
CONTROL_MODE_VELOCITY = 2
CONTROL_MODE_POSITION = 3
INPUT_MODE_INACTIVE = 0
INPUT_MODE_PASSTHROUGH = 1
INPUT_MODE_VEL_RAMP = 2
INPUT_MODE_TORQUE_RAMP = 6
AXIS_ERROR_NONE = 0
AXIS_ERROR_BAD_CONFIG = 0x10
AXIS_ERROR_DRV_FAULT = 0x20
AXIS_ERROR_VELOCITY_LIMIT_VIOLATION = 0x8000
AXIS_ERROR_WATCHDOG_TIMER_EXPIRED = 0x0100_0000
AXIS_ERROR_ESTOP_REQUESTED = 0x0200_0000
PROCEDURE_RESULT_SUCCESS = 0
PROCEDURE_RESULT_DISARMED = 3
PROCEDURE_RESULT_INVALID_STATE = 13
"""Procedure_Result values of the 0.6.10 DBC: the axis was disarmed by an error; a requested state it cannot enter."""
NODE_ID_MAX = 63
NODE_ID_MASK = 0x7E0
"""The id bits that carry the node id (``node_id << 5``)."""


def check_node_id(node_id: int) -> None:
    """``ValueError`` unless ``node_id`` is an ODrive node id 0..63."""
    if not isinstance(node_id, int) or isinstance(node_id, bool) or not 0 <= node_id <= NODE_ID_MAX:
        raise ValueError(f"odrive node_id = {node_id!r} is not allowed; allowed 0 <= node_id <= {NODE_ID_MAX}")


def arbitration_id(node_id: int, cmd: int) -> int:
    """``node_id << 5 | cmd``."""
    return (node_id << 5) | cmd


def split_id(can_id: int) -> tuple[int, int]:
    """(node_id, cmd) of an 11-bit CANSimple id."""
    return can_id >> 5, can_id & 0x1F


def frame(node_id: int, cmd: int, data: bytes, timestamp_s: float = 0.0) -> can.Message:
    """A standard-id data frame of ``cmd`` for ``node_id``."""
    return can.Message(arbitration_id=arbitration_id(node_id, cmd), data=data, is_extended_id=False,
                       timestamp=timestamp_s)


def version_request(node_id: int, timestamp_s: float = 0.0) -> can.Message:
    """The RTR frame that asks for Get_Version."""
    return can.Message(arbitration_id=arbitration_id(node_id, CMD_GET_VERSION), is_remote_frame=True, dlc=8,
                       is_extended_id=False, timestamp=timestamp_s)


def is_version_request(node_id: int, message: can.Message) -> bool:
    """True for the Get_Version RTR of ``node_id``."""
    return requested(node_id, message) == CMD_GET_VERSION


def requested(node_id: int, message: can.Message) -> int | None:
    """The command an RTR request of ``node_id`` asks for (None: not such a request)."""
    if not message.is_remote_frame or message.is_extended_id:
        return None
    node, cmd = split_id(message.arbitration_id)
    return cmd if node == node_id else None


def version(node_id: int, firmware: tuple[int, int, int], hardware: tuple[int, int, int] = (4, 4, 58),
            protocol: int = 2, timestamp_s: float = 0.0) -> can.Message:
    """Get_Version: protocol, hardware (major, minor, variant), firmware (major, minor, revision), released."""
    return frame(node_id, CMD_GET_VERSION, struct.pack("<8B", protocol, *hardware, *firmware, 0), timestamp_s)


def heartbeat(node_id: int, axis_error: int, axis_state: int, timestamp_s: float = 0.0,
              procedure_result: int = PROCEDURE_RESULT_SUCCESS) -> can.Message:
    """Heartbeat: axis error, axis state, procedure result (trajectory done 0)."""
    return frame(node_id, CMD_HEARTBEAT, struct.pack("<IBBBx", axis_error, axis_state, procedure_result, 0),
                 timestamp_s)


def get_error(node_id: int, active_errors: int, disarm_reason: int, timestamp_s: float = 0.0) -> can.Message:
    """Get_Error: the active errors and the error that disarmed the axis last."""
    return frame(node_id, CMD_GET_ERROR, struct.pack("<II", active_errors, disarm_reason), timestamp_s)


def torques(node_id: int, target_nm: float, estimate_nm: float, timestamp_s: float = 0.0) -> can.Message:
    """Get_Torques: torque target and estimate [N*m], float32."""
    return frame(node_id, CMD_GET_TORQUES, struct.pack("<ff", target_nm, estimate_nm), timestamp_s)


def encoder_estimates(node_id: int, pos_rev: float, vel_rev_s: float, timestamp_s: float = 0.0) -> can.Message:
    """Get_Encoder_Estimates: position [rev] and velocity [rev/s] as float32."""
    return frame(node_id, CMD_GET_ENCODER_ESTIMATES, struct.pack("<ff", pos_rev, vel_rev_s), timestamp_s)


def set_axis_state(node_id: int, state: int, timestamp_s: float = 0.0) -> can.Message:
    """Set_Axis_State (8 closed loop, 1 idle)."""
    return frame(node_id, CMD_SET_AXIS_STATE, struct.pack("<Ixxxx", state), timestamp_s)


def set_controller_mode(node_id: int, control_mode: int = CONTROL_MODE_TORQUE,
                        input_mode: int = INPUT_MODE_PASSTHROUGH, timestamp_s: float = 0.0) -> can.Message:
    """Set_Controller_Mode (torque control, passthrough by default)."""
    return frame(node_id, CMD_SET_CONTROLLER_MODE, struct.pack("<II", control_mode, input_mode), timestamp_s)


def set_input_torque(node_id: int, torque_nm: float, timestamp_s: float = 0.0) -> can.Message:
    """Set_Input_Torque: float32 N*m (4 reserved bytes, zero)."""
    return frame(node_id, CMD_SET_INPUT_TORQUE, struct.pack("<fxxxx", torque_nm), timestamp_s)


def clear_errors(node_id: int, timestamp_s: float = 0.0) -> can.Message:
    """Clear_Errors (Identify 0)."""
    return frame(node_id, CMD_CLEAR_ERRORS, bytes(1), timestamp_s)


def set_input_vel(node_id: int, vel_rev_s: float, torque_ff_nm: float = 0.0, timestamp_s: float = 0.0) -> can.Message:
    """Set_Input_Vel: velocity [rev/s] and torque feed-forward [N*m], float32."""
    return frame(node_id, CMD_SET_INPUT_VEL, struct.pack("<ff", vel_rev_s, torque_ff_nm), timestamp_s)


def estop(node_id: int, timestamp_s: float = 0.0) -> can.Message:
    """Estop (no payload)."""
    return frame(node_id, CMD_ESTOP, b"", timestamp_s)


@dataclass(frozen=True)
class Decoded:
    """A CANSimple frame of one node: its command and the values of its payload."""

    cmd: int
    values: tuple[int | float, ...]


_LAYOUTS = {
    CMD_GET_VERSION: ("<8B", 8),
    CMD_HEARTBEAT: ("<IBBB", 7),
    CMD_SET_AXIS_STATE: ("<I", 4),
    CMD_GET_ENCODER_ESTIMATES: ("<ff", 8),
    CMD_SET_CONTROLLER_MODE: ("<II", 8),
    CMD_SET_INPUT_TORQUE: ("<f", 4),
    CMD_CLEAR_ERRORS: ("<B", 1),
    CMD_ESTOP: ("<", 0),
    CMD_GET_ERROR: ("<II", 8),
    CMD_GET_TORQUES: ("<ff", 8),
    CMD_SET_INPUT_POS: ("<fhh", 8),
    CMD_SET_INPUT_VEL: ("<ff", 8),
    CMD_SET_LIMITS: ("<ff", 8),
    CMD_SET_ABSOLUTE_POSITION: ("<f", 4),
    CMD_SET_VEL_GAINS: ("<ff", 8),
}


def decode(node_id: int, message: can.Message) -> Decoded | None:
    """The command and values of a data frame of ``node_id`` in the table above, else None (never raises)."""
    if message.is_extended_id or message.is_remote_frame or message.is_error_frame:
        return None
    node, cmd = split_id(message.arbitration_id)
    layout = _LAYOUTS.get(cmd)
    if node != node_id or layout is None or len(message.data) < layout[1]:
        return None
    return Decoded(cmd, struct.unpack_from(layout[0], bytes(message.data)))
