"""The emulated CiA 402 drive on its own: its state machine driven by SDO and RPDO, the fault reset,
its consumer heartbeat of the master, what a third-party master sees (0x6061, SDO aborts, PDOs only in
OPERATIONAL, the motor running in PRE-OPERATIONAL) and its stop reactions (0x605A, 0x605E, 0x6085)."""

from __future__ import annotations

import struct

import pytest

from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.can.secoc import Key
from hil.core.settings import prepare
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from flexsim.stop_functions import StopFunction
from hil.core.plant import Plant
from hil.nodes.drives.emulated_cia402 import (
    ABORT_DEVICE_STATE,
    ABORT_MAPPING_LENGTH,
    ABORT_UNSUPPORTED_ACCESS,
    ABORT_VALUE_RANGE,
    CONSUMER_HEARTBEAT_MS,
    EMCY_HEARTBEAT,
    EMCY_OVER_CURRENT,
    EmulatedCiA402Plant,
)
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


# -- conformance: what a third-party master sees ----------------------------------------------------
def _sdo(plant, request, now_s=0.0):
    answer, = (f for f in plant.on_frame(request, now_s) if f.arbitration_id == cia301.SDO_TX_BASE + DRIVE)
    return cia301.decode_sdo_response(answer)


def _write(plant, index, subindex, fmt, value):
    """The abort code of an SDO write (0: written)."""
    return _sdo(plant, cia301.sdo_download(DRIVE, index, subindex, struct.pack(fmt, value))).abort_code


def _read(plant, index, subindex, fmt):
    return struct.unpack(fmt, _sdo(plant, cia301.sdo_upload(DRIVE, index, subindex)).data)[0]


def _enable_by_sdo(plant) -> None:
    assert _write(plant, 0x6060, 0, "<b", states.MODE_CYCLIC_SYNCHRONOUS_TORQUE) == 0
    for controlword in (states.CW_SHUTDOWN, states.CW_SWITCH_ON, states.CW_ENABLE_OPERATION):
        assert _write(plant, 0x6040, 0, "<H", controlword) == 0
    assert plant.state == states.OPERATION_ENABLED


def _syncs(plant, n: int) -> list:
    """``n`` SYNC periods on the plant's clock; every frame the drive sent."""
    out = []
    for _ in range(n):
        now_s = (plant.plant.periods + 1) * plant.plant.config.period_s
        out += plant.on_frame(cia301.sync(None), now_s) + plant.poll(now_s)
    return out


def _hub_rate_rad_s(plant) -> float:
    """The hub's angular rate from the plant's state (truth, not the encoder)."""
    ss = plant.plant.model.ss
    row = ss.c[ss.output_index("hub_angle_rad")]
    n = len(row) // 2
    return float(row[:n] @ plant.plant.state[n:])


def test_modes_of_operation_display_reflects_0x6060_and_an_unsupported_mode_is_aborted() -> None:
    plant = _plant()
    assert _read(plant, 0x6061, 0, "<b") == 0
    assert _write(plant, 0x6060, 0, "<b", states.MODE_CYCLIC_SYNCHRONOUS_TORQUE) == 0
    assert _read(plant, 0x6061, 0, "<b") == states.MODE_CYCLIC_SYNCHRONOUS_TORQUE
    assert _write(plant, 0x6060, 0, "<b", 9) == ABORT_VALUE_RANGE  # cyclic synchronous velocity: not run here
    assert _read(plant, 0x6060, 0, "<b") == _read(plant, 0x6061, 0, "<b") == states.MODE_CYCLIC_SYNCHRONOUS_TORQUE
    assert _write(plant, 0x6061, 0, "<b", 10) == 0x0601_0002  # read-only (canopen's server)
    assert _sdo(plant, cia301.sdo_upload(DRIVE, 0x2000, 0)).abort_code == 0x0602_0000  # no such object


@pytest.mark.parametrize("index, fmt, value", [(0x605A, "<h", 1), (0x605E, "<h", 1), (0x605C, "<h", 1), (0x6085, "<I", 0)])
def test_option_codes_the_drive_does_not_run_are_out_of_range(index, fmt, value) -> None:
    assert _write(_plant(), index, 0, fmt, value) == ABORT_VALUE_RANGE


