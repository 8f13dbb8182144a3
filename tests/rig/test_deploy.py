"""``deploy run`` against the standalone emulated ODrive and CiA 402 drive (``flexlink plant --drive
odrive|cia402`` as its own process, UDS broker): it runs, logs both directions to an MCAP that
``flexlink report`` reads, and always ends with the drive at zero torque (ODrive: IDLE; CiA 402:
controlword shutdown, target torque 0) — after its duration, a limit breach or a drive fault. With
cia402 the drive faults (EMCY 0x8130) within its consumer heartbeat time once the master stops."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from firmware_model.weights import Weights, initial_weights
from hil.core.settings import SimSettings, prepare

from hil.can.transport import open_bus, start_broker
from hil.core.errors import EXIT_INTERRUPTED
from hil.logs.mcap_log import frame_data, read_run
from hil.cli import main
from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.nodes.drives import cansimple, cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.emulated_cia402 import CONSUMER_HEARTBEAT_MS, EMCY_HEARTBEAT, EMCY_OVER_CURRENT
from hil.rig.deploy import Limits, deploy_run
from hil.rig.scenario import scenario_from_dict

NODE = 4


def _deploy(tmp_path, limits=Limits(), fault_at_s=None, duration_s=1.5, profile="odrive", listen_after_s=0.0,
            save_weights=None):
    """The summary, and the frames (with their receive time [s]) heard for ``listen_after_s`` after the run."""
    drive_table = {"profile": profile, "node_id": NODE} | ({} if fault_at_s is None else {"fault_at_s": fault_at_s})
    # the mechanics under test, not the timing: a sensor timeout and frame age this loaded test machine meets
    scenario = scenario_from_dict({"name": "deploy", "duration_s": duration_s, "drive": drive_table,
                                   "controller_settings": {"sensor_timeout_s": 0.5}})
    (tmp_path / "drive.json").write_text(json.dumps({"name": "drive", "duration_s": 30.0, "drive": drive_table}))
    after = []
    with start_broker(tmp_path / "bus.sock") as broker:
        drive = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--channel", broker.channel, "--scenario",
                                  str(tmp_path / "drive.json"), "--watchdog-timeout-s", "0.5"])
        try:
            with open_bus(broker.channel) as bus:
                summary = deploy_run(scenario, bus, tmp_path / "run", limits, lambda: False, frame_max_age_s=0.5,
                                     start_timeout_s=60.0,  # the drive process starts slowly on a loaded machine
                                     save_weights=save_weights)
                end_s = time.time() + listen_after_s
                while (left := end_s - time.time()) > 0:
                    if (frame := bus.recv(timeout=left)) is not None:
                        after.append((time.time(), frame))
        finally:
            drive.terminate()
            drive.wait(30)
    return summary, after


def _frames(tmp_path):
    return read_run(tmp_path / "run" / "run.mcap").messages["/can/frames"]


def test_a_deploy_run_steps_logs_and_ends_at_zero_torque(tmp_path) -> None:
    summary, _ = _deploy(tmp_path)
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


def test_save_weights_keeps_what_was_learned_loadable_as_initial_weights(tmp_path) -> None:
    path = tmp_path / "learned.npz"
    summary, _ = _deploy(tmp_path, save_weights=path)
    assert summary["stopped_by"] == "duration" and summary["saved_weights"] == str(path)
    assert summary["supervisor_freezes"] == 0  # the learning supervisor's default bounds: a nominal run
    learned = Weights.load(path)
    start = initial_weights(prepare(SimSettings()).config)
    assert learned.hidden.shape == start.hidden.shape
    assert not np.array_equal(learned.hidden, start.hidden)  # the run learned (default: learning on)
    controller = prepare(SimSettings(weights_path=str(path))).controller  # the initial-weights path
    assert np.array_equal(controller.weights.hidden, learned.hidden)  # Q.M masters: exact both ways


@pytest.mark.parametrize("name,message", [("w.txt", "ending in .npz"), ("missing/w.npz", "does not exist")])
def test_bad_save_weights_is_a_one_line_error_before_anything_runs(tmp_path, capsys, name, message) -> None:
    (tmp_path / "deploy.json").write_text(json.dumps({"name": "deploy", "duration_s": 1.0,
                                                      "drive": {"profile": "odrive", "node_id": NODE}}))
    code = main(["deploy", "run", "--channel", "vcan-none", "--scenario", str(tmp_path / "deploy.json"),
                 "--out", str(tmp_path / "run"), "--save-weights", str(tmp_path / name)])
    err = capsys.readouterr().err
    assert code == 2 and "save_weights" in err and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_a_limit_breach_stops_the_run(tmp_path) -> None:
    summary, _ = _deploy(tmp_path, limits=Limits(hub_angle_rad=0.002))
    assert summary["stopped_by"].startswith("limit: hub angle")
    assert summary["wall_s"] < 1.4
    torque_id = (NODE << 5) | cansimple.CMD_SET_INPUT_TORQUE
    assert frame_data([m for m in _frames(tmp_path) if m.data["id"] == torque_id][-1].data)[:4] == bytes(4)


def test_a_drive_fault_stops_the_run(tmp_path) -> None:
    summary, _ = _deploy(tmp_path, fault_at_s=0.3)
    assert summary["stopped_by"].startswith("drive fault: axis_error")
    assert summary["controller_state"] == "READY"


RPDO1, TPDO1 = cia301.RPDO1_BASE + NODE, cia301.TPDO1_BASE + NODE
MASTER_HEARTBEAT = cia301.HEARTBEAT_BASE + DEFAULT_MASTER_NODE_ID


def _last_rpdo1(tmp_path):
    """(controlword, target torque [‰]) of the last RPDO1 the run sent."""
    return struct.unpack("<Hh", frame_data([m for m in _frames(tmp_path) if m.data["id"] == RPDO1][-1].data))


def test_a_cia402_deploy_run_steps_logs_reports_and_ends_at_zero_torque(tmp_path, capsys) -> None:
    summary, after = _deploy(tmp_path, profile="cia402", listen_after_s=CONSUMER_HEARTBEAT_MS / 1000 + 1.0)
    assert summary["stopped_by"] == "duration" and summary["drive_faults"] == 0, summary
    assert summary["steps"] > 50
    frames = _frames(tmp_path)
    assert any(m.data["id"] == TPDO1 and m.data["direction"] == "rx" for m in frames)
    assert any(m.data["id"] == cia301.SYNC_ID and m.data["direction"] == "tx" for m in frames)
    torques = [struct.unpack("<Hh", frame_data(m.data))[1] for m in frames if m.data["id"] == RPDO1]
    assert any(torques)
    assert _last_rpdo1(tmp_path) == (states.CW_SHUTDOWN, 0)
    beats = [m for m in frames if m.data["id"] == MASTER_HEARTBEAT and m.data["direction"] == "tx"]
    assert len(beats) >= 10 and all(frame_data(m.data) == bytes((cia301.STATE_OPERATIONAL,)) for m in beats)
    # the master stopped: the drive's consumer heartbeat 0x1016 trips within its time (+ this machine's latency)
    emcy = [(t, f) for t, f in after if f.arbitration_id == cia301.EMCY_BASE + NODE
            and struct.unpack_from("<H", bytes(f.data))[0] == EMCY_HEARTBEAT]
    assert emcy, "no EMCY 0x8130 after the master's heartbeat stopped"
    assert emcy[0][0] - beats[-1].log_time_ns / 1e9 <= CONSUMER_HEARTBEAT_MS / 1000 + 0.3
    assert main(["report", str(tmp_path / "run" / "run.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["files"]


def test_a_cia402_limit_breach_stops_the_run_at_zero_torque(tmp_path) -> None:
    summary, _ = _deploy(tmp_path, limits=Limits(hub_angle_rad=0.002), profile="cia402")
    assert summary["stopped_by"].startswith("limit: hub angle")
    assert summary["wall_s"] < 1.4
    assert _last_rpdo1(tmp_path) == (states.CW_SHUTDOWN, 0)


def test_a_cia402_drive_fault_stops_the_run_at_zero_torque(tmp_path) -> None:
    summary, _ = _deploy(tmp_path, fault_at_s=0.3, profile="cia402")
    assert summary["stopped_by"] == f"drive fault: EMCY 0x{EMCY_OVER_CURRENT:04X} (error register 0x03)", summary
    assert summary["controller_state"] == "READY"
    assert _last_rpdo1(tmp_path) == (states.CW_SHUTDOWN, 0)


@pytest.mark.parametrize("field", ["hub_angle_rad", "hub_velocity_rad_s"])
def test_bad_limits_are_refused(field) -> None:
    with pytest.raises(ValueError, match=f"Limits.{field}"):
        Limits(**{field: 0.0})


def _wait_for(bus, can_id: int, timeout_s: float) -> bool:
    """True once a frame of ``can_id`` arrives on ``bus`` within ``timeout_s`` [s]."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        frame = bus.recv(timeout=left)
        if frame is not None and frame.arbitration_id == can_id:
            return True
    return False


