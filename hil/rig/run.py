"""The HIL orchestrator: plant and controller as separate processes on one CAN bus, one MCAP.

``run_hil(scenario, channel, out_dir)``:

1. resolves the channel (``auto``: ``vcan0`` if it opens, else a UDS broker under a temp dir;
   ``uds:PATH`` starts a broker there unless one answers) and writes the resolved scenario to
   ``out_dir/scenario.json`` for the nodes;
2. opens its own bus (the tap), starts ``python -m hil controller`` and ``python -m hil plant``
   (stdout/stderr in ``out_dir/*.log``), sends ModeCommand enable once both nodes'
   heartbeats show up (after the scenario's ``before_enable`` parameter commands, each
   answered by a ParamAck); the plant starts sampling when the controller reports RUN;
   at a timed command's sample the host disables, sends the due commands one ParamAck at a
   time and enables again (``_Host``; writes are accepted only in INIT/READY);
3. logs every frame on the bus to ``out_dir/run.mcap`` while the plant runs (``/can/frames``;
   frames the orchestrator sends are ``tx``: the host sends on a bus connection of its own and
   the tap logs them when they come back, at their place in the bus order, which is the order
   the controller received them in), decodes them onto ``/can/<Message>`` once the run
   is over (``TapLog``: the decoding stays out of the nodes' CPU time); when the plant
   process ends, SIGTERMs the controller and reads both nodes' reports: per-step plant truth
   on ``/plant/truth`` and timing on ``/timing``, metadata ``run_config`` (plant config,
   controller kind and full ``ControllerConfig``, timing mode, scenario) and ``summary``;
4. scores the run (``hil.core.metrics.run_metrics`` on plant truth) against the scenario's pass
   criteria; every parameter command must be answered *accepted* (summary ``parameters``).

A Ctrl-C or SIGTERM of the orchestrator stops the nodes and still finalises the MCAP.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections import deque
from contextlib import ExitStack
from datetime import datetime
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.core.configure import controller_config_for
from hil.can.contract import AckRequest, AckResult, ModeCode
from hil.logs.mcap_log import RunLog, sigterm_as_exit
from hil.core.metrics import run_metrics
from hil.core.plant import Plant
from hil.can.protocol import Decoder, Encoder, SampleUnwrapper, frame_id
from hil.rig.scenario import HostCommand, RESET_WEIGHTS, Scenario
from hil.core.jsonvalue import to_json_value
from hil.nodes.timing import percentiles
from hil.can.transport import open_bus, start_broker
from hil.can.transport.uds import CHANNEL_PREFIX, socket_path

STATE_INIT, STATE_READY = 0, 1
ENABLE_RETRY_S = 1.0
ACK_TIMEOUT_S = 1.0
HOST_DISCARD_S = 0.1
ACK_RESULTS = {result: result.name.lower() for result in AckResult}
UNANSWERED = "unanswered"
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
REALTIME_SLACK_S = 30.0
LOCKSTEP_WALL_PER_SIM = 10.0
TAP_RECEIVE_BUFFER_BYTES = 16 << 20
REJECTION_KEYS = ("wrong_length", "bad_crc", "repeated", "out_of_order", "stale", "undecodable", "foreign")


@dataclasses.dataclass
class RunResult:
    """A finished (or interrupted) run: the summary dict, whether it passed, the MCAP path."""

    summary: dict[str, Any]
    passed: bool
    mcap: Path


def run_hil(scenario: Scenario, channel: str = "auto", out_dir: Path | None = None) -> RunResult:
    """Run ``scenario`` as a HIL test on ``channel`` (see the module docstring)."""
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir(scenario.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_path = out_dir / "scenario.json"
    scenario_path.write_text(json.dumps(scenario.data, indent=1))
    run_config = _run_config(scenario)
    with ExitStack() as stack:
        channel, transport = _resolve_channel(channel, stack)
        tap = open_bus(channel)
        stack.callback(tap.shutdown)
        _enlarge_receive_buffer(tap)
        host_bus = open_bus(channel)
        stack.callback(host_bus.shutdown)
        log = stack.enter_context(RunLog(out_dir / "run.mcap"))
        stack.enter_context(sigterm_as_exit())
        log.add_metadata("run_config", run_config | {"transport": transport, "channel": channel})
        nodes = _Nodes(channel, scenario_path, out_dir)
        stack.callback(nodes.stop)
        tap_stats = _tap(log, tap, _Host.for_scenario(scenario, host_bus), nodes)
        nodes.stop()
        summary = _summarise(scenario, transport, nodes, tap_stats, log)
        summary["mcap"] = str(log.path)
        log.add_metadata("summary", {k: v for k, v in summary.items() if k != "mcap"})
    return RunResult(summary, bool(summary["passed"]), out_dir / "run.mcap")


def default_out_dir(name: str) -> Path:
    """``runs/<YYYYmmdd-HHMMSS>-<name>`` under the current directory."""
    return Path("runs") / f"{datetime.now():%Y%m%d-%H%M%S}-{name}"


def _resolve_channel(channel: str, stack: ExitStack) -> tuple[str, str]:
    if channel == "auto":
        try:
            open_bus("vcan0").shutdown()
            return "vcan0", "socketcan"
        except (OSError, can.CanError):
            tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="flexlink-bus-")))
            channel = f"{CHANNEL_PREFIX}{tmp / 'bus.sock'}"
    if channel.startswith(CHANNEL_PREFIX):
        try:
            open_bus(channel).shutdown()
        except can.CanError:
            stack.enter_context(start_broker(socket_path(channel)))
        return channel, "uds"
    return channel, "socketcan"


def _enlarge_receive_buffer(bus: can.BusABC) -> None:
    """Give the tap's SocketCAN socket room for lock-step bursts (no-op for the UDS bus)."""
    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, TAP_RECEIVE_BUFFER_BYTES)
            return
        except OSError:
            continue


