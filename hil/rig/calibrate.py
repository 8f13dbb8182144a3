"""``flexlink deploy calibrate``: gauge tare, gain and polarity, encoder zero and torque sign of a rig.

The experiment is ``flexsim.calibration``'s doublet (rest, +pulse, -pulse, settle), commanded by a
scripted controller (``DoubletController``) behind the same ``ControllerNode`` and drive link a
``deploy run`` uses (profiles ``odrive`` and ``cia402``: ``hil.nodes.drives.profile.controller_link``),
or straight on a ``Plant`` in this process (``record_in_process``: the emulated rig without a bus).
The estimate is ``flexsim.calibration.estimate_calibration`` against the model of the beam the
settings name (the identified beam); ``calibration_of`` turns it into the settings file's
``[calibration]`` table (``hil.core.settings_file.Calibration``), or refuses a reversed torque sign
with one line saying what to swap.

Bounds: the pulse is ``PULSE_FRACTION_OF_LIMIT`` of the torque limit; the model's predicted hub
travel must stay within half the hub-angle limit (else a ``ValueError`` before anything moves), and
on the rig the pulse stops (zero torque for the rest of the run) once |hub - start| passes the limit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

import can
import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.fixed import Q15_ONE
from firmware_model.interface import Command, ControllerState, Measurement
from firmware_model.safety import SafetyCommands, SafetyMonitor
from flexsim.calibration import (
    CalibrationEstimate,
    CalibrationRecord,
    DoubletPlan,
    ModelResponse,
    doublet_torques,
    estimate_calibration,
)
from hil.can.contract import ModeCode
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender, generate_key
from hil.core.configure import controller_config_for
from hil.core.errors import RunFailed
from hil.core.plant import Plant, PlantConfig
from hil.core.settings_file import GAUGE_GAIN_RANGE, TORQUE_SCALE_RANGE, Calibration, ControllerSettings
from hil.nodes.controller_node import ControllerNode
from hil.nodes.drives.profile import DriveSettings, controller_link

PULSE_FRACTION_OF_LIMIT = 0.1
"""The doublet's amplitude as a fraction of the torque limit [-]."""
START_TIMEOUT_S = 10.0
"""How long to wait for the drive's heartbeat before giving up [s]."""
MAX_GAP_PERIODS = 4.5
"""The longest gap between two samples [periods] a bus record may have (``LateSamples``): shorter gaps (samples
dropped as stale after a stall of this host) are modelled — the drive held the last command — but a longer one
leaves too much of the doublet unseen."""
MAX_HUB_RESIDUAL_FRACTION = 0.04
"""The largest RMS hub residual of an estimate that is written, as a fraction of the hub's travel (``calibration_of``):
a 30 % tip-mass error in the model gives 3.4 %, a real-time bus run on a loaded host about 2 %."""


class TorqueSignReversed(RunFailed):
    """The hub moved against the commanded torque (exit 1; nothing is written)."""


class LateSamples(RunFailed):
    """The samples of a bus run had a gap longer than ``MAX_GAP_PERIODS`` (the experiment may be repeated)."""


def plan_for(plant_config: PlantConfig, hub_angle_limit_rad: float, pulse_nm: float | None = None) -> DoubletPlan:
    """The doublet for ``plant_config``'s beam (default amplitude ``PULSE_FRACTION_OF_LIMIT`` of its torque limit);
    ``ValueError`` when the model predicts a hub travel beyond half of ``hub_angle_limit_rad`` [rad]."""
    limit_nm = plant_config.torque_limit_nm
    pulse_nm = PULSE_FRACTION_OF_LIMIT * limit_nm if pulse_nm is None else pulse_nm
    if not 0.0 < pulse_nm <= limit_nm:
        raise ValueError(f"pulse_nm = {pulse_nm!r} is out of range; allowed 0 < pulse_nm <= {limit_nm:g} (the torque limit)")
    plan = DoubletPlan(pulse_nm=pulse_nm)
    hub_rad, _ = ModelResponse(Plant(plant_config).model, plant_config.period_s).outputs(
        doublet_torques(plan, plant_config.period_s))
    travel_rad = float(np.max(np.abs(hub_rad)))
    if travel_rad > hub_angle_limit_rad / 2:
        raise ValueError(f"pulse_nm = {pulse_nm:g}: the model predicts {travel_rad:.3f} rad of hub travel; allowed at most "
                         f"half the hub angle limit ({hub_angle_limit_rad / 2:.3f} rad): a smaller pulse_nm")
    return plan


