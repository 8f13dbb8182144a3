"""The plant side of a loop: beam model, integrator, emulated sensors and actuator.

One ``Plant`` serves both the in-process closed loop and the HIL plant node, so the two run the
same arithmetic and can be compared bit for bit. Per control period the caller does
``sample(time_s)`` (sensor readings at the start of the period) then ``advance(torque_nm)``
(the actuator turns the command into the torque held over the period, the integrator moves the
state one period).

A beam with Coulomb or static hub friction (``BeamParams.has_dry_friction``) is moved by
``flexsim.friction.StickSlipIntegrator`` (RK4 sub-steps, stick-slip located inside them);
``Plant.integrator`` stays the linear integrator of the same model, the one a controller is
designed on. ``with_bench`` applies a ``flexsim.bench.BenchPreset`` to a configuration.

``PlantConfig.plant_changes`` (``flexsim.plant_change.PlantChange``) change the plant during the run: at the first
period boundary at or after each ``PlantEvent`` of the timeline, ``sample`` rebuilds the model and the propagator
of the changed beam (the state carried across by ``flexsim.plant_change.map_state``), or sets the actuator's
torque constant or the gauges' gain, and appends the event to ``Plant.changes_applied``. ``model`` and
``integrator`` stay the configuration's (the design model); ``current_model`` is the one the state moves on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from flexsim.actuator import Actuator
from flexsim.bench import BenchPreset
from flexsim.faults import Fault
from flexsim.friction import StickSlipIntegrator
from flexsim.integrate import Integrator, IntegratorName, make_integrator
from flexsim.model import FlexibleLinkModel, build_model
from flexsim.params import BeamParams
from flexsim.plant_change import CHANGE_FIELDS, PlantChange, PlantEvent, map_state, plant_events
from flexsim.sensors import HubEncoder, StrainGauge


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant process needs (SI units).

    beam: the link. fidelity/basis: model choice (``flexsim.model.build_model``).
    gauge_xi: strain-gauge positions (fractions of the length). integrator: "rk4" (paper,
    0.25 ms sub-steps) or "zoh" (exact). realistic_sensors: strain noise and amplifier offset,
    actuator lag/quantisation (else ideal). encoder_faults/strain_faults/actuator_faults:
    timed fault hooks (``flexsim.faults.Fault``). seed: sensor noise seed.
    encoder_on_motor: the encoder sits on the motor, so it counts ``beam.gear_ratio`` times
    ``encoder_counts_per_rev`` per hub revolution (which must be a whole number); else on the hub.
    torque_constant_scale: delivered / commanded torque (``flexsim.actuator.Actuator``).
    gauge_gain_scale, gauge_offset_drift_counts_s [counts/s]: strain-chain errors
    (``flexsim.sensors.StrainGauge``). Dry hub friction and the gear are ``beam`` fields.
    """

    beam: BeamParams = field(default_factory=BeamParams)
    fidelity: str = "exact"
    basis: str = "pinned"
    gauge_xi: tuple[float, ...] = (0.05,)
    integrator: IntegratorName = "rk4"
    period_s: float = 0.008
    substep_s: float = 0.00025
    encoder_counts_per_rev: int = 16384
    torque_limit_nm: float = 2.0
    realistic_sensors: bool = False
    actuator_lag_s: float = 0.0
    actuator_resolution_nm: float = 0.0
    actuator_delay_periods: int = 0
    encoder_faults: tuple[Fault, ...] = ()
    strain_faults: tuple[Fault, ...] = ()
    actuator_faults: tuple[Fault, ...] = ()
    seed: int = 0
    encoder_on_motor: bool = False
    torque_constant_scale: float = 1.0
    gauge_gain_scale: float = 1.0
    gauge_offset_drift_counts_s: float = 0.0
    plant_changes: tuple[PlantChange, ...] = ()

    def __post_init__(self) -> None:
        if self.integrator not in ("rk4", "zoh"):
            raise ValueError(f"PlantConfig.integrator = {self.integrator!r} is not allowed; choose one of rk4, zoh")
        if self.integrator == "zoh" and self.beam.has_dry_friction:
            raise ValueError(
                "PlantConfig.integrator = 'zoh' with Coulomb/static hub friction is not allowed; "
                "the stick-slip integrator uses RK4 sub-steps: choose rk4"
            )
        if not isinstance(self.encoder_on_motor, bool):
            raise ValueError(f"PlantConfig.encoder_on_motor = {self.encoder_on_motor!r} is not a bool")
        if self.encoder_on_motor:
            hub_counts = self.beam.gear_ratio * self.encoder_counts_per_rev
            if hub_counts != math.floor(hub_counts):
                raise ValueError(
                    f"PlantConfig.encoder_on_motor: gear_ratio {self.beam.gear_ratio!r} x encoder_counts_per_rev "
                    f"{self.encoder_counts_per_rev!r} = {hub_counts!r} counts per hub revolution; allowed a whole number"
                )
        self._check_changes()

    def _check_changes(self) -> None:
        """``ValueError`` when a plant change is malformed or leads through an invalid beam or integrator."""
        for change in self.plant_changes:
            if not isinstance(change, PlantChange):
                raise ValueError(f"PlantConfig.plant_changes holds {change!r}; allowed PlantChange entries")
        beam = self.beam
        for event in plant_events(self.plant_changes, change_initial_values(self)):
            beam = changed_beam(beam, event)
            if self.integrator == "zoh" and beam.has_dry_friction:
                raise ValueError(f"PlantConfig.plant_changes: the change at {event.time_s:g} s adds Coulomb/static "
                                 "hub friction to a zoh plant; allowed: integrator = 'rk4'")

    @property
    def hub_counts_per_rev(self) -> int:
        """Encoder counts per hub revolution: ``encoder_counts_per_rev``, times the gear ratio on the motor."""
        if self.encoder_on_motor:
            return int(self.beam.gear_ratio * self.encoder_counts_per_rev)
        return self.encoder_counts_per_rev


