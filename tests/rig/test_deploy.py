"""``deploy run`` against the standalone emulated ODrive and CiA 402 drive (``flexlink plant --drive
odrive|cia402`` as its own process, UDS broker): it runs, logs both directions to an MCAP that
``flexlink report`` reads, ends with a controlled stop (ODrive: velocity 0, then IDLE; CiA 402: the
drive's own quick stop, 0x605A = 2 in the shipped EDS, then disable voltage) and leaves the drive ready:
two and three runs in a row against the same drive (CiA 402; ODrive streaming from power-up and not)
all succeed, and ``deploy check`` passes after each. A controller torque limit above the drive's is
refused, the drive's own limit never written."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import time
from contextlib import contextmanager

import can
import numpy as np
import pytest

from firmware_model.weights import Weights, initial_weights
from hil.can.contract import ModeCode
from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.can.protocol import codec, frame_id
from hil.can.transport import open_bus, start_broker
from hil.cli import main
from hil.core.errors import EXIT_INTERRUPTED
from hil.core.settings import SimSettings, prepare
from hil.logs.mcap_log import frame_data, read_run
from hil.nodes.drives import cansimple, cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.emulated_cia402 import EMCY_OVER_CURRENT
from hil.rig.deploy import FIRST_MOTION, DeployDrive, DeployRefused, Limits, bus_trouble, deploy_run
from hil.rig.preflight.cia402 import cia402_checklist, listen_cia402
from hil.rig.preflight.odrive import listen_odrive, odrive_checklist
from hil.rig.scenario import scenario_from_dict

NODE = 4
LIMIT_NM = 0.5
"""The controller's torque limit [N*m at the hub]: below the emulated drives' own (CiA 402 0x6072 x 0x6076 = 1 N*m)."""
ODRIVE_LIMIT_NM = 2.0
"""The emulated ODrive's torque limit (its plant's), as a user states it with --drive-torque-limit-nm."""
WATCHDOG_S = 0.5


def _scenario(profile, duration_s=1.5, fault_at_s=None, limit_nm=LIMIT_NM):
    drive_table = {"profile": profile, "node_id": NODE} | ({} if fault_at_s is None else {"fault_at_s": fault_at_s})
    # the mechanics under test, not the timing: a sensor timeout and frame age this loaded test machine meets
    return scenario_from_dict({"name": "deploy", "duration_s": duration_s, "drive": drive_table,
                               "reference": FIRST_MOTION, "plant": {"torque_limit_nm": limit_nm},
                               "controller_settings": {"sensor_timeout_s": 0.5}})


@contextmanager
def _drive(tmp_path, profile, stream_idle=False, fault_at_s=None):
    """The emulated drive (``flexlink plant``) as its own process on a UDS broker; yields the bus."""
    drive_table = {"profile": profile, "node_id": NODE} | ({} if fault_at_s is None else {"fault_at_s": fault_at_s})
    (tmp_path / "drive.json").write_text(json.dumps({"name": "drive", "duration_s": 120.0, "drive": drive_table}))
    with start_broker(tmp_path / "bus.sock") as broker:
        drive = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--channel", broker.channel, "--scenario",
                                  str(tmp_path / "drive.json"), "--watchdog-timeout-s", str(WATCHDOG_S),
                                  *(["--stream-idle"] if stream_idle else [])])
        try:
            with open_bus(broker.channel) as bus:
                yield bus
        finally:
            drive.terminate()
            drive.wait(30)


def _run(bus, tmp_path, scenario, name="run", limits=Limits(), drive=None, learning=None, save_weights=None):
    if drive is None:
        drive = DeployDrive(drive_torque_limit_nm=ODRIVE_LIMIT_NM if scenario.drive.profile == "odrive" else None)
    return deploy_run(scenario, bus, tmp_path / name, limits, lambda: False, frame_max_age_s=0.5,
                      start_timeout_s=60.0, drive=drive, learning=learning,  # the drive process starts slowly here
                      save_weights=save_weights)


def _listen(bus, seconds):
    """The frames (with their receive time [s]) heard for ``seconds``."""
    heard, end_s = [], time.time() + seconds
    while (left := end_s - time.time()) > 0:
        if (frame := bus.recv(timeout=left)) is not None:
            heard.append((time.time(), frame))
    return heard


def _check(bus, profile):
    """``deploy check``'s lines against the drive on ``bus``."""
    config = prepare(_scenario(profile).settings).config
    if profile == "cia402":
        heard = listen_cia402(bus, NODE, 0, config.period_s, 1.0)
        return cia402_checklist(heard, NODE, LIMIT_NM, config.encoder_counts_per_rev)
    return odrive_checklist(listen_odrive(bus, NODE, 0, 1.0), config.period_s, LIMIT_NM, ODRIVE_LIMIT_NM, WATCHDOG_S)


