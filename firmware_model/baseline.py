"""Fixed-gain baseline: PD on the gauge tip estimate plus hub-velocity and strain-rate feedback.

``tau = kp * e_tip - kd * v_hub - ks * sdot`` [N*m], clamped to +-``torque_limit_nm``, with
the same sensor conversion and estimators as the ANN controller (``SensorFrontEnd``), the same
Q15 command and the same ``SafetyMonitor``. The gains come from ``hil.baseline_design``
(designed on the plant model, which the firmware may not import).
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model.config import ControllerConfig, check_range
from firmware_model.estimators import SensorFrontEnd
from firmware_model.fixed import Q15_ONE
from firmware_model.float_controller import quantise_torque
from firmware_model.interface import Command, Measurement
from firmware_model.network import cost_terms
from firmware_model.safety import SafetyCommands, SafetyMonitor
from firmware_model.supervisor import fixed_gain_torque

GAIN_LIMIT = 1e6
COST_PARAMETERS = ("q", "r", "s")
"""The run-time parameters the baseline uses (its Eq. 4 cost telemetry); it learns nothing."""


@dataclass(frozen=True)
class BaselineGains:
    """Gains of the fixed law (SI and ADC units).

    kp_nm_per_rad: on the tip error [N*m/rad], >= 0.
    kd_nm_s_per_rad: on the hub-velocity estimate [N*m*s/rad], >= 0.
    ks_nm_s_per_count: on the strain rate of gauge 0 [N*m per count/s], either sign (the
        sign of a gauge's reading depends on how it is mounted).
    """

    kp_nm_per_rad: float
    kd_nm_s_per_rad: float
    ks_nm_s_per_count: float = 0.0

    def __post_init__(self) -> None:
        check_range("BaselineGains", "kp_nm_per_rad", self.kp_nm_per_rad, 0.0, GAIN_LIMIT)
        check_range("BaselineGains", "kd_nm_s_per_rad", self.kd_nm_s_per_rad, 0.0, GAIN_LIMIT)
        check_range("BaselineGains", "ks_nm_s_per_count", self.ks_nm_s_per_count, -GAIN_LIMIT, GAIN_LIMIT)


class BaselineController(SafetyCommands):
    """The fixed-gain controller behind the ``Controller`` protocol (nothing to learn).

    Inspectable: gains, front_end (sensor values, estimator state), torque_nm (clamped,
    unquantised torque of the last step, 0 outside RUN), safety.
    """

    def __init__(self, config: ControllerConfig, gains: BaselineGains) -> None:
        self.config = config
        self.gains = gains
        self.safety = SafetyMonitor()
        self.front_end = SensorFrontEnd(config)
        self.torque_nm = 0.0
        self._tau_prev_nm = 0.0
        self._cost = (0.0, 0.0, 0.0)

    def step(self, measurement: Measurement) -> Command:
        """Convert, estimate, apply the fixed law; zero torque outside RUN."""
        fe = self.front_end
        fe.update(measurement)
        gains, limit = self.gains, self.config.torque_limit_nm
        self._cost = cost_terms(self.config, fe.e_tip_rad, self._tau_prev_nm, fe.v_hub_rad_s)
        if not self.safety.torque_allowed:
            self.torque_nm = self._tau_prev_nm = 0.0
            return Command(0, self.safety.state)
        tau, clamped = fixed_gain_torque(gains.kp_nm_per_rad, gains.kd_nm_s_per_rad, gains.ks_nm_s_per_count, limit,
                                         fe.e_tip_rad, fe.v_hub_rad_s, fe.strain_rate_counts_s)
        q15, clipped = quantise_torque(tau / limit)
        if clamped or clipped:
            self.safety.count_clamp()
        self.torque_nm = tau
        self._tau_prev_nm = q15 / Q15_ONE * limit
        return Command(q15, self.safety.state)

    def reset(self) -> None:
        """Clear a FAULT and the estimators; back to READY."""
        self.safety.reset()
        self.front_end.reset()

    def set_learning(self, enabled: bool) -> None:
        """Part of the ``Controller`` protocol; a fixed-gain law has nothing to learn."""

    def telemetry(self) -> dict[str, float | int]:
        """Tip error, hub velocity, strain rate, torque, the Eq. 4 cost terms, state and counters."""
        fe = self.front_end
        tip, torque, velocity = self._cost
        return {
            "cost_j": tip + torque + velocity,
            "cost_tip": tip,
            "cost_torque": torque,
            "cost_velocity": velocity,
            "e_tip_rad": fe.e_tip_rad,
            "v_hub_rad_s": fe.v_hub_rad_s,
            "strain_rate_counts_s": fe.strain_rate_counts_s,
            "torque_nm": self.torque_nm,
            **self.safety.counters(),
        }

    def set_parameter(self, name: str, value: float) -> bool:
        """Set a cost weight (q, r, s: they weight the cost telemetry); False outside INIT/READY.

        ``ValueError`` for learning_rate, c1b, c2b (nothing to learn), any other name, or a value
        outside ``ControllerConfig``'s range; nothing is changed then.
        """
        if name not in COST_PARAMETERS:
            raise ValueError(f"BaselineController has no run-time parameter {name!r}; it uses {', '.join(COST_PARAMETERS)}")
        config = self.config.with_parameter(name, value)
        if not self.safety.parameters_writable:
            return False
        self.config = config
        return True

    def reset_weights(self) -> bool:
        """A fixed-gain law has no weights: always refused (False)."""
        return False