class DoubletController(SafetyCommands):
    """A ``Controller`` that commands the doublet and records what it saw (nothing learnt, no feedback).

    ``rows``: (commanded torque [N*m] as sent (Q15), encoder counts, strain codes) per step in RUN; ``times_s``
    (sample sent, command sent) [s] per row, from ``stamp``. Past
    ``torques_nm`` or after a hub breach (|counts - first counts| > ``hub_limit_counts``) it commands zero.
    """

    def __init__(self, config: ControllerConfig, torques_nm: np.ndarray, hub_limit_counts: int) -> None:
        self.config = config
        self.safety = SafetyMonitor()
        self.torques_nm = torques_nm
        self.hub_limit_counts = hub_limit_counts
        self.rows: list[tuple[float, int, tuple[int, ...]]] = []
        self.times_s: list[tuple[float, float]] = []
        self.breach: str | None = None

    @property
    def done(self) -> bool:
        """True once every period of the doublet was commanded (or a breach stopped it)."""
        return self.breach is not None or len(self.rows) >= len(self.torques_nm)

    def step(self, measurement: Measurement) -> Command:
        """The doublet's next torque as Q15 (zero outside RUN, after the doublet, after a breach)."""
        if not self.safety.torque_allowed:
            return Command(0, self.safety.state)
        counts = measurement.encoder_counts
        if self.rows and abs(counts - self.rows[0][1]) > self.hub_limit_counts and self.breach is None:
            self.breach = f"hub moved {abs(counts - self.rows[0][1])} counts, beyond the limit of {self.hub_limit_counts}"
        if self.done:
            return Command(0, self.safety.state)
        limit = self.config.torque_limit_nm
        q15 = max(-Q15_ONE, min(Q15_ONE - 1, round(self.torques_nm[len(self.rows)] / limit * Q15_ONE)))
        self.rows.append((q15 / Q15_ONE * limit, counts, tuple(measurement.strain_adc)))
        return Command(q15, self.safety.state)

    def stamp(self, sampled_s: float, answered_s: float) -> None:
        """The time the last row's sample was sent (its frame's timestamp) and the time its command went out [s,
        one clock]."""
        self.times_s.append((sampled_s, answered_s))

    def record(self, rest_periods: int) -> CalibrationRecord:
        """What it commanded and saw, as the estimator's record. A row's period is its sample's send time since the
        first over the period (strictly ascending); its command holds from the period in which it went out — the
        drive applies the latest command at the end of each period, so one sent after its sample's period ended
        takes effect a period (or more) later."""
        torque, encoder, strain = zip(*self.rows) if self.rows else ((), (), ())
        period_s = self.config.period_s
        first_s = self.times_s[0][0] if self.times_s else 0.0
        samples, commands, last = [], [], -1
        for sampled_s, answered_s in self.times_s:
            last = max(last + 1, round((sampled_s - first_s) / period_s))
            samples.append(last)
            commands.append(max(last, math.floor((answered_s - first_s) / period_s)))
        return CalibrationRecord(np.array(torque, dtype=float), np.array(encoder, dtype=np.int64),
                                 np.array(strain, dtype=float).reshape(len(self.rows), -1), rest_periods, period_s,
                                 np.array(samples, dtype=np.int64), np.array(commands, dtype=np.int64))

    def reset(self) -> None:
        """Clear a FAULT; back to READY."""
        self.safety.reset()

    def set_learning(self, enabled: bool) -> None:
        """Nothing to learn."""

    def telemetry(self) -> dict[str, float | int]:
        """No cost: zeros, and the safety counters."""
        return {"cost_tip": 0.0, "cost_torque": 0.0, "cost_velocity": 0.0, **self.safety.counters()}

    def set_parameter(self, name: str, value: float) -> bool:
        """No run-time parameters: refused."""
        return False

    def reset_weights(self) -> bool:
        """No weights: refused."""
        return False