def _frames(tmp_path, name="run"):
    return read_run(tmp_path / name / "run.mcap").messages["/can/frames"]


def _ids(tmp_path, name="run"):
    return [(m.data["id"], frame_data(m.data)) for m in _frames(tmp_path, name) if m.data["direction"] == "tx"]


def test_a_deploy_run_steps_logs_and_ends_with_velocity_zero_then_idle(tmp_path) -> None:
    with _drive(tmp_path, "odrive") as bus:
        summary = _run(bus, tmp_path, _scenario("odrive"), learning=True)
    assert summary["stopped_by"] == "duration" and summary["drive_faults"] == 0, summary
    assert summary["steps"] > 50 and summary["stop"].endswith("IDLE") and summary["released"]
    modes = [codec("ModeCommand").decode(d)["command"] for i, d in _ids(tmp_path) if i == frame_id("ModeCommand", 0)]
    assert modes[:2] == [ModeCode.LEARNING_ON, ModeCode.ENABLE] and summary["learning"] == "on"
    frames = _frames(tmp_path)
    torque_id, estimates_id = (NODE << 5) | cansimple.CMD_SET_INPUT_TORQUE, (NODE << 5) | cansimple.CMD_GET_ENCODER_ESTIMATES
    assert any(m.data["id"] == estimates_id and m.data["direction"] == "rx" for m in frames)
    sent = _ids(tmp_path)
    mode_id, vel_id = cansimple.arbitration_id(NODE, cansimple.CMD_SET_CONTROLLER_MODE), cansimple.arbitration_id(
        NODE, cansimple.CMD_SET_INPUT_VEL)
    state_id = cansimple.arbitration_id(NODE, cansimple.CMD_SET_AXIS_STATE)
    velocity_mode = sent.index((mode_id, struct.pack("<II", cansimple.CONTROL_MODE_VELOCITY, 1)))
    ours = [(i, d) for i, d in sent if i >> 5 == NODE]
    last_torque = max(k for k, (i, _) in enumerate(sent) if i == torque_id)
    assert sent[last_torque][1][:4] == bytes(4) and last_torque < velocity_mode  # 0 N*m, then velocity control
    assert all(d == struct.pack("<ff", 0.0, 0.0) for i, d in sent[velocity_mode:] if i == vel_id)
    assert ours[-1] == (state_id, struct.pack("<I4x", cansimple.AXIS_STATE_IDLE))  # IDLE last


def test_save_weights_keeps_what_was_learned_loadable_as_initial_weights(tmp_path) -> None:
    path = tmp_path / "learned.npz"
    with _drive(tmp_path, "odrive") as bus:
        summary = _run(bus, tmp_path, _scenario("odrive"), save_weights=path)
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
                 "--out", str(tmp_path / "run"), "--save-weights", str(tmp_path / name),
                 "--drive-torque-limit-nm", str(ODRIVE_LIMIT_NM)])
    err = capsys.readouterr().err
    assert code == 2 and "save_weights" in err and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("profile", ["odrive", "cia402"])
def test_learning_off_from_random_weights_runs_away_and_the_angle_limit_stops_it_under_control(tmp_path, profile):
    """What the first motion needs learning for: the initial weights alone, holding 0 rad at 0.5 N*m, run the
    hub beyond pi rad; the angle limit ends the run, the controlled stop brings it to rest, the drive is left ready."""
    with _drive(tmp_path, profile) as bus:
        summary = _run(bus, tmp_path, _scenario(profile, duration_s=6.0), learning=False)
        items = _check(bus, profile) if profile == "cia402" else []
    print(f"{profile} learning off: {summary['stopped_by']} after {summary['wall_s'] - summary['stop_s'] - summary['release_s']:.2f} s; "
          f"stop from {summary['hub_rate_at_stop_rad_s']:.2f} rad/s in {summary['stop_s']:.3f} s ({summary['stop']})")
    assert summary["stopped_by"].startswith("limit: hub angle"), summary
    assert summary["learning"] == "off" and summary["released"]
    assert all(i.passed for i in items), [i for i in items if not i.passed]


