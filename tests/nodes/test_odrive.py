"""The odrive profile with the pure cores wired frame by frame (no processes, simulated time):
the emulated ODrive + gauge node against the controller's ODrive link, compared with the
in-process loop, and the three faults (drive fault, silent controller, silent gauge node)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.interface import ControllerState
from hil.can.contract import ModeCode
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender
from hil.core.settings import prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.drives import cansimple
from hil.nodes.drives.base import Gear
from hil.nodes.drives.emulated_odrive import EmulatedODrivePlant, float32
from hil.nodes.drives.odrive import ODriveLink
from hil.rig.scenario import scenario_from_dict, with_overrides
from hil.studies.closed_loop import ClosedLoop

ODRIVE_NODE = 3
KEY = Key(bytes(range(16)))


def _parts(seed: int = 3, torque_limit_nm: float = 2.0):
    scenario = scenario_from_dict(with_overrides({"name": "od", "controller": "fixed", "duration_s": 2.0,
                                                  "plant": {"seed": seed, "torque_limit_nm": torque_limit_nm}},
                                                 drive="odrive"))
    return prepare(scenario.settings)


def _wired(parts, fault_at_s=None):
    plant = EmulatedODrivePlant(parts.plant, parts.reference, 0, ODRIVE_NODE, drive_fault_at_s=fault_at_s, key=KEY)
    link = ODriveLink(ODRIVE_NODE, parts.config.encoder_counts_per_rev)
    controller = ControllerNode(parts.controller, 0, drive=link, key=KEY)
    return plant, controller


def _run(plant, controller, steps, *, controller_silent_from=None, gauge_silent_from=None):
    """Host enable, then ``steps`` samples; every frame goes to the other node at once (lock-step)."""
    period_s = plant.plant.config.period_s
    sent_to_drive = []

    def to_plant(frames, now_s):
        sent_to_drive.extend(frames)
        for frame in frames:
            plant.on_frame(frame, now_s)

    enable = Encoder(0).encode("ModeCommand", {"command": int(ModeCode.ENABLE)})
    for frame in SecOcSender(KEY).secure("ModeCommand", enable):
        to_plant(controller.on_frame(frame, 0.0), 0.0)
    assert plant.ready_to_sample
    for k in range(steps):
        now_s = k * period_s
        for frame in plant.begin_sample(now_s):
            if gauge_silent_from is not None and k >= gauge_silent_from and frame.arbitration_id == 0x6A0:
                continue
            answers = controller.on_frame(frame, now_s)
            if controller_silent_from is None or k < controller_silent_from:
                to_plant(answers, now_s)
        polled = controller.poll(now_s)
        if controller_silent_from is None or k < controller_silent_from:
            to_plant(polled, now_s)
        plant.end_sample()
    return sent_to_drive


@pytest.mark.parametrize("torque_limit_nm", [2.0, 1.7])
def test_torques_equal_the_in_process_loop_with_float32_torque_bit_for_bit(torque_limit_nm: float) -> None:
    plant, controller = _wired(_parts(torque_limit_nm=torque_limit_nm))
    _run(plant, controller, 250)
    reference = _parts(torque_limit_nm=torque_limit_nm)
    expected = ClosedLoop(reference.plant, reference.controller, reference.reference, drive_torque_nm=float32).run(2.0)
    assert plant.log.column("torque_q15").tolist() == expected.torque_q15
    assert plant.log.column("applied_torque_nm").tolist() == expected.applied_torque_nm
    assert any(plant.log.column("torque_q15").tolist()) and controller.stats.steps == 250 and controller.drive.stats.unpaired_samples == 0


def test_float32_torque_is_exact_for_a_power_of_two_limit_and_rounds_otherwise() -> None:
    """q15 / 32768 * 2.0 N*m is a 16-bit integer times 2**-14: float32 holds it exactly, so the
    ODrive's float32 Set_Input_Torque changes nothing; with 1.7 N*m it rounds (relative <= 2**-24)."""
    runs = {}
    for limit in (2.0, 1.7):
        plant, controller = _wired(_parts(torque_limit_nm=limit))
        _run(plant, controller, 250)
        reference = _parts(torque_limit_nm=limit)
        runs[limit] = (plant.log.records(), ClosedLoop(reference.plant, reference.controller, reference.reference).run(2.0))
    hil, exact = runs[2.0]
    assert hil["applied_torque_nm"].tolist() == exact.applied_torque_nm
    hil, exact = runs[1.7]
    first = next(i for i, (a, b) in enumerate(zip(hil["applied_torque_nm"], exact.applied_torque_nm)) if a != b)
    a, b = hil["applied_torque_nm"][first], exact.applied_torque_nm[first]
    assert 0 < abs(a - b) <= 2.0**-24 * abs(b)
    assert np.max(np.abs(hil["tip_rad"] - np.array(exact.tip_rad))) <= 1e-6


