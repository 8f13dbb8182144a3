"""The float64 reference of the ANN tip controller, exactly as in ``docs/controller.md``.

``FloatController`` implements the ``Controller`` protocol: integer ``Measurement`` in,
integer ``Command`` out, online backprop learning on the Eq. 9 output error, the
``SafetyMonitor`` state machine and a CRC-32 guard on the weights.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from firmware_model.config import NETWORK_INPUTS, ControllerConfig
from firmware_model.estimators import SensorFrontEnd
from firmware_model.fixed import Q15_ONE
from firmware_model.friction_comp import feedforward_nm
from firmware_model.interface import Command, ControllerState, FaultCode, Measurement
from firmware_model.network import (
    TanhNetwork,
    augmented_hidden,
    augmented_inputs,
    cost_derivative,
    cost_error_rad,
    cost_terms,
    strain_rate_cost,
    weight_checksum,
    weight_norm,
)
from firmware_model.observer import StateObserver, full_state_cost, full_state_derivative, strain_at_rail
from firmware_model.safety import SafetyCommands, SafetyMonitor
from firmware_model.supervisor import FloatSupervisor
from firmware_model.weights import Weights, initial_weights


def quantise_torque(fraction: float) -> tuple[int, bool]:
    """``clip(floor(fraction * 32768 + 0.5), -32768, 32767)`` and whether it was clipped.

    fraction: torque as a fraction of ``torque_limit_nm`` (dimensionless).
    """
    q15 = math.floor(fraction * Q15_ONE + 0.5)
    if q15 > Q15_ONE - 1:
        return Q15_ONE - 1, True
    if q15 < -Q15_ONE:
        return -Q15_ONE, True
    return q15, False


def clip_unit(value: float) -> tuple[float, bool]:
    """``value`` clipped to [-1, 1] and whether it was clipped."""
    if value > 1.0:
        return 1.0, True
    if value < -1.0:
        return -1.0, True
    return value, False


def outside_envelope(config: ControllerConfig, fe: SensorFrontEnd) -> bool:
    """True when |hub angle| [rad], |hub velocity estimate| [rad/s] or any |strain| [counts]
    exceeds the configured motion envelope (``envelope_*`` fields): FAULT(ENVELOPE)."""
    return (
        abs(fe.hub_rad) > config.envelope_hub_angle_rad
        or abs(fe.v_hub_rad_s) > config.envelope_hub_velocity_rad_s
        or any(abs(s) > config.envelope_strain_counts for s in fe.strain_counts)
    )


class FloatController(SafetyCommands):
    """Online-learning 9-H-1 tanh controller in float64 (the reference for the fixed-point one).

    Inspectable state after each ``step``:
      weights (``Weights``, updated in place), front_end (sensor values and the velocity
      estimator in ``front_end.velocity``), torque_nm (unquantised learned torque of the last step,
      0 outside RUN), tau_prev_nm (the learned torque as quantised: the command without the friction
      feed-forward, ``firmware_model.friction_comp``), cost_tip / cost_torque /
      cost_velocity / cost_strain_rate (the cost terms; cost_tip weights e_blend when
      ``cost="extended"``, and is the state terms for ``"full-state"``), safety (state and counters),
      learning_enabled, observer (the full-state cost's ``StateObserver``, else None).
    """

    def __init__(self, config: ControllerConfig, weights: Weights | None = None) -> None:
        self.config = config
        self.safety = SafetyMonitor()
        self.front_end = SensorFrontEnd(config)
        self.learning_enabled = config.learning_enabled
        self.friction_enabled = config.friction_compensation.enabled
        self._x = augmented_inputs()
        self._x_prev = augmented_inputs()
        self._h = augmented_hidden(config.hidden_units)
        self._h_prev = augmented_hidden(config.hidden_units)
        weights = initial_weights(config) if weights is None else weights
        self._initial_weights = weights.copy()
        self.supervisor = FloatSupervisor(config)
        self.observer = StateObserver(config) if config.full_state_cost else None
        self._install(weights)
        self._clear_history()
        self.cost_tip = self.cost_torque = self.cost_velocity = self.cost_strain_rate = 0.0

    # -- weights -----------------------------------------------------------------------
    def _install(self, weights: Weights) -> None:
        if weights.hidden_units != self.config.hidden_units:
            raise ValueError(
                f"weights have {weights.hidden_units} hidden units; config.hidden_units = {self.config.hidden_units}"
            )
        self.weights = weights
        self._network = TanhNetwork(weights)
        self._checksum = weight_checksum(weights)
        self.supervisor.snapshot(self)

    @property
    def initial_weights(self) -> Weights:
        """A copy of the weights of construction (the ``reset_weights`` target)."""
        return self._initial_weights.copy()

    def set_weights(self, weights: Weights) -> None:
        """Use ``weights`` from now on (kept by reference), store their checksum; the supervisor's good snapshot."""
        self._install(weights)

    def save_weights(self, path: str | Path) -> None:
        """Write the current weights to ``path`` (``.npz``; read back with ``Weights.load``)."""
        self.weights.save(path)

    # -- Controller protocol -----------------------------------------------------------
    def step(self, measurement: Measurement) -> Command:
        """One control period (docs/controller.md steps 1-8) on a ``Measurement``."""
        config = self.config
        safety = self.safety
        if safety.state != ControllerState.FAULT and weight_checksum(self.weights) != self._checksum:
            safety.fault(FaultCode.WEIGHT_CHECKSUM)
        fe = self.front_end
        fe.update(measurement)
        if outside_envelope(config, fe):
            safety.fault(FaultCode.ENVELOPE)
        e, v_hub, tau_prev = cost_error_rad(config, fe.e_tip_rad, fe.e_hub_rad), fe.v_hub_rad_s, self.tau_prev_nm
        if self.observer is not None:
            dj_dtau = self._full_state_cost(measurement)
        else:
            strain_rate_n = fe.strain_rate_counts_s / config.strain_rate_scale_counts_s
            self.cost_tip, self.cost_torque, self.cost_velocity = cost_terms(config, e, tau_prev, v_hub)
            self.cost_strain_rate = strain_rate_cost(config, strain_rate_n)
            dj_dtau = cost_derivative(config, e, tau_prev, v_hub, strain_rate_n)
        run = safety.torque_allowed
        if run and self._prev_ran and self.learning_enabled:
            self._learn(dj_dtau)
            self.supervisor.after_learn(self)
        self._fill_inputs()
        o = self._network.forward(self._x, self._h)
        if run:
            if self.supervisor.law_active:
                self.torque_nm, law_clamped = self.supervisor.law_torque(self)
                learned = self.torque_nm / config.torque_limit_nm
            else:
                law_clamped = False
                learned = o
                self.torque_nm = config.torque_limit_nm * o
            learned_q15, clamped = quantise_torque(learned)
            q15 = learned_q15
            clamped = clamped or law_clamped
            if self.friction_enabled:  # step 7: the feed-forward added, saturated after the sum
                friction = feedforward_nm(config.friction_compensation, v_hub, fe.e_hub_rad, self.torque_nm,
                                          fe.tip_rad - fe.hub_rad)
                q15, clipped = quantise_torque(learned + friction / config.torque_limit_nm)
                clamped = clamped or clipped
            if clamped:
                safety.count_clamp()
            self.tau_prev_nm = learned_q15 / Q15_ONE * config.torque_limit_nm
        else:
            q15 = 0
            self.torque_nm = self.tau_prev_nm = 0.0
        self._prev_ran = run
        self._x, self._x_prev = self._x_prev, self._x
        self._h, self._h_prev = self._h_prev, self._h
        self._o_prev = o
        return Command(q15, safety.state)

    def reset(self) -> None:
        """Clear a FAULT, the estimators and the previous-step memory; back to READY. Weights kept."""
        self.safety.reset()
        self.front_end.reset()
        if self.observer is not None:
            self.observer.reset()
        self._clear_history()

    def set_learning(self, enabled: bool) -> None:
        """Freeze (False) or resume (True) online learning (resuming ends a supervisor's fixed-gain fallback)."""
        self.learning_enabled = bool(enabled)
        if enabled:
            self.supervisor.resume()

    def telemetry(self) -> dict[str, float | int]:
        """Cost J and its terms, e_tip, v_hub, torque, weight norm and CRC-32, state and counters."""
        fe = self.front_end
        return {
            "cost_j": self.cost_tip + self.cost_torque + self.cost_velocity + self.cost_strain_rate,
            "cost_tip": self.cost_tip,
            "cost_torque": self.cost_torque,
            "cost_velocity": self.cost_velocity,
            "cost_strain_rate": self.cost_strain_rate,
            "e_tip_rad": fe.e_tip_rad,
            "v_hub_rad_s": fe.v_hub_rad_s,
            "torque_nm": self.torque_nm,
            "weight_norm": weight_norm(self.weights),
            "weight_crc32": self._checksum,
            "learning_enabled": int(self.learning_enabled),
            **self.safety.counters(),
            **self.supervisor.status(),
        }

    # -- internals -----------------------------------------------------------------------
    def _clear_history(self) -> None:
        self._prev_ran = False
        self._o_prev = 0.0
        self.torque_nm = self.tau_prev_nm = 0.0

    def _full_state_cost(self, measurement: Measurement) -> float:
        """The full-state cost (docs/controller.md "Full-state cost"): observer update (encoder-only when a gauge of
        ``measurement`` is at its ADC rail), its terms (the state terms reported as ``cost_tip``), and dJ/dtau."""
        config, fe = self.config, self.front_end
        measured = np.array([fe.hub_rad - fe.desired_rad, *fe.strain_counts])
        z = self.observer.update(fe.desired_rad, measured, self.tau_prev_nm, strain_at_rail(measurement.strain_adc))
        self.cost_tip = full_state_cost(config, z)
        self.cost_torque = 0.5 * config.r * self.tau_prev_nm * self.tau_prev_nm
        self.cost_velocity = self.cost_strain_rate = 0.0
        return full_state_derivative(config, z, self.tau_prev_nm, self.observer.shift_rad)

    def _learn(self, dj_dtau: float) -> None:
        network = self._network
        network.gradient(self._x_prev, self._h_prev, self._o_prev, dj_dtau, self.config.torque_limit_nm)
        network.descend(self.config.learning_rate)
        self._checksum = weight_checksum(self.weights)

    def _fill_inputs(self) -> None:
        """Step 5: the nine inputs, each clipped to [-1, 1]; clips count as saturations."""
        config = self.config
        fe = self.front_end
        raw = (
            math.sin(fe.desired_rad),
            math.cos(fe.desired_rad),
            math.sin(fe.hub_rad),
            math.cos(fe.hub_rad),
            fe.v_hub_rad_s / config.velocity_scale_rad_s,
            fe.strain_counts[0] / config.strain_scale_counts,
            fe.strain_rate_counts_s / config.strain_rate_scale_counts_s,
            fe.e_tip_rad / config.error_scale_rad,
            self.tau_prev_nm / config.torque_limit_nm,
        )
        if self.observer is not None:  # full-state cost: the observer's states take the first inputs
            n = config.state_count
            raw = tuple(self.observer.z / np.array(config.state_scales)) + raw[n:]
        clipped = [clip_unit(value) for value in raw]
        self._x[:NETWORK_INPUTS] = [value for value, _ in clipped]
        clips = sum(flag for _, flag in clipped)
        if clips:
            self.safety.count_saturations(clips)

    # -- run-time parameters and weight reset ------------------------------------------------
    def set_parameter(self, name: str, value: float) -> bool:
        """Set run-time parameter ``name`` (``RUNTIME_PARAMETERS``: q, r, s, learning_rate, c1b, c2b,
        tip_blend, strain_rate_weight, c3b).

        ``ValueError`` (checked first, in every state) naming the field and its range when
        ``value`` is outside ``ControllerConfig``'s range; False outside INIT/READY. Nothing
        changes in either case.
        """
        config = self.config.with_parameter(name, value)
        if not self.safety.parameters_writable:
            return False
        self.config = config
        return True

    def set_friction_compensation(self, enabled: bool) -> bool:
        """Switch the friction feed-forward on or off; only in INIT or READY (False otherwise, nothing changed)."""
        if not self.safety.parameters_writable:
            return False
        self.friction_enabled = bool(enabled)
        return True

    def reset_weights(self) -> bool:
        """Back to (a copy of) the weights of construction, checksum re-stored; False in RUN."""
        if not self.safety.weights_resettable:
            return False
        self._install(self.initial_weights)
        return True