class _Nodes:
    """The plant and controller processes of one run."""

    def __init__(self, channel: str, scenario_path: Path, out_dir: Path) -> None:
        self.reports = {name: out_dir / f"{name}.json" for name in ("plant", "controller")}
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        for name in ("controller", "plant"):
            self.reports[name].unlink(missing_ok=True)
            with open(out_dir / f"{name}.log", "wb") as output:
                self.processes[name] = subprocess.Popen(
                    [sys.executable, "-m", "hil", name, "--channel", channel, "--scenario", str(scenario_path),
                     "--report", str(self.reports[name])],
                    stdout=output, stderr=subprocess.STDOUT, env=os.environ | {"PYTHONUNBUFFERED": "1"})

    def stop(self) -> None:
        """SIGTERM every node still running (the plant first), SIGKILL after ``STOP_TIMEOUT_S``."""
        for name in ("plant", "controller"):
            process = self.processes[name]
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()

    def exit_codes(self) -> dict[str, int | None]:
        """Each node's exit status (None while running)."""
        return {name: p.poll() for name, p in self.processes.items()}

    def report(self, name: str) -> dict[str, Any] | None:
        """A node's JSON report, or None when it wrote none."""
        path = self.reports[name]
        try:
            return json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None


def _tap(log: RunLog, bus: can.BusABC, host: _Host, nodes: _Nodes) -> dict[str, Any]:
    """Log every frame until the plant process ends, handing each to the ``host`` (``_Host.on_frame``)."""
    scenario = host.scenario
    frames = TapLog(log, Decoder(scenario.node_id))
    duration_s = scenario.settings.duration_s
    budget_s = START_TIMEOUT_S + (duration_s * LOCKSTEP_WALL_PER_SIM if scenario.timing == "lockstep"
                                  else duration_s + REALTIME_SLACK_S)
    deadline = time.monotonic() + budget_s
    try:
        while nodes.processes["plant"].poll() is None and time.monotonic() < deadline:
            if nodes.processes["controller"].poll() is not None:
                break
            host.poll()
            frame = bus.recv(timeout=0.05)
            if frame is not None:
                frames.add(frame, host.direction(frame))
                host.on_frame(frame)
        _drain(frames, bus, host)
    finally:
        frames.decode_all()
    return {"counters": frames.decoder.counters.as_dict(), "timed_out": time.monotonic() >= deadline,
            "parameters": host.parameters()}