def test_drive_fault_disables_the_controller_and_the_drive() -> None:
    plant, controller = _wired(_parts(), fault_at_s=0.5)
    sent = _run(plant, controller, 120)
    assert controller.stats.drive_faults == 1
    assert controller.state == ControllerState.READY
    assert plant.axis_state == cansimple.AXIS_STATE_IDLE and plant.axis_error & cansimple.AXIS_ERROR_DRV_FAULT
    after = [cansimple.decode(ODRIVE_NODE, f) for f in sent if f.timestamp >= 0.5]
    assert any(d is not None and d.cmd == cansimple.CMD_SET_AXIS_STATE and d.values[0] == cansimple.AXIS_STATE_IDLE
               for d in after)
    assert all(q == 0 for q in plant.log.column("torque_q15").tolist()[63:])  # zero torque from the fault sample (0.504 s) on


def test_silent_controller_trips_the_odrive_watchdog_within_its_timeout() -> None:
    plant, controller = _wired(_parts())
    _run(plant, controller, 100, controller_silent_from=40)
    timeout_samples = round(plant.watchdog_timeout_s / plant.plant.config.period_s)
    assert plant.tripped and plant.axis_error & cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
    assert plant.axis_state == cansimple.AXIS_STATE_IDLE
    first_zero = plant.log.column("watchdog").tolist().index(True)
    assert 40 <= first_zero <= 40 + timeout_samples
    assert all(q == 0 for q in plant.log.column("torque_q15").tolist()[first_zero:])
    assert not all(q == 0 for q in plant.log.column("torque_q15").tolist()[:40])


def test_silent_gauge_node_faults_the_controller_and_disables_the_drive() -> None:
    parts = _parts()
    plant, controller = _wired(parts)
    sent = _run(plant, controller, 100, gauge_silent_from=30)
    assert controller.state == ControllerState.FAULT and controller.stats.sensor_timeouts == 1
    assert controller.stats.steps == 30
    idle = [f for f in sent if (d := cansimple.decode(ODRIVE_NODE, f)) is not None
            and d.cmd == cansimple.CMD_SET_AXIS_STATE and d.values[0] == cansimple.AXIS_STATE_IDLE]
    assert idle and idle[0].timestamp - 29 * parts.config.period_s <= parts.config.sensor_timeout_s + parts.config.period_s
    assert plant.axis_state == cansimple.AXIS_STATE_IDLE


def test_the_gear_converts_motor_turns_rates_and_torque_closed_form() -> None:
    """Gear 8, model gear 2: 3 motor rev -> 3/8 hub rev = 1536 of 4096 counts; 4 rev/s -> 4/8 * 2 pi rad/s at the
    hub; the controller's 1 N*m (its model's drive torque, 2 N*m at its hub) -> 2/8 = 0.25 N*m at the motor."""
    link = ODriveLink(ODRIVE_NODE, 4096, Gear(8.0, 2.0))
    sample = link.on_drive_frame(cansimple.encoder_estimates(ODRIVE_NODE, 3.0, 4.0), 0.0)
    assert sample.encoder_counts == 1536 and link.hub_rate_rad_s == pytest.approx(np.pi)
    (torque,) = link.torque_frames(1.0, 0.0)
    assert cansimple.decode(ODRIVE_NODE, torque).values[0] == 0.25
    assert Gear(8.0, 2.0).hub_torque_nm(0.25) == 2.0


