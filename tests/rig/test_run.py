"""The orchestrator: CLI, summary, pass criteria, scenario parameter commands, a readable MCAP after SIGTERM."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import can
import pytest

from firmware_model.cortex_m.image_runner import image_target_available
from firmware_model.interface import ControllerState
from flexsim.stop_functions import StopSettings
from hil.can.contract import AckRequest, AckResult, ModeCode
from hil.can.protocol import Decoder, Encoder, database, frame_id
from hil.can.secoc import Key, write_key_file
from hil.cli import main
from hil.core.forked import Forked
from hil.core.settings import prepare
from hil.logs.mcap_log import frame_data, read_run
from hil.logs.report import SOURCE_TRUTH, build_report
from hil.rig import host as hil_host
from hil.rig.criteria import parameter_failures
from hil.rig.host import Host
from hil.rig.run import SPAWN_NODES_ENV, node_role, run_hil, start_node
from hil.rig.scenario import scenario_from_dict, with_overrides
from hil.studies.closed_loop import ClosedLoop

SUMMARY_KEYS = {"transport", "timing", "duration_s", "metrics", "lateness_s", "roundtrip_s", "deadline_misses",
                "frames", "faults_injected", "faults_detected", "controller_state", "passed", "mcap", "parameters"}


def test_cli_json_summary_and_failed_criterion_exit_code(tmp_path, capsys):
    scenario = tmp_path / "expect.toml"
    scenario.write_text('controller = "float"\nduration_s = 1.0\ntiming = "lockstep"\n[pass]\nexpect_fault = "plant_watchdog"\n'
                        'require_converged = false\n')
    code = main(["hil", "run", "--scenario", str(scenario), "--channel", f"uds:{tmp_path / 'bus.sock'}",
                 "--out", str(tmp_path / "run"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 1 and not summary["passed"]
    assert SUMMARY_KEYS <= set(summary)
    assert summary["failures"] == ["expected the plant watchdog to trip; it did not"]
    assert set(summary["frames"]) >= {"sent", "received", "dropped", "bad_crc", "stale", "foreign"}
    run = read_run(summary["mcap"])
    config = run.metadata["run_config"]
    assert json.loads(config["controller_config"])["period_s"] == 0.008 and config["timing"] == "lockstep"
    assert len(run.messages["/timing"]) == 125


def test_configuration_errors_stop_before_anything_runs(tmp_path, capsys):
    code = main(["hil", "run", "--controller", "quantum", "--out", str(tmp_path / "run")])
    assert code == 2 and "quantum" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_sigterm_of_the_orchestrator_leaves_a_readable_mcap(tmp_path):
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "hil", "hil", "run", "--controller", "float", "--duration-s", "30",
                                "--channel", f"uds:{tmp_path / 'bus.sock'}", "--out", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60  # the nodes start slowly on a loaded machine: wait for logged frames
    while time.monotonic() < deadline and _live_frames(out / "run.mcap") <= 100:
        time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    assert process.wait(30) == 143
    run = read_run(out / "run.mcap")
    assert run.complete and len(run.messages["/can/frames"]) > 100
    assert "run_config" in run.metadata


def _live_frames(path):
    """Frames in the complete chunks of a run log still being written (0 before it exists)."""
    return len(read_run(path).messages.get("/can/frames", [])) if path.exists() else 0


def test_sample_unwrapper_follows_wraps_and_ignores_corrupted_counters():
    from hil.can.protocol import SampleUnwrapper

    samples = SampleUnwrapper()
    assert [samples.update(c) for c in (0, 1, 2)] == [0, 1, 2]
    assert samples.update(1189) == 2  # a bit-flipped, unprotected truth counter does not jump ahead
    assert samples.update(3) == 3
    unwrap = SampleUnwrapper()
    unwrap.update(65534)
    assert [unwrap.update(c) for c in (65535, 0, 1)] == [65535, 65536, 65537]


def _lockstep(parameters, seed=4, duration_s=2.0):
    return scenario_from_dict(with_overrides({"name": "param", "controller": "fixed", "duration_s": duration_s,
                                              "timing": "lockstep", "plant": {"seed": seed}, "parameters": parameters,
                                              "pass": {"require_converged": False}}))


def _in_process(settings, **changed):
    """The scenario's own loop in process (its tuned controller settings kept), with ``changed`` fields."""
    parts = prepare(dataclasses.replace(settings, controller_settings={**settings.controller_settings, **changed}))
    return ClosedLoop(parts.plant, parts.controller, parts.reference).run(settings.duration_s).torque_q15


