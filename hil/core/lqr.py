"""Full-state discrete LQR: the yardstick with perfect sensing (simulation only).

The law ``tau = -K (x - x_ref)``, clipped to the torque limit, on the plant's true state ``x``
(ZOH model at the control period). ``x_ref`` is the rest state with the tip at the setpoint
(rigid angle = setpoint, every modal coordinate and rate zero: no torque holds it). ``K`` is
``scipy.linalg.solve_discrete_are`` for the cost ``sum (w_tip (tip - r)^2 + tau^2)`` plus a
small regularising weight on every state. ``best_lqr_weight`` sweeps ``w_tip`` for the shortest
2 % settling of a step with the saturating law. The controller reads the state through a
callable (``state_of``), so the firmware package never sees the plant model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from firmware_model.config import ControllerConfig
from firmware_model.fixed import Q15_ONE
from firmware_model.float_controller import quantise_torque
from firmware_model.interface import Command, Measurement
from firmware_model.safety import SafetyCommands, SafetyMonitor

REGULARISATION = 1e-6
"""Weight on every state (in its own units squared) added to the tip-error weight."""

TIP_WEIGHT_GRID = tuple(float(w) for w in np.geomspace(1.0, 1e5, 31))
"""The tip-error weights [1/rad^2, per N*m^2 of torque] that ``best_lqr_weight`` tries."""


def lqr_gain(phi: np.ndarray, gamma: np.ndarray, tip_row: np.ndarray, tip_weight: float,
             state_weights: np.ndarray | None = None) -> np.ndarray:
    """Discrete LQR gain ``K`` (``tau = -K x``) for ``x' = phi x + gamma tau`` and weight ``tip_weight``;
    ``state_weights`` (n,): extra diagonal weights, each state in its own unit squared (default none)."""
    if not tip_weight > 0.0:
        raise ValueError(f"tip_weight = {tip_weight!r} is out of range; allowed tip_weight > 0")
    n = phi.shape[0]
    q = tip_weight * np.outer(tip_row, tip_row) + REGULARISATION * np.eye(n)
    if state_weights is not None:
        q += np.diag(state_weights)
    b = gamma.reshape(n, 1)
    p = solve_discrete_are(phi, b, q, np.eye(1))
    return np.linalg.solve(np.eye(1) + b.T @ p @ b, b.T @ p @ phi).ravel()


def rest_state(n_states: int, angle_rad: float) -> np.ndarray:
    """The rest state with rigid angle ``angle_rad`` (tip = hub = angle, no deflection, no motion)."""
    x = np.zeros(n_states)
    x[0] = angle_rad
    return x


@dataclass(frozen=True)
class LqrStep:
    """A saturating LQR step response: tip_weight, settling_time_s (None: not settled), overshoot_pct, peak_demand_nm."""

    tip_weight: float
    settling_time_s: float | None
    overshoot_pct: float
    peak_demand_nm: float


def lqr_step(
    phi: np.ndarray, gamma: np.ndarray, tip_row: np.ndarray, tip_weight: float, torque_limit_nm: float,
    period_s: float, step_rad: float = 0.5, duration_s: float = 20.0,
) -> LqrStep:
    """Step response of the saturating LQR from rest: 2 % settling time, overshoot, largest unsaturated demand."""
    gain = lqr_gain(phi, gamma, tip_row, tip_weight)
    x, target = np.zeros(phi.shape[0]), rest_state(phi.shape[0], step_rad)
    periods = round(duration_s / period_s)
    tip, peak = np.empty(periods), 0.0
    for k in range(periods):
        tip[k] = tip_row @ x
        demand = -gain @ (x - target)
        peak = max(peak, abs(demand))
        x = phi @ x + gamma * min(max(demand, -torque_limit_nm), torque_limit_nm)
    outside = np.flatnonzero(np.abs(tip - step_rad) > 0.02 * step_rad)
    settling = None if outside.size and outside[-1] == periods - 1 else (0.0 if not outside.size else (outside[-1] + 1) * period_s)
    return LqrStep(tip_weight, settling, max(0.0, float(np.max(tip)) / step_rad - 1.0) * 100.0, peak)


def best_lqr_weight(
    phi: np.ndarray, gamma: np.ndarray, tip_row: np.ndarray, torque_limit_nm: float, period_s: float,
    step_rad: float = 0.5, duration_s: float = 20.0,
) -> LqrStep:
    """The ``TIP_WEIGHT_GRID`` entry with the shortest 2 % settling of the saturating step response."""
    steps = [lqr_step(phi, gamma, tip_row, w, torque_limit_nm, period_s, step_rad, duration_s) for w in TIP_WEIGHT_GRID]
    settled = [s for s in steps if s.settling_time_s is not None]
    if not settled:
        raise ValueError(f"best_lqr_weight: no tip weight in {TIP_WEIGHT_GRID[0]:g}..{TIP_WEIGHT_GRID[-1]:g} settles in {duration_s:g} s")
    return min(settled, key=lambda s: s.settling_time_s)


def saturated_q15(demand_nm: float, limit_nm: float, safety: SafetyMonitor) -> tuple[int, float]:
    """A model controller's torque command: ``demand_nm`` clamped to +-``limit_nm``, quantised to Q15 (a clamp counted
    on ``safety``); returns (q15, the commanded torque [N*m])."""
    tau = max(-limit_nm, min(limit_nm, demand_nm))
    q15, clipped = quantise_torque(tau / limit_nm)
    if clipped or tau != demand_nm:
        safety.count_clamp()
    return q15, q15 / Q15_ONE * limit_nm


class LqrController(SafetyCommands):
    """The saturating LQR behind the ``Controller`` protocol (Q15 command, safety states; learns nothing).

    gain: ``K``; state_of: returns the plant's true state at the sample instant; torque_nm: the last
    clipped command (0 outside RUN).
    """

    def __init__(self, config: ControllerConfig, gain: np.ndarray, state_of: Callable[[], np.ndarray]) -> None:
        self.config = config
        self.gain = np.asarray(gain, dtype=float)
        self.state_of = state_of
        self.safety = SafetyMonitor()
        self.torque_nm = 0.0

    def step(self, measurement: Measurement) -> Command:
        """``tau = clip(-K (x - x_ref))`` with ``x_ref`` at the setpoint; zero torque outside RUN."""
        if not self.safety.torque_allowed:
            self.torque_nm = 0.0
            return Command(0, self.safety.state)
        limit = self.config.torque_limit_nm
        target = rest_state(len(self.gain), measurement.setpoint_counts * self.config.rad_per_count)
        q15, self.torque_nm = saturated_q15(float(-self.gain @ (self.state_of() - target)), limit, self.safety)
        return Command(q15, self.safety.state)

    def reset(self) -> None:
        """Clear a FAULT; back to READY."""
        self.safety.reset()

    def set_learning(self, enabled: bool) -> None:
        """Part of the ``Controller`` protocol; the LQR learns nothing."""

    def telemetry(self) -> dict[str, float | int]:
        """Commanded torque, state and counters."""
        return {"torque_nm": self.torque_nm, **self.safety.counters()}

    def set_parameter(self, name: str, value: float) -> bool:
        """The LQR has no run-time parameters: ``ValueError``."""
        raise ValueError(f"LqrController has no run-time parameter {name!r}")

    def reset_weights(self) -> bool:
        """No weights: always refused (False)."""
        return False
