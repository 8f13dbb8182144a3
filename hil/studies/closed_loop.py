"""In-process closed loop: plant, emulated sensors, controller and actuator, one period at a time.

Each period k (t = k T): the plant samples its sensors -> a ``Measurement`` (setpoint in encoder
counts) -> ``controller.step`` -> ``Command.torque_q15`` -> N*m -> actuator -> integrator. This is
the HIL path with the CAN hop left out, so a lock-step HIL run must reproduce it bit for bit.
A sensor dropout means no measurement: the controller is not stepped, the last command is held,
and after ``sensor_timeout_s`` without a sample the controller is told (FAULT, zero torque).
"""

from __future__ import annotations

from collections.abc import Callable

from firmware_model.interface import Command, Controller, ControllerState, Measurement
from hil.core.plant import Plant, SensorSample
from hil.core.reference import Reference
from hil.core.trajectory import Trajectory, setpoint_counts, torque_nm_of


class ClosedLoop:
    """Plant + controller + reference; ``run`` steps it for a duration, ``step`` one period."""

    def __init__(self, plant: Plant, controller: Controller, reference: Reference, record_telemetry: bool = True,
                 drive_torque_nm: Callable[[float], float] | None = None, encoder_zero_counts: int = 0) -> None:
        """``drive_torque_nm``: what the drive makes of a commanded torque [N*m] before the actuator
        (e.g. the float32 of an ODrive's Set_Input_Torque); default: exactly the command.
        ``encoder_zero_counts``: the calibration's encoder zero; the controller sees the encoder counts minus it
        (the HIL controller node's ``Measurement``)."""
        self.plant = plant
        self.drive_torque_nm = drive_torque_nm
        self.encoder_zero_counts = encoder_zero_counts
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
        torque_nm = torque_nm_of(self._command, plant.config.torque_limit_nm)
        if self.drive_torque_nm is not None:
            torque_nm = self.drive_torque_nm(torque_nm)
        applied = plant.advance(torque_nm)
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
            encoder_counts=sample.encoder_counts - self.encoder_zero_counts,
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
