"""``flexlink deploy run``: the controller against a real (or emulated) drive, in this one process.

The controller node (the same ``ControllerNode`` and safety state machine as in a HIL run) owns
the adapter, so single-process adapters (slcan, gs_usb) work. This process is also the host: it
enables the controller (which enables the drive), sends the scenario's reference as Setpoint frames
(on change and every 100 ms) and logs every frame to ``out_dir/run.mcap`` (``/can/frames``, rx and
tx, decoded flexlink and drive topics while the bus is quiet between samples, ``hil.logs.drive_log``) with
``run_config`` (``hil.logs.deploy_config``) and ``summary`` metadata.

Profiles ``odrive`` and ``cia402`` (``hil.nodes.drives.profile.controller_link``); with cia402 this
process is the drive's CANopen master (SDO configuration, SYNC every period, its own heartbeat
0x77F every 100 ms for the drive's consumer heartbeat 0x1016, which it arms at the start).

Torque and gear (``DeployDrive``): ``torque_limit_nm`` is the controller's limit at the hub; the
``Gear`` converts the drive's motor-side angles and torques. The drive's own limit is never raised:
cia402 reads 0x6072 x 0x6076, an odrive's is the stated ``drive_torque_limit_nm`` (CANSimple cannot
read it back); a controller limit above the drive's (both at the hub) is refused in one line
(``DeployRefused`` before anything runs, or ``stopped_by`` = ``refused: ...`` once cia402 read it).

It waits up to ``START_TIMEOUT_S`` for the drive's heartbeat before it enables anything (a drive
FAULT is reset by the link's enable: ODrive Clear_Errors, CiA 402 fault reset; one line when it
persists). It stops on the duration, Ctrl-C/SIGTERM, a controller FAULT, a drive fault, a limit
breach (|hub angle| > ``Limits.hub_angle_rad`` or |hub velocity| from consecutive drive samples >
``Limits.hub_velocity_rad_s``) or an adapter that goes error-passive, bus-off or gets no ACK
(``bus_trouble``): ModeCommand disable applied to the controller, the drive link's controlled stop
run to its end (``STOP_PHASE_S`` at most: odrive velocity 0 then IDLE; cia402 quick stop or the
master's rate brake, then disabled), then the link's release (cia402: SYNC off, 0x1016 disarmed,
NMT pre-operational, so the master's silence faults nothing and the next run or ``deploy check``
finds the drive ready), then the log closed. An adapter that cannot send any more leaves the stop
to the drive's own reaction (ODrive watchdog, CiA 402 heartbeat consumer), as the summary says.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib.resources import files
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
from hil.core.errors import ConfigError
from hil.nodes.controller_node import ControllerNode
from hil.nodes.drives.base import DriveLink, Gear
from hil.nodes.drives.profile import controller_link
from hil.rig.scenario import Scenario
from hil.rig.tap import TapLog

SETPOINT_PERIOD_S = 0.1
IDLE_DECODE_S = 0.0005
"""The longest the loop decodes logged frames at a time, and only on a quiet bus: RAM holds a few samples' frames."""
START_TIMEOUT_S = 10.0
STOP_PHASE_S = 3.5
"""The longest the controlled stop may take before the run goes on to the release [s] (the links' own stop
timeouts: 1 s, a CiA 402 drive's own quick stop 3 s)."""
RELEASE_PHASE_S = 1.0
"""The longest the drive's release exchange may take [s]."""
BUS_STATE_PERIOD_S = 0.1
"""How often the adapter's error state (python-can ``BusABC.state``) is read [s]."""
FIRST_MOTION_PATH = str(files("hil.rig") / "first_motion.csv")
FIRST_MOTION = f"file:{FIRST_MOTION_PATH}"
"""The default reference of ``deploy run``: hold 2 s, a raised-cosine move to 0.1 rad in 4 s (peak rate
0.039 rad/s), hold 4 s, back to 0 in 4 s, hold (tip angle from the hub's power-on position)."""

SOCKETCAN_ERROR_CLASSES = ((0x40, "bus-off"), (0x20, "no ACK"), (0x04, "controller error"))
"""SocketCAN error-frame classes (``linux/can/error.h``: CAN_ERR_BUSOFF, CAN_ERR_ACK, CAN_ERR_CRTL) in the
order they are named."""
CAN_ERR_CRTL_PASSIVE = 0x30
"""CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE in data[1] of a CAN_ERR_CRTL error frame."""


class DeployRefused(ConfigError):
    """A deploy run refused before anything ran (one line: which limit, which values)."""


