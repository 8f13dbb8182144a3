"""The emulated ODrive and gauge node on their own, driven by CANSimple frames as any client would send them."""

from __future__ import annotations

import math

from hil.can.protocol import Decoder
from hil.can.secoc import Key
from hil.core.settings import prepare
from hil.nodes.drives import cansimple
from hil.nodes.drives.emulated_odrive import FIRMWARE_VERSION, EmulatedODrivePlant, float32
from hil.rig.scenario import scenario_from_dict, with_overrides

KEY = Key(bytes(range(16)))
ODRIVE = 3


def _plant(fault_at_s: float | None = None) -> EmulatedODrivePlant:
    scenario = scenario_from_dict(with_overrides({"name": "od", "controller": "fixed", "duration_s": 2.0}, drive="odrive"))
    parts = prepare(scenario.settings)
    return EmulatedODrivePlant(parts.plant, parts.reference, 0, ODRIVE, drive_fault_at_s=fault_at_s, key=KEY)


def _closed_loop(plant: EmulatedODrivePlant) -> None:
    plant.on_frame(cansimple.set_controller_mode(ODRIVE), 0.0)
    plant.on_frame(cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)


def test_closed_loop_needs_torque_control_first() -> None:
    plant = _plant()
    plant.on_frame(cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)
    assert not plant.closed_loop and not plant.ready_to_sample
    _closed_loop(plant)
    assert plant.closed_loop and plant.ready_to_sample


def test_a_sample_is_the_estimates_and_the_gauge_frame_of_one_trigger() -> None:
    plant = _plant()
    _closed_loop(plant)
    frames = plant.begin_sample(0.0)
    estimates, gauge = frames[-2:]
    assert cansimple.decode(ODRIVE, estimates).cmd == cansimple.CMD_GET_ENCODER_ESTIMATES
    assert Decoder(0, ("GaugeFrame",)).decode(gauge).signals["sync_counter"] == 0 == plant.estimates_sent - 1


def test_set_input_torque_is_applied_as_float32() -> None:
    plant = _plant()
    _closed_loop(plant)
    plant.begin_sample(0.0)
    plant.on_frame(cansimple.set_input_torque(ODRIVE, 0.1), 0.0)
    plant.end_sample()
    assert plant.command_nm == float32(0.1) != 0.1


def test_the_watchdog_expires_without_torque_idles_the_axis_and_latches() -> None:
    plant = _plant()
    _closed_loop(plant)
    for _ in range(math.ceil(plant.watchdog_timeout_s / plant.plant.config.period_s) + 1):
        plant.begin_sample(0.0)
        plant.end_sample()
    assert plant.tripped and plant.axis_state == cansimple.AXIS_STATE_IDLE
    assert plant.axis_error & cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
    plant.on_frame(cansimple.clear_errors(ODRIVE), 0.0)
    assert plant.axis_error & cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED  # latched for the run


def test_an_injected_drive_fault_idles_the_axis_with_a_heartbeat_at_once() -> None:
    plant = _plant(fault_at_s=0.008)
    _closed_loop(plant)
    plant.begin_sample(0.0)
    plant.on_frame(cansimple.set_input_torque(ODRIVE, 0.5), 0.0)
    plant.end_sample()
    heartbeat = cansimple.decode(ODRIVE, plant.begin_sample(0.008)[0])
    assert heartbeat.cmd == cansimple.CMD_HEARTBEAT and heartbeat.values[0] & cansimple.AXIS_ERROR_DRV_FAULT
    assert plant.axis_state == cansimple.AXIS_STATE_IDLE and plant.command_nm == 0.0


def test_get_version_is_answered_with_the_next_status_frames() -> None:
    plant = _plant()
    plant.on_frame(cansimple.version_request(ODRIVE), 0.0)
    answers = [cansimple.decode(ODRIVE, f) for f in plant.status_frames(0.0)]
    versions = [d for d in answers if d is not None and d.cmd == cansimple.CMD_GET_VERSION]
    assert len(versions) == 1 and tuple(versions[0].values[4:7]) == FIRMWARE_VERSION
