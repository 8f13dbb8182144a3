"""The contract's named values: the DBC's value tables, periods and counter widths, and the firmware they meet."""

from __future__ import annotations

import pytest

from firmware_model.interface import ControllerState
from firmware_model.interface import FaultCode as FirmwareFaultCode
from hil.can.contract import HEARTBEAT_PERIOD_S, SYNC_COUNTER_MODULUS, FaultCode, NodeState
from hil.can.e2e import COUNTER_MODULUS
from hil.can.protocol import message


def _table(message_name: str, signal_name: str) -> dict[int, str]:
    return {int(v): str(n) for v, n in message(message_name).get_signal_by_name(signal_name).choices.items()}


@pytest.mark.parametrize(("message_name", "signal_name"), [
    ("HeartbeatController", "node_state"), ("HeartbeatPlant", "node_state"),
    ("TorqueCommand", "controller_state"), ("TelemetryStatus", "controller_state")])
def test_every_state_signal_has_the_node_state_table(message_name: str, signal_name: str) -> None:
    assert _table(message_name, signal_name) == {s.value: s.name for s in NodeState}


@pytest.mark.parametrize("message_name", ["TorqueCommand", "TelemetryStatus"])
def test_every_fault_code_signal_has_the_fault_code_table(message_name: str) -> None:
    assert _table(message_name, "fault_code") == {f.value: f.name for f in FaultCode}


def test_the_firmware_states_and_fault_codes_are_the_wire_ones() -> None:
    assert {s.name: s.value for s in ControllerState} == {s.name: s.value for s in NodeState}
    assert {f.name: f.value for f in FirmwareFaultCode} == {f.name: f.value for f in FaultCode}


def test_both_heartbeats_have_one_period() -> None:
    assert HEARTBEAT_PERIOD_S == 0.1
    assert message("HeartbeatController").cycle_time == message("HeartbeatPlant").cycle_time == 100


def test_counter_moduli_are_the_signal_widths() -> None:
    assert SYNC_COUNTER_MODULUS == 256 == 1 << message("GaugeFrame").get_signal_by_name("sync_counter").length
    assert COUNTER_MODULUS == 1 << message("SensorFrame").get_signal_by_name("counter").length