@dataclass(frozen=True)
class DeployDrive:
    """The arm behind the drive: ``gear_ratio`` (motor revolutions per hub revolution; None: the controller
    model's beam's) and the drive's stated torque limit [N*m, motor side] (odrive only; None: not stated)."""

    gear_ratio: float | None = None
    drive_torque_limit_nm: float | None = None

    def __post_init__(self) -> None:
        limit = self.drive_torque_limit_nm
        if limit is not None and not (math.isfinite(limit) and limit > 0):
            raise ValueError(f"drive_torque_limit_nm = {limit!r} is not allowed; allowed a torque > 0 [N*m]")


def bus_trouble(frame: can.Message | None, state: can.BusState | None,
                initial_state: can.BusState = can.BusState.ACTIVE) -> str | None:
    """The adapter's trouble, one line, from an error frame or a change of its error state (None: none).

    ``state``: python-can ``BusABC.state`` now (None: not read), ``initial_state``: at the run's start. The
    interfaces differ (PASSIVE is listen-only on pcan/ixxat/systec, error-passive on etas; ERROR is bus-off on
    ixxat), so only a change during the run counts: to ERROR as bus-off, to PASSIVE as error-passive.
    """
    if state is not None and state != initial_state:
        if state == can.BusState.ERROR:
            return "adapter bus-off (python-can BusState.ERROR)"
        if state == can.BusState.PASSIVE:
            return "adapter error-passive (python-can BusState.PASSIVE)"
    if frame is None or not frame.is_error_frame:
        return None
    error_class = frame.arbitration_id & 0x1FFF_FFFF
    data = bytes(frame.data)
    for bit, name in SOCKETCAN_ERROR_CLASSES:
        if error_class & bit:
            if bit == 0x04:
                if len(data) > 1 and data[1] & CAN_ERR_CRTL_PASSIVE:
                    return "adapter error-passive (error frame, CAN_ERR_CRTL)"
                continue
            return f"adapter {name} (error frame 0x{error_class:X})"
    return None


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
               start_timeout_s: float = START_TIMEOUT_S, settings_file: Path | None = None,
               drive: DeployDrive = DeployDrive(), learning: bool | None = None,
               save_weights: Path | None = None) -> dict[str, Any]:
    """Run the controller against the drive on ``bus`` for the scenario's duration; the summary.

    save_weights: after the run, write the controller's weights there (``Weights.save``, ``.npz``: what it
        learned, loadable as initial weights, ``weights_path``).
    frame_max_age_s: received frames older than this at their check are stale and dropped
        (default: one control period, as in a real-time HIL run).
    start_timeout_s: how long to wait for the drive's heartbeat before giving up [s].
    settings_file: the ``--settings`` file the scenario was built with (its text and hash go into the log).
    drive: gear ratio and the odrive's stated torque limit (``DeployDrive``); ``DeployRefused`` when the
        controller's limit at the hub is above the stated drive limit's.
    learning: ModeCommand learning on/off before the enable (None: the controller's configured state).
    """
    if scenario.drive.profile == "flexlink":
        raise ValueError("deploy run needs a drive profile (odrive, cia402); the flexlink profile's drive is the HIL plant")
    parts = prepare(scenario.settings)
    config = parts.config
    model_ratio = parts.plant.config.beam.gear_ratio
    gear = Gear(model_ratio if drive.gear_ratio is None else drive.gear_ratio, model_ratio)
    hub_limit_nm = gear.hub_torque_nm(gear.drive_torque_nm(config.torque_limit_nm))
    _refuse_above_stated(scenario.drive.profile, drive, gear, hub_limit_nm)
    link = controller_link(scenario.drive, config.encoder_counts_per_rev, config.period_s, config.torque_limit_nm,
                           gear=gear, keep_drive_limits=True)
    max_age_s = config.period_s if frame_max_age_s is None else frame_max_age_s
    key = Key(generate_key())  # host and controller share this process: the key never leaves it
    node = ControllerNode(parts.controller, scenario.node_id, key=key, max_age_s=max_age_s, drive=link)
    host = Encoder(scenario.node_id)
    watch = _Watch(config.encoder_counts_per_rev, config.period_s, limits)
    learning_on = bool(config.learning_enabled) if learning is None else learning
    out_dir.mkdir(parents=True, exist_ok=True)
    with RunLog(out_dir / "run.mcap") as log:
        tap = TapLog(log, start_deploy_log(log, scenario, parts, limits, settings_file))  # run_config, drive topics
        log.add_metadata("deploy_arm", {"torque_limit_hub_nm": hub_limit_nm, "gear_ratio": gear.ratio,
                                        "model_gear_ratio": gear.model_ratio, "learning": learning_on,
                                        "drive_torque_limit_nm": drive.drive_torque_limit_nm})
        session = _Session(node, bus, tap, host, SecOcSender(key, scenario.node_id))
        reason = None if session.wait_for_drive(should_stop, start_timeout_s) else "no drive heartbeat"
        start_s = time.time()
        if reason is None:
            if learning is not None:
                session.host_command(ModeCode.LEARNING_ON if learning else ModeCode.LEARNING_OFF, start_s)
            session.host_command(ModeCode.ENABLE, start_s)
            reason = session.loop(start_s, scenario, parts.reference, watch, should_stop)
        run_steps, unpaired = node.stats.steps, node.drive.stats.unpaired_samples  # the run's, until its stop
        stop = session.stop_and_release(reason)
        tap.decode_all()
        if save_weights is not None:
            parts.controller.weights.save(save_weights)
        summary = {"stopped_by": reason, "steps": node.stats.steps, "run_steps": run_steps, "drive_faults": node.stats.drive_faults,
                   "sensor_timeouts": node.stats.sensor_timeouts, "unpaired_samples": unpaired,
                   "controller_state": node.state.name, "drive_fault": link.fault, "wall_s": time.time() - start_s,
                   "first_step_s": session.first_step_s, **stop,
                   "torque_limit_hub_nm": hub_limit_nm,
                   "drive_torque_limit_hub_nm": _drive_limit_hub_nm(link, drive, gear),
                   "gear_ratio": gear.ratio, "learning": "on" if learning_on else "off",
                   "mcap": str(log.path), "saved_weights": None if save_weights is None else str(save_weights),
                   "supervisor_freezes": int(parts.controller.telemetry().get("supervisor_freezes", 0))}
        log.add_metadata("summary", {k: str(v) for k, v in summary.items()})
    return summary


