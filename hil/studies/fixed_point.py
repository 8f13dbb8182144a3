"""The linear check behind the learning results: the law the learning rule is driven to.

The learning rule's fixed point dJ/dtau = 0 is a linear law (``docs/beyond-paper.md``):

- paper cost (Eq. 4): ``tau = Kp e_tip - Kd v`` with ``Kp = Q C2B / R``, ``Kd = kappa S C1B / R``;
- extended cost: ``tau = Kp e_blend - Kd v - Kw sdot_n`` with ``e_blend = alpha e_tip + (1 - alpha) e_hub``
  and ``Kw = W C3B / R`` on the normalised strain rate ``sdot_n`` of gauge 0;
- full-state cost: ``tau = -K z`` on the controller's observer estimate ``z`` with
  ``K = g A / (R + g B)``, ``g_i = W_i b_i`` (``full_state_gain``; the observer's one-period prediction
  makes the look-ahead of the regression target exact, ``hil.core.full_state``).

``analyse_fixed_point`` builds that law's sampled closed loop with the plant (ZOH at the control
period, the controller's tip estimate from its gauges, its hub-velocity estimator and the
strain-rate difference) and returns the eigenvalues; ``fixed_point_step`` simulates the same
loop's step response with the torque limit. ``fixed_point_radius`` is the original, separate
derivation for the paper's PD law with the Tustin estimator (kept as the independent check).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.observer import observer_matrices
from flexsim.gauge import tip_gains
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig
from hil.studies.paper_cases import COMMON_CONTROLLER_SETTINGS, PaperCase

TUSTIN_POLE_TOLERANCE = 1e-6
"""Distance from z = -1 within which an eigenvalue is the Tustin estimator's own pole."""


def fixed_point_gains(case: PaperCase, velocity_weight: str = "s", period_s: float = 0.008) -> tuple[float, float]:
    """(Kp [N*m/rad], Kd [N*m*s/rad]) of the PD law at the learning rule's fixed point dJ/dtau = 0.

    dJ/dtau = -Q C2B e + R tau + kappa S C1B v = 0  ->  tau = (Q C2B / R) e - (kappa S C1B / R) v,
    kappa = 1 ("s") or 2/T ("2s/T", Eq. 9 as printed).
    """
    kappa = 1.0 if velocity_weight == "s" else 2.0 / period_s
    c1b, c2b = COMMON_CONTROLLER_SETTINGS["c1b"], COMMON_CONTROLLER_SETTINGS["c2b"]
    return case.q * c2b / case.r, kappa * case.s * c1b / case.r


def fixed_point_radius(case: PaperCase, fidelity: str = "exact", velocity_weight: str = "s") -> float:
    """Largest |eigenvalue| of the sampled fixed-point loop (``fixed_point_eigenvalues``); above 1: unstable."""
    return float(np.abs(fixed_point_eigenvalues(case, fidelity, velocity_weight)[0]))


def fixed_point_eigenvalues(case: PaperCase, fidelity: str = "exact", velocity_weight: str = "s") -> np.ndarray:
    """Eigenvalues of the sampled loop: plant + Tustin estimator + the fixed-point PD law, largest |z| first.

    The controller's view: tip = hub + g * strain (one gauge, ``flexsim.gauge.tip_gains``),
    v from Eq. 5, tau_k = Kp (r - tip_k) - Kd v_k held over the period; no torque limit. The
    Tustin estimator's own pole at z = -1 (which no feedback moves: the sampled rigid-body channel
    has its zero there) is left out. Below 1: stable; above 1: the learned law cannot settle.
    """
    beam = BeamParams(length_m=case.length_m, modal_damping=case.modal_damping, hub_friction_nms=case.hub_friction_nms)
    plant = Plant(PlantConfig(beam=beam, fidelity=fidelity))
    ss, phi, gamma = plant.model.ss, plant.integrator.phi, plant.integrator.gamma
    period_s = plant.config.period_s
    hub = ss.c[ss.output_index("hub_angle_rad")]
    tip = hub + tip_gains(plant.model)[0] * ss.c[ss.output_index("strain_0")]
    kp, kd = fixed_point_gains(case, velocity_weight, period_s)
    n = ss.n_states
    # augmented state [x, x0]: v = -2 x0 + (2/T) hub x; x0' = -x0 + (2/T) hub x; tau = -kp tip x - kd v
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = phi
    a[n, :n] = 2.0 / period_s * hub
    a[n, n] = -1.0
    gain = np.concatenate([-kp * tip - kd * 2.0 / period_s * hub, [2.0 * kd]])
    eigenvalues = np.linalg.eigvals(a + np.outer(np.append(gamma, 0.0), gain))
    eigenvalues = eigenvalues[np.abs(eigenvalues + 1.0) > TUSTIN_POLE_TOLERANCE]
    return eigenvalues[np.argsort(-np.abs(eigenvalues), kind="stable")]


