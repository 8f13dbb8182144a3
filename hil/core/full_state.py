"""The full-state cost's design from the assumed plant: reduced modal model, observer gain, state
feedback and the cost weights whose learning fixed point is that feedback (docs/controller.md
"Full-state cost", docs/beyond-paper.md section 7).

The firmware may not import the model, so everything ``cost="full-state"`` needs is computed here and
handed over in ``ControllerConfig`` (``full_state_settings``):

- **Assumed plant** (``reduced_model``): the model in modal coordinates, the rigid angle and the
  ``flexible_modes`` lowest flexible modes kept (each scaled so that one unit is 1 rad at the tip),
  positions then rates, ZOH at the control period. Measurements ``y = [hub - desired [rad],
  strain_i [ADC counts]]``.
- **Observer** (``observer_gain``): the steady-state Kalman filter of that model in current-estimate
  form, process noise ``torque_noise_nm`` on the torque input and ``STATE_NOISE`` on every state, measurement noise the encoder's
  quantisation and ``GAUGE_NOISE_COUNTS`` per gauge; and the encoder-only filter of the same model
  (``encoder_observer_gain``), which the controller switches to on a sample where a gauge reads at its ADC
  rail (a fast law bends a long beam past the bridge's full scale: a clipped strain read as a measurement
  misleads the estimate, and the loop then settles in 3.6 s where its analysis says 1.5 s at 1.6 m).
- **State feedback** (``design_gain``): the discrete LQR of the reduced model (``hil.core.lqr.lqr_gain``,
  tip weight ``tip_weight``, weight ``rate_weight`` on each flexible mode's rate) on the observer's estimate:
  the observer-based LQR. The tip weight alone leaves the modes the tip barely sees at their open-loop
  damping; the rate weight damps them (their transients would carry over into the next step).
- **Network input scales** (``input_scales``): each state's largest magnitude in the design law's saturated
  ``STEP_RAD`` step on the reduced model, times ``SCALE_MARGIN``, so that every state input spans most of
  [-1, 1] without clipping (fixed scales clip the first mode of a long beam and leave the rigid rate and the
  higher modes near zero, where learning their weights is slow).
- **Cost weights** (``weights_for_gain``): the network that produced ``tau_{k-1}`` from the estimate
  ``z_{k-1}`` learns towards ``dJ/dtau = R tau_{k-1} + sum_i W_i b_i z_k,i = 0``. With the observer's
  one-period prediction ``E[z_k] = A z_{k-1} + B tau_{k-1}`` that fixed point is
  ``tau = -(g A / (R + g B)) z_{k-1}``, ``g_i = W_i b_i``. For a chosen gain K the weights solve
  ``g A / (R + g B) = K``: ``g = R K (A - B K)^-1``, ``W_i = g_i / b_i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import eigh, expm, solve_discrete_are

from firmware_model.config import SUPERVISOR_COST_RISE_MAX
from hil.core.lqr import lqr_gain
from hil.core.plant import Plant

GAUGE_NOISE_COUNTS = 1.0
"""Standard deviation [ADC counts] of each gauge reading the observer assumes."""
TORQUE_NOISE_NM = 0.05
"""Default process noise [N*m rms per period] on the torque input of the observer's model."""
STATE_NOISE = 1e-7
"""Process noise [state unit^2 per period] on every state: the assumed plant's own error (EI, tip mass), which keeps
the filter listening to the measurements (1e-9, a mere regulariser, left the loop settling 30-40 % later on EI
+-20 % and tip mass x0.5 at 1.2-1.6 m in the linear analysis of the tuned designs); also makes the DARE well posed."""
STEP_RAD = 0.5
"""The reference step [rad] the input scales are taken from (the goal's and the tuner's step)."""
SCALE_MARGIN = 1.5
"""Full scale of a state input over the state's largest magnitude in the design step (room for plant variants)."""
STEP_PERIODS = 1250
"""Periods of the design step the input scales look at (10 s at 8 ms: one step of the goal reference)."""