def test_pdo_rules_of_a_canopen_stack() -> None:
    plant = _plant()
    rpdo1 = cia301.RPDO1_BASE + DRIVE
    assert _write(plant, 0x1600, 0, "<B", 0) == ABORT_UNSUPPORTED_ACCESS  # RPDO1 valid: its mapping is locked
    assert _write(plant, 0x1400, 1, "<I", 0x300 + DRIVE) == ABORT_VALUE_RANGE  # a valid PDO keeps its COB-ID
    assert _write(plant, 0x1400, 2, "<B", 250) == ABORT_VALUE_RANGE
    assert _write(plant, 0x1400, 1, "<I", cia301.PDO_INVALID | rpdo1) == 0
    assert _write(plant, 0x1600, 1, "<I", 0x6040_0010) == ABORT_UNSUPPORTED_ACCESS  # sub 0 still non-zero
    assert _write(plant, 0x1600, 0, "<B", 0) == 0 and _write(plant, 0x1600, 1, "<I", 0x6040_0010) == 0
    assert _write(plant, 0x1600, 0, "<B", 9) == ABORT_MAPPING_LENGTH
    assert _write(plant, 0x1600, 0, "<B", 1) == 0 and _write(plant, 0x1400, 1, "<I", rpdo1) == 0


def test_an_sdo_target_torque_in_pre_operational_drives_the_plant_without_pdos() -> None:
    """The motor does not stop in PRE-OPERATIONAL: the SDO-written torque is applied exactly (a second plant
    advanced with the same torque), on SYNC, with no TPDO and no RPDO watchdog (no RPDOs come there)."""
    plant = _plant()
    assert plant.nmt_state == cia301.STATE_PRE_OPERATIONAL
    _enable_by_sdo(plant)
    assert _write(plant, 0x6071, 0, "<h", 500) == 0  # 0.5 of the 1 N*m rated torque
    out = _syncs(plant, 60)
    twin = Plant(plant.plant.config)
    for _ in range(plant.plant.periods):  # every period since the first SYNC held the torque
        twin.advance(0.5)
    assert plant.plant.state == pytest.approx(twin.state, rel=1e-12, abs=1e-15) and plant.plant.sample().hub_angle_rad > 0.05
    assert not any(f.arbitration_id in (cia301.TPDO1_BASE + DRIVE, cia301.TPDO2_BASE + DRIVE) for f in out)
    assert not plant.tripped and plant.state == states.OPERATION_ENABLED
    assert _read(plant, 0x6064, 0, "<i") > 0  # position actual by SDO


def test_rpdos_are_ignored_outside_operational() -> None:
    plant = _plant()
    _enable_by_sdo(plant)
    plant.on_frame(cia301.frame(cia301.RPDO1_BASE + DRIVE, struct.pack("<Hh", states.CW_ENABLE_OPERATION, 700)), 0.0)
    assert plant.command_nm == 0.0
    plant.on_frame(cia301.nmt(cia301.NMT_START, DRIVE), 0.0)
    plant.on_frame(cia301.frame(cia301.RPDO1_BASE + DRIVE, struct.pack("<Hh", states.CW_ENABLE_OPERATION, 700)), 0.0)
    assert plant.command_nm == pytest.approx(0.7)


def _spinning(quick_stop_code: int | None = None, fault_reaction_code: int | None = None):
    plant = _plant()
    if quick_stop_code is not None:
        assert _write(plant, 0x605A, 0, "<h", quick_stop_code) == 0
    if fault_reaction_code is not None:
        assert _write(plant, 0x605E, 0, "<h", fault_reaction_code) == 0
    _enable_by_sdo(plant)
    _write(plant, 0x6071, 0, "<h", 300)
    _syncs(plant, 40)  # 0.32 s of 0.3 N*m
    _write(plant, 0x6071, 0, "<h", 0)
    assert _hub_rate_rad_s(plant) > 1.0
    return plant