def _refuse_above_stated(profile: str, drive: DeployDrive, gear: Gear, hub_limit_nm: float) -> None:
    """``DeployRefused`` when an odrive's stated torque limit, at the hub, is below the controller's."""
    if profile != "odrive" or drive.drive_torque_limit_nm is None:
        return
    hub_drive_nm = gear.hub_torque_nm(drive.drive_torque_limit_nm)
    if hub_limit_nm > hub_drive_nm * (1 + 1e-9):
        raise DeployRefused(f"torque_limit_nm = {hub_limit_nm:g} N*m at the hub is above the drive's "
                            f"{hub_drive_nm:g} N*m (--drive-torque-limit-nm {drive.drive_torque_limit_nm:g} x gear "
                            f"ratio {gear.ratio:g}); allowed torque_limit_nm <= {hub_drive_nm:g} (the drive's limit is "
                            "never raised)")


def _drive_limit_hub_nm(link: DriveLink, drive: DeployDrive, gear: Gear) -> float | None:
    """The drive's own torque limit at the hub [N*m]: cia402's 0x6072 x 0x6076 read, an odrive's stated one."""
    permille = getattr(link, "drive_max_permille", None)
    rated = getattr(link, "rated_torque_nm", None)
    if permille is not None and rated is not None:
        return gear.hub_torque_nm(permille * rated / 1000)
    return None if drive.drive_torque_limit_nm is None else gear.hub_torque_nm(drive.drive_torque_limit_nm)