@dataclass(frozen=True)
class FixedPointLaw:
    """The learned law's gains: ``tau = kp (r - (alpha tip + (1 - alpha) hub)) - kd v - kw sdot_n`` [N*m].

    kp [N*m/rad], kd [N*m*s/rad], kw [N*m per unit normalised strain rate], alpha [-].
    """

    kp: float
    kd: float
    kw: float
    alpha: float
    state_gain: tuple[float, ...] = ()


def full_state_gain(config: ControllerConfig) -> np.ndarray:
    """K of the full-state cost's fixed point ``tau = -K z`` [N*m per state unit]: ``g A / (R + g B)``, ``g_i = W_i b_i``,
    A, B the configuration's assumed plant (``ValueError`` when R + g B = 0: no fixed point)."""
    a, b = np.array(config.state_observer_a), np.array(config.state_observer_b)
    g = np.array(config.state_weights) * b
    denominator = config.r + float(g @ b)
    if denominator == 0.0:
        raise ValueError("ControllerConfig.state_weights: R + sum W_i b_i^2 = 0, the full-state cost has no fixed point")
    return g @ a / denominator


def fixed_point_law(config: ControllerConfig) -> FixedPointLaw:
    """The law at dJ/dtau = 0 for ``config``'s cost (``ValueError`` when R = 0: no fixed point)."""
    if config.r <= 0.0:
        raise ValueError(f"ControllerConfig.r = {config.r!r}: the fixed-point law needs R > 0")
    if config.full_state_cost:
        gain = full_state_gain(config)
        return FixedPointLaw(0.0, 0.0, 0.0, 1.0, tuple(float(v) for v in gain))
    kp = config.q * config.c2b / config.r
    kd = config.velocity_gain * config.s * config.c1b / config.r
    if config.cost == "paper":
        return FixedPointLaw(kp, kd, 0.0, 1.0)
    kw = config.strain_rate_weight * config.c3b / config.r
    return FixedPointLaw(kp, kd, kw, config.tip_blend)


@dataclass(frozen=True)
class SampledLoop:
    """The fixed-point law's sampled closed loop ``z' = a z + b_ref r``, ``tau = k z + k_ref r``.

    a, b_ref: closed-loop matrices; k, k_ref: the (unsaturated) torque; tip_row: true tip [rad] on z;
    b_tau: the torque's column (for the saturated simulation); plant_states: how many leading
    entries of z are the plant state; excluded: eigenvalues that belong to the estimator alone
    (the Tustin pole at z = -1).
    """

    a: np.ndarray
    b_tau: np.ndarray
    k: np.ndarray
    k_ref: float
    tip_row: np.ndarray
    plant_states: int
    tustin: bool