def record_in_process(plant: Plant, plan: DoubletPlan) -> CalibrationRecord:
    """The doublet run straight on ``plant`` (no bus, no controller): its record."""
    torques = doublet_torques(plan, plant.config.period_s)
    rows = []
    for torque_nm in torques:
        sample = plant.sample()
        rows.append((sample.encoder_counts, sample.strain_adc))
        plant.advance(float(torque_nm))
    encoder, strain = zip(*rows)
    return CalibrationRecord(torques, np.array(encoder, dtype=np.int64), np.array(strain, dtype=float),
                             plan.rest_periods(plant.config.period_s), plant.config.period_s)


def record_over_bus(plant_config: PlantConfig, drive: DriveSettings, node_id: int, bus: can.BusABC, plan: DoubletPlan,
                    hub_angle_limit_rad: float, should_stop: Callable[[], bool], frame_max_age_s: float | None = None,
                    start_timeout_s: float = START_TIMEOUT_S, sensor_timeout_s: float | None = None) -> CalibrationRecord:
    """The doublet against the drive on ``bus`` (profile ``drive``): wait for its heartbeat, enable, command the
    doublet, disable (the drive's disable frames: zero torque). ``RunFailed`` when no heartbeat came, a fault or a
    stop signal ended it early, or the hub passed ``hub_angle_limit_rad``; ``LateSamples`` for a gap in the samples.
    ``sensor_timeout_s``: the controller's (default ``ControllerConfig``'s) [s]."""
    config = controller_config_for(Plant(plant_config))
    if sensor_timeout_s is not None:
        config = replace(config, sensor_timeout_s=sensor_timeout_s)
    controller = DoubletController(config, doublet_torques(plan, config.period_s),
                                   math.ceil(hub_angle_limit_rad / (2 * math.pi) * config.encoder_counts_per_rev))
    # the drive's own counts: an earlier calibration's zero must not shift the new one
    link = controller_link(replace(drive, encoder_zero_counts=0), config.encoder_counts_per_rev, config.period_s,
                           config.torque_limit_nm)
    key = Key(generate_key())  # host and controller share this process: the key never leaves it
    node = ControllerNode(controller, node_id, key=key, max_age_s=config.period_s if frame_max_age_s is None
                          else frame_max_age_s, drive=link)
    host, secoc = Encoder(node_id), SecOcSender(key, node_id)

    def send(frames: list[can.Message]) -> None:
        for frame in frames:
            bus.send(frame)

    def mode(code: ModeCode) -> None:
        now_s = time.time()
        for out in secoc.secure("ModeCommand", host.encode("ModeCommand", {"command": int(code)}, timestamp_s=now_s),
                                timestamp_s=now_s):
            send(node.on_frame(out, now_s))

    reason = _wait_for_drive(node, bus, should_stop, start_timeout_s)
    if reason is None:
        mode(ModeCode.ENABLE)
        reason = _doublet_loop(node, controller, bus, send, should_stop)
    mode(ModeCode.DISABLE)
    send(link.disable_frames(time.time()))
    if reason is not None:
        raise RunFailed(f"calibration stopped: {reason}; the drive was sent its disable frames (zero torque)")
    sampled_s = [sampled for sampled, _ in controller.times_s]
    gap_s = float(np.max(np.diff(sampled_s))) if len(sampled_s) > 1 else 0.0
    if gap_s > MAX_GAP_PERIODS * config.period_s:
        raise LateSamples(f"calibration: a {gap_s * 1e3:.0f} ms gap between two samples (> {MAX_GAP_PERIODS:g} periods): "
                          "this host stalled and too much of the doublet went unseen; run it again on a quieter host")
    return controller.record(plan.rest_periods(config.period_s))


def _wait_for_drive(node: ControllerNode, bus: can.BusABC, should_stop: Callable[[], bool], timeout_s: float) -> str | None:
    deadline = time.monotonic() + timeout_s
    while not node.drive.heard:
        if should_stop():
            return "stop signal"
        if time.monotonic() >= deadline:
            return f"no drive heartbeat within {timeout_s:g} s"
        frame = bus.recv(timeout=0.05)
        if frame is not None:
            node.on_frame(frame, time.time())
    return None


