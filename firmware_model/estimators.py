"""Float signal path of the controllers: sensor conversion and the velocity/rate estimators.

Steps 1-3 of ``docs/controller.md``: integer ``Measurement`` -> hub angle, gauge strains,
tip estimate, desired tip, hub-velocity estimate, strain rate of gauge 0 and tip error.
Shared by the ANN float controller and the fixed-gain baseline.
"""

from __future__ import annotations

import math
from typing import Protocol

from firmware_model.config import ControllerConfig
from firmware_model.interface import Measurement


class VelocityEstimator(Protocol):
    """A causal estimate of a signal's time derivative, one sample at a time."""

    def update(self, value: float) -> float:
        """Take the sample at step k (signal units) and return the derivative estimate [units/s]."""

    def reset(self) -> None:
        """Forget all history; the next sample is treated as the first."""


class TustinVelocity:
    """Paper Eq. 5: ``v_k = -2 x_k + (2/T) y_k``, ``x_{k+1} = -x_k + (2/T) y_k``.

    Transfer function ``(2/T)(z - 1)/(z + 1)``: on a sinusoid of angular frequency w it
    returns the exact derivative times ``tan(wT/2) / (wT/2)`` with no phase error. Its pole
    is at z = -1, so ``x`` is initialised to ``y_0 / T`` on the first sample (a constant
    signal then gives exactly 0); any mismatch of that start persists as a Nyquist ripple.
    state: ``x`` (None before the first sample).
    """

    __slots__ = ("period_s", "state")

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.state: float | None = None

    def update(self, value: float) -> float:
        """One sample of Eq. 5."""
        two_over_t = 2.0 / self.period_s
        x = value / self.period_s if self.state is None else self.state
        self.state = -x + two_over_t * value
        return -2.0 * x + two_over_t * value

    def reset(self) -> None:
        """Back to the uninitialised state."""
        self.state = None


class BackwardDifference:
    """``(u_k - u_{k-1}) / T``, and 0 on the first sample. previous: ``u_{k-1}`` or None."""

    __slots__ = ("period_s", "previous")

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.previous: float | None = None

    def update(self, value: float) -> float:
        """One sample of the backward difference [units/s]."""
        rate = 0.0 if self.previous is None else (value - self.previous) / self.period_s
        self.previous = value
        return rate

    def reset(self) -> None:
        """Forget the previous sample."""
        self.previous = None


class FilteredVelocity:
    """Backward difference followed by a first-order low-pass at ``cutoff_hz``.

    ``v_k = v_{k-1} + a (v_raw,k - v_{k-1})``, ``a = 1 - exp(-2 pi f_c T)``; ``v = 0`` on the
    first sample. Transfer function ``a (1 - z^-1) / (T (1 - (1 - a) z^-1))``.
    velocity_rad_s: the last output (the filter state).
    """

    __slots__ = ("alpha", "difference", "velocity_rad_s")

    def __init__(self, period_s: float, cutoff_hz: float) -> None:
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period_s)
        self.difference = BackwardDifference(period_s)
        self.velocity_rad_s = 0.0

    def update(self, value: float) -> float:
        """One sample of the filtered derivative."""
        raw = self.difference.update(value)
        self.velocity_rad_s += self.alpha * (raw - self.velocity_rad_s)
        return self.velocity_rad_s

    def reset(self) -> None:
        """Zero the filter and forget the previous sample."""
        self.difference.reset()
        self.velocity_rad_s = 0.0


def observer_gains(period_s: float, bandwidth_hz: float) -> tuple[float, float]:
    """Dimensionless gains ``(g1, g2)`` of ``TrackingObserver``: a double pole at ``z = exp(-2 pi f T)``.

    With ``r = exp(-2 pi f T)``: ``g1 = 2 (1 - r)``, ``g2 = (1 - r)**2`` (continuous-time
    ``k1 = g1 / T ~ 2 w``, ``k2 = g2 / T**2 ~ w**2`` for small ``wT``: critically damped).
    """
    r = math.exp(-2.0 * math.pi * bandwidth_hz * period_s)
    return 2.0 * (1.0 - r), (1.0 - r) ** 2