class TapLog:
    """The tap's frames: raw on ``/can/frames`` as they arrive, decoded by ``decode_all`` later.

    Checking and decoding a frame (E2E, cantools scaling, JSON of the signals) costs several
    times what logging the raw frame costs; deferring it to the end of the run keeps the tap
    from taking CPU the nodes need (the vcan VM has one CPU for all three processes). The
    ``decoder`` sees every frame in bus order, so its counters are those of a live decode.
    """

    def __init__(self, log: RunLog, decoder: Decoder) -> None:
        self.log = log
        self.decoder = decoder
        self._pending: list[tuple[can.Message, str]] = []

    def add(self, frame: can.Message, direction: str) -> None:
        """Log ``frame`` (``rx``/``tx``) on ``/can/frames`` now; keep it for ``decode_all``."""
        self.log.log_can(frame, direction)
        self._pending.append((frame, direction))

    def decode_all(self) -> None:
        """Decode the frames kept so far, in order, onto ``/can/<Message>`` (log time = frame time)."""
        pending, self._pending = self._pending, []
        for frame, direction in pending:
            decoded = self.decoder.decode(frame)
            if decoded is not None:
                self.log.log_decoded(decoded, direction)


@dataclasses.dataclass
class _Host:
    """The orchestrator's side of the bus: ModeCommand enable/disable and the scenario's host commands.

    Enables the controller when its heartbeat shows it is not running yet (after the
    ``before_enable`` commands), and disables it when the plant's last sample goes by, so the
    end of the run is not a sensor timeout. The firmware takes parameter writes only in
    INIT/READY, so at the first plant sample at or after a timed command's ``at_s`` the host
    sends disable, the commands due (one at a time: each waits for its ParamAck, or
    ``ACK_TIMEOUT_S``), then enable; the controller answers the samples in between with zero
    torque. Frames go out on ``bus``, the host's own connection (``direction`` recognises
    them when the tap receives them); what arrives on it is discarded.
    """

    scenario: Scenario
    bus: can.BusABC
    encoder: Encoder
    ids: dict[str, int]
    commands: deque[HostCommand]
    last_sample: int
    acks: Decoder
    samples: SampleUnwrapper = dataclasses.field(default_factory=SampleUnwrapper)
    state: int | None = None
    enabled_at: float | None = None
    stopped: bool = False
    paused: bool = False
    plant_alive: bool = False
    outstanding: tuple[HostCommand, float, int | None] | None = None
    results: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    in_flight: deque[tuple[int, bytes]] = dataclasses.field(default_factory=deque)
    discarded_at: float = 0.0

    @classmethod
    def for_scenario(cls, scenario: Scenario, bus: can.BusABC) -> _Host:
        """The host of ``scenario``'s node id, sending on ``bus``."""
        node_id = scenario.node_id
        names = ("HeartbeatController", "HeartbeatPlant", "PlantTruthAngles", "ParamAck")
        settings = scenario.settings
        return cls(scenario, bus, Encoder(node_id), {name: frame_id(name, node_id) for name in names},
                   deque(scenario.parameters), round(settings.duration_s / settings.plant.period_s) - 1,
                   Decoder(node_id, ("ParamAck",)))

    # -- what the tap hands over ----------------------------------------------------------------
    def direction(self, frame: can.Message) -> str:
        """``tx`` for the next frame this host sent (coming back over the bus), else ``rx``."""
        if self.in_flight and self.in_flight[0] == (frame.arbitration_id, bytes(frame.data)):
            self.in_flight.popleft()
            return "tx"
        return "rx"

    def on_frame(self, frame: can.Message) -> None:
        """Follow the heartbeats, the plant's samples and the ParamAck answers; act on them."""
        frame_id_, ids = frame.arbitration_id, self.ids
        if frame_id_ == ids["HeartbeatPlant"]:
            self.plant_alive = True
        elif frame_id_ == ids["HeartbeatController"] and len(frame.data) == 8:
            self.state = frame.data[2]
        elif frame_id_ == ids["PlantTruthAngles"] and len(frame.data) == 8 and not self.stopped:
            if self.samples.update(int.from_bytes(frame.data[:2], "little")) >= self.last_sample:
                self.stopped = True
                self.send_mode(ModeCode.DISABLE)
        elif frame_id_ == ids["ParamAck"] and (ack := self.acks.decode(frame)) is not None:
            self._on_ack(ack.signals)
        else:
            return
        self._advance()

    def poll(self) -> None:
        """Give up on an answer after ``ACK_TIMEOUT_S``; discard what arrived on the host's bus."""
        now = time.monotonic()
        if self.outstanding is not None and now - self.outstanding[1] > ACK_TIMEOUT_S:
            self._record(UNANSWERED)
            self._advance()
        if now - self.discarded_at > HOST_DISCARD_S:
            self.discarded_at = now
            while self.bus.recv(timeout=0.0) is not None:
                pass

    # -- decisions -----------------------------------------------------------------------------
    def _advance(self) -> None:
        """Send what is due: the next host command (disabling first when running), else enable."""
        if self.stopped or self.outstanding is not None or not self.plant_alive:
            return
        due = self._due()
        if due is not None:
            if self.enabled_at is not None and not self.paused:
                self.send_mode(ModeCode.DISABLE)
                self.paused = True
            self._send_command(due)
        elif self.paused or (self.state in (STATE_INIT, STATE_READY) and self._enable_waiting()):
            self.paused = False
            self.send_mode(ModeCode.ENABLE)
            self.enabled_at = time.monotonic()

    def _due(self) -> HostCommand | None:
        """The next command if it is due: before enable once the controller is up, else at its sample."""
        if not self.commands:
            return None
        command = self.commands[0]
        if command.at_s is None:
            return command if self.state in (STATE_INIT, STATE_READY) else None
        due_sample = round(command.at_s / self.scenario.settings.plant.period_s)
        return command if self.enabled_at is not None and self.samples.value >= due_sample else None

    def _enable_waiting(self) -> bool:
        return self.enabled_at is None or time.monotonic() - self.enabled_at > ENABLE_RETRY_S

    # -- frames out ----------------------------------------------------------------------------
    def send_mode(self, command: int) -> None:
        """Send one ModeCommand."""
        self._send(self.encoder.encode("ModeCommand", {"command": command}, timestamp_s=time.time()))

    def _send_command(self, command: HostCommand) -> None:
        if command.name == RESET_WEIGHTS:
            frame = self.encoder.encode("ModeCommand", {"command": ModeCode.RESET_WEIGHTS}, timestamp_s=time.time())
        else:
            frame = self.encoder.encode("ParamCommand", {"param_id": command.param_id,
                                                         "param_value": command.raw_value}, timestamp_s=time.time())
        self.commands.popleft()
        self.outstanding = (command, time.monotonic(), None if command.at_s is None else self.samples.value)
        self._send(frame)

    def _send(self, frame: can.Message) -> None:
        self.in_flight.append((frame.arbitration_id, bytes(frame.data)))
        self.bus.send(frame)

    # -- answers -------------------------------------------------------------------------------
    def _on_ack(self, signals: dict[str, int]) -> None:
        """Record the answer to the outstanding command (answers to other senders' commands are ignored)."""
        if self.outstanding is None:
            return
        command = self.outstanding[0]
        request = AckRequest.RESET_WEIGHTS if command.name == RESET_WEIGHTS else AckRequest.PARAM_COMMAND
        if (signals["request"], signals["param_id"], signals["param_value"]) == \
                (request, command.param_id, command.raw_value):
            self._record(ACK_RESULTS.get(int(signals["result"]), f"result {signals['result']}"))

    def _record(self, result: str) -> None:
        command, _, sample = self.outstanding
        self.outstanding = None
        self.results.append({"command": command.describe(), "name": command.name, "value": command.value,
                             "at_s": command.at_s, "sample": sample, "result": result})

    def parameters(self) -> dict[str, Any]:
        """The summary's ``parameters``: counts by answer, commands never sent, and each command."""
        counts = {key: sum(r["result"] == key for r in self.results)
                  for key in (*ACK_RESULTS.values(), UNANSWERED)}
        return {"sent": len(self.results), **counts, "not_sent": len(self.commands), "commands": self.results}


