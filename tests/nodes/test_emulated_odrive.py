"""The emulated ODrive and gauge node on their own, driven by CANSimple frames as any client would send them:
the axis state machine, errors and watchdog as the firmware has them, and its velocity control."""

from __future__ import annotations

import math

import pytest

from hil.can.protocol import Decoder
from hil.can.secoc import Key
from hil.core.settings import prepare
from hil.nodes.drives import cansimple
from hil.nodes.drives.emulated_odrive import FIRMWARE_VERSION, EmulatedODrivePlant, float32
from hil.nodes.safe_stop import StopRecord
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


def _heartbeat(plant: EmulatedODrivePlant) -> tuple:
    """(Axis_Error, Axis_State, Procedure_Result) of the ODrive's next Heartbeat."""
    beats = [d for d in (cansimple.decode(ODRIVE, f) for f in plant.status_frames(0.0))
             if d is not None and d.cmd == cansimple.CMD_HEARTBEAT]
    return tuple(beats[-1].values[:3])


def _hub_rate_rad_s(plant: EmulatedODrivePlant) -> float:
    """The hub's angular rate from the plant's state (truth, not the encoder)."""
    ss = plant.plant.model.ss
    row = ss.c[ss.output_index("hub_angle_rad")]
    n = len(row) // 2
    return float(row[:n] @ plant.plant.state[n:])


def _periods(plant: EmulatedODrivePlant, n: int, *frames_each) -> None:
    for _ in range(n):
        plant.begin_sample(0.0)
        for frame in frames_each:
            plant.on_frame(frame, 0.0)
        plant.end_sample()


@pytest.mark.parametrize("mode_first", [True, False])
def test_closed_loop_in_any_order_of_mode_and_state(mode_first) -> None:
    """A real ODrive enters closed loop in whatever control mode is set; its CAN example asks closed loop first."""
    plant = _plant()
    mode = cansimple.set_controller_mode(ODRIVE)
    state = cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP)
    for frame in (mode, state) if mode_first else (state, mode):
        plant.on_frame(frame, 0.0)
    assert plant.closed_loop and plant.ready_to_sample and plant.control_mode == cansimple.CONTROL_MODE_TORQUE
    _periods(plant, 3, cansimple.set_input_torque(ODRIVE, 0.2))
    assert plant.command_nm == float32(0.2)


def test_a_state_the_axis_cannot_enter_is_invalid_state_and_idle() -> None:
    plant = _plant()
    _closed_loop(plant)
    plant.on_frame(cansimple.set_axis_state(ODRIVE, 4), 0.0)  # MOTOR_CALIBRATION: not emulated
    assert _heartbeat(plant) == (0, cansimple.AXIS_STATE_IDLE, cansimple.PROCEDURE_RESULT_INVALID_STATE)
    plant.on_frame(cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)
    assert plant.closed_loop and _heartbeat(plant)[2] == cansimple.PROCEDURE_RESULT_SUCCESS


def test_estop_disarms_and_closed_loop_is_refused_until_clear_errors() -> None:
    plant = _plant()
    _closed_loop(plant)
    plant.on_frame(cansimple.estop(ODRIVE), 0.0)
    assert _heartbeat(plant) == (cansimple.AXIS_ERROR_ESTOP_REQUESTED, cansimple.AXIS_STATE_IDLE,
                                 cansimple.PROCEDURE_RESULT_DISARMED)
    plant.on_frame(cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)
    assert not plant.closed_loop
    plant.on_frame(cansimple.clear_errors(ODRIVE), 0.0)
    plant.on_frame(cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)
    assert plant.closed_loop and _heartbeat(plant) == (0, cansimple.AXIS_STATE_CLOSED_LOOP, 0)


def test_a_control_mode_the_emulation_does_not_run_disarms_with_bad_config() -> None:
    plant = _plant()
    _closed_loop(plant)
    plant.on_frame(cansimple.set_controller_mode(ODRIVE, cansimple.CONTROL_MODE_VOLTAGE), 0.0)
    _periods(plant, 1)
    assert _heartbeat(plant)[:2] == (cansimple.AXIS_ERROR_BAD_CONFIG, cansimple.AXIS_STATE_IDLE)
    assert plant.command_nm == 0.0


def test_any_frame_to_the_axis_feeds_the_watchdog() -> None:
    plant = _plant()
    _closed_loop(plant)
    periods = math.ceil(plant.watchdog_timeout_s / plant.plant.config.period_s) + 2
    _periods(plant, periods, cansimple.version_request(ODRIVE))  # an RTR, no input: still fed
    assert not plant.tripped and plant.closed_loop


def test_vel_ramp_moves_the_setpoint_at_the_ramp_rate() -> None:
    plant = _plant()
    _closed_loop(plant)
    plant.on_frame(cansimple.set_controller_mode(ODRIVE, cansimple.CONTROL_MODE_VELOCITY, cansimple.INPUT_MODE_VEL_RAMP), 0.0)
    plant.on_frame(cansimple.set_input_vel(ODRIVE, 0.05), 0.0)
    period_s, rate = plant.plant.config.period_s, plant.config.vel_ramp_rate
    _periods(plant, 3)
    assert plant.vel_setpoint_rev_s == pytest.approx(3 * period_s * rate)
    _periods(plant, 10)
    assert plant.vel_setpoint_rev_s == pytest.approx(0.05)


