"""``flexlink deploy run``: the controller against a real (or emulated) drive, in this one process.

The controller node (the same ``ControllerNode`` and safety state machine as in a HIL run) owns
the adapter, so single-process adapters (slcan, gs_usb) work. This process is also the host: it
enables the controller (which enables the drive), sends the scenario's reference as Setpoint frames
(on change and every 100 ms) and logs every frame to ``out_dir/run.mcap`` (``/can/frames``, rx and
tx, decoded flexlink and drive topics while the bus is quiet between samples, ``hil.logs.drive_log``) with
``run_config`` (``hil.logs.deploy_config``) and ``summary`` metadata.

Profiles ``odrive`` and ``cia402`` (``hil.nodes.drives.profile.controller_link``); with cia402 this
process is the drive's CANopen master (SDO configuration, SYNC every period, its own heartbeat
0x77F every 100 ms for the drive's consumer heartbeat 0x1016).

It waits up to ``START_TIMEOUT_S`` for the drive's heartbeat before it enables anything. It stops —
ModeCommand disable applied to the controller, the drive's disable frames sent (odrive: zero
torque, IDLE; cia402: RPDO1 controlword shutdown 0x06, target torque 0), then the log closed — on
the duration, Ctrl-C/SIGTERM, a controller FAULT or a drive fault, or a limit breach: |hub angle|
> ``Limits.hub_angle_rad`` or |hub velocity| (from consecutive drive samples) >
``Limits.hub_velocity_rad_s``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import can

from firmware_model.interface import ControllerState
from hil.can.contract import ModeCode
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender, generate_key
from hil.core.settings import prepare
from hil.core.trajectory import setpoint_counts
from hil.logs.drive_log import start_deploy_log
from hil.logs.mcap_log import RunLog
from hil.nodes.controller_node import ControllerNode
from hil.nodes.drives.profile import controller_link
from hil.rig.scenario import Scenario
from hil.rig.tap import TapLog

SETPOINT_PERIOD_S = 0.1
IDLE_DECODE_S = 0.0005
"""The longest the loop decodes logged frames at a time, and only on a quiet bus: RAM holds a few samples' frames."""
START_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Limits:
    """Stop bounds of a deploy run: hub angle [rad] and hub velocity [rad/s] (both > 0)."""

    hub_angle_rad: float = math.pi
    hub_velocity_rad_s: float = 20.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"Limits.{name} = {value!r} is not allowed; allowed a finite value > 0")


class _Watch:
    """Hub angle and velocity from the drive samples the controller stepped on."""

    def __init__(self, counts_per_rev: int, period_s: float, limits: Limits) -> None:
        self.counts_per_rev = counts_per_rev
        self.rad_per_count = 2.0 * math.pi / counts_per_rev
        self.period_s = period_s
        self.limits = limits
        self.last_counts: int | None = None
        self.breach: str | None = None

    def sample(self, counts: int) -> None:
        angle = counts * self.rad_per_count
        velocity = 0.0 if self.last_counts is None else (counts - self.last_counts) * self.rad_per_count / self.period_s
        self.last_counts = counts
        if abs(angle) > self.limits.hub_angle_rad:
            self.breach = f"hub angle {angle:.3f} rad beyond {self.limits.hub_angle_rad:g} rad"
        elif abs(velocity) > self.limits.hub_velocity_rad_s:
            self.breach = f"hub velocity {velocity:.2f} rad/s beyond {self.limits.hub_velocity_rad_s:g} rad/s"