def test_a_limit_breach_stops_the_run(tmp_path) -> None:
    with _drive(tmp_path, "odrive") as bus:
        summary = _run(bus, tmp_path, _scenario("odrive"), limits=Limits(hub_angle_rad=1e-4))
    assert summary["stopped_by"].startswith("limit: hub angle"), summary
    assert summary["wall_s"] < 1.4 + summary["stop_s"] + summary["release_s"]


def test_a_drive_fault_stops_the_run(tmp_path) -> None:
    with _drive(tmp_path, "odrive", fault_at_s=0.3) as bus:
        summary = _run(bus, tmp_path, _scenario("odrive"))
    assert summary["stopped_by"].startswith("drive fault: axis_error")
    assert summary["controller_state"] == "READY"


RPDO1, TPDO1 = cia301.RPDO1_BASE + NODE, cia301.TPDO1_BASE + NODE
SDO_RX = cia301.SDO_RX_BASE + NODE
MASTER_HEARTBEAT = cia301.HEARTBEAT_BASE + DEFAULT_MASTER_NODE_ID


def _last_rpdo1(tmp_path, name="run"):
    """(controlword, target torque [‰]) of the last RPDO1 the run sent."""
    return struct.unpack("<Hh", [d for i, d in _ids(tmp_path, name) if i == RPDO1][-1])