@dataclass(frozen=True)
class ReducedModel:
    """The assumed plant: ``z' = a z + b tau``, measurements ``c z``, true-tip row ``tip`` (n states).

    a (n, n), b (n,), c (1 + gauges, n): hub [rad] then strain_i [counts]; tip (n,) [rad];
    frequencies_hz: the kept flexible modes' natural frequencies.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    tip: np.ndarray
    frequencies_hz: tuple[float, ...]


def reduced_model(plant: Plant, flexible_modes: int) -> ReducedModel:
    """The rigid angle and the ``flexible_modes`` lowest modes of ``plant.model`` (0..3), ZOH at the period."""
    model = plant.model
    count = model.mass_matrix.shape[0] - 1
    if not 0 <= flexible_modes <= min(3, count):
        raise ValueError(f"flexible_modes = {flexible_modes!r} is out of range; allowed 0 <= flexible_modes <= {min(3, count)}")
    mass, stiffness, damping = model.mass_matrix, model.stiffness_matrix, model.damping_matrix
    _, shapes = eigh(stiffness, mass)
    shapes = shapes.copy()
    shapes[:, 0] = 0.0
    shapes[0, 0] = 1.0  # the rigid mode is the angle itself (K e_0 = 0)
    for i in range(1, count + 1):
        shapes[:, i] /= model.tip_row @ shapes[:, i]  # one unit = 1 rad at the tip
    keep = shapes[:, : flexible_modes + 1]
    m_r, k_r, d_r = keep.T @ mass @ keep, keep.T @ stiffness @ keep, keep.T @ damping @ keep
    u_r = keep.T @ model.input_vector * model.params.gear_ratio
    size = flexible_modes + 1
    inv = np.linalg.inv(m_r)
    a_c = np.zeros((2 * size, 2 * size))
    a_c[:size, size:] = np.eye(size)
    a_c[size:, :size] = -inv @ k_r
    a_c[size:, size:] = -inv @ d_r
    a_c[:, 0] = 0.0  # no force depends on the rigid angle
    b_c = np.concatenate((np.zeros(size), inv @ u_r))
    t = plant.config.period_s
    n = 2 * size
    block = np.zeros((n + 1, n + 1))
    block[:n, :n], block[:n, n] = a_c * t, b_c * t
    zoh = expm(block)
    a, b = zoh[:n, :n], zoh[:n, n]
    a[:, 0] = 0.0
    a[0, 0] = 1.0
    counts = np.array([g.counts_per_strain for g in plant.gauges])
    positions = np.vstack((model.hub_row @ keep, counts[:, None] * (model.strain_rows @ keep)))
    c = np.hstack((positions, np.zeros_like(positions)))
    c[0, 0], c[1:, 0] = 1.0, 0.0
    tip = np.concatenate((model.tip_row @ keep, np.zeros(size)))
    omega = np.sqrt(np.maximum(np.diag(k_r)[1:] / np.diag(m_r)[1:], 0.0))
    return ReducedModel(a, b, c, tip, tuple(float(w / (2.0 * np.pi)) for w in omega))


def observer_gain(model: ReducedModel, rad_per_count: float, torque_noise_nm: float = TORQUE_NOISE_NM) -> np.ndarray:
    """The steady-state Kalman gain L (n, 1 + gauges) of the current-estimate observer
    ``z_k = (I - L C)(A z_{k-1} + B tau) + L y_k`` (noise: see the module docstring)."""
    if not torque_noise_nm > 0.0:
        raise ValueError(f"torque_noise_nm = {torque_noise_nm!r} is out of range; allowed torque_noise_nm > 0")
    n, m = model.a.shape[0], model.c.shape[0]
    process = torque_noise_nm**2 * np.outer(model.b, model.b) + STATE_NOISE * np.eye(n)
    measurement = np.diag([rad_per_count**2 / 12.0] + [GAUGE_NOISE_COUNTS**2] * (m - 1))
    prior = solve_discrete_are(model.a.T, model.c.T, process, measurement)
    return prior @ model.c.T @ np.linalg.inv(model.c @ prior @ model.c.T + measurement)


def encoder_observer_gain(model: ReducedModel, rad_per_count: float, torque_noise_nm: float = TORQUE_NOISE_NM) -> np.ndarray:
    """The steady-state Kalman gain l_e (n,) of the same observer with the encoder alone (``observer_gain`` of the
    hub row of C)."""
    hub = ReducedModel(model.a, model.b, model.c[:1], model.tip, model.frequencies_hz)
    return observer_gain(hub, rad_per_count, torque_noise_nm)[:, 0]


def design_gain(model: ReducedModel, tip_weight: float, rate_weight: float = 0.0) -> np.ndarray:
    """The LQR gain K (``tau = -K z``) of the reduced model: weight ``tip_weight`` on the tip error squared,
    ``rate_weight`` on each flexible mode's rate squared [(rad/s at the tip)^-2, per N*m^2 of torque]."""
    if not rate_weight >= 0.0:
        raise ValueError(f"rate_weight = {rate_weight!r} is out of range; allowed rate_weight >= 0")
    size = model.a.shape[0] // 2
    rates = np.zeros(2 * size)
    rates[size + 1:] = rate_weight
    return lqr_gain(model.a, model.b, model.tip, tip_weight, rates)