@pytest.mark.parametrize("ratio", [0.0, -1.0, float("nan"), 1e4])
def test_a_bad_gear_ratio_is_refused(ratio) -> None:
    with pytest.raises(ValueError, match="gear_ratio = .* allowed 0.01 <= gear_ratio <= 1000"):
        Gear(ratio)


def _heartbeat(link, now_s, axis_error, state):
    link.on_drive_frame(cansimple.heartbeat(ODRIVE_NODE, axis_error, state), now_s)


def test_an_error_still_reported_after_clear_errors_is_a_one_line_fault() -> None:
    link = ODriveLink(ODRIVE_NODE, 4096)
    link.enable_frames(0.0)
    for k in range(1, 6):  # a latched watchdog error, the axis idle: within 0.5 s it may be a heartbeat in flight
        _heartbeat(link, 0.1 * k, cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, cansimple.AXIS_STATE_IDLE)
    assert link.fault is None
    _heartbeat(link, 0.6, cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, cansimple.AXIS_STATE_IDLE)
    assert link.fault == ("axis_error 0x01000000 (WATCHDOG_TIMER_EXPIRED) persists 0.5 s after Clear_Errors (the "
                          "ODrive latched it: fix its cause or reboot the ODrive)")


def test_a_stale_error_heartbeat_after_the_enable_is_no_fault() -> None:
    link = ODriveLink(ODRIVE_NODE, 4096)
    link.enable_frames(0.0)
    _heartbeat(link, 0.02, cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, cansimple.AXIS_STATE_IDLE)
    _heartbeat(link, 0.1, cansimple.AXIS_ERROR_NONE, cansimple.AXIS_STATE_CLOSED_LOOP)
    _heartbeat(link, 0.7, cansimple.AXIS_ERROR_NONE, cansimple.AXIS_STATE_CLOSED_LOOP)
    assert link.fault is None
    _heartbeat(link, 0.8, cansimple.AXIS_ERROR_DRV_FAULT, cansimple.AXIS_STATE_IDLE)
    assert link.fault == "axis_error 0x00000020"


def test_disable_in_closed_loop_is_velocity_zero_until_standstill_then_idle() -> None:
    link = ODriveLink(ODRIVE_NODE, 4096)
    link.enable_frames(0.0)
    _heartbeat(link, 0.1, cansimple.AXIS_ERROR_NONE, cansimple.AXIS_STATE_CLOSED_LOOP)
    cmds = [cansimple.decode(ODRIVE_NODE, f) for f in link.disable_frames(0.2)]
    assert [(c.cmd, c.values) for c in cmds] == [
        (cansimple.CMD_SET_INPUT_TORQUE, (0.0,)),
        (cansimple.CMD_SET_CONTROLLER_MODE, (cansimple.CONTROL_MODE_VELOCITY, cansimple.INPUT_MODE_PASSTHROUGH)),
        (cansimple.CMD_SET_INPUT_VEL, (0.0, 0.0))]
    assert not link.stopped and link.disable_frames(0.21) == []
    for k, vel_rev_s in enumerate((1.0, 0.5, 0.002, 0.001, 0.001)):  # 0.002 rev/s = 0.0126 rad/s: standstill
        link.on_drive_frame(cansimple.encoder_estimates(ODRIVE_NODE, 0.0, vel_rev_s), 0.21 + 0.008 * k)
        assert cansimple.decode(ODRIVE_NODE, link.torque_frames(0.3, 0.0)[0]).cmd == cansimple.CMD_SET_INPUT_VEL
        polled = link.poll(0.21 + 0.008 * k)
        assert polled == [] if k < 4 else [cansimple.decode(ODRIVE_NODE, f).values for f in polled] == [(1,)]
    assert link.stopped and link.stop_detail.startswith("standstill (|hub rate| < 0.02 rad/s) after 0.042 s, then IDLE")
