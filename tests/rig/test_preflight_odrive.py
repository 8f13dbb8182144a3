"""``deploy check`` against the standalone emulated ODrive (streaming from power-up, python-can
``virtual`` bus): every line passes on a healthy drive, and each fails when its item is missing."""

from __future__ import annotations

import threading

import can
import pytest

from hil.can.fault_injection import SendPath
from hil.cli import main
from hil.core.settings import prepare
from hil.nodes.drives import cansimple
from hil.can.secoc import Key
from hil.nodes.drives.emulated_odrive import EmulatedODrivePlant
from hil.nodes.plant_node import run_realtime
from hil.rig.preflight.odrive import ROWS, listen_odrive, odrive_checklist
from hil.rig.scenario import scenario_from_dict

NODE = 2
PERIOD_S = 0.008


class _NoGauge(EmulatedODrivePlant):
    def _sensor_frames(self, sample, k, now_s):
        return [f for f in super()._sensor_frames(sample, k, now_s) if f.arbitration_id != 0x6A0]


def _heard(channel: str, node_class=EmulatedODrivePlant, closed_loop: bool = False):
    parts = prepare(scenario_from_dict({"name": "pf", "drive": {"profile": "odrive", "node_id": NODE}}).settings)
    node = node_class(parts.plant, parts.reference, 0, NODE, watchdog_timeout_s=1.0, stream_idle=True,
                      key=Key(bytes(16)))
    if closed_loop:
        node.control_mode, node.axis_state = cansimple.CONTROL_MODE_TORQUE, cansimple.AXIS_STATE_CLOSED_LOOP
    stop = threading.Event()
    drive_bus = can.Bus(interface="virtual", channel=channel)
    server = threading.Thread(target=run_realtime, args=(node, drive_bus, SendPath(drive_bus, (), seed=1), 100_000,
                                                         stop.is_set), daemon=True)
    with can.Bus(interface="virtual", channel=channel) as bus:
        server.start()
        try:
            heard = listen_odrive(bus, NODE, 0, 1.0)
        finally:
            stop.set()
            server.join(5.0)
            drive_bus.shutdown()
    return heard


def _by_name(items):
    return {i.name: i for i in items}


@pytest.fixture(scope="module")
def healthy():
    return _heard("pf-healthy")


def test_a_healthy_drive_passes_every_line(healthy) -> None:
    items = odrive_checklist(healthy, PERIOD_S, 1.5, 2.0, 0.05)
    assert all(i.passed for i in items), [i for i in items if not i.passed]
    assert [i.name for i in items] == [row.name for row in ROWS] and len(items) == 10


def test_stated_limits_fail_when_missing_or_out_of_range(healthy) -> None:
    assert not _by_name(odrive_checklist(healthy, PERIOD_S, 2.0, None, 0.05))["torque limit"].passed
    assert not _by_name(odrive_checklist(healthy, PERIOD_S, 2.0, 1.5, 0.05))["torque limit"].passed  # the drive gives less
    # the stated limit is the motor's: x gear ratio 4 at the hub
    assert _by_name(odrive_checklist(healthy, PERIOD_S, 2.0, 0.5, 0.05, gear_ratio=4.0))["torque limit"].passed
    assert not _by_name(odrive_checklist(healthy, PERIOD_S, 2.1, 0.5, 0.05, gear_ratio=4.0))["torque limit"].passed
    assert not _by_name(odrive_checklist(healthy, PERIOD_S, 1.5, 2.0, None))["watchdog"].passed
    assert not _by_name(odrive_checklist(healthy, PERIOD_S, 1.5, 2.0, 0.01))["watchdog"].passed  # < 2 periods


def test_feedback_at_another_period_fails(healthy) -> None:
    assert not _by_name(odrive_checklist(healthy, 0.004, 1.5, 2.0, 0.05))["feedback at the period"].passed


def test_missing_gauge_node_fails() -> None:
    items = _by_name(odrive_checklist(_heard("pf-nogauge", _NoGauge), PERIOD_S, 1.5, 2.0, 0.05))
    assert not items["gauge node present"].passed and items["drive found"].passed


def test_an_enabled_axis_fails_the_idle_line() -> None:
    items = _by_name(odrive_checklist(_heard("pf-enabled", closed_loop=True), PERIOD_S, 1.5, 2.0, 0.05))
    assert not items["axis idle (torque off)"].passed and items["no axis error"].passed


def test_cli_exits_1_when_no_drive_answers(capsys) -> None:
    code = main(["deploy", "check", "--drive", "odrive", "--node-id", "3", "--interface", "virtual",
                 "--channel", "pf-empty", "--listen-s", "0.3", "--drive-torque-limit-nm", "1", "--drive-watchdog-s", "0.1",
                 "--torque-limit-nm", "1"])
    out = capsys.readouterr().out
    assert code == 1 and "[FAIL] drive found" in out and "[PASS] torque limit" in out


def test_another_controller_on_the_arm_fails_the_ids_line(healthy) -> None:
    from dataclasses import replace

    assert not _by_name(odrive_checklist(replace(healthy, foreign_flexlink=3), PERIOD_S, 1.5, 2.0, 0.05))[
        "flexlink ids free"].passed


def test_the_table_drives_what_is_heard(healthy) -> None:
    assert set(healthy.frames) == {cansimple.CMD_HEARTBEAT, cansimple.CMD_GET_ENCODER_ESTIMATES,
                                   cansimple.CMD_GET_VERSION}  # Get_Version answered the one request
    assert len(healthy.frames[cansimple.CMD_GET_VERSION]) == 1