def deploy_run(scenario: Scenario, bus: can.BusABC, out_dir: Path, limits: Limits,
               should_stop: Callable[[], bool], frame_max_age_s: float | None = None,
               start_timeout_s: float = START_TIMEOUT_S, settings_file: Path | None = None) -> dict[str, Any]:
    """Run the controller against the drive on ``bus`` for the scenario's duration; the summary.

    frame_max_age_s: received frames older than this at their check are stale and dropped
        (default: one control period, as in a real-time HIL run).
    start_timeout_s: how long to wait for the drive's heartbeat before giving up [s].
    settings_file: the ``--settings`` file the scenario was built with (its text and hash go into the log).
    """
    if scenario.drive.profile == "flexlink":
        raise ValueError("deploy run needs a drive profile (odrive, cia402); the flexlink profile's drive is the HIL plant")
    parts = prepare(scenario.settings)
    config = parts.config
    link = controller_link(scenario.drive, config.encoder_counts_per_rev, config.period_s, config.torque_limit_nm)
    max_age_s = config.period_s if frame_max_age_s is None else frame_max_age_s
    key = Key(generate_key())  # host and controller share this process: the key never leaves it
    node = ControllerNode(parts.controller, scenario.node_id, key=key, max_age_s=max_age_s, drive=link)
    host = Encoder(scenario.node_id)
    watch = _Watch(config.encoder_counts_per_rev, config.period_s, limits)
    out_dir.mkdir(parents=True, exist_ok=True)
    with RunLog(out_dir / "run.mcap") as log:
        tap = TapLog(log, start_deploy_log(log, scenario, parts, limits, settings_file))  # run_config, drive topics
        session = _Session(node, bus, tap, host, SecOcSender(key, scenario.node_id))
        reason = None if session.wait_for_drive(should_stop, start_timeout_s) else "no drive heartbeat"
        start_s = time.time()
        if reason is None:
            session.host_command(ModeCode.ENABLE, start_s)
            reason = session.loop(start_s, scenario, parts.reference, watch, should_stop)
        session.host_command(ModeCode.DISABLE, time.time())
        session.send(link.disable_frames(time.time()))
        tap.decode_all()
        summary = {"stopped_by": reason, "steps": node.stats.steps, "drive_faults": node.stats.drive_faults,
                   "sensor_timeouts": node.stats.sensor_timeouts, "unpaired_samples": node.drive.stats.unpaired_samples,
                   "controller_state": node.state.name, "drive_fault": link.fault, "wall_s": time.time() - start_s,
                   "mcap": str(log.path)}
        log.add_metadata("summary", {k: str(v) for k, v in summary.items()})
    return summary


class _Session:
    """The controller node, the bus and the log of one deploy run."""

    def __init__(self, node: ControllerNode, bus: can.BusABC, tap: TapLog, host: Encoder, secoc: SecOcSender) -> None:
        self.node, self.bus, self.tap, self.host, self.secoc = node, bus, tap, host, secoc
        self.setpoint: int | None = None
        self.setpoint_sent_s = -math.inf

    def send(self, frames: list[can.Message]) -> None:
        for frame in frames:
            self.bus.send(frame)
            self.tap.add(frame, "tx")

    def wait_for_drive(self, should_stop: Callable[[], bool], timeout_s: float = START_TIMEOUT_S) -> bool:
        """Receive until the drive's heartbeat arrived (True) or ``timeout_s`` / a stop signal (False)."""
        deadline = time.monotonic() + timeout_s
        while not self.node.drive.heard:
            if should_stop() or time.monotonic() >= deadline:
                return False
            frame = self.bus.recv(timeout=0.05)
            if frame is not None:
                self.tap.add(frame, "rx")
                self.node.on_frame(frame, time.time())
        return True

    def host_command(self, code: int, now_s: float) -> None:
        frame = self.host.encode("ModeCommand", {"command": int(code)}, timestamp_s=now_s)
        for out in self.secoc.secure("ModeCommand", frame, timestamp_s=now_s):
            self.tap.add(out, "tx")
            self.send(self.node.on_frame(out, now_s))

    def loop(self, start_s: float, scenario: Scenario, reference, watch: _Watch, should_stop: Callable[[], bool]) -> str:
        steps = self.node.stats.steps
        while True:
            now_s = time.time()
            if should_stop():
                return "stop signal"
            if now_s - start_s >= scenario.settings.duration_s:
                return "duration"
            self._setpoint(now_s - start_s, reference, watch, now_s)
            frame = self.bus.recv(timeout=0.002)
            if frame is not None:
                self.tap.add(frame, "rx")
                self.send(self.node.on_frame(frame, time.time()))
                if self.node.stats.steps != steps:
                    steps = self.node.stats.steps
                    watch.sample(self.node.last_encoder_counts)
            else:  # 2 ms of quiet bus: decode what was logged raw, briefly (the next sample may be near)
                self.tap.decode_pending(IDLE_DECODE_S)
            self.send(self.node.poll(time.time()))
            if watch.breach is not None:
                return f"limit: {watch.breach}"
            if self.node.stats.drive_faults:
                return f"drive fault: {self.node.drive.fault}"
            if self.node.state == ControllerState.FAULT:
                return "controller FAULT"

    def _setpoint(self, elapsed_s: float, reference, watch: _Watch, now_s: float) -> None:
        counts = setpoint_counts(reference.angle_rad(elapsed_s), watch.counts_per_rev)
        if counts == self.setpoint and now_s - self.setpoint_sent_s < SETPOINT_PERIOD_S:
            return
        self.setpoint, self.setpoint_sent_s = counts, now_s
        frame = self.host.encode("Setpoint", {"tip_setpoint_counts": counts}, timestamp_s=now_s)
        for out in self.secoc.secure("Setpoint", frame, timestamp_s=now_s):
            self.tap.add(out, "tx")
            self.node.on_frame(out, now_s)
            self.bus.send(out)