def change_initial_values(config: PlantConfig) -> dict[str, float]:
    """The value of every ``CHANGE_FIELDS`` field in ``config`` before any plant change."""
    values = {name: float(getattr(config.beam, name)) for name, (where, _, _) in CHANGE_FIELDS.items()
              if where == "beam" and name != "modal_damping"}
    damping = config.beam.modal_damping
    values["modal_damping"] = float(damping if not isinstance(damping, tuple) else damping[0])
    return values | {"torque_constant_scale": config.torque_constant_scale, "gauge_gain_scale": config.gauge_gain_scale}


def changed_beam(beam: BeamParams, event: PlantEvent) -> BeamParams:
    """``beam`` with the beam fields of ``event`` (``ValueError`` naming the field when the result is invalid)."""
    values = {name: value for name, value in event.values if CHANGE_FIELDS[name][0] == "beam"}
    if not values:
        return beam
    try:
        return replace(beam, **values)
    except ValueError as err:
        raise ValueError(f"PlantConfig.plant_changes: at {event.time_s:g} s: {err}") from None


def rebuilt(config: PlantConfig, model: FlexibleLinkModel, beam: BeamParams,
            state: np.ndarray) -> tuple[FlexibleLinkModel, Integrator, np.ndarray]:
    """After a beam change: the model of ``beam`` (``config``'s fidelity, basis, gauges), its linear integrator and
    ``state`` of ``model`` carried across (``flexsim.plant_change.map_state``)."""
    new = build_model(beam, config.fidelity, config.basis, config.gauge_xi)
    integrator = make_integrator(config.integrator, new.ss, config.period_s, config.substep_s)
    return new, integrator, map_state(model, new, state)


def with_bench(config: PlantConfig, preset: BenchPreset) -> PlantConfig:
    """``config`` with the bench non-idealities of ``preset`` (``flexsim.bench.realistic_bench()``)."""
    return replace(
        config,
        beam=preset.beam(config.beam),
        torque_constant_scale=preset.torque_constant_scale,
        gauge_gain_scale=preset.gauge_gain_scale,
        gauge_offset_drift_counts_s=preset.gauge_offset_drift_counts_s,
    )


@dataclass(frozen=True)
class AppliedChange:
    """A plant-change event as the plant applied it: at plant time ``time_s`` [s] (a period boundary), the
    ``event`` (``flexsim.plant_change.PlantEvent``) and the first flexible mode of the model from then on [Hz]."""

    time_s: float
    event: PlantEvent
    first_mode_hz: float

    def record(self) -> dict[str, float | int | bool]:
        """The ``/plant/change`` record (``hil.logs.schemas.PLANT_CHANGE_SCHEMA``): time, change index, whether it
        completes the change, first mode, and every field's new value."""
        return {"time_s": self.time_s, "change": self.event.change, "final": self.event.final,
                "first_mode_hz": self.first_mode_hz, **dict(self.event.values)}


@dataclass(slots=True)
class SensorSample:
    """One period's sensor readings (raw codes; ``None`` where a sensor dropped out) and truth.

    encoder_counts, strain_adc: what the drive's peripherals deliver.
    hub_angle_rad, tip_angle_rad, strain: plant truth at the sample instant (never sent to a
    controller; logged). state: the full model state vector.
    """

    time_s: float
    encoder_counts: int | None
    strain_adc: tuple[int | None, ...]
    hub_angle_rad: float
    tip_angle_rad: float
    strain: tuple[float, ...]
    state: np.ndarray

    @property
    def complete(self) -> bool:
        """True when no sensor dropped out."""
        return self.encoder_counts is not None and all(code is not None for code in self.strain_adc)


