"""Gains of the fixed-gain baseline, designed on the plant model sampled at the controller period.

Method: a direct search over (kp, kd, ks) minimising the ITAE of the true tip angle's response
to a setpoint step, on the exact discrete closed loop -- ZOH plant at ``config.period_s`` and
the firmware's own estimators as states (Tustin or filtered hub velocity, backward-difference
strain rate), with the torque computed from sample k applied over [kT, (k+1)T) (no computation
delay; the paper's convention that tau_{k-1} moves y_k). Candidates whose closed-loop spectral
radius rho has ``rho ** (settling_time_s / T) > SETTLING_FRACTION`` are rejected, so the result
is stable by construction and every mode -- also those a setpoint step hardly excites, which
the ITAE alone would leave ringing -- decays to 2 % within ``settling_time_s``; candidates whose step response needs more than ``torque_limit_nm`` are
penalised, so the linear design holds for steps up to ``step_rad``.

Why not LQR then projection: the law is a fixed output feedback (three gains on three
measured signals), and projecting a full-state LQR gain onto it carries no stability
guarantee, while undamped flexible modes leave little room. A three-parameter search on the
exact sampled loop optimises the performance index that matters (tip ITAE) and checks the
eigenvalues of exactly the loop the firmware runs. Sensors are ideal here: linear, no
quantisation, gauge counts ``= counts_per_strain * strain``.

The design needs ``velocity_estimator="filtered"``. With the paper's Tustin estimator (Eq. 5)
the loop keeps the estimator's eigenvalue at z = -1 whatever the gains: the ZOH sample of every
undamped mode, ``(1 - cos wT)/w^2 (z + 1)/(z^2 - 2 cos(wT) z + 1)``, has its zero at exactly
z = -1, so every output of the undamped plant does, and no output feedback can move that
pole. (The firmware keeps that mode dormant by starting ``x = y/T``; a fixed design cannot
claim asymptotic stability for it.)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm
from scipy.optimize import minimize

from firmware_model.baseline import BaselineGains
from firmware_model.config import ControllerConfig
from flexsim.model import FlexibleLinkModel

SETTLING_FRACTION = 0.02
"""Every closed-loop mode must decay to this fraction within the settling time."""

SATURATION_PENALTY = 100.0
"""ITAE multiplier per unit of peak torque above the limit (relative)."""


def discretise(model: FlexibleLinkModel, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold ``(Ad, Bd)`` of ``model.ss`` at ``period_s`` (matrix exponential)."""
    a, b = model.ss.a, model.ss.b
    n = a.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = a
    block[:n, n:] = b
    phi = expm(block * period_s)
    return phi[:n, :n], phi[:n, n:]


