"""Float64 math of the 9-H-1 tanh network: forward pass, cost terms, backprop (docs/controller.md).

Vectors carry a trailing constant 1.0 so that biases are ordinary weights:
  x_aug: shape (NETWORK_INPUTS + 1,), the 9 inputs then 1.0;
  h_aug: shape (H + 1,), the H hidden activations then 1.0.
The network works in place on preallocated arrays (a step must take tens of microseconds);
the ``Weights`` it holds are updated in place by ``descend``.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from firmware_model.config import NETWORK_INPUTS, ControllerConfig
from firmware_model.weights import Weights


def augmented_inputs() -> np.ndarray:
    """A zeroed input vector with the bias entry set to 1.0, shape (NETWORK_INPUTS + 1,)."""
    x_aug = np.zeros(NETWORK_INPUTS + 1)
    x_aug[NETWORK_INPUTS] = 1.0
    return x_aug


def augmented_hidden(hidden_units: int) -> np.ndarray:
    """A zeroed hidden-activation vector with the bias entry set to 1.0, shape (H + 1,)."""
    h_aug = np.zeros(hidden_units + 1)
    h_aug[hidden_units] = 1.0
    return h_aug


def cost_error_rad(config: ControllerConfig, e_tip_rad: float, e_hub_rad: float) -> float:
    """The error the cost weights [rad]: ``e_tip`` (``cost="paper"``) or
    ``e_blend = alpha e_tip + (1 - alpha) e_hub`` (``"extended"``, alpha = ``tip_blend``)."""
    if not config.extended_cost:
        return e_tip_rad
    return config.tip_blend * e_tip_rad + (1.0 - config.tip_blend) * e_hub_rad


def cost_terms(config: ControllerConfig, e_rad: float, tau_prev_nm: float, v_hub_rad_s: float) -> tuple[float, float, float]:
    """The first three terms of Eq. 4: 0.5 Q e^2, 0.5 R tau_prev^2, 0.5 S v^2 (e from ``cost_error_rad``)."""
    return (
        0.5 * config.q * e_rad * e_rad,
        0.5 * config.r * tau_prev_nm * tau_prev_nm,
        0.5 * config.s * v_hub_rad_s * v_hub_rad_s,
    )


def strain_rate_cost(config: ControllerConfig, strain_rate_n: float) -> float:
    """The extended cost's fourth term ``0.5 W sdot_n^2`` (0 for ``cost="paper"``).

    strain_rate_n: strain rate of gauge 0 / ``strain_rate_scale_counts_s`` (dimensionless, unclipped).
    """
    if not config.extended_cost:
        return 0.0
    return 0.5 * config.strain_rate_weight * strain_rate_n * strain_rate_n


def cost_derivative(
    config: ControllerConfig, e_rad: float, tau_prev_nm: float, v_hub_rad_s: float, strain_rate_n: float = 0.0
) -> float:
    """dJ/dtau_{k-1} of Eq. 9 [1/(N*m) times the cost's units]: the output layer's error.

    ``-Q C2B e + R tau_prev + kappa S C1B v`` with ``kappa = config.velocity_gain``
    (1 for ``velocity_weight="s"``, 2/T for ``"2s/T"``) and ``e`` from ``cost_error_rad``;
    ``cost="extended"`` adds ``W C3B sdot_n`` (``strain_rate_n`` as in ``strain_rate_cost``).
    """
    dj = (
        -config.q * config.c2b * e_rad
        + config.r * tau_prev_nm
        + config.velocity_gain * config.s * config.c1b * v_hub_rad_s
    )
    if config.extended_cost:
        dj += config.strain_rate_weight * config.c3b * strain_rate_n
    return dj


def weight_checksum(weights: Weights) -> int:
    """CRC-32 of the float64 bytes of ``weights.hidden`` followed by ``weights.output``."""
    return zlib.crc32(weights.output, zlib.crc32(weights.hidden))


def weight_norm(weights: Weights) -> float:
    """Euclidean norm of all weights and biases together."""
    return math.sqrt(float(np.vdot(weights.hidden, weights.hidden) + np.vdot(weights.output, weights.output)))


class TanhNetwork:
    """Forward pass and per-sample gradient descent of ``o = tanh(W2 . tanh(W1 x_aug))``.

    weights: the ``Weights`` worked on (kept by reference, updated in place).
    After ``gradient`` the arrays ``grad_hidden`` (H, NETWORK_INPUTS + 1) and
    ``grad_output`` (H + 1,) hold dJ/dW1 and dJ/dW2; ``descend`` applies them.
    """

    __slots__ = ("weights", "grad_hidden", "grad_output", "_pre", "_delta_hidden")

    def __init__(self, weights: Weights) -> None:
        self.weights = weights
        h = weights.hidden_units
        self.grad_hidden = np.zeros((h, NETWORK_INPUTS + 1))
        self.grad_output = np.zeros(h + 1)
        self._pre = np.zeros(h)
        self._delta_hidden = np.zeros(h)

    def forward(self, x_aug: np.ndarray, h_aug: np.ndarray) -> float:
        """Write the hidden activations into ``h_aug[:H]`` and return the output o in (-1, 1)."""
        w = self.weights
        np.dot(w.hidden, x_aug, out=self._pre)
        np.tanh(self._pre, out=h_aug[: w.hidden_units])
        return math.tanh(float(np.dot(w.output, h_aug)))

    def gradient(self, x_aug: np.ndarray, h_aug: np.ndarray, o: float, dj_dtau: float, torque_limit_nm: float) -> None:
        """dJ/dW for the step that produced ``tau = torque_limit_nm * o`` from ``x_aug`` and ``h_aug``.

        The deltas use the current (old) ``W2``: ``d_o = dJ/dtau * limit * (1 - o^2)``,
        ``d_h[j] = d_o * W2[j] * (1 - h[j]^2)``; results go to ``grad_hidden``, ``grad_output``.
        """
        w = self.weights
        h = w.hidden_units
        d_o = dj_dtau * torque_limit_nm * (1.0 - o * o)
        delta = self._delta_hidden
        hidden = h_aug[:h]
        np.multiply(hidden, hidden, out=delta)
        np.subtract(1.0, delta, out=delta)
        delta *= w.output[:h]
        delta *= d_o
        np.multiply(h_aug, d_o, out=self.grad_output)
        np.multiply.outer(delta, x_aug, out=self.grad_hidden)

    def descend(self, learning_rate: float) -> None:
        """``W -= learning_rate * dJ/dW`` with the gradient of the last ``gradient`` call."""
        w = self.weights
        w.hidden -= learning_rate * self.grad_hidden
        w.output -= learning_rate * self.grad_output