def _drain(frames: TapLog, bus: can.BusABC, host: _Host, quiet_s: float = 0.1, max_s: float = 1.0) -> None:
    """Log the frames still arriving, until the bus is quiet for ``quiet_s`` or ``max_s`` passed."""
    end = time.monotonic() + max_s
    while time.monotonic() < end and (frame := bus.recv(timeout=quiet_s)) is not None:
        frames.add(frame, host.direction(frame))


def _run_config(scenario: Scenario) -> dict[str, Any]:
    settings = scenario.settings
    plant = Plant(settings.plant)
    config = controller_config_for(plant, **settings.controller_settings)
    return {
        "scenario": scenario.name,
        "plant_config": to_json_value(dataclasses.asdict(settings.plant)),
        "controller": settings.controller,
        "controller_config": to_json_value(dataclasses.asdict(config)),
        "reference": settings.reference,
        "duration_s": settings.duration_s,
        "timing": scenario.timing,
        "node_id": scenario.node_id,
        "link_faults": [dataclasses.asdict(f) for f in scenario.link_faults],
    }


def _log_plant_steps(log: RunLog, plant_log: dict[str, list], start_ns: int) -> None:
    keys = ("time_s", "reference_rad", "tip_rad", "hub_rad", "torque_q15", "applied_torque_nm", "watchdog")
    for i, sample in enumerate(plant_log["sample"]):
        t_ns = start_ns + round(plant_log["time_s"][i] * 1e9)
        log.log("/plant/truth", {"sample": sample, **{k: plant_log[k][i] for k in keys}}, t_ns)
        log.log("/timing", {"sample": sample, "lateness_s": plant_log["lateness_s"][i],
                            "roundtrip_s": plant_log["roundtrip_s"][i], "answered": plant_log["answered"][i]}, t_ns)