class SampledLoop:
    """The discrete closed loop of the baseline law on the sampled model.

    State ``[plant x, previous hub angle, previous velocity estimate, previous gauge-0 counts]``; for each gains vector the
    loop is ``xi_{k+1} = F xi_k + G r`` with ``tau_k = K xi_k + kp r``.
    """

    def __init__(self, model: FlexibleLinkModel, config: ControllerConfig, counts_per_strain: float) -> None:
        if not math.isfinite(counts_per_strain) or counts_per_strain <= 0:
            raise ValueError(f"counts_per_strain = {counts_per_strain!r} is out of range; allowed > 0")
        if model.ss.output_names.count("strain_0") != 1 or len(model.gauge_xi) != config.gauge_count:
            raise ValueError(
                f"model has {len(model.gauge_xi)} gauges; config.tip_gain_rad_per_count has {config.gauge_count}"
            )
        if config.velocity_estimator != "filtered":
            raise ValueError(
                f"config.velocity_estimator = {config.velocity_estimator!r} is not allowed for the baseline design; "
                "choose filtered (Tustin keeps a closed-loop pole at z = -1)"
            )
        self.config = config
        ss = model.ss
        ad, bd = discretise(model, config.period_s)
        n = ad.shape[0]
        T = config.period_s
        hub = ss.c[ss.output_index("hub_angle_rad")]
        self.tip_row = ss.c[ss.output_index("tip_angle_rad")]
        strain_counts = [counts_per_strain * ss.c[ss.output_index(f"strain_{i}")] for i in range(config.gauge_count)]
        tip_estimate = hub + sum(g * row for g, row in zip(config.tip_gain_rad_per_count, strain_counts))
        if config.tip_source == "truth":
            tip_estimate = self.tip_row
        size = n + 3
        a = np.zeros((size, size))
        b = np.zeros(size)
        a[:n, :n] = ad
        b[:n] = bd[:, 0]
        # velocity estimate v = cv @ xi and the estimator-state update
        # filtered velocity: states previous hub angle, previous filtered velocity
        alpha = 1.0 - math.exp(-2.0 * math.pi * config.velocity_filter_hz * T)
        cv = np.zeros(size)
        cv[:n] = alpha / T * hub
        cv[n] = -alpha / T
        cv[n + 1] = 1.0 - alpha
        a[n, :n] = hub
        a[n + 1] = cv
        # strain rate sdot = cs @ xi, and the previous-counts state
        cs = np.zeros(size)
        cs[:n] = strain_counts[0] / T
        cs[-1] = -1.0 / T
        a[-1, :n] = strain_counts[0]
        self._a, self._b = a, b
        self._ce = np.concatenate((tip_estimate, np.zeros(size - n)))
        self._cv, self._cs = cv, cs
        self.true_tip = np.concatenate((self.tip_row, np.zeros(size - n)))
        self.size = size

    def matrices(self, gains: BaselineGains) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(F, G, K)``: closed-loop dynamics, setpoint input and torque row for ``gains``."""
        k = -gains.kp_nm_per_rad * self._ce - gains.kd_nm_s_per_rad * self._cv - gains.ks_nm_s_per_count * self._cs
        f = self._a + np.outer(self._b, k)
        return f, self._b * gains.kp_nm_per_rad, k

    def spectral_radius(self, gains: BaselineGains) -> float:
        """Largest closed-loop eigenvalue magnitude (stable below 1)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.matrices(gains)[0]))))

    def step_response(self, gains: BaselineGains, step_rad: float, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(true tip angle [rad], torque [N*m]) per sample for a setpoint step from rest.

        Closed form on the eigenvectors of F: ``xi_k = (I - F^k)(I - F)^-1 G r`` (F stable).
        """
        f, g, k = self.matrices(gains)
        final = np.linalg.solve(np.eye(self.size) - f, g * step_rad)
        eigenvalues, vectors = np.linalg.eig(f)
        modal = np.linalg.solve(vectors, final)
        steps = int(round(horizon_s / self.config.period_s))
        powers = eigenvalues[:, None] ** np.arange(steps)[None, :]
        outputs = np.vstack((self.true_tip, k))
        transient = ((outputs @ vectors) * modal) @ powers
        tips, torques = (outputs @ final)[:, None] - transient.real
        return tips, torques + gains.kp_nm_per_rad * step_rad


def max_spectral_radius(period_s: float, settling_time_s: float) -> float:
    """Largest rho with ``rho ** (settling_time_s / period_s) <= SETTLING_FRACTION``."""
    return SETTLING_FRACTION ** (period_s / settling_time_s)


def itae_cost(loop: SampledLoop, gains: BaselineGains, step_rad: float, horizon_s: float) -> float:
    """ITAE ``sum t_k |r - tip_k| T`` [rad s^2] of the true tip over ``horizon_s`` (also the
    settling time); inf when a mode decays too slowly, penalised when the torque saturates."""
    if loop.spectral_radius(gains) > max_spectral_radius(loop.config.period_s, horizon_s):
        return math.inf
    tips, torques = loop.step_response(gains, step_rad, horizon_s)
    period = loop.config.period_s
    times = np.arange(tips.size) * period
    itae = float(np.sum(times * np.abs(step_rad - tips)) * period)
    overload = max(0.0, float(np.max(np.abs(torques))) / loop.config.torque_limit_nm - 1.0)
    return itae * (1.0 + SATURATION_PENALTY * overload)


def reference_gains(model: FlexibleLinkModel, counts_per_strain: float) -> BaselineGains:
    """Scales for the search: rigid-body PD at 1 Hz, damping ratio 0.7, on the model's rigid inertia;
    strain-rate gain = kd times the first mode's tip deflection per gauge count."""
    omega = 2.0 * math.pi
    inertia = float(model.mass_matrix[0, 0])
    kp = inertia * omega**2
    kd = 2.0 * 0.7 * omega * inertia
    ss = model.ss
    deflection = ss.c[ss.output_index("tip_angle_rad"), 1] - ss.c[ss.output_index("hub_angle_rad"), 1]
    counts = counts_per_strain * ss.c[ss.output_index("strain_0"), 1]
    return BaselineGains(kp, kd, kd * abs(deflection / counts))


def design_baseline_gains(
    model: FlexibleLinkModel,
    config: ControllerConfig,
    counts_per_strain: float,
    step_rad: float = 0.1,
    settling_time_s: float = 12.0,
) -> BaselineGains:
    """Minimum-ITAE stable (kp, kd, ks) for ``model`` under ``config`` (see the module docstring).

    counts_per_strain: ADC counts per unit strain of the gauges (ideal, linear).
    step_rad: setpoint step used for the ITAE and the torque-limit check [rad].
    settling_time_s: every closed-loop mode decays to 2 % within it [s]; also the ITAE horizon.
    A coarse log grid around ``reference_gains`` is followed by a Nelder-Mead refinement in
    log(kp), log(kd) and a signed ks. ``ValueError`` if no stable gains are found.
    """
    if not 0.0 < step_rad <= math.pi:
        raise ValueError(f"step_rad = {step_rad!r} is out of range; allowed 0 < step_rad <= pi")
    if not 10 * config.period_s <= settling_time_s <= 60.0:
        raise ValueError(
            f"settling_time_s = {settling_time_s!r} is out of range; allowed {10 * config.period_s} <= settling_time_s <= 60"
        )
    loop = SampledLoop(model, config, counts_per_strain)
    ref = reference_gains(model, counts_per_strain)

    def gains_of(p: np.ndarray) -> BaselineGains:
        return BaselineGains(ref.kp_nm_per_rad * math.exp(p[0]), ref.kd_nm_s_per_rad * math.exp(p[1]),
                             ref.ks_nm_s_per_count * p[2])

    def cost(p: np.ndarray) -> float:
        if np.max(np.abs(p[:2])) > 12.0:
            return math.inf
        return itae_cost(loop, gains_of(p), step_rad, settling_time_s)

    grid = [np.array([lp, ld, s]) for lp in np.log(np.geomspace(0.01, 3.0, 10)) for ld in np.log(np.geomspace(0.03, 10.0, 10))
            for s in np.linspace(-6.0, 6.0, 7)]
    costs = [cost(p) for p in grid]
    best = int(np.argmin(costs))
    if not math.isfinite(costs[best]):
        raise ValueError(f"no gains on the search grid settle within settling_time_s = {settling_time_s} s")
    result = minimize(cost, grid[best], method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-6, "maxfev": 300})
    p = result.x if result.fun <= costs[best] else grid[best]
    return gains_of(p)
