"""LQR on a Kalman-filter state estimate from the encoder and the gauges: the yardstick a user would pick instead.

The same saturating gain ``K`` as the true-state LQR (``hil.core.lqr``, ``hil.core.controllers.build_lqr``) acts on
the estimate ``x_hat`` of a steady-state Kalman filter in current-estimator form, designed on the plant's own
sampled model (``Plant.integrator``: ``x' = Phi x + Gamma tau``) with the measurements a drive has:

    y = [hub angle, strain_0 .. strain_{g-1}]            (rows of the model's C)
    correct:  x_hat+ = x_hat- + L (y - C x_hat-)           L = P C^T (C P C^T + R)^-1
    command:  tau = clip(-K (x_hat+ - x_ref))
    predict:  x_hat-' = Phi x_hat+ + Gamma tau              (the command the controller sent)

``P`` is the prior covariance of ``scipy.linalg.solve_discrete_are`` (the filter's dual Riccati equation) with
process noise a torque disturbance of ``DISTURBANCE_NM`` rms through ``Gamma`` plus ``STATE_NOISE`` on every state,
and measurement noise the encoder's quantisation (one count / sqrt(12)) and each gauge's noise and quantisation.
The hub angle is the encoder count's centre (``(counts + 1/2)`` counts: the encoder floors); the strains are the
offset-removed ADC counts over the nominal ``counts_per_strain``. A gauge reading at either end of its ADC's range
is no measurement of the strain (the bridge is beyond full scale: the aggressive LQR bends a long beam past
+-1000 microstrain): such a sample is corrected with the encoder alone (``hub_filter_gain``, the Kalman gain of
the hub row only). By the separation principle the closed loop's
eigenvalues are those of ``Phi - Gamma K`` and of ``(I - L C) Phi`` (``tests/core/test_observer_lqr.py``).

Simulation only, like the true-state LQR: the design needs the plant model, so it is built in process
(``hil.core.controllers.build_controller("observer-lqr", ...)``, ``observer_lqr_for``) and no HIL node runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from firmware_model.config import ControllerConfig
from firmware_model.fixed import Q15_ONE
from firmware_model.float_controller import quantise_torque
from firmware_model.interface import Command, Measurement
from firmware_model.safety import SafetyCommands, SafetyMonitor
from hil.core.lqr import rest_state
from hil.core.plant import Plant

DISTURBANCE_NM = 0.02
"""Torque disturbance [N*m rms] the filter assumes (1 % of the 2 N*m limit: friction, torque-constant error)."""

STATE_NOISE = 1e-10
"""Process-noise variance added on every state (regularises the Riccati equation)."""


@dataclass(frozen=True)
class ObserverDesign:
    """The filter and the gain: ``phi``, ``gamma`` (the sampled model), ``c`` (measurement rows [rad; -]),
    ``gain`` (``K`` [N*m per state unit]), ``filter_gain`` (``L``, states x measurements), ``hub_filter_gain``
    (the encoder-only filter's, states x 1)."""

    phi: np.ndarray
    gamma: np.ndarray
    c: np.ndarray
    gain: np.ndarray
    filter_gain: np.ndarray
    hub_filter_gain: np.ndarray

    def correct(self, prior: np.ndarray, y: np.ndarray, gauges: bool = True) -> np.ndarray:
        """The posterior estimate from the prior and the measurement ``y`` [hub rad, strains]; ``gauges`` False:
        from the hub angle alone."""
        if gauges:
            return prior + self.filter_gain @ (y - self.c @ prior)
        return prior + self.hub_filter_gain @ (y[:1] - self.c[:1] @ prior)

    def predict(self, posterior: np.ndarray, torque_nm: float) -> np.ndarray:
        """The prior of the next sample with ``torque_nm`` [N*m] held over the period."""
        return self.phi @ posterior + self.gamma * torque_nm

    def regulator_poles(self) -> np.ndarray:
        """Eigenvalues of ``Phi - Gamma K``."""
        return np.linalg.eigvals(self.phi - np.outer(self.gamma, self.gain))

    def estimator_poles(self, gauges: bool = True) -> np.ndarray:
        """Eigenvalues of ``(I - L C) Phi`` (the prior estimation error's dynamics; ``gauges`` False: encoder only)."""
        n = self.phi.shape[0]
        l, c = (self.filter_gain, self.c) if gauges else (self.hub_filter_gain, self.c[:1])
        return np.linalg.eigvals((np.eye(n) - l @ c) @ self.phi)


def measurement_noise(plant: Plant) -> np.ndarray:
    """Measurement variances: encoder quantisation [rad^2], then per gauge noise + quantisation [strain^2]."""
    encoder = plant.encoder.rad_per_count**2 / 12.0
    gauges = []
    for gauge in plant.gauges:
        noise_counts = gauge.noise_std_v * gauge.amplifier_gain / gauge.lsb_v
        gauges.append((noise_counts**2 + 1.0 / 12.0) / gauge.counts_per_strain**2)
    return np.diag([encoder, *gauges])


def observer_design(plant: Plant, gain: np.ndarray) -> ObserverDesign:
    """The Kalman filter of ``plant``'s design model (module docstring) beside the regulator ``gain``."""
    ss, phi, gamma = plant.model.ss, plant.integrator.phi, plant.integrator.gamma
    rows = ["hub_angle_rad"] + [f"strain_{i}" for i in range(len(plant.gauges))]
    c = ss.c[[ss.output_index(name) for name in rows]]
    n = phi.shape[0]
    process = DISTURBANCE_NM**2 * np.outer(gamma, gamma) + STATE_NOISE * np.eye(n)
    noise = measurement_noise(plant)
    return ObserverDesign(phi, gamma, c, np.asarray(gain, dtype=float), kalman_gain(phi, c, process, noise),
                          kalman_gain(phi, c[:1], process, noise[:1, :1]))


def kalman_gain(phi: np.ndarray, c: np.ndarray, process: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Steady-state current-estimator gain ``L = P C^T (C P C^T + R)^-1`` (``P`` the prior covariance)."""
    prior = solve_discrete_are(phi.T, c.T, process, noise)
    return prior @ c.T @ np.linalg.inv(c @ prior @ c.T + noise)


class ObserverLqrController(SafetyCommands):
    """The saturating LQR on the Kalman estimate behind the ``Controller`` protocol (learns nothing).

    design: ``ObserverDesign``; counts_per_strain: each gauge's nominal slope [counts per unit strain];
    adc_rails: each gauge's lowest and highest ADC code (a reading there is beyond full scale).
    estimate: the posterior of the last step; torque_nm: the last command (0 outside RUN); rail_samples: samples
    corrected from the encoder alone.
    """

    def __init__(self, config: ControllerConfig, design: ObserverDesign, counts_per_strain: tuple[float, ...],
                 adc_rails: tuple[tuple[int, int], ...]) -> None:
        self.config = config
        self.design = design
        self.counts_per_strain = tuple(float(c) for c in counts_per_strain)
        self.adc_rails = tuple((int(low), int(high)) for low, high in adc_rails)
        self.rail_samples = 0
        self.safety = SafetyMonitor()
        self.torque_nm = 0.0
        self.reset_estimate()

    def reset_estimate(self) -> None:
        """The estimate back to rest at zero (where the plant starts)."""
        self.prior = np.zeros(self.design.phi.shape[0])
        self.estimate = self.prior.copy()

    def measurement_vector(self, measurement: Measurement) -> np.ndarray:
        """``y`` of a measurement: hub angle [rad] (the count's centre), strains [-] (offset removed)."""
        hub = (measurement.encoder_counts + 0.5) * self.config.rad_per_count
        strains = [(reading - offset) / cps for reading, offset, cps in
                   zip(measurement.strain_adc, self.config.strain_offset_counts, self.counts_per_strain)]
        return np.array([hub, *strains])

    def step(self, measurement: Measurement) -> Command:
        """Correct, command ``clip(-K (x_hat - x_ref))``, predict with the command sent; zero torque outside RUN."""
        design, limit = self.design, self.config.torque_limit_nm
        in_range = all(low < code < high for code, (low, high) in zip(measurement.strain_adc, self.adc_rails))
        self.rail_samples += not in_range
        self.estimate = design.correct(self.prior, self.measurement_vector(measurement), in_range)
        if not self.safety.torque_allowed:
            self.torque_nm = 0.0
            self.prior = design.predict(self.estimate, 0.0)
            return Command(0, self.safety.state)
        target = rest_state(len(design.gain), measurement.setpoint_counts * self.config.rad_per_count)
        demand = float(-design.gain @ (self.estimate - target))
        tau = max(-limit, min(limit, demand)) if math.isfinite(demand) else 0.0
        q15, clipped = quantise_torque(tau / limit)
        if clipped or tau != demand:
            self.safety.count_clamp()
        self.torque_nm = q15 / Q15_ONE * limit
        self.prior = design.predict(self.estimate, self.torque_nm)
        return Command(q15, self.safety.state)

    def reset(self) -> None:
        """Clear a FAULT; back to READY."""
        self.safety.reset()

    def set_learning(self, enabled: bool) -> None:
        """Part of the ``Controller`` protocol; the LQR learns nothing."""

    def telemetry(self) -> dict[str, float | int]:
        """Commanded torque, samples corrected from the encoder alone, state and counters."""
        return {"torque_nm": self.torque_nm, "rail_samples": self.rail_samples, **self.safety.counters()}

    def set_parameter(self, name: str, value: float) -> bool:
        """No run-time parameters: ``ValueError``."""
        raise ValueError(f"ObserverLqrController has no run-time parameter {name!r}")

    def reset_weights(self) -> bool:
        """No weights: always refused (False)."""
        return False


def observer_lqr_for(config: ControllerConfig, plant: Plant, gain: np.ndarray) -> ObserverLqrController:
    """The controller for ``plant`` (its design model, its gauges' nominal slopes and ADC rails) and LQR ``gain``."""
    gauges = plant.gauges
    return ObserverLqrController(config, observer_design(plant, gain), tuple(g.counts_per_strain for g in gauges),
                                 tuple((g.code_min, g.code_max) for g in gauges))