def _estimator_matrices(config: ControllerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A_e, B_e, C_e, D_e): ``s' = A_e s + B_e hub``, ``v = C_e s + D_e hub`` (docs/controller.md step 2)."""
    t = config.period_s
    if config.velocity_estimator == "tustin":
        return np.array([[-1.0]]), np.array([2.0 / t]), np.array([-2.0]), 2.0 / t
    if config.velocity_estimator == "filtered":
        a = 1.0 - math.exp(-2.0 * math.pi * config.velocity_filter_hz * t)
        # s = [v_prev, hub_prev]
        return np.array([[1.0 - a, -a / t], [0.0, 0.0]]), np.array([a / t, 1.0]), np.array([1.0 - a, -a / t]), a / t
    r = math.exp(-2.0 * math.pi * config.velocity_observer_hz * t)
    g1, g2t = 2.0 * (1.0 - r), (1.0 - r) ** 2 / t
    # s = [p, v_obs]: e = hub - p; p' = p + T v + g1 e; v' = v + (g2/T) e; output v'
    return np.array([[1.0 - g1, t], [-g2t, 1.0]]), np.array([g1, g2t]), np.array([-g2t, 1.0]), g2t


def sampled_loop(plant: Plant, config: ControllerConfig) -> SampledLoop:
    """The closed loop of ``plant`` (ZOH at ``config.period_s``) and ``config``'s fixed-point law.

    Torque computed from sample k is held over period k (``docs/controller.md``: the command of
    step k is what the plant applies next). State ``z = [x, estimator state, strain_0 of k-1]``.
    """
    if config.full_state_cost:
        return _full_state_loop(plant, config)
    ss, phi, gamma = plant.model.ss, plant.integrator.phi, plant.integrator.gamma
    law = fixed_point_law(config)
    n, t = ss.n_states, config.period_s
    hub = ss.c[ss.output_index("hub_angle_rad")]
    true_tip = ss.c[ss.output_index("tip_angle_rad")]
    strains = [ss.c[ss.output_index(f"strain_{i}")] for i in range(config.gauge_count)]
    counts_per_strain = [g.counts_per_strain for g in plant.gauges]
    if config.tip_source == "truth":
        tip = true_tip
    else:
        tip = hub + sum(g * c * row for g, c, row in zip(config.tip_gain_rad_per_count, counts_per_strain, strains))
    a_e, b_e, c_e, d_e = _estimator_matrices(config)
    m = a_e.shape[0]
    size = n + m + 1
    a = np.zeros((size, size))
    a[:n, :n] = phi
    a[n : n + m, :n] = np.outer(b_e, hub)
    a[n : n + m, n : n + m] = a_e
    a[-1, :n] = strains[0]
    rate_gain = counts_per_strain[0] / (t * config.strain_rate_scale_counts_s)  # sdot_n per unit strain change
    k = np.zeros(size)
    k[:n] = -law.kp * (law.alpha * tip + (1.0 - law.alpha) * hub) - law.kd * d_e * hub - law.kw * rate_gain * strains[0]
    k[n : n + m] = -law.kd * c_e
    k[-1] = law.kw * rate_gain
    b_tau = np.zeros(size)
    b_tau[:n] = gamma
    tip_row = np.zeros(size)
    tip_row[:n] = true_tip
    return SampledLoop(a, b_tau, k, law.kp, tip_row, n, config.velocity_estimator == "tustin")


def _full_state_loop(plant: Plant, config: ControllerConfig) -> SampledLoop:
    """The full-state fixed point on ``plant``: state ``[x, x_hat]`` (plant, the observer's absolute estimate
    ``x_hat = z + r e_0``), ``x_hat' = F x_hat + G tau + L y'`` with the plant's own measurement rows
    (hub [rad], strain_i [counts]); ``tau = -K (x_hat - r e_0)``."""
    ss, phi, gamma = plant.model.ss, plant.integrator.phi, plant.integrator.gamma
    f, g, gain = observer_matrices(config)
    k_law = full_state_gain(config)
    n, m = ss.n_states, f.shape[0]
    counts = [gauge.counts_per_strain for gauge in plant.gauges]
    rows = [ss.c[ss.output_index("hub_angle_rad")]]
    rows += [c * ss.c[ss.output_index(f"strain_{i}")] for i, c in enumerate(counts[: config.gauge_count])]
    measure = gain @ np.array(rows)
    a = np.zeros((n + m, n + m))
    a[:n, :n] = phi
    a[n:, :n] = measure @ phi
    a[n:, n:] = f
    b_tau = np.concatenate((gamma, g + measure @ gamma))
    k = np.concatenate((np.zeros(n), -k_law))
    tip_row = np.concatenate((ss.c[ss.output_index("tip_angle_rad")], np.zeros(m)))
    return SampledLoop(a, b_tau, k, float(k_law[0]), tip_row, n, False)