def _summarise(scenario: Scenario, transport: str, nodes: _Nodes, tap: dict[str, Any], log: RunLog) -> dict[str, Any]:
    plant, controller = nodes.report("plant"), nodes.report("controller")
    exit_codes = nodes.exit_codes()
    metrics = None
    if plant is not None:
        _log_plant_steps(log, plant["log"], time.time_ns() - round(len(plant["log"]["sample"]) *
                                                                    scenario.settings.plant.period_s * 1e9))
        metrics = _metrics(plant["log"])
    lateness = (plant or {}).get("lateness") or {}
    detected = _faults_detected(plant, controller)
    detected["bad_crc_frames"] = tap["counters"]["bad_crc"]
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "transport": transport,
        "timing": scenario.timing,
        "controller": scenario.settings.controller,
        "duration_s": len(plant["log"]["sample"]) * scenario.settings.plant.period_s if plant else 0.0,
        "wall_s": (plant or {}).get("loop_wall_s"),
        "metrics": metrics,
        "lateness_s": {k: lateness.get(k) for k in ("p50", "p99", "max")},
        "roundtrip_s": (plant or {}).get("roundtrip_s", percentiles([])),
        "deadline_misses": lateness.get("deadline_misses"),
        "frames": _frames(plant, controller),
        "faults_injected": _faults_injected(scenario, plant, controller),
        "faults_detected": detected,
        "controller_state": (controller or {}).get("state"),
        "controller_fault": (controller or {}).get("fault_code"),
        "exit_codes": exit_codes,
        "tap_frames": tap["counters"]["received"],
        "parameters": tap["parameters"],
    }
    failures = _failures(scenario, summary, plant, controller, tap)
    summary["failures"] = failures
    summary["passed"] = not failures
    return summary


def _metrics(plant_log: dict[str, list]) -> dict[str, Any] | None:
    if len(plant_log["sample"]) < 2:
        return None
    try:
        result = run_metrics(np.array(plant_log["time_s"]), np.array(plant_log["tip_rad"]),
                             np.array(plant_log["reference_rad"]), np.array(plant_log["applied_torque_nm"]))
    except ValueError:
        return None
    return to_json_value(result.as_dict())


def _frames(plant: dict | None, controller: dict | None) -> dict[str, int]:
    """Both nodes' frame counters summed; dropped = rejected (E2E, length) plus foreign."""
    reports = [r["counters"] for r in (plant, controller) if r is not None]
    total = {k: sum(c[k] for c in reports) for k in ("sent", "received", "bad_crc", "stale", "foreign", "lost")}
    total["dropped"] = sum(c[k] for c in reports for k in REJECTION_KEYS)
    return total