class TrackingObserver:
    """Second-order tracking observer (a PLL-style position/velocity loop), critically damped.

    Per sample: ``e = y - p``, ``p <- p + T v + g1 e``, ``v <- v + (g2 / T) e``, output the
    updated ``v`` [units/s]. Characteristic polynomial ``z**2 + (g1 - 2) z + (1 - g1 + g2)``
    = ``(z - r)**2`` with ``observer_gains``; the transfer function from ``y`` to ``v`` is
    ``(g2/T) z (z - 1) / (z - r)**2``: a derivative, low-passed at ``bandwidth_hz`` (no pole at
    z = -1, so quantisation steps do not ring at Nyquist). First sample: ``p = y``, ``v = 0``.
    position, velocity: the state (position None before the first sample).
    """

    __slots__ = ("period_s", "g1", "g2_over_t", "position", "velocity")

    def __init__(self, period_s: float, bandwidth_hz: float) -> None:
        self.period_s = period_s
        g1, g2 = observer_gains(period_s, bandwidth_hz)
        self.g1 = g1
        self.g2_over_t = g2 / period_s
        self.position: float | None = None
        self.velocity = 0.0

    def update(self, value: float) -> float:
        """One observer sample; returns the velocity estimate [units/s]."""
        if self.position is None:
            self.position = value
        e = value - self.position
        self.position += self.period_s * self.velocity + self.g1 * e
        self.velocity += self.g2_over_t * e
        return self.velocity

    def reset(self) -> None:
        """Back to the uninitialised state (velocity 0)."""
        self.position = None
        self.velocity = 0.0


def make_velocity_estimator(config: ControllerConfig) -> TustinVelocity | FilteredVelocity | TrackingObserver:
    """The hub-velocity estimator chosen by ``config.velocity_estimator``."""
    if config.velocity_estimator == "tustin":
        return TustinVelocity(config.period_s)
    if config.velocity_estimator == "observer":
        return TrackingObserver(config.period_s, config.velocity_observer_hz)
    return FilteredVelocity(config.period_s, config.velocity_filter_hz)


class SensorFrontEnd:
    """Converts each ``Measurement`` and runs the estimators (steps 1-3 of docs/controller.md).

    After ``update`` the attributes hold step k's values:
      hub_rad, tip_rad, desired_rad, e_tip_rad, e_hub_rad (desired - hub) [rad]; v_hub_rad_s [rad/s];
      strain_counts (offset-removed, one per gauge) [counts]; strain_rate_counts_s (gauge 0).
    """

    __slots__ = (
        "config", "velocity", "strain_rate", "hub_rad", "tip_rad", "desired_rad", "e_tip_rad", "e_hub_rad",
        "v_hub_rad_s", "strain_counts", "strain_rate_counts_s",
    )

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self.velocity = make_velocity_estimator(config)
        self.strain_rate = BackwardDifference(config.period_s)
        self.hub_rad = self.tip_rad = self.desired_rad = self.e_tip_rad = self.e_hub_rad = 0.0
        self.v_hub_rad_s = self.strain_rate_counts_s = 0.0
        self.strain_counts: list[float] = [0.0] * config.gauge_count

    def update(self, measurement: Measurement) -> None:
        """Process one measurement; ``ValueError`` if its gauge count or tip truth is missing."""
        config = self.config
        adc = measurement.strain_adc
        if len(adc) != config.gauge_count:
            raise ValueError(
                f"Measurement.strain_adc has {len(adc)} readings; the configuration has {config.gauge_count} gauges"
            )
        rad_per_count = config.rad_per_count
        hub = measurement.encoder_counts * rad_per_count
        strains = self.strain_counts
        tip = hub
        for i, (reading, offset, gain) in enumerate(zip(adc, config.strain_offset_counts, config.tip_gain_rad_per_count)):
            strains[i] = float(reading - offset)
            tip += gain * strains[i]
        if config.tip_source == "truth":
            if measurement.tip_truth_counts is None:
                raise ValueError("Measurement.tip_truth_counts is None; tip_source='truth' needs it")
            tip = measurement.tip_truth_counts * rad_per_count
        self.hub_rad = hub
        self.tip_rad = tip
        self.desired_rad = measurement.setpoint_counts * rad_per_count
        self.e_tip_rad = self.desired_rad - tip
        self.e_hub_rad = self.desired_rad - hub
        self.v_hub_rad_s = self.velocity.update(hub)
        self.strain_rate_counts_s = self.strain_rate.update(strains[0])

    def reset(self) -> None:
        """Forget the estimators' history (the next measurement is a first sample)."""
        self.velocity.reset()
        self.strain_rate.reset()
