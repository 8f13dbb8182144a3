"""What to simulate and what came out: ``SimSettings`` -> ``prepare`` -> parts, ``SimResult``.

``prepare(SimSettings(...))`` builds the plant, fills the controller configuration from it
(``hil.core.configure.controller_config_for``), builds the controller by name and parses the
reference. Every setting is checked before anything runs; a bad one raises ``ValueError``
naming it. The in-process studies (``hil.studies.simulate``), the HIL nodes (scenario
settings) and the accuracy reports all build their loops through here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.interface import Controller
from firmware_model.weights import Weights
from hil.core.configure import controller_config_for
from hil.core.controllers import CONTROLLER_KINDS, MODEL_CONTROLLER_KINDS, PIL_KIND, build_controller
from hil.core.jsonvalue import to_json_value
from hil.core.metrics import RunMetrics, VerdictBasis
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import Reference, default_reference, parse_reference
from hil.core.trajectory import Trajectory

MAX_DURATION_S = 1e5


@dataclass(frozen=True)
class SimSettings:
    """What to simulate.

    plant: the plant (beam, fidelity, integrator, sensors, seed).
    controller: "fixed" (firmware twin), "float" (reference ANN), "c" (compiled firmware), "baseline"
        (fixed gains), "lqr" (full-state yardstick, in process only), "observer-lqr" (the LQR on a Kalman
        estimate from the encoder and gauges, in process only) or "pil" (the firmware image in the
        emulator, HIL runs only; in process its twin "fixed").
    controller_settings: ``ControllerConfig`` fields other than the plant-derived ones
        (e.g. ``q``, ``r``, ``s``, ``learning_rate``, ``velocity_weight``); unset fields keep
        the ``ControllerConfig`` defaults.
    reference: reference spec (``hil.core.reference.parse_reference``), e.g. ``"square:0.5:20"``;
        None (the default) takes ``default_reference(plant.beam.length_m)`` (10-s steps up to
        1.4 m, 20-s beyond) and stores it.
    duration_s: simulated time [s], at least two control periods, at most 1e5 s.
    weights_path: initial weights (``.npz``, ``Weights.save``) for the ANN controllers;
        ``None`` draws them from ``ControllerConfig.weight_seed``.
    encoder_zero_counts: the calibration's encoder zero (a settings file's ``[calibration]``): the controller
        steps on the plant's encoder counts minus it, as the HIL controller node does (int32).
    """

    plant: PlantConfig = field(default_factory=PlantConfig)
    controller: str = "fixed"
    controller_settings: dict[str, Any] = field(default_factory=dict)
    reference: str | None = None
    duration_s: float = 100.0
    weights_path: str | None = None
    encoder_zero_counts: int = 0

    def __post_init__(self) -> None:
        if self.reference is None:
            object.__setattr__(self, "reference", default_reference(self.plant.beam.length_m))
        if self.controller not in CONTROLLER_KINDS + (PIL_KIND,):
            raise ValueError(f"SimSettings.controller = {self.controller!r} is not allowed; choose one of "
                             f"{', '.join(CONTROLLER_KINDS + (PIL_KIND,))}")
        low = 2 * self.plant.period_s
        d = self.duration_s
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or not low <= d <= MAX_DURATION_S:
            raise ValueError(
                f"SimSettings.duration_s = {d!r} is out of range; allowed {low:g} <= duration_s <= {MAX_DURATION_S:g}"
            )
        zero = self.encoder_zero_counts
        if isinstance(zero, bool) or not isinstance(zero, int) or not -(2**31) <= zero <= 2**31 - 1:
            raise ValueError(f"SimSettings.encoder_zero_counts = {zero!r} is not allowed; allowed an integer "
                             f"{-(2**31)} <= encoder_zero_counts <= {2**31 - 1}")
        if parse_reference(self.reference).step_amplitude_rad == 0.0:
            raise ValueError(f"SimSettings.reference = {self.reference!r} has no step; metrics need one")
        known = {f.name for f in dataclasses.fields(ControllerConfig)}
        unknown = sorted(set(self.controller_settings) - known)
        if unknown:
            raise ValueError(f"SimSettings.controller_settings: unknown ControllerConfig field(s) {', '.join(unknown)}")
        dataclasses.replace(ControllerConfig(), **self.controller_settings)  # each field's own range check
        if self.weights_path is not None:
            if self.controller in MODEL_CONTROLLER_KINDS:
                raise ValueError(f"SimSettings.weights_path is set but controller = {self.controller!r} has no network weights")
            if not Path(self.weights_path).is_file():
                raise ValueError(f"SimSettings.weights_path = {self.weights_path!r} does not exist")

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of the settings (nested plant and beam included)."""
        return to_json_value(dataclasses.asdict(self))


@dataclass
class SimResult:
    """A finished run.

    settings: what was asked for. plant: the plant after the run. controller_config, controller: what drove it (the
    controller holds its learned weights). reference: the parsed reference. trajectory: one
    row per period. plant_states: (periods, n_states) model state at the start of each period
    (names in ``plant.model.ss.state_names``). metrics: ``run_metrics`` of tip vs reference
    and applied torque.
    """

    settings: SimSettings
    plant: Plant
    controller_config: ControllerConfig
    controller: Controller
    reference: Reference
    trajectory: Trajectory
    plant_states: np.ndarray
    metrics: RunMetrics


@dataclass
class SimParts:
    """A run's pieces before it starts: fresh plant, controller configuration, controller, reference."""

    plant: Plant
    config: ControllerConfig
    controller: Controller
    reference: Reference


def verdict_basis(plant: Plant) -> VerdictBasis:
    """The verdict's plant figures: first flexible mode of the plant's model [Hz] and its torque limit [N*m]."""
    return VerdictBasis(float(plant.model.natural_frequencies_hz[0]), float(plant.config.torque_limit_nm))


def prepare(settings: SimSettings) -> SimParts:
    """Build plant, controller configuration, controller and reference; ``ValueError`` if any is bad."""
    reference = parse_reference(settings.reference)
    plant = Plant(settings.plant)
    config = controller_config_for(plant, **settings.controller_settings)
    weights = None if settings.weights_path is None else Weights.load(settings.weights_path)
    if weights is not None and weights.hidden_units != config.hidden_units:
        raise ValueError(
            f"SimSettings.weights_path = {settings.weights_path!r} has {weights.hidden_units} hidden units; "
            f"ControllerConfig.hidden_units = {config.hidden_units}"
        )
    controller = build_controller(settings.controller, config, plant, weights)
    return SimParts(plant, config, controller, reference)
