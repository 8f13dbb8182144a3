"""In-process closed loop: plant, emulated sensors, controller and actuator, one period at a time.

Each period k (t = k T): the plant samples its sensors -> a ``Measurement`` (setpoint in encoder
counts) -> ``controller.step`` -> ``Command.torque_q15`` -> N*m -> actuator -> integrator. This is
the HIL path with the CAN hop left out, so a lock-step HIL run must reproduce it bit for bit.
A sensor dropout means no measurement: the controller is not stepped, the last command is held,
and after ``sensor_timeout_s`` without a sample the controller is told (FAULT, zero torque).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from firmware_model.interface import Command, Controller, ControllerState, Measurement
from hil.plant import Plant, SensorSample
from hil.reference import Reference

Q15_ONE = 32768


def setpoint_counts(angle_rad: float, counts_per_rev: int) -> int:
    """Desired tip angle [rad] as the nearest encoder count (what the host sends)."""
    return math.floor(angle_rad * counts_per_rev / (2.0 * math.pi) + 0.5)


def torque_nm_of(command: Command, torque_limit_nm: float) -> float:
    """The torque [N*m] a Q15 command asks for."""
    return command.torque_q15 / Q15_ONE * torque_limit_nm


@dataclass
class Trajectory:
    """One row per control period: what the plant did, what the controller saw and said.

    Angles in rad, torques in N*m, codes as integers; ``telemetry`` holds one dict per period
    (``Controller.telemetry()``) when recorded.
    """

    time_s: list[float] = field(default_factory=list)
    reference_rad: list[float] = field(default_factory=list)
    hub_rad: list[float] = field(default_factory=list)
    tip_rad: list[float] = field(default_factory=list)
    torque_q15: list[int] = field(default_factory=list)
    applied_torque_nm: list[float] = field(default_factory=list)
    encoder_counts: list[int | None] = field(default_factory=list)
    strain_adc: list[tuple[int | None, ...]] = field(default_factory=list)
    state: list[int] = field(default_factory=list)
    telemetry: list[dict] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        """A recorded column as a float array."""
        return np.asarray(getattr(self, name), dtype=float)


class ClosedLoop:
    """Plant + controller + reference; ``run`` steps it for a duration, ``step`` one period."""

    def __init__(self, plant: Plant, controller: Controller, reference: Reference, record_telemetry: bool = True) -> None:
        self.plant = plant
        self.controller = controller
        self.reference = reference
        self.record_telemetry = record_telemetry
        self.trajectory = Trajectory()
        self._command = Command(0, ControllerState.INIT)
        self._last_sample_s = 0.0
        self._timeout_s = controller.config.sensor_timeout_s

    def step(self) -> SensorSample:
        """One control period; returns the plant's sample (with truth) for the period."""
        plant, controller = self.plant, self.controller
        sample = plant.sample()
        reference_rad = self.reference.angle_rad(sample.time_s)
        if sample.complete:
            self._last_sample_s = sample.time_s
            self._command = controller.step(self._measurement(sample, reference_rad))
        elif sample.time_s - self._last_sample_s >= self._timeout_s - 1e-12:
            controller.on_sensor_timeout()
            self._command = Command(0, ControllerState.FAULT)
        applied = plant.advance(torque_nm_of(self._command, plant.config.torque_limit_nm))
        self._record(sample, reference_rad, applied)
        return sample

    def run(self, duration_s: float, on_step: Callable[[int, int], None] | None = None) -> Trajectory:
        """Enable the controller and run ``duration_s`` [s]; ``on_step(k, total)`` reports progress."""
        if not 0.0 < duration_s <= 1e5:
            raise ValueError(f"duration_s = {duration_s!r} is out of range; allowed 0 < duration_s <= 1e5")
        total = round(duration_s / self.plant.config.period_s)
        self.controller.enable()
        for k in range(total):
            self.step()
            if on_step is not None:
                on_step(k + 1, total)
        return self.trajectory

    def _measurement(self, sample: SensorSample, reference_rad: float) -> Measurement:
        counts_per_rev = self.plant.encoder.counts_per_rev
        return Measurement(
            encoder_counts=sample.encoder_counts,
            strain_adc=sample.strain_adc,
            setpoint_counts=setpoint_counts(reference_rad, counts_per_rev),
            tip_truth_counts=setpoint_counts(sample.tip_angle_rad, counts_per_rev),
        )

    def _record(self, sample: SensorSample, reference_rad: float, applied_nm: float) -> None:
        t = self.trajectory
        t.time_s.append(sample.time_s)
        t.reference_rad.append(reference_rad)
        t.hub_rad.append(sample.hub_angle_rad)
        t.tip_rad.append(sample.tip_angle_rad)
        t.torque_q15.append(self._command.torque_q15)
        t.applied_torque_nm.append(applied_nm)
        t.encoder_counts.append(sample.encoder_counts)
        t.strain_adc.append(sample.strain_adc)
        t.state.append(int(self._command.state))
        if self.record_telemetry:
            t.telemetry.append(self.controller.telemetry())