def _faults_injected(scenario: Scenario, plant: dict | None, controller: dict | None) -> dict[str, Any]:
    injected: dict[str, Any] = {}
    for name, report in (("plant", plant), ("controller", controller)):
        for kind, count in ((report or {}).get("send_path", {}).get("injected", {})).items():
            injected[f"{name}_{kind}_frames"] = count
    config = scenario.settings.plant
    for target, faults in (("encoder", config.encoder_faults), ("strain", config.strain_faults),
                           ("actuator", config.actuator_faults)):
        for fault in faults:
            key = f"{target}_{fault.kind}"
            injected[key] = injected.get(key, 0) + 1
    return injected


def _faults_detected(plant: dict | None, controller: dict | None) -> dict[str, int]:
    """Detections by the nodes (the bus-wide bad-CRC count comes from the tap, which checks every frame)."""
    plant, controller = plant or {"counters": {}}, controller or {"counters": {}}
    return {
        "lost_frames": plant["counters"].get("lost", 0) + controller["counters"].get("lost", 0),
        "stale_torque_frames": plant.get("stale_torque", 0),
        "plant_watchdog_trips": plant.get("watchdog_trips", 0),
        "controller_sensor_timeouts": controller.get("sensor_timeouts", 0),
    }


def _failures(scenario: Scenario, summary: dict[str, Any], plant: dict | None, controller: dict | None,
              tap: dict[str, Any]) -> list[str]:
    failures = []
    codes = summary["exit_codes"]
    if plant is None or codes["plant"] != 0:
        failures.append(f"plant node failed (exit {codes['plant']})")
    if controller is None or codes["controller"] not in (0, None):
        failures.append(f"controller node failed (exit {codes['controller']})")
    if tap["timed_out"]:
        failures.append("the run did not finish in time")
    failures.extend(_parameter_failures(summary["parameters"]))
    if plant is None or controller is None:
        return failures
    passes = scenario.passes
    detected = summary["faults_detected"]
    watchdog, timeout = detected["plant_watchdog_trips"] > 0, detected["controller_sensor_timeouts"] > 0
    faulted = watchdog or timeout or summary["controller_state"] == "FAULT"
    if passes.expect_fault == "none" and faulted:
        failures.append(f"unexpected FAULT (watchdog trips {detected['plant_watchdog_trips']}, sensor timeouts "
                        f"{detected['controller_sensor_timeouts']}, controller {summary['controller_state']})")
    elif passes.expect_fault == "plant_watchdog" and not watchdog:
        failures.append("expected the plant watchdog to trip; it did not")
    elif passes.expect_fault == "controller_sensor_timeout" and not timeout:
        failures.append("expected a controller sensor timeout; there was none")
    elif passes.expect_fault == "any" and not faulted:
        failures.append("expected a FAULT; there was none")
    failures.extend(_metric_failures(passes, summary))
    return failures


def _parameter_failures(parameters: dict[str, Any]) -> list[str]:
    """One failure per host command not answered *accepted*, and one for commands never sent."""
    failures = [f"parameter command {c['command']} was {c['result']}" for c in parameters["commands"]
                if c["result"] != ACK_RESULTS[AckResult.ACCEPTED]]
    if parameters["not_sent"]:
        failures.append(f"{parameters['not_sent']} parameter command(s) were never sent (the run ended first)")
    return failures


def _metric_failures(passes, summary: dict[str, Any]) -> list[str]:
    metrics = summary["metrics"]
    failures = []
    needs_metrics = passes.max_settling_time_s is not None or passes.max_overshoot_pct is not None \
        or passes.require_converged
    if needs_metrics and metrics is None:
        return ["no metrics (the run has no reference step)"]
    if passes.max_settling_time_s is not None:
        settling = metrics["settling_time_s"]
        if settling is None or settling > passes.max_settling_time_s:
            failures.append(f"settling time {settling} s > {passes.max_settling_time_s} s")
    if passes.max_overshoot_pct is not None and metrics["overshoot_pct"] > passes.max_overshoot_pct:
        failures.append(f"overshoot {metrics['overshoot_pct']:.3g} % > {passes.max_overshoot_pct} %")
    if passes.require_converged and not metrics["converged"]:
        failures.append("the run did not converge")
    misses = summary["deadline_misses"]
    if passes.max_deadline_misses is not None and misses is not None and misses > passes.max_deadline_misses:
        failures.append(f"{misses} deadline misses > {passes.max_deadline_misses}")
    return failures