@dataclass(frozen=True)
class LoopAnalysis:
    """Eigenvalues of the fixed-point law's sampled closed loop.

    eigenvalues: all of them (the Tustin pole at z = -1 left out when that estimator is used).
    below_nyquist: those that do not belong to a plant mode above the Nyquist frequency.
    above_nyquist: the closed-loop eigenvalues nearest to each open-loop mode above Nyquist
        (f > 1 / 2T: sampled at T they cannot be controlled), with ``above_nyquist_hz`` their
        open-loop natural frequencies [Hz].
    radius: largest |z| below Nyquist (< 1: stable); slowest: that eigenvalue.
    dominant: the eigenvalue below Nyquist whose mode contributes most to the reference -> tip
        step response, weight ``|r_i| / (|1 - z_i| (1 - |z_i|))`` (``r_i`` its residue: the
        l1 norm of its transient); a lightly damped flexible mode the tip barely sees is slow
        but not dominant. Its damping ratio ``dominant_damping`` (from s = ln z / T; 1 for a
        positive real pole); ``slowest_damping`` the slowest pole's; ``min_damping`` the smallest
        of any eigenvalue below Nyquist.
    """

    eigenvalues: tuple[complex, ...]
    below_nyquist: tuple[complex, ...]
    above_nyquist: tuple[complex, ...]
    above_nyquist_hz: tuple[float, ...]
    radius: float
    slowest: complex
    slowest_damping: float
    dominant: complex
    dominant_damping: float
    min_damping: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: complex numbers as [re, im]."""

        def pairs(values: tuple[complex, ...]) -> list[list[float]]:
            return [[float(v.real), float(v.imag)] for v in values]

        return {
            "radius": self.radius,
            "slowest": [self.slowest.real, self.slowest.imag],
            "slowest_damping": self.slowest_damping,
            "dominant": [self.dominant.real, self.dominant.imag],
            "dominant_damping": self.dominant_damping,
            "min_damping": self.min_damping,
            "below_nyquist": pairs(self.below_nyquist),
            "above_nyquist": pairs(self.above_nyquist),
            "above_nyquist_hz": list(self.above_nyquist_hz),
        }


def damping_ratio(z: complex, period_s: float) -> float:
    """Damping ratio of a discrete pole: ``s = ln(z) / T``, ``zeta = -Re s / |s|`` (1 for z in (0, 1))."""
    if abs(z) == 0.0:
        return 1.0
    s = np.log(complex(z)) / period_s
    return float(-s.real / abs(s)) if abs(s) > 0.0 else 0.0


def _above_nyquist(plant: Plant, eigenvalues: np.ndarray, period_s: float) -> tuple[list[int], list[float]]:
    """Indices of the closed-loop eigenvalues nearest to each open-loop pole above Nyquist, and the frequencies."""
    nyquist_rad_s = math.pi / period_s
    open_loop = np.linalg.eigvals(plant.model.ss.a)
    high = [lam for lam in open_loop if lam.imag > 0.0 and abs(lam) > nyquist_rad_s]
    taken: list[int] = []
    frequencies: list[float] = []
    for lam in sorted(high, key=abs):
        for target in (np.exp(lam * period_s), np.exp(np.conj(lam) * period_s)):
            distance = np.abs(eigenvalues - target)
            distance[taken] = np.inf
            taken.append(int(np.argmin(distance)))
        frequencies.append(float(abs(lam) / (2.0 * math.pi)))
    return taken, frequencies


def _step_weights(eigenvalues: np.ndarray, vectors: np.ndarray, loop: SampledLoop) -> np.ndarray:
    """Per eigenvalue, the l1 norm of its transient in the reference -> true tip step response."""
    residues = (loop.tip_row @ vectors) * np.linalg.solve(vectors, loop.b_tau * loop.k_ref)
    decay = np.maximum(1.0 - np.abs(eigenvalues), 1e-12)
    return np.abs(residues) / (np.maximum(np.abs(1.0 - eigenvalues), 1e-12) * decay)


def analyse_loop(plant: Plant, config: ControllerConfig) -> LoopAnalysis:
    """Eigenvalue analysis of ``sampled_loop(plant, config)`` (see ``LoopAnalysis``)."""
    loop = sampled_loop(plant, config)
    eigenvalues, vectors = np.linalg.eig(loop.a + np.outer(loop.b_tau, loop.k))
    weights = _step_weights(eigenvalues, vectors, loop)
    if loop.tustin:
        tustin_pole = int(np.argmin(np.abs(eigenvalues + 1.0)))
        eigenvalues, weights = np.delete(eigenvalues, tustin_pole), np.delete(weights, tustin_pole)
    high, frequencies = _above_nyquist(plant, eigenvalues, config.period_s)
    low, low_weights = np.delete(eigenvalues, high), np.delete(weights, high)
    slowest = complex(low[int(np.argmax(np.abs(low)))])
    dominant = complex(low[int(np.argmax(low_weights))])
    t = config.period_s
    return LoopAnalysis(
        eigenvalues=tuple(complex(v) for v in eigenvalues),
        below_nyquist=tuple(complex(v) for v in low),
        above_nyquist=tuple(complex(eigenvalues[i]) for i in high),
        above_nyquist_hz=tuple(frequencies),
        radius=float(abs(slowest)),
        slowest=slowest,
        slowest_damping=damping_ratio(slowest, t),
        dominant=dominant,
        dominant_damping=damping_ratio(dominant, t),
        min_damping=min(damping_ratio(v, t) for v in low),
    )


def analyse_fixed_point(plant_config: PlantConfig, controller_settings: dict[str, Any]) -> LoopAnalysis:
    """``analyse_loop`` for a plant configuration and ``ControllerConfig`` settings (as ``SimSettings`` takes them)."""
    plant = Plant(plant_config)
    return analyse_loop(plant, controller_config_for(plant, **controller_settings))


@dataclass(frozen=True)
class LinearStep:
    """Step response of the fixed-point law (torque saturated at the limit).

    time_s, tip_rad, torque_nm: per period; peak_demand_nm: largest |unsaturated torque|;
    settling_time_s: last time outside the 2 % band (None if outside at the end);
    overshoot_pct: peak beyond the step, in % of it.
    """

    time_s: np.ndarray
    tip_rad: np.ndarray
    torque_nm: np.ndarray
    peak_demand_nm: float
    settling_time_s: float | None
    overshoot_pct: float


def settling_time(time_s: np.ndarray, output: np.ndarray, target: float, band: float = 0.02) -> float | None:
    """Last time [s] ``output`` is outside ``band`` x |target| of ``target``, from ``time_s[0]``; None if at the end."""
    outside = np.flatnonzero(np.abs(output - target) > band * abs(target))
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(output) - 1:
        return None
    return float(time_s[outside[-1] + 1] - time_s[0])


def fixed_point_step(plant: Plant, config: ControllerConfig, step_rad: float = 0.5, duration_s: float = 20.0) -> LinearStep:
    """Simulate the sampled fixed-point loop from rest on a ``step_rad`` step for ``duration_s``, torque saturated."""
    loop = sampled_loop(plant, config)
    limit = config.torque_limit_nm
    periods = round(duration_s / config.period_s)
    z = np.zeros(loop.a.shape[0])
    tip, torque = np.empty(periods), np.empty(periods)
    peak = 0.0
    for k in range(periods):
        tip[k] = loop.tip_row @ z
        demand = loop.k @ z + loop.k_ref * step_rad
        peak = max(peak, abs(demand))
        torque[k] = min(max(demand, -limit), limit)
        z = loop.a @ z + loop.b_tau * torque[k]
    time_s = np.arange(periods) * config.period_s
    overshoot = max(0.0, float(np.max(tip)) / step_rad - 1.0) * 100.0
    return LinearStep(time_s, tip, torque, peak, settling_time(time_s, tip, step_rad), overshoot)