def _run(scenario, tmp_path):
    result = run_hil(scenario, f"uds:{tmp_path / 'bus.sock'}", tmp_path / "run")
    run = read_run(result.mcap)
    return result, run, [m.data["torque_q15"] for m in run.messages["/plant/truth"]]


def test_a_before_enable_learning_rate_write_equals_the_in_process_loop_with_that_rate(tmp_path):
    scenario = _lockstep([{"name": "learning_rate", "value": 0.02, "at": "before_enable"}])  # not the tuned 0.05
    result, run, torques = _run(scenario, tmp_path)
    rate = scenario.parameters[0].value
    assert result.passed, result.summary["failures"]
    assert result.summary["parameters"] | {"commands": None} == {
        "sent": 1, "accepted": 1, "refused": 0, "invalid": 0, "unanswered": 0, "not_sent": 0, "commands": None}
    assert torques == _in_process(scenario.settings, learning_rate=rate)
    assert torques != _in_process(scenario.settings)
    acks = [m.data for m in run.messages["/can/ParamAck"]]
    assert [(a["request"], a["param_id"], a["result"]) for a in acks] == [
        (AckRequest.PARAM_COMMAND, 4, AckResult.ACCEPTED), (AckRequest.MODE_COMMAND, ModeCode.ENABLE, AckResult.ACCEPTED),
        (AckRequest.MODE_COMMAND, ModeCode.DISABLE, AckResult.ACCEPTED)]  # every ModeCommand is answered
    host = [(m.data["id"], m.data["direction"]) for m in run.messages["/can/frames"] if m.data["direction"] == "tx"]
    assert host[:4] == [(frame_id("ParamCommand"), "tx"), (frame_id("SecOcAuth"), "tx"),
                        (frame_id("ModeCommand"), "tx"), (frame_id("SecOcAuth"), "tx")]
    assert result.summary["mode_commands"]["failures"] == [] and result.summary["key"] == "ephemeral"


def test_a_timed_write_pauses_the_controller_is_accepted_and_changes_the_torques_from_there(tmp_path):
    # the host follows the plant through the tap, which may lag the lock-step nodes by a second
    # or more of plant time on a loaded machine: the run goes on long enough after the command
    scenario = _lockstep([{"name": "learning_rate", "value": 0.2, "at_s": 1.0}], duration_s=20.0)  # not the tuned 0.05
    result, run, torques = _run(scenario, tmp_path)
    due = round(1.0 / scenario.settings.plant.period_s)
    assert result.passed, result.summary["failures"]
    [command] = result.summary["parameters"]["commands"]
    assert command["result"] == "accepted" and command["sample"] >= due
    [ack] = [m.data for m in run.messages["/can/ParamAck"] if m.data["request"] == AckRequest.PARAM_COMMAND]
    assert (ack["result"], ack["param_value"]) == (AckResult.ACCEPTED, pytest.approx(0.2))

    states = {m.data["sample_counter"]: m.data["controller_state"] for m in run.messages["/can/TorqueCommand"]}
    # the plant does not wait for the host in lock-step: the pause lasts as many samples as the
    # disable -> write -> ParamAck -> enable exchange happens to take, possibly none (the new
    # learning rate changes the torques all the same)
    paused = [k for k in sorted(states) if states[k] == ControllerState.READY and k < len(torques) - 1]
    start, end = (paused[0], paused[-1]) if paused else (command["sample"] + 1, command["sample"])
    assert start > due and paused == list(range(start, end + 1))
    assert all(states[k] == ControllerState.RUN for k in states if k < start or end < k < len(torques) - 1)
    # the paused samples asked the plant for SS2 (protocol version 4): its torques, within the stop's limit, until RUN
    assert all(abs(torques[k]) <= StopSettings().torque_limit_nm / 2.0 * 32768 for k in paused)
    if paused:
        first_stop = json.loads((result.mcap.parent / "plant.json").read_text())["stop_records"][0]
        assert first_stop["cause"] == "host_disable" and first_stop["ended_at_s"] is not None  # ended by the enable

    unchanged = _in_process(scenario.settings)
    first_changed = next(k for k, (a, b) in enumerate(zip(torques, unchanged)) if a != b)
    assert due < first_changed and first_changed >= start
    assert torques[end + 1:] != unchanged[end + 1:]