def input_scales(model: ReducedModel, gain: np.ndarray, torque_limit_nm: float) -> np.ndarray:
    """Network input scale per state: ``SCALE_MARGIN`` x its largest |z_i| over ``STEP_PERIODS`` of the saturated
    ``STEP_RAD`` step of ``tau = -gain z`` on the reduced model (from ``z = -STEP_RAD e_0``), in each state's unit."""
    z = np.zeros(model.a.shape[0])
    z[0] = -STEP_RAD
    peak = np.abs(z)
    for _ in range(STEP_PERIODS):
        tau = min(max(float(-gain @ z), -torque_limit_nm), torque_limit_nm)
        z = model.a @ z + model.b * tau
        peak = np.maximum(peak, np.abs(z))
    if not np.all(peak > 0.0):
        raise ValueError("input_scales: a state never moves in the design step; its input has no scale")
    return SCALE_MARGIN * peak


def weights_for_gain(model: ReducedModel, gain: np.ndarray, r: float = 1.0) -> np.ndarray:
    """The state weights W whose learning fixed point is ``tau = -gain z`` (module docstring):
    ``W_i = g_i / b_i`` with ``g = R K (A - B K)^-1``."""
    g = r * np.linalg.solve((model.a - np.outer(model.b, gain)).T, gain)
    return g / model.b


def learned_gain(a: np.ndarray, b: np.ndarray, weights: np.ndarray, r: float) -> np.ndarray:
    """The learning fixed point's gain K (``tau = -K z``) of weights W on plant (a, b): ``g A / (R + g B)``."""
    g = np.asarray(weights) * b
    return g @ a / (r + g @ b)


def full_state_settings(plant: Plant, flexible_modes: int, tip_weight: float,
                        torque_noise_nm: float = TORQUE_NOISE_NM, rate_weight: float = 0.0,
                        feedback_gain: np.ndarray | None = None,
                        filter_gain: np.ndarray | None = None) -> dict[str, Any]:
    """``ControllerConfig`` settings of ``cost="full-state"`` for ``plant``: the observer-based LQR's gain
    (``design_gain``; or ``feedback_gain``, K [N*m per state unit] of the reduced model's states, when given: the
    tuner's gain refined for the plant variants) as the learning fixed point (R = 1), the input scales from its
    step (``input_scales``); the observer's gain ``observer_gain`` (or ``filter_gain``, L (n, 1 + gauges), when
    given: the tuner's observer gain refined for the variants; the fixed point does not depend on L). The
    supervisor's cost-rise check is switched off: the state terms (W up to ~1e5 on the rigid angle) exceed the Q.S
    range of the cost, the weight-norm check stays."""
    model = reduced_model(plant, flexible_modes)
    rad_per_count = 2.0 * np.pi / plant.encoder.counts_per_rev
    gain = observer_gain(model, rad_per_count, torque_noise_nm)
    if filter_gain is not None:
        refined = np.asarray(filter_gain, dtype=float)
        if refined.shape != gain.shape or not np.all(np.isfinite(refined)):
            raise ValueError(f"filter_gain must be {gain.shape[0]} x {gain.shape[1]} finite values (states x "
                             f"measurements of the reduced model); got shape {refined.shape}")
        gain = refined
    if feedback_gain is None:
        feedback = design_gain(model, tip_weight, rate_weight)
    else:
        feedback = np.asarray(feedback_gain, dtype=float)
        if feedback.shape != model.b.shape or not np.all(np.isfinite(feedback)):
            raise ValueError(f"feedback_gain must be {model.b.size} finite values (one per state of the reduced model); "
                             f"got shape {feedback.shape}")

    def rows(matrix: np.ndarray) -> tuple[tuple[float, ...], ...]:
        return tuple(tuple(float(v) for v in row) for row in matrix)

    return {
        "cost": "full-state", "r": 1.0, "supervisor_cost_rise_max": SUPERVISOR_COST_RISE_MAX,
        "state_observer_a": rows(model.a), "state_observer_b": tuple(float(v) for v in model.b),
        "state_observer_c": rows(model.c), "state_observer_l": rows(gain),
        "state_observer_l_encoder": tuple(float(v) for v in encoder_observer_gain(model, rad_per_count, torque_noise_nm)),
        "state_weights": tuple(float(v) for v in weights_for_gain(model, feedback)),
        "state_scales": tuple(float(v) for v in input_scales(model, feedback, plant.config.torque_limit_nm)),
    }