def plant_gauges(config: PlantConfig) -> tuple[StrainGauge, ...]:
    """The strain gauges of a plant built from ``config``: gauge i seeded with ``config.seed + 1 + i``."""
    errors = {"gain_scale": config.gauge_gain_scale, "offset_drift_counts_s": config.gauge_offset_drift_counts_s}
    return tuple(
        StrainGauge.realistic(config.strain_faults, seed=config.seed + 1 + i, **errors) if config.realistic_sensors
        else StrainGauge(faults=config.strain_faults, seed=config.seed + 1 + i, **errors)
        for i in range(len(config.gauge_xi))
    )


class Plant:
    """Beam + integrator + encoder + strain gauges + actuator, advanced one period at a time.

    ``integrator`` is the linear model's (a controller's design model); ``propagator`` moves the
    state: the same integrator, or the stick-slip one when the beam has dry hub friction.
    """

    def __init__(self, config: PlantConfig) -> None:
        self.config = config
        self.model: FlexibleLinkModel = build_model(config.beam, config.fidelity, config.basis, config.gauge_xi)
        self.integrator = make_integrator(config.integrator, self.model.ss, config.period_s, config.substep_s)
        self.propagator: Integrator | StickSlipIntegrator = (
            StickSlipIntegrator.for_model(self.model, config.period_s, config.substep_s) if config.beam.has_dry_friction
            else self.integrator
        )
        self.encoder = HubEncoder(config.hub_counts_per_rev, config.encoder_faults, seed=config.seed)
        self.gauges = plant_gauges(config)
        self.actuator = Actuator(
            config.torque_limit_nm,
            lag_s=config.actuator_lag_s,
            resolution_nm=config.actuator_resolution_nm,
            delay_periods=config.actuator_delay_periods,
            period_s=config.period_s,
            faults=config.actuator_faults,
            torque_constant_scale=config.torque_constant_scale,
        )
        ss = self.model.ss
        self._hub_row = ss.c[ss.output_index("hub_angle_rad")]
        self._tip_row = ss.c[ss.output_index("tip_angle_rad")]
        self._strain_rows = ss.c[[ss.output_index(f"strain_{i}") for i in range(len(config.gauge_xi))]]
        self.state = np.zeros(ss.n_states)
        self.periods = 0
        self.applied_torque_nm = 0.0
        self.current_model = self.model
        self.changes_applied: list[AppliedChange] = []
        self._events = list(plant_events(config.plant_changes, change_initial_values(config)))

    def _apply_due_changes(self) -> None:
        """Apply every plant-change event due at the current period boundary (module docstring)."""
        while self._events and self._events[0].time_s <= self.time_s + 1e-9:
            event = self._events.pop(0)
            beam = changed_beam(self.current_model.params, event)
            if beam is not self.current_model.params:
                self._rebuild(beam)
            for name, value in event.values:
                if name == "torque_constant_scale":
                    self.actuator.torque_constant_scale = value
                elif name == "gauge_gain_scale":
                    for gauge in self.gauges:
                        gauge.set_gain_scale(value)
            first_mode_hz = float(self.current_model.natural_frequencies_hz[0])
            self.changes_applied.append(AppliedChange(self.time_s, event, first_mode_hz))

    def _rebuild(self, beam: BeamParams) -> None:
        """The model and propagator of ``beam``; the state carried across (``flexsim.plant_change.map_state``)."""
        config = self.config
        new, integrator, self.state = rebuilt(config, self.current_model, beam, self.state)
        self.propagator = (StickSlipIntegrator.for_model(new, config.period_s, config.substep_s)
                           if beam.has_dry_friction else integrator)
        ss = new.ss
        self._hub_row = ss.c[ss.output_index("hub_angle_rad")]
        self._tip_row = ss.c[ss.output_index("tip_angle_rad")]
        self._strain_rows = ss.c[[ss.output_index(f"strain_{i}") for i in range(len(config.gauge_xi))]]
        self.current_model = new

    @property
    def time_s(self) -> float:
        """Simulated time [s]: whole periods advanced times the period (no accumulated drift)."""
        return self.periods * self.config.period_s

    def sample(self) -> SensorSample:
        """Sensor readings and truth at the current time (the start of the period), after the plant changes due."""
        if self._events:
            self._apply_due_changes()
        hub = float(self._hub_row @ self.state)
        tip = float(self._tip_row @ self.state)
        strain = tuple(float(v) for v in self._strain_rows @ self.state)
        return SensorSample(
            time_s=self.time_s,
            encoder_counts=self.encoder.read(hub, self.time_s),
            strain_adc=tuple(g.read(s, self.time_s) for g, s in zip(self.gauges, strain)),
            hub_angle_rad=hub,
            tip_angle_rad=tip,
            strain=strain,
            state=self.state.copy(),
        )

    def advance(self, command_nm: float) -> float:
        """Apply ``command_nm`` [N*m] through the actuator for one period; returns the held torque."""
        self.applied_torque_nm = self.actuator.apply(command_nm, self.time_s)
        self.state = self.propagator.step(self.state, self.applied_torque_nm)
        self.periods += 1
        return self.applied_torque_nm