class _FakeBus:
    """The host's bus without a broker: records what is sent, receives nothing."""

    def __init__(self):
        self.sent = []

    def send(self, frame):
        self.sent.append(frame)

    def recv(self, timeout=None):
        return None


def _frame(name, signals, **kw):
    return Encoder(0).encode(name, signals, **kw)


def test_the_host_pauses_for_timed_commands_and_reports_answers_other_than_accepted(monkeypatch):
    scenario = _lockstep([{"name": "q", "value": 2.0}, {"name": "reset_weights", "at_s": 0.5}])
    bus = _FakeBus()
    host = Host.for_scenario(scenario, bus, Key(bytes(16)))
    decoder = Decoder(0)

    def sent():
        names = [(d.name, d.signals.get("command")) for d in map(decoder.decode, bus.sent) if d.name != "SecOcAuth"]
        assert len(bus.sent) == 2 * len(names)  # each with its SecOcAuth
        bus.sent.clear()
        return names

    host.on_frame(_frame("HeartbeatPlant", {"node_state": 0, "protocol_version": 2, "uptime_ms": 0}))
    host.on_frame(_frame("HeartbeatController", {"node_state": int(ControllerState.INIT), "protocol_version": 2,
                                                 "uptime_ms": 0}))
    assert sent() == [("ParamCommand", None)]
    host.on_frame(_frame("ParamAck", {"request": AckRequest.PARAM_COMMAND, "param_id": 1, "result": AckResult.ACCEPTED,
                                      "param_value": 1}))  # an answer to another command: ignored
    host.on_frame(_frame("ParamAck", {"request": AckRequest.PARAM_COMMAND, "param_id": 1, "result": AckResult.REFUSED,
                                      "param_value": 2_000_000}, counter=1))
    assert sent() == [("ModeCommand", ModeCode.ENABLE)]
    for k in range(round(0.5 / 0.008) + 1):
        host.on_frame(can.Message(arbitration_id=frame_id("PlantTruthAngles"), data=k.to_bytes(2, "little") + bytes(6),
                                  is_extended_id=False))
    assert sent() == [("ModeCommand", ModeCode.DISABLE), ("ModeCommand", 6)]
    monkeypatch.setattr(hil_host, "ACK_TIMEOUT_S", 0.0)
    time.sleep(0.001)
    host.poll()
    assert sent() == [("ModeCommand", ModeCode.ENABLE)]

    parameters = host.parameters()
    assert (parameters["sent"], parameters["accepted"], parameters["refused"], parameters["unanswered"]) == (2, 0, 1, 1)
    assert parameters["commands"][1]["sample"] == round(0.5 / 0.008)
    assert parameter_failures(parameters) == ["parameter command q = 2 (before enable) was refused",
                                                      "parameter command reset_weights (at 0.5 s) was unanswered"]


