"""``deploy run`` against the standalone emulated ODrive (``flexlink plant --drive odrive`` as its own
process, UDS broker): it runs, logs both directions, and always ends with the drive at zero
torque and IDLE — after its duration, a limit breach or a drive fault."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hil.can.transport import open_bus, start_broker
from hil.logs.mcap_log import frame_data, read_run
from hil.nodes.drives import cansimple
from hil.rig.deploy import Limits, deploy_run
from hil.rig.scenario import scenario_from_dict

NODE = 4


def _deploy(tmp_path, limits=Limits(), fault_at_s=None, duration_s=1.5):
    drive_table = {"profile": "odrive", "node_id": NODE} | ({} if fault_at_s is None else {"fault_at_s": fault_at_s})
    # the mechanics under test, not the timing: a sensor timeout and frame age this loaded test machine meets
    scenario = scenario_from_dict({"name": "deploy", "duration_s": duration_s, "drive": drive_table,
                                   "controller_settings": {"sensor_timeout_s": 0.5}})
    (tmp_path / "drive.json").write_text(json.dumps({"name": "drive", "duration_s": 30.0, "drive": drive_table}))
    with start_broker(tmp_path / "bus.sock") as broker:
        drive = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--channel", broker.channel, "--scenario",
                                  str(tmp_path / "drive.json"), "--watchdog-timeout-s", "0.5"])
        try:
            with open_bus(broker.channel) as bus:
                summary = deploy_run(scenario, bus, tmp_path / "run", limits, lambda: False, frame_max_age_s=0.5,
                                     start_timeout_s=60.0)  # the drive process starts slowly on a loaded machine
        finally:
            drive.terminate()
            drive.wait(30)
    return summary


def _frames(tmp_path):
    return read_run(tmp_path / "run" / "run.mcap").messages["/can/frames"]


def test_a_deploy_run_steps_logs_and_ends_at_zero_torque(tmp_path) -> None:
    summary = _deploy(tmp_path)
    assert summary["stopped_by"] == "duration" and summary["drive_faults"] == 0
    assert summary["steps"] > 50
    frames = _frames(tmp_path)
    torque_id, estimates_id = (NODE << 5) | cansimple.CMD_SET_INPUT_TORQUE, (NODE << 5) | cansimple.CMD_GET_ENCODER_ESTIMATES
    assert any(m.data["id"] == estimates_id and m.data["direction"] == "rx" for m in frames)
    assert any(m.data["id"] == torque_id and m.data["direction"] == "tx" for m in frames)
    last_torque = [m for m in frames if m.data["id"] == torque_id][-1]
    assert frame_data(last_torque.data)[:4] == bytes(4)  # the last command is 0 N*m
    idle = [m for m in frames if m.data["id"] == (NODE << 5) | cansimple.CMD_SET_AXIS_STATE][-1]
    assert frame_data(idle.data)[0] == cansimple.AXIS_STATE_IDLE and idle.log_time_ns >= last_torque.log_time_ns


def test_a_limit_breach_stops_the_run(tmp_path) -> None:
    summary = _deploy(tmp_path, limits=Limits(hub_angle_rad=0.002))
    assert summary["stopped_by"].startswith("limit: hub angle")
    assert summary["wall_s"] < 1.4
    torque_id = (NODE << 5) | cansimple.CMD_SET_INPUT_TORQUE
    assert frame_data([m for m in _frames(tmp_path) if m.data["id"] == torque_id][-1].data)[:4] == bytes(4)


def test_a_drive_fault_stops_the_run(tmp_path) -> None:
    summary = _deploy(tmp_path, fault_at_s=0.3)
    assert summary["stopped_by"].startswith("drive fault: axis_error")
    assert summary["controller_state"] == "READY"


@pytest.mark.parametrize("field", ["hub_angle_rad", "hub_velocity_rad_s"])
def test_bad_limits_are_refused(field) -> None:
    with pytest.raises(ValueError, match=f"Limits.{field}"):
        Limits(**{field: 0.0})