def _doublet_loop(node: ControllerNode, controller: DoubletController, bus: can.BusABC,
                  send: Callable[[list[can.Message]], None], should_stop: Callable[[], bool]) -> str | None:
    """Step the doublet on every sample until it is done; the reason it ended early (None: done)."""
    while not controller.done:
        if should_stop():
            return "stop signal"
        frame = bus.recv(timeout=0.002)
        if frame is not None:
            rows = len(controller.rows)
            send(node.on_frame(frame, time.time()))
            if len(controller.rows) > rows:  # the frame completed a sample: stamp it (its own time, the answer's)
                controller.stamp(frame.timestamp, time.time())
        send(node.poll(time.time()))
        if node.stats.drive_faults:
            return f"drive fault: {node.drive.fault}"
        if node.state == ControllerState.FAULT:
            return "controller FAULT (sensor timeout)"
    return None if controller.breach is None else f"limit: {controller.breach}"


def estimate(record: CalibrationRecord, plant_config: PlantConfig) -> CalibrationEstimate:
    """The calibration of ``record`` against the model of ``plant_config``'s beam and gauges (nominal gauge slope)."""
    plant = Plant(plant_config)
    return estimate_calibration(record, ModelResponse(plant.model, plant_config.period_s),
                                plant.gauges[0].counts_per_strain, plant_config.hub_counts_per_rev)


def calibration_of(found: CalibrationEstimate, pulse_nm: float) -> Calibration:
    """The settings file's ``[calibration]`` of ``found``; ``TorqueSignReversed`` (one line: what to swap) when the hub
    turned against the ``pulse_nm`` [N*m] commanded, ``RunFailed`` for an estimate outside the allowed ranges or a hub
    that did not follow the model (residual beyond ``MAX_HUB_RESIDUAL_FRACTION`` of the travel)."""
    if found.torque_sign < 0:
        raise TorqueSignReversed(
            f"torque sign reversed: +{pulse_nm:g} N*m turned the hub the negative way (delivered/commanded = "
            f"{-found.torque_constant_scale:.3f}): swap two motor phases (or invert the drive's motor direction), "
            "then calibrate again; nothing was written")
    _check_ranges(found)
    return Calibration(tuple(round(v) for v in found.gauge_offset_counts), found.gauge_gain, found.gauge_polarity,
                       found.encoder_zero_counts, 1, found.torque_constant_scale)


def _check_ranges(found: CalibrationEstimate) -> None:
    allowed = MAX_HUB_RESIDUAL_FRACTION * found.hub_travel_counts
    if found.hub_residual_rms_counts > allowed:
        raise RunFailed(f"the hub did not follow the model: residual {found.hub_residual_rms_counts:.1f} counts rms > "
                        f"{allowed:.1f} ({MAX_HUB_RESIDUAL_FRACTION:.0%} of its {found.hub_travel_counts}-count travel: a "
                        "beam that does not match this rig, or samples late on the bus); nothing was written")
    for i, gain in enumerate(found.gauge_gain):
        if not GAUGE_GAIN_RANGE[0] <= gain <= GAUGE_GAIN_RANGE[1]:
            raise RunFailed(f"gauge {i}: measured gain {gain:.3f} (real / nominal slope) is outside "
                            f"{GAUGE_GAIN_RANGE[0]:g}..{GAUGE_GAIN_RANGE[1]:g}: check the gauge's wiring and the "
                            "identified beam; nothing was written")
    if not TORQUE_SCALE_RANGE[0] <= found.torque_constant_scale <= TORQUE_SCALE_RANGE[1]:
        raise RunFailed(f"delivered / commanded torque {found.torque_constant_scale:.3f} is outside "
                        f"{TORQUE_SCALE_RANGE[0]:g}..{TORQUE_SCALE_RANGE[1]:g}: check the drive's torque constant "
                        "and the identified beam; nothing was written")


def with_calibration(settings: ControllerSettings, calibration: Calibration) -> ControllerSettings:
    """``settings`` with ``calibration`` as their ``[calibration]`` table."""
    return replace(settings, calibration=calibration)
