"""The emulated CiA 402 drive on its own: its state machine driven by SDO and RPDO, the fault reset,
and its consumer heartbeat of the master."""

from __future__ import annotations

import struct

import pytest

from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.can.secoc import Key
from hil.core.settings import prepare
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.emulated_cia402 import CONSUMER_HEARTBEAT_MS, EMCY_HEARTBEAT, EMCY_OVER_CURRENT, EmulatedCiA402Plant
from hil.rig.scenario import scenario_from_dict, with_overrides

KEY = Key(bytes(range(16)))
DRIVE = 4


def _plant() -> EmulatedCiA402Plant:
    scenario = scenario_from_dict(with_overrides({"name": "c4", "controller": "fixed", "duration_s": 2.0}, drive="cia402"))
    parts = prepare(scenario.settings)
    return EmulatedCiA402Plant(parts.plant, parts.reference, 0, DRIVE, key=KEY)


@pytest.mark.parametrize("state, controlword, after", [
    (states.SWITCH_ON_DISABLED, states.CW_SHUTDOWN, states.READY_TO_SWITCH_ON),
    (states.READY_TO_SWITCH_ON, states.CW_SWITCH_ON, states.SWITCHED_ON),
    (states.SWITCHED_ON, states.CW_ENABLE_OPERATION, states.OPERATION_ENABLED),
    (states.OPERATION_ENABLED, states.CW_SWITCH_ON, states.SWITCHED_ON),
    (states.OPERATION_ENABLED, states.CW_SHUTDOWN, states.READY_TO_SWITCH_ON),
    (states.OPERATION_ENABLED, states.CW_DISABLE_VOLTAGE, states.SWITCH_ON_DISABLED),
    (states.OPERATION_ENABLED, 0x0B, states.QUICK_STOP_ACTIVE),
    (states.QUICK_STOP_ACTIVE, states.CW_ENABLE_OPERATION, states.QUICK_STOP_ACTIVE),  # 0x605A = 2: no way back
    (states.QUICK_STOP_ACTIVE, states.CW_QUICK_STOP, states.QUICK_STOP_ACTIVE),
    (states.QUICK_STOP_ACTIVE, states.CW_DISABLE_VOLTAGE, states.SWITCH_ON_DISABLED),
    (states.SWITCHED_ON, states.CW_SHUTDOWN, states.READY_TO_SWITCH_ON),
    (states.SWITCH_ON_DISABLED, states.CW_ENABLE_OPERATION, states.SWITCH_ON_DISABLED),
    (states.FAULT, states.CW_ENABLE_OPERATION, states.FAULT),
])
def test_each_transition_of_the_emulated_drive_by_sdo(state, controlword, after) -> None:
    """Drive the emulated drive's state machine with SDO writes of 0x6040 and read 0x6041 back by SDO."""
    plant = _plant()
    plant._set_state(state)  # the start state (FAULT reached as the drive does on a fault)

    def sdo(request):
        answer, = (f for f in plant.on_frame(request, 0.0) if f.arbitration_id == cia301.SDO_TX_BASE + DRIVE)
        return cia301.decode_sdo_response(answer)

    assert sdo(cia301.sdo_download(DRIVE, 0x6040, 0, struct.pack("<H", controlword))).abort_code == 0
    word = int.from_bytes(sdo(cia301.sdo_upload(DRIVE, 0x6041, 0)).data, "little")
    assert states.state_of(word) == after == plant.state


def test_fault_reset_needs_a_rising_edge_of_bit_7_and_clears_the_fault() -> None:
    plant = _plant()
    plant.on_frame(cia301.nmt(cia301.NMT_START, DRIVE), 0.0)
    plant._fault(EMCY_OVER_CURRENT, 0x03)
    assert plant.od.sdo[0x603F].raw == EMCY_OVER_CURRENT and plant.od.sdo[0x1001].raw == 0x03
    rpdo = cia301.RPDO1_BASE + DRIVE
    plant.on_frame(cia301.frame(rpdo, struct.pack("<Hh", states.CW_FAULT_RESET, 0)), 0.0)
    assert plant.state == states.SWITCH_ON_DISABLED and plant.od.sdo[0x603F].raw == 0 and plant.emcy_sent[-1] == 0
    plant._fault(EMCY_OVER_CURRENT, 0x03)
    plant.on_frame(cia301.frame(rpdo, struct.pack("<Hh", states.CW_FAULT_RESET, 0)), 0.0)  # no edge: bit 7 still set
    assert plant.state == states.FAULT


def test_a_drive_monitors_the_master_only_after_its_first_heartbeat() -> None:
    plant = _plant()
    assert not any(f.arbitration_id == cia301.EMCY_BASE + DRIVE for f in plant.poll(0.0) + plant.poll(5.0))
    plant.on_frame(cia301.heartbeat(DEFAULT_MASTER_NODE_ID, cia301.STATE_OPERATIONAL), 5.0)
    plant.poll(5.0 + CONSUMER_HEARTBEAT_MS / 1000 - 0.01)
    assert plant.emcy_sent == [] and plant.state == states.SWITCH_ON_DISABLED
    plant.poll(5.0 + CONSUMER_HEARTBEAT_MS / 1000 + 0.01)
    assert plant.emcy_sent == [EMCY_HEARTBEAT] and plant.state == states.FAULT