def test_quick_stop_code_0_is_torque_off_at_once() -> None:
    plant = _spinning(quick_stop_code=0)
    _write(plant, 0x6040, 0, "<H", states.CW_QUICK_STOP)
    assert plant.state == states.SWITCH_ON_DISABLED and plant.command_nm == 0.0 and plant.safe_stop.records == []
    _syncs(plant, 1)
    assert plant.safe_stop.records[-1].function == "STO" and plant.command_nm == 0.0


def test_quick_stop_code_2_brakes_on_the_drive_encoder_then_switch_on_disabled() -> None:
    plant = _spinning()
    assert _read(plant, 0x605A, 0, "<h") == 2  # the EDS default
    speed = _hub_rate_rad_s(plant)
    _write(plant, 0x6040, 0, "<H", states.CW_QUICK_STOP)
    _syncs(plant, 1)  # the stop starts with the period the quick stop came in
    assert plant.state == states.QUICK_STOP_ACTIVE and plant.safe_stop.drive.function == StopFunction.SS1
    assert _write(plant, 0x605A, 0, "<h", 6) == ABORT_DEVICE_STATE  # not while the reaction runs on it
    assert _write(plant, 0x6040, 0, "<H", states.CW_ENABLE_OPERATION) == 0 and plant.state == states.QUICK_STOP_ACTIVE
    rates = []
    while plant.state == states.QUICK_STOP_ACTIVE and len(rates) < 500:
        _syncs(plant, 1)
        rates.append(_hub_rate_rad_s(plant))
    assert plant.state == states.SWITCH_ON_DISABLED and plant.command_nm == 0.0
    assert len(rates) * plant.plant.config.period_s < 2.0 and abs(rates[-1]) < 0.05 * speed
    # the ramp: the stop's deceleration is 0x6085 [increments/s^2] in rad/s^2
    assert plant.safe_stop.drive.settings.deceleration_rad_s2 == pytest.approx(20861 * 2 * 3.141592653589793 / 16384, rel=1e-9)


def test_quick_stop_code_6_holds_standstill_until_enable_operation() -> None:
    plant = _spinning(quick_stop_code=6)
    _write(plant, 0x6040, 0, "<H", states.CW_QUICK_STOP)
    _syncs(plant, 250)
    assert plant.state == states.QUICK_STOP_ACTIVE and plant.safe_stop.drive.at_standstill and not plant.safe_stop.drive.torque_off
    assert _write(plant, 0x6040, 0, "<H", states.CW_ENABLE_OPERATION) == 0
    assert plant.state == states.OPERATION_ENABLED and not plant.safe_stop.active


@pytest.mark.parametrize("code, state_at_once", [(0, states.FAULT), (2, states.FAULT_REACTION_ACTIVE)])
def test_the_fault_reaction_option_code_decides_a_fault(code, state_at_once) -> None:
    plant = _spinning(fault_reaction_code=code)
    plant._fault(EMCY_OVER_CURRENT, 0x03)
    assert plant.state == state_at_once and plant.emcy_sent[-1] == EMCY_OVER_CURRENT
    _syncs(plant, 250)
    assert plant.state == states.FAULT and plant.command_nm == 0.0


def test_without_sync_the_drive_clock_runs_the_stop_reaction() -> None:
    """A master gone silent: the fault reaction still brakes the hub, on the drive's own clock (``poll``)."""
    plant = _spinning()
    plant._fault(EMCY_HEARTBEAT, 0x11)
    periods, now_s = plant.plant.periods, plant.plant.periods * plant.plant.config.period_s
    for tick in range(1, 2001):  # 2 s of a 1 ms I/O loop, no SYNC
        plant.poll(now_s + tick * 0.001)
    assert plant.free_run_periods >= 240 and plant.plant.periods == periods + 1 + plant.free_run_periods  # + the open one
    drive = plant.summary()["drive"]
    assert drive["state"] == states.FAULT and drive["emcy_sent"][-1] == EMCY_HEARTBEAT
    assert drive["free_run_periods"] == plant.free_run_periods
    assert plant.state == states.FAULT and abs(_hub_rate_rad_s(plant)) < 0.1
