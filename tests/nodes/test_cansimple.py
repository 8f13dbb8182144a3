"""Our CANSimple frames against ODrive's own 0.6.10 DBC as shipped in the odrive-can package."""

from __future__ import annotations

import struct

import pytest

from hil.nodes.drives import cansimple

odrive_can_utils = pytest.importorskip("odrive_can.utils")
DBC = odrive_can_utils.get_dbc("odrive-cansimple-0.6.10")
NODE = 3


def _decode(frame):
    message = DBC.get_message_by_frame_id(frame.arbitration_id & 0x1F)  # the DBC lists node 0
    assert message.length == len(frame.data)
    return message.name.split("_", 1)[1], message.decode(bytes(frame.data), decode_choices=False)


def test_ids_are_node_shifted_by_five_bits() -> None:
    assert cansimple.set_input_torque(NODE, 0.0).arbitration_id == (NODE << 5) | 0x0E == 0x6E
    assert cansimple.split_id(0x6E) == (NODE, 0x0E)


@pytest.mark.parametrize("frame, name, values", [
    (cansimple.heartbeat(NODE, 0x0100_0000, 8), "Heartbeat", {"Axis_Error": 0x0100_0000, "Axis_State": 8}),
    (cansimple.encoder_estimates(NODE, 1.25, -3.5), "Get_Encoder_Estimates", {"Pos_Estimate": 1.25, "Vel_Estimate": -3.5}),
    (cansimple.set_axis_state(NODE, 8), "Set_Axis_State", {"Axis_Requested_State": 8}),
    (cansimple.set_controller_mode(NODE), "Set_Controller_Mode", {"Control_Mode": 1, "Input_Mode": 1}),
    (cansimple.set_input_torque(NODE, -0.75), "Set_Input_Torque", {"Input_Torque": -0.75}),
    (cansimple.clear_errors(NODE), "Clear_Errors", {"Identify": 0}),
    (cansimple.heartbeat(NODE, 0, 1, procedure_result=cansimple.PROCEDURE_RESULT_INVALID_STATE), "Heartbeat",
     {"Procedure_Result": 13}),
    (cansimple.set_input_vel(NODE, -1.5, 0.25), "Set_Input_Vel", {"Input_Vel": -1.5, "Input_Torque_FF": 0.25}),
    (cansimple.estop(NODE), "Estop", {}),
    (cansimple.get_error(NODE, 0x0100_0020, 0x20), "Get_Error", {"Active_Errors": 0x0100_0020, "Disarm_Reason": 0x20}),
    (cansimple.torques(NODE, 0.5, -0.25), "Get_Torques", {"Torque_Target": 0.5, "Torque_Estimate": -0.25}),
])
def test_every_frame_decodes_with_odrives_dbc(frame, name, values) -> None:
    decoded_name, decoded = _decode(frame)
    assert decoded_name == name
    assert {k: decoded[k] for k in values} == values
    ours = cansimple.decode(NODE, frame)
    assert ours is not None and ours.cmd == frame.arbitration_id & 0x1F


def test_odrives_dbc_encoding_decodes_with_ours() -> None:
    message = DBC.get_message_by_name("Axis0_Set_Input_Torque")
    data = message.encode({"Input_Torque": 0.123})
    frame = cansimple.frame(NODE, message.frame_id, data)
    assert cansimple.decode(NODE, frame).values[0] == pytest.approx(struct.unpack("<f", struct.pack("<f", 0.123))[0])


def test_foreign_and_short_frames_are_not_decoded() -> None:
    assert cansimple.decode(NODE + 1, cansimple.set_input_torque(NODE, 1.0)) is None
    short = cansimple.set_input_torque(NODE, 1.0)
    short.data, short.dlc = short.data[:2], 2
    assert cansimple.decode(NODE, short) is None
    with pytest.raises(ValueError, match="odrive node_id"):
        cansimple.check_node_id(64)