def test_velocity_control_to_zero_brings_the_hub_to_standstill() -> None:
    """The graceful stop an ODrive offers: VELOCITY_CONTROL, Set_Input_Vel 0, on the drive's own encoder, from
    2.9 rad/s; judged from the plant's truth by ``hil.nodes.safe_stop.StopRecord``: |hub rate| < 0.01 rad/s
    for good within 2 s (measured 1.65 s; the undamped beam's first mode decays through the hub loop only)."""
    plant = _plant()
    _closed_loop(plant)
    _periods(plant, 19, cansimple.set_input_torque(ODRIVE, 0.3))
    _periods(plant, 1, cansimple.set_input_torque(ODRIVE, 0.0))
    sample = plant.plant.sample()
    record = StopRecord("drive", "velocity 0", sample.time_s, _hub_rate_rad_s(plant), sample.hub_angle_rad,
                        plant.plant.config.period_s)
    assert record.hub_rate_at_fault_rad_s > 2.5
    plant.on_frame(cansimple.set_controller_mode(ODRIVE, cansimple.CONTROL_MODE_VELOCITY), 0.0)
    for _ in range(round(3.0 / plant.plant.config.period_s)):
        _periods(plant, 1, cansimple.set_input_vel(ODRIVE, 0.0))
        sample = plant.plant.sample()
        record.observe(sample.time_s, sample.hub_angle_rad, _hub_rate_rad_s(plant))
    assert record.standstill_s is not None and record.standstill_s < 2.0
    assert record.as_dict()["drift_rad"] < 0.005
    assert plant.closed_loop and not plant.tripped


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


def test_the_watchdog_expires_without_frames_idles_the_axis_until_clear_errors() -> None:
    plant = _plant()
    _closed_loop(plant)
    _periods(plant, math.ceil(plant.watchdog_timeout_s / plant.plant.config.period_s) + 1)
    assert plant.tripped and plant.axis_state == cansimple.AXIS_STATE_IDLE
    assert plant.axis_error & cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
    plant.on_frame(cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)
    assert not plant.closed_loop  # refused while the error is active
    plant.on_frame(cansimple.clear_errors(ODRIVE), 0.0)
    assert plant.axis_error == 0 and not plant.tripped
    plant.on_frame(cansimple.set_axis_state(ODRIVE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)
    _periods(plant, 2, cansimple.set_input_torque(ODRIVE, 0.1))
    assert plant.closed_loop and plant.command_nm == float32(0.1)


def test_an_injected_drive_fault_idles_the_axis_with_a_heartbeat_at_once() -> None:
    plant = _plant(fault_at_s=0.008)
    _closed_loop(plant)
    plant.begin_sample(0.0)
    plant.on_frame(cansimple.set_input_torque(ODRIVE, 0.5), 0.0)
    plant.end_sample()
    heartbeat = cansimple.decode(ODRIVE, plant.begin_sample(0.008)[0])
    assert heartbeat.cmd == cansimple.CMD_HEARTBEAT and heartbeat.values[0] & cansimple.AXIS_ERROR_DRV_FAULT
    assert plant.axis_state == cansimple.AXIS_STATE_IDLE and plant.command_nm == 0.0


def test_rtr_requests_are_answered_as_the_firmware_answers_them() -> None:
    """Get_Error after a watchdog trip, Get_Torques and Get_Encoder_Estimates on their RTR requests."""
    plant = _plant()
    _closed_loop(plant)
    _periods(plant, 3, cansimple.set_input_torque(ODRIVE, 0.25))
    answers = {}
    for cmd in (cansimple.CMD_GET_TORQUES, cansimple.CMD_GET_ENCODER_ESTIMATES):
        request = cansimple.version_request(ODRIVE)
        request.arbitration_id = cansimple.arbitration_id(ODRIVE, cmd)
        plant.on_frame(request, 0.0)
    for decoded in (cansimple.decode(ODRIVE, f) for f in plant.status_frames(0.0)):
        if decoded is not None:
            answers[decoded.cmd] = decoded.values
    assert answers[cansimple.CMD_GET_TORQUES] == (float32(0.25), float32(0.25))
    assert answers[cansimple.CMD_GET_ENCODER_ESTIMATES][0] == plant.pos_estimate_rev
    _periods(plant, math.ceil(plant.watchdog_timeout_s / plant.plant.config.period_s) + 1)
    request = cansimple.version_request(ODRIVE)
    request.arbitration_id = cansimple.arbitration_id(ODRIVE, cansimple.CMD_GET_ERROR)
    plant.on_frame(request, 0.0)
    error, = [d.values for d in (cansimple.decode(ODRIVE, f) for f in plant.status_frames(0.0))
              if d is not None and d.cmd == cansimple.CMD_GET_ERROR]
    assert error == (cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED)
    drive = plant.summary()["drive"]
    assert drive["axis_state"] == cansimple.AXIS_STATE_IDLE and drive["disarm_reason"] == error[1]


def test_get_version_is_answered_with_the_next_status_frames() -> None:
    plant = _plant()
    plant.on_frame(cansimple.version_request(ODRIVE), 0.0)
    answers = [cansimple.decode(ODRIVE, f) for f in plant.status_frames(0.0)]
    versions = [d for d in answers if d is not None and d.cmd == cansimple.CMD_GET_VERSION]
    assert len(versions) == 1 and tuple(versions[0].values[4:7]) == FIRMWARE_VERSION