def _children(pid):
    """The pids of ``pid``'s live child processes (Linux /proc)."""
    try:
        return [int(p) for p in open(f"/proc/{pid}/task/{pid}/children").read().split()]
    except FileNotFoundError:
        return []


def _process_name(pid):
    return open(f"/proc/{pid}/comm").read().strip()


def _alive(pid):
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux only")
@pytest.mark.parametrize("timing, duration_s, processes, truth_lag", [
    ("realtime", 60, ["controller", "plant", "uds-broker"], 300),
    # lock-step draws its figures beside the run (matplotlib imported in a worker); 600 s so it is still running;
    # it logs 4000 frames in ~0.3 s, before the truth tap's first second: the truth is checked in real time only
    ("lockstep", 600, ["controller", "plant", "report-figures", "uds-broker"], None),
])
def test_sigkill_of_the_orchestrator_leaves_no_process_behind(tmp_path, timing, duration_s, processes,
                                                             truth_lag: int | None):
    """Broker, controller, plant (and in lock-step the figure worker) are gone a few seconds after a ``kill -9``."""
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "hil", "hil", "run", "--duration-s", str(duration_s),
                                "--timing", timing, "--out", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _live_frames(out / "run.mcap") <= 4000:  # several decode batches (≈ 9 frames per sample)
        time.sleep(0.2)
    children = _children(process.pid)
    # the auto channel's UDS broker, controller, plant (all three forked), in lock-step the report's figure worker
    assert sorted(node_role(pid) or _process_name(pid) for pid in children) == processes
    process.send_signal(signal.SIGKILL)
    process.wait(10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(pid) for pid in children):
        time.sleep(0.1)
    left = [pid for pid in children if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert left == []
    run = read_run(out / "run.mcap")  # the killed run's decoded topics: all but the last batch
    raw_torque = sum(m.data["id"] == frame_id("TorqueCommand") for m in run.messages["/can/frames"])
    assert raw_torque > 300 and len(run.messages.get("/can/TorqueCommand", [])) >= raw_torque - 150  # one batch: 125
    if truth_lag is not None:  # the plant's truth too: its step log flushes every 125 samples, the tap every second
        assert len(run.messages.get("/plant/truth", [])) >= raw_torque - truth_lag
        assert build_report(out / "run.mcap").trajectory_source == SOURCE_TRUTH


def _node_pid(orchestrator_pid, name):
    for pid in _children(orchestrator_pid):
        if node_role(pid) == name:
            return pid
    raise AssertionError(f"no {name} node under {orchestrator_pid}")


def _stall_a_node(process, out, node):
    """Once the run logs frames, SIGSTOP ``node`` for 0.3 s, SIGCONT it; the run's JSON summary."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _live_frames(out / "run.mcap") <= 300:
        time.sleep(0.1)
    pid = _node_pid(process.pid, node)
    os.kill(pid, signal.SIGSTOP)
    time.sleep(0.3)
    os.kill(pid, signal.SIGCONT)
    return json.loads(process.communicate(timeout=120)[0])


@pytest.mark.parametrize("node", ["plant", "controller"])
def test_a_sigstop_of_a_node_tells_harness_from_controller(node, tmp_path):
    """SIGSTOP 0.3 s, SIGCONT: a stopped plant is a harness overrun (run invalid, exit 3); a stopped controller
    is the controller going silent (its watchdog trip, exit 1), not a harness overrun of the plant."""
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "hil", "hil", "run", "--duration-s", "6", "--out", str(out),
                                "--json", "--channel", f"uds:{tmp_path / 'bus.sock'}"],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    summary = _stall_a_node(process, out, node)
    harness, trips = summary["harness"], summary["faults_detected"]["plant_watchdog_trips"]
    if node == "plant":
        assert process.returncode == 3 and summary["invalid"] and not summary["passed"]
        assert harness["plant_overruns"] >= 1 and harness["worst_lateness_s"] >= 0.2
        assert summary["failures"][0].startswith("INVALID run")
    else:  # the plant sees a controller gone silent; the controller process knows it was not scheduled
        assert trips - harness["watchdog_trips"] >= 1  # a trip the plant's own lateness did not cause
        assert harness["controller_overruns"] >= 1 and harness["worst_controller_gap_s"] >= 0.2
        assert process.returncode == 3 and summary["invalid"] and not summary["passed"]


@pytest.mark.parametrize("controller", ["fixed", pytest.param("pil", marks=[pytest.mark.slow, pytest.mark.skipif(
    not image_target_available(), reason="no `make image` in firmware_model/c (the C application image)")])])
@pytest.mark.parametrize("node", ["plant", "controller"])
def test_with_recover_the_run_continues_after_a_sigstop_of_either_node(node, controller, tmp_path):
    """SIGSTOP 0.3 s (about 37 samples, more than 16: the rolling counter alone cannot resync), SIGCONT.
    With ``recover = true`` the host answers the FAULT with reset + enable, the controller resyncs its sample
    counter from the plant's heartbeat, the plant re-arms its watchdog, and the last 2 s are answered again
    (the Python node, and the firmware image in the emulator: ``controller = "pil"``)."""
    scenario = tmp_path / "recover.toml"
    scenario.write_text(f'name = "recover"\ncontroller = "{controller}"\nduration_s = 8.0\nrecover = true\n')
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "hil", "hil", "run", "--scenario", str(scenario), "--json",
                                "--out", str(out), "--channel", f"uds:{tmp_path / 'bus.sock'}"],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    summary = _stall_a_node(process, out, node)
    detected = summary["faults_detected"]
    assert detected["plant_watchdog_trips"] + detected["controller_sensor_timeouts"] >= 1  # the stall did fault the loop
    assert summary["recoveries"] >= 1 and summary["resyncs"] >= 1
    # a stopped controller trips the plant's watchdog; after a stopped plant the controller's answers to the samples it
    # caught up with are late answers, which feed the watchdog: then only the controller's sensor timeout faulted
    assert detected["plant_watchdog_trips"] >= (node == "controller")
    assert summary["watchdog_rearms"] >= min(1, detected["plant_watchdog_trips"])
    answered = [m.data["answered"] for m in read_run(out / "run.mcap").messages["/timing"]]
    tail = answered[-250:]  # the last 2 s
    assert len(answered) >= 900 and sum(tail) >= 0.95 * len(tail)


def test_one_clock_for_all_topics_of_a_sample(tmp_path):
    """/plant/truth and /timing of sample k are stamped on the clock of the CAN frames of sample k: the SensorFrame
    that starts it is within the send path's delay (median < 2 ms; it was 548 ms, the whole log shifted), the
    truth frame (sent after the torque answer since the torque-first change) within a round trip more."""
    scenario = scenario_from_dict(with_overrides({"name": "clock", "controller": "float", "duration_s": 3.0,
                                                  "timing": "lockstep"}))
    result = run_hil(scenario, f"uds:{tmp_path / 'bus.sock'}", tmp_path / "run")
    run = read_run(result.mcap)
    can_truth = {}
    unwrap = None
    for m in run.messages["/can/PlantTruthAngles"]:
        counter = m.data["sample_counter"]
        unwrap = counter if unwrap is None else unwrap + (counter - unwrap) % 65536
        can_truth[unwrap] = m.log_time_ns
    sensor = [m.log_time_ns for m in run.messages["/can/SensorFrame"]]  # lock-step: one per sample, in order
    offsets_s = [abs(m.log_time_ns - sensor[m.data["sample"]]) * 1e-9 for m in run.messages["/plant/truth"]]
    assert len(offsets_s) == len(sensor) == 375
    assert sorted(offsets_s)[len(offsets_s) // 2] < 0.002 and max(offsets_s) < 0.1
    truth_lag_s = [(can_truth[m.data["sample"]] - m.log_time_ns) * 1e-9 for m in run.messages["/plant/truth"]]
    assert 0 <= sorted(truth_lag_s)[len(truth_lag_s) // 2] < 0.01
    timing = {m.data["sample"]: m.log_time_ns for m in run.messages["/timing"]}
    truth = {m.data["sample"]: m.log_time_ns for m in run.messages["/plant/truth"]}
    assert timing == truth


def test_ctrl_c_in_the_tap_is_a_flag_read_between_frames_never_an_exception_inside_a_write():
    """A KeyboardInterrupt raised inside an MCAP write left half a record in the chunk (the killed
    file then held a garbage channel id); inside the tap, SIGINT only sets a flag."""
    import os
    import signal

    from hil.rig.run import _SigintFlag

    before = signal.getsignal(signal.SIGINT)
    with _SigintFlag() as sigint:
        os.kill(os.getpid(), signal.SIGINT)
        assert sigint.requested
    assert signal.getsignal(signal.SIGINT) is before


def test_the_plant_node_applies_a_plant_change_logs_it_and_matches_the_in_process_loop(tmp_path):
    scenario = scenario_from_dict(with_overrides({
        "name": "payload", "controller": "fixed", "duration_s": 2.0, "timing": "lockstep", "plant": {"seed": 3},
        "pass": {"require_converged": False}, "plant_change": [{"at_s": 1.0, "tip_mass_kg": 0.1}]}))
    result, run, torques = _run(scenario, tmp_path)
    assert result.passed, result.summary["failures"]
    [change] = [m.data for m in run.messages["/plant/change"]]
    assert (change["time_s"], change["tip_mass_kg"], change["change"], change["final"]) == (1.0, 0.1, 0, True)
    assert torques == _in_process(scenario.settings)  # the change, bit for bit as in process
    unchanged = dataclasses.replace(scenario.settings, plant=dataclasses.replace(scenario.settings.plant, plant_changes=()))
    assert torques[:125] == _in_process(unchanged)[:125] and torques[126:] != _in_process(unchanged)[126:]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no os.fork here")
@pytest.mark.parametrize("spawned", [False, True])
def test_a_node_started_by_the_run_writes_to_its_log_and_ends_with_its_verbs_status(spawned, tmp_path, monkeypatch):
    """Forked (the default here: one thread) or spawned (``$FLEXLINK_SPAWN_NODES``): the verb's error line on the
    log (not on this test's captured stderr) and its exit status 2 (``node_role`` of a running forked node: the
    SIGSTOP tests)."""
    if spawned:
        monkeypatch.setenv(SPAWN_NODES_ENV, "1")
    log = tmp_path / "node.log"
    with open(log, "wb") as output:
        node = start_node(["report", str(tmp_path / "missing.mcap")], output)
    assert isinstance(node, Forked) is not spawned
    assert node.wait(60) == 2
    assert "flexlink report: error:" in log.read_text()


def test_the_log_holds_every_frame_the_nodes_and_the_host_sent_and_the_broker_was_forked(tmp_path, monkeypatch):
    """The wind-down ends when the tap holds what the nodes (their reports' send counts) and the host sent, and not
    before: the MCAP's raw frames are exactly that many, the host's coming back as ``tx``. The broker of the run is
    forked from the orchestrator (its process name), as the nodes are."""
    from hil.rig import run as run_module

    forked, fork_broker = [], run_module.fork_broker
    monkeypatch.setattr(run_module, "fork_broker", lambda path: forked.append(path) or fork_broker(path))
    result, run, _ = _run(_lockstep([]), tmp_path)
    frames = run.messages["/can/frames"]
    sent = sum(json.loads((tmp_path / "run" / f"{name}.json").read_text())["send_path"]["sent"]
               for name in ("plant", "controller"))
    tx = sum(m.data["direction"] == "tx" for m in frames)
    assert tx >= 4 and len(frames) == sent + tx  # enable and disable, each with its SecOcAuth
    assert result.summary["frames"]["dropped"] == 0 and forked == [tmp_path / "bus.sock"]


WALL_CLOCK_FIELDS = {"TelemetryTiming": ("crc", "step_time_us")}
"""What the controller measures on the wall clock, per message (the C step takes less of it); both nodes'
heartbeats (``uptime_ms``, sent per 100 ms of wall time) and the controller's trip sync SecOcAuth on them are
wall-clock records too (``HEARTBEATS``)."""
HEARTBEATS = ("HeartbeatController", "HeartbeatPlant")


def _bus_record(run):
    """Per message name, the rx frames in bus order: raw bytes, or the decoded signals less the wall-clock fields."""
    db, by_name = database(), {}
    for m in run.messages["/can/frames"]:
        if m.data["direction"] != "rx":
            continue
        message, data = db.get_message_by_frame_id(m.data["id"]), frame_data(m.data)
        if message.name in HEARTBEATS or (message.name == "SecOcAuth"
                                           and message.decode(data)["secured_message"] in HEARTBEATS):
            continue
        if message.name in WALL_CLOCK_FIELDS:
            signals = message.decode(data, scaling=False)
            data = tuple(v for k, v in sorted(signals.items()) if k not in WALL_CLOCK_FIELDS[message.name])
        by_name.setdefault(message.name, []).append(data)
    return by_name


def test_a_lockstep_run_logs_the_same_frames_with_the_compiled_c_step_and_the_python_step(tmp_path):
    """``--fixed-step`` (``auto``: the C in lock-step) changes which code runs the fixed-point step, not one bit of
    the run: with one key, every frame the nodes sent (bytes, MACs included; the wall-clock records aside:
    ``WALL_CLOCK_FIELDS``) and every truth record are the same with the compiled C step and with the Python model,
    and the summary names the step that ran."""
    key_file = write_key_file(tmp_path / "secoc.key")
    scenario = _lockstep([{"name": "learning_rate", "value": 0.02, "at": "before_enable"}], seed=6)
    runs = {}
    for step in ("c", "python"):
        result = run_hil(scenario, f"uds:{tmp_path / step}.sock", tmp_path / step, key_file=key_file, fixed_step=step)
        assert result.passed, result.summary["failures"]
        assert result.summary["controller_step"] == step
        run = read_run(result.mcap)
        runs[step] = _bus_record(run), [m.data for m in run.messages["/plant/truth"]]
    (c_frames, c_truth), (python_frames, python_truth) = runs["c"], runs["python"]
    assert len(c_truth) == 250 and c_truth == python_truth
    assert {len(c_frames[name]) for name in ("TorqueCommand", "SensorFrame", "TelemetryTiming", "TelemetryCost")} == {250}
    assert c_frames.keys() == python_frames.keys() and len(c_frames) >= 10
    for name, frames in c_frames.items():
        assert frames == python_frames[name], name


def test_without_a_compiler_the_run_takes_the_python_step_and_says_so_in_one_line(monkeypatch, capsys):
    from hil.core import controllers
    from hil.rig.run import controller_step

    scenario = _lockstep([])
    assert controller_step(scenario, "auto") == "c" and capsys.readouterr().err == ""
    assert controller_step(scenario, "python") == "python"
    monkeypatch.setattr(controllers.shutil, "which", lambda tool: None)
    assert controller_step(scenario, "auto") == "python"
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith("flexlink: note: the C step cannot be built (gcc and make not found)") and "Python" in line
    realtime = scenario_from_dict(with_overrides({"name": "rt", "controller": "fixed", "timing": "realtime"}))
    assert controller_step(realtime, "auto") == "python" and capsys.readouterr().err == ""  # real time: no C by default
