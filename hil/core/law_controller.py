"""The learning rule's fixed-point law run directly, as a fixed-gain controller (a yardstick for the bench).

``tau = kp (r - (alpha tip + (1 - alpha) hub)) - kd v - kw sdot_n`` [N*m], clamped to the torque limit, on the ANN's
own front end (``firmware_model.estimators.SensorFrontEnd``: the gauge tip estimate, the configured hub-velocity
estimator, the strain rate of gauge 0 over ``strain_rate_scale_counts_s``). The gains are the law the learning is
driven to (``hil.studies.fixed_point.fixed_point_law``, ``docs/beyond-paper.md`` section 1); a study computes them
and hands them over, so this room needs nothing of ``studies``. The law is applied at sample k over period k, as
the fixed-point analysis assumes (the network can only approximate that; this controller runs it exactly).

``FullStateLawController`` is the same for ``cost="full-state"``: ``tau = -K z`` on the cost's own float observer
(``firmware_model.observer.StateObserver``, fed the torque it commanded, encoder-only on a sample where a gauge is
at its ADC rail), ``K`` the fixed point
(``hil.studies.fixed_point.full_state_gain``): the observer-based LQR the full-state cost is built from, run as a
drive would run it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.estimators import SensorFrontEnd
from firmware_model.interface import Command, Measurement
from firmware_model.observer import StateObserver, strain_at_rail
from firmware_model.safety import SafetyCommands, SafetyMonitor
from hil.core.lqr import saturated_q15


@dataclass(frozen=True)
class LawGains:
    """kp [N*m/rad], kd [N*m*s/rad], kw [N*m per unit normalised strain rate], alpha [-] (tip/hub error blend)."""

    kp: float
    kd: float
    kw: float
    alpha: float


class FixedLawController(SafetyCommands):
    """``LawGains`` behind the ``Controller`` protocol (nothing to learn; Q15 command, safety states)."""

    def __init__(self, config: ControllerConfig, gains: LawGains) -> None:
        self.config = config
        self.gains = gains
        self.safety = SafetyMonitor()
        self.front_end = SensorFrontEnd(config)
        self.torque_nm = 0.0

    def step(self, measurement: Measurement) -> Command:
        """Convert, estimate, apply the law; zero torque outside RUN."""
        fe, g, limit = self.front_end, self.gains, self.config.torque_limit_nm
        fe.update(measurement)
        if not self.safety.torque_allowed:
            self.torque_nm = 0.0
            return Command(0, self.safety.state)
        error = g.alpha * fe.e_tip_rad + (1.0 - g.alpha) * fe.e_hub_rad
        rate_n = fe.strain_rate_counts_s / self.config.strain_rate_scale_counts_s
        q15, self.torque_nm = saturated_q15(g.kp * error - g.kd * fe.v_hub_rad_s - g.kw * rate_n, limit, self.safety)
        return Command(q15, self.safety.state)

    def reset(self) -> None:
        """Clear a FAULT and the estimators; back to READY."""
        self.safety.reset()
        self.front_end.reset()

    def set_learning(self, enabled: bool) -> None:
        """Part of the ``Controller`` protocol; a fixed law has nothing to learn."""

    def telemetry(self) -> dict[str, float | int]:
        """Commanded torque, state and counters."""
        return {"torque_nm": self.torque_nm, **self.safety.counters()}

    def set_parameter(self, name: str, value: float) -> bool:
        """No run-time parameters: ``ValueError``."""
        raise ValueError(f"FixedLawController has no run-time parameter {name!r}")

    def reset_weights(self) -> bool:
        """No weights: always refused (False)."""
        return False


class FullStateLawController(FixedLawController):
    """``tau = -gain z`` on the full-state cost's observer estimate ``z`` (``config.full_state_cost``), clamped to
    the torque limit, Q15 command; gain (n,) [N*m per state unit]. ``observer``: its ``StateObserver``."""

    def __init__(self, config: ControllerConfig, gain: tuple[float, ...]) -> None:
        if not config.full_state_cost or len(gain) != config.state_count:
            raise ValueError(f"FullStateLawController: gain has {len(gain)} entries; the configuration's full-state "
                             f"cost has {config.state_count} states")
        super().__init__(config, LawGains(0.0, 0.0, 0.0, 1.0))
        self.gain = np.array(gain, dtype=float)
        self.observer = StateObserver(config)

    def step(self, measurement: Measurement) -> Command:
        """Convert, observe (with the torque commanded last), apply the law; zero torque outside RUN."""
        fe = self.front_end
        fe.update(measurement)
        z = self.observer.update(fe.desired_rad, np.array([fe.hub_rad - fe.desired_rad, *fe.strain_counts]),
                                 self.torque_nm, strain_at_rail(measurement.strain_adc))
        if not self.safety.torque_allowed:
            self.torque_nm = 0.0
            return Command(0, self.safety.state)
        q15, self.torque_nm = saturated_q15(float(-self.gain @ z), self.config.torque_limit_nm, self.safety)
        return Command(q15, self.safety.state)

    def reset(self) -> None:
        """Clear a FAULT, the estimators and the observer; back to READY."""
        super().reset()
        self.observer.reset()