def test_a_cia402_deploy_run_ends_with_a_quick_stop_disarms_the_heartbeat_and_faults_nothing(tmp_path, capsys) -> None:
    with _drive(tmp_path, "cia402") as bus:
        summary = _run(bus, tmp_path, _scenario("cia402"))
        after = _listen(bus, 0.3 + 1.0)  # the EDS's consumer heartbeat time 300 ms, + this machine's latency
    assert summary["stopped_by"] == "duration" and summary["drive_faults"] == 0, summary
    assert summary["steps"] > 50 and summary["stop"].startswith("quick stop: ") and summary["released"]
    assert summary["drive_torque_limit_hub_nm"] == 1.0 and summary["torque_limit_hub_nm"] == LIMIT_NM
    frames = _frames(tmp_path)
    assert any(m.data["id"] == TPDO1 and m.data["direction"] == "rx" for m in frames)
    sent = _ids(tmp_path)
    controlwords = [struct.unpack_from("<H", d)[0] for i, d in sent if i == RPDO1]
    assert controlwords[-1] == states.CW_DISABLE_VOLTAGE and 0x02 in controlwords
    # never written: the drive's max torque 0x6072; armed at the start and disarmed at the end: 0x1016:1
    downloads = [d for i, d in sent if i == SDO_RX and d[0] in cia301.SDO_DOWNLOAD.values()]
    assert not [d for d in downloads if d[1:3] == (0x6072).to_bytes(2, "little")]
    heartbeat_writes = [struct.unpack_from("<I", d, 4)[0] for d in downloads if d[1:4] == b"\x16\x10\x01"]
    assert heartbeat_writes == [DEFAULT_MASTER_NODE_ID << 16 | 300, 0]
    disarm = max(k for k, (i, d) in enumerate(sent) if i == SDO_RX and d[1:4] == b"\x16\x10\x01")
    pre_operational = sent.index((cia301.NMT_ID, bytes((cia301.NMT_PRE_OPERATIONAL, NODE))), disarm)
    last_rpdo1 = max(k for k, (i, _) in enumerate(sent) if i == RPDO1)
    assert last_rpdo1 < disarm < pre_operational
    # the disarm goes out while the master's heartbeat is alive (within the 300-ms consumer time of the last one)
    tx = [m for m in frames if m.data["direction"] == "tx"]
    beats_s = [m.log_time_ns / 1e9 for m in tx[:disarm] if m.data["id"] == MASTER_HEARTBEAT]
    assert tx[disarm].log_time_ns / 1e9 - beats_s[-1] < 0.3
    assert not [f for _, f in after if f.arbitration_id == cia301.EMCY_BASE + NODE], "the drive faulted after the run"
    assert main(["report", str(tmp_path / "run" / "run.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["files"]


def test_a_cia402_limit_breach_stops_the_run(tmp_path) -> None:
    with _drive(tmp_path, "cia402") as bus:
        summary = _run(bus, tmp_path, _scenario("cia402"), limits=Limits(hub_angle_rad=1e-4))
    assert summary["stopped_by"].startswith("limit: hub angle"), summary
    assert _last_rpdo1(tmp_path)[1] == 0 and summary["released"]


def test_a_cia402_drive_fault_stops_the_run_and_the_next_run_resets_it(tmp_path) -> None:
    with _drive(tmp_path, "cia402", fault_at_s=0.3) as bus:
        first = _run(bus, tmp_path, _scenario("cia402"), "first")
        second = _run(bus, tmp_path, _scenario("cia402"), "second")
    assert first["stopped_by"] == f"drive fault: EMCY 0x{EMCY_OVER_CURRENT:04X} (error register 0x03)", first
    assert first["controller_state"] == "READY" and _last_rpdo1(tmp_path, "first") == (states.CW_SHUTDOWN, 0)
    # the drive was left in FAULT: the next run's enable resets it (0x6040 = 0x00, then 0x80) and runs
    assert second["stopped_by"] == "duration" and second["drive_faults"] == 0, second
    resets = [d for i, d in _ids(tmp_path, "second") if i == SDO_RX and d[1:4] == b"\x40\x60\x00"]
    assert [struct.unpack_from("<H", d, 4)[0] for d in resets][:2] == [0x00, states.CW_FAULT_RESET]


def test_the_controllers_limit_above_the_cia402_drives_is_refused_and_the_drive_left_ready(tmp_path) -> None:
    with _drive(tmp_path, "cia402") as bus:
        summary = _run(bus, tmp_path, _scenario("cia402", limit_nm=1.5))
        items = _check(bus, "cia402")
    assert summary["stopped_by"].startswith("refused: the controller's torque limit 1.5 N*m at the hub is above the "
                                            "drive's 1 N*m"), summary
    assert summary["steps"] == 0 and summary["released"]
    assert not [d for i, d in _ids(tmp_path) if i == SDO_RX and d[1:3] == (0x6072).to_bytes(2, "little")
                and d[0] != cia301.SDO_UPLOAD_REQUEST]
    assert all(i.passed for i in items), [i for i in items if not i.passed]


def test_the_controllers_limit_above_a_stated_odrive_limit_is_refused_before_anything(tmp_path) -> None:
    bus = can.Bus(interface="virtual", channel="deploy-refused")
    try:
        with pytest.raises(DeployRefused, match=r"torque_limit_nm = 0.5 N\*m at the hub is above the drive's 0.4 N\*m"):
            deploy_run(_scenario("odrive"), bus, tmp_path / "run", Limits(), lambda: False,
                       drive=DeployDrive(1.0, 0.4))
        # with a 4:1 gear the same motor limit gives 1.6 N*m at the hub: no refusal (no drive: no heartbeat)
        summary = deploy_run(_scenario("odrive"), bus, tmp_path / "run2", Limits(), lambda: False, start_timeout_s=0.1,
                             drive=DeployDrive(4.0, 0.4))
    finally:
        bus.shutdown()
    assert summary["stopped_by"] == "no drive heartbeat" and summary["drive_torque_limit_hub_nm"] == pytest.approx(1.6)
    assert not (tmp_path / "run").exists()


# -- two and three runs in a row, deploy check after each ------------------------------------------------------------
NEEDS_THE_STREAM = {"feedback at the period", "gauge node present"}
"""The odrive check's lines a drive that streams only in closed loop (the non-streaming emulation) cannot pass."""


@pytest.mark.parametrize("profile, stream_idle, runs", [
    ("cia402", False, 3), ("odrive", True, 3), ("odrive", False, 2)], ids=["cia402", "odrive-streaming", "odrive"])
def test_runs_in_a_row_all_succeed_and_deploy_check_passes_after_each(tmp_path, profile, stream_idle, runs) -> None:
    summaries, checks = [], []
    with _drive(tmp_path, profile, stream_idle=stream_idle) as bus:
        for k in range(runs):
            summaries.append(_run(bus, tmp_path, _scenario(profile), f"run{k}"))
            checks.append(_check(bus, profile))
    for k, (summary, items) in enumerate(zip(summaries, checks)):
        print(f"{profile}{' streaming' if stream_idle else ''} run {k}: first step {summary['first_step_s']:.3f} s "
              f"after the enable, stop {summary['stop_s']:.3f} s ({summary['stop']}), release {summary['release_s']:.3f} s, "
              f"unpaired {summary['unpaired_samples']}")
        assert summary["stopped_by"] == "duration" and summary["drive_faults"] == 0, (k, summary)
        assert summary["steps"] > 50 and summary["sensor_timeouts"] == 0 and summary["released"], (k, summary)
        assert summary["unpaired_samples"] <= 2, (k, summary)
        failed = {i.name for i in items if not i.passed}
        allowed = NEEDS_THE_STREAM if profile == "odrive" and not stream_idle else set()
        assert failed <= allowed, (k, [i for i in items if not i.passed])


def test_bus_trouble_names_bus_off_error_passive_and_no_ack() -> None:
    assert bus_trouble(None, can.BusState.ERROR).startswith("adapter bus-off")
    assert bus_trouble(None, can.BusState.PASSIVE).startswith("adapter error-passive")
    assert bus_trouble(None, can.BusState.ACTIVE) is None
    # a state the adapter had from the start (pcan's listen-only is PASSIVE) is no trouble; a change from it is
    assert bus_trouble(None, can.BusState.PASSIVE, can.BusState.PASSIVE) is None
    assert bus_trouble(None, can.BusState.ERROR, can.BusState.PASSIVE).startswith("adapter bus-off")
    error = lambda can_id, data=bytes(8): can.Message(arbitration_id=can_id, data=data, is_error_frame=True)
    assert bus_trouble(error(0x40), None).startswith("adapter bus-off")
    assert bus_trouble(error(0x20), None).startswith("adapter no ACK")
    assert bus_trouble(error(0x04, bytes((0, 0x20, 0, 0, 0, 0, 0, 0))), None).startswith("adapter error-passive")
    assert bus_trouble(error(0x04, bytes(8)), None) is None  # a warning level, not passive
    assert bus_trouble(can.Message(arbitration_id=0x40), None) is None  # a data frame


class _NoAckBus(can.BusABC):
    """A bus whose drive answers (the frames of ``inner``) until ``fail_after_s``, then every send fails as an adapter
    without ACK does (python-can raises ``CanOperationError``)."""

    def __init__(self, inner: can.BusABC, fail_after_s: float) -> None:
        super().__init__(channel="no-ack")
        self.inner, self.fail_at_s = inner, time.monotonic() + fail_after_s

    def send(self, msg, timeout=None):
        if time.monotonic() >= self.fail_at_s:
            raise can.CanOperationError("Transmit buffer full (no ACK)")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self):
        super().shutdown()


def test_an_adapter_that_gets_no_ack_stops_the_run_and_says_so(tmp_path) -> None:
    with _drive(tmp_path, "odrive") as bus:
        # wait for the drive first, then fail the sends a second into the run
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            frame = bus.recv(1.0)
            if frame is not None and frame.arbitration_id == cansimple.arbitration_id(NODE, cansimple.CMD_HEARTBEAT):
                break
        summary = _run(_NoAckBus(bus, 0.5), tmp_path, _scenario("odrive", duration_s=5.0))
    assert summary["stopped_by"].startswith("adapter cannot send (CanOperationError: Transmit buffer full"), summary
    assert summary["bus_trouble"] == summary["stopped_by"]
    assert "stop frames not sent (adapter cannot send" in summary["stop"]
    assert "the drive's own reaction (ODrive watchdog" in summary["stop"]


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
                                                      "plant": {"torque_limit_nm": LIMIT_NM},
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