class _Session:
    """The controller node, the bus and the log of one deploy run."""

    def __init__(self, node: ControllerNode, bus: can.BusABC, tap: TapLog, host: Encoder, secoc: SecOcSender) -> None:
        self.node, self.bus, self.tap, self.host, self.secoc = node, bus, tap, host, secoc
        self.setpoint: int | None = None
        self.setpoint_sent_s = -math.inf
        self.enable_s: float | None = None
        self.first_step_s: float | None = None
        """From the enable to the first step after it [s] (the drive's configuration and the pairing)."""
        self.trouble: str | None = None
        """The adapter's trouble (``bus_trouble``, a failed send or receive), once seen."""
        self.send_failures = 0
        self._next_state_check_s = 0.0
        self._initial_state: can.BusState | None = None

    def send(self, frames: list[can.Message]) -> None:
        for frame in frames:
            self.tap.add(frame, "tx")
            try:
                self.bus.send(frame)
            except can.CanError as err:  # no ACK, bus-off, a full transmit queue: the adapter's own error
                self.trouble = self.trouble or f"adapter cannot send ({type(err).__name__}: {err})"
                self.send_failures += 1

    def receive(self, timeout_s: float) -> can.Message | None:
        """One frame (None: none in ``timeout_s``, or the adapter's trouble, which ``trouble`` then names)."""
        try:
            frame = self.bus.recv(timeout=timeout_s)
        except can.CanError as err:
            self.trouble = self.trouble or f"adapter cannot receive ({type(err).__name__}: {err})"
            return None
        now_s = time.monotonic()
        state = None
        if now_s >= self._next_state_check_s:
            self._next_state_check_s = now_s + BUS_STATE_PERIOD_S
            state = self.bus.state
            self._initial_state = state if self._initial_state is None else self._initial_state
        trouble = bus_trouble(frame, state, self._initial_state or can.BusState.ACTIVE)
        if trouble is not None and self.trouble is None:
            self.trouble = trouble
        if frame is not None and frame.is_error_frame:
            self.tap.add(frame, "rx")
            return None
        return frame

    def wait_for_drive(self, should_stop: Callable[[], bool], timeout_s: float = START_TIMEOUT_S) -> bool:
        """Receive until the drive's heartbeat arrived (True) or ``timeout_s`` / a stop signal (False)."""
        deadline = time.monotonic() + timeout_s
        while not self.node.drive.heard:
            if should_stop() or time.monotonic() >= deadline:
                return False
            frame = self.receive(0.05)
            if frame is not None:
                self.tap.add(frame, "rx")
                self.node.on_frame(frame, time.time())
        return True

    def host_command(self, code: int, now_s: float) -> None:
        frame = self.host.encode("ModeCommand", {"command": int(code)}, timestamp_s=now_s)
        if code == ModeCode.ENABLE:
            self.enable_s = now_s
        for out in self.secoc.secure("ModeCommand", frame, timestamp_s=now_s):
            self.tap.add(out, "tx")
            self.send(self.node.on_frame(out, now_s))

    def exchange(self, timeout_s: float) -> None:
        """One frame in (up to ``timeout_s``) and the node's answers and periodic frames out."""
        frame = self.receive(timeout_s)
        if frame is not None:
            self.tap.add(frame, "rx")
            steps = self.node.stats.steps
            self.send(self.node.on_frame(frame, time.time()))
            if self.node.stats.steps != steps and self.first_step_s is None and self.enable_s is not None:
                self.first_step_s = time.time() - self.enable_s
        else:  # 2 ms of quiet bus: decode what was logged raw, briefly (the next sample may be near)
            self.tap.decode_pending(IDLE_DECODE_S)
        self.send(self.node.poll(time.time()))

    def loop(self, start_s: float, scenario: Scenario, reference, watch: _Watch, should_stop: Callable[[], bool]) -> str:
        steps = self.node.stats.steps
        link = self.node.drive
        while True:
            now_s = time.time()
            if should_stop():
                return "stop signal"
            if now_s - start_s >= scenario.settings.duration_s:
                return "duration"
            self._setpoint(now_s - start_s, reference, watch, now_s)
            self.exchange(0.002)
            if self.node.stats.steps != steps:
                steps = self.node.stats.steps
                watch.sample(self.node.last_encoder_counts)
            if self.trouble is not None:
                return self.trouble
            if watch.breach is not None:
                return f"limit: {watch.breach}"
            if getattr(link, "refusal", None) is not None:
                return f"refused: {link.refusal}"
            if self.node.stats.drive_faults:
                return f"drive fault: {link.fault}"
            if self.node.state == ControllerState.FAULT:
                return "controller FAULT"

    def stop_and_release(self, reason: str | None) -> dict[str, Any]:
        """Disable, run the link's controlled stop to its end, then its release; what happened, timed."""
        link = self.node.drive
        began_s = time.time()
        failures_before = self.send_failures
        hub_rate_rad_s = getattr(link, "hub_rate_rad_s", None)
        self.host_command(ModeCode.DISABLE, began_s)
        self.send(link.disable_frames(time.time()))  # the controlled stop's first frames (none when it runs already)
        deadline_s = began_s + STOP_PHASE_S
        while not link.stopped and time.time() < deadline_s:
            self.exchange(0.002)
        stop_s = time.time() - began_s
        stopped = link.stopped
        release_began_s = time.time()
        self.send(link.release_frames(release_began_s))
        while not link.released and time.time() < release_began_s + RELEASE_PHASE_S:
            self.exchange(0.002)
        detail = link.stop_detail if stopped else f"no end of the controlled stop within {STOP_PHASE_S:g} s"
        failures = self.send_failures - failures_before
        if failures:
            detail = (f"{failures} stop frames not sent ({self.trouble}); the drive's own reaction "
                      "(ODrive watchdog, CiA 402 consumer heartbeat) stops it")
        return {"stop": detail, "stop_s": stop_s, "hub_rate_at_stop_rad_s": hub_rate_rad_s, "released": link.released,
                "release_s": time.time() - release_began_s, "bus_trouble": self.trouble}

    def _setpoint(self, elapsed_s: float, reference, watch: _Watch, now_s: float) -> None:
        counts = setpoint_counts(reference.angle_rad(elapsed_s), watch.counts_per_rev)
        if counts == self.setpoint and now_s - self.setpoint_sent_s < SETPOINT_PERIOD_S:
            return
        self.setpoint, self.setpoint_sent_s = counts, now_s
        frame = self.host.encode("Setpoint", {"tip_setpoint_counts": counts}, timestamp_s=now_s)
        for out in self.secoc.secure("Setpoint", frame, timestamp_s=now_s):
            self.node.on_frame(out, now_s)
            self.send([out])