def test_ctrl_c_of_deploy_run_stops_at_zero_torque_finalises_the_log_and_exits_130(tmp_path) -> None:
    drive_table = {"profile": "odrive", "node_id": NODE}
    (tmp_path / "drive.json").write_text(json.dumps({"name": "drive", "duration_s": 120.0, "drive": drive_table}))
    (tmp_path / "deploy.json").write_text(json.dumps({"name": "deploy", "duration_s": 60.0, "drive": drive_table,
                                                      "controller_settings": {"sensor_timeout_s": 0.5}}))
    torque_id = cansimple.arbitration_id(NODE, cansimple.CMD_SET_INPUT_TORQUE)
    with start_broker(tmp_path / "bus.sock") as broker, open_bus(broker.channel) as bus:
        drive = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--channel", broker.channel, "--scenario",
                                  str(tmp_path / "drive.json"), "--watchdog-timeout-s", "0.5"])
        deploy = None
        try:  # the processes start slowly on a loaded machine
            assert _wait_for(bus, cansimple.arbitration_id(NODE, cansimple.CMD_HEARTBEAT), 60.0), "no drive heartbeat"
            deploy = subprocess.Popen([sys.executable, "-m", "hil", "deploy", "run", "--channel", broker.channel,
                                       "--scenario", str(tmp_path / "deploy.json"), "--out", str(tmp_path / "run")],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            assert _wait_for(bus, torque_id, 60.0), "the deploy run sent no torque command"
            deploy.send_signal(signal.SIGINT)
            out, err = deploy.communicate(timeout=60)
        finally:
            if deploy is not None and deploy.poll() is None:
                deploy.kill()
            drive.terminate()
            drive.wait(30)
    assert deploy.returncode == EXIT_INTERRUPTED, (out, err)
    assert "Traceback" not in err and err.splitlines()[-1].startswith("flexlink deploy: interrupted: ")
    assert "stopped_by: stop signal" in out
    run = read_run(tmp_path / "run" / "run.mcap")
    assert run.complete and run.metadata["summary"]["stopped_by"] == "stop signal"
    torques = [m for m in run.messages["/can/frames"] if m.data["id"] == torque_id]
    assert torques and frame_data(torques[-1].data)[:4] == bytes(4)  # the last command is 0 N*m
