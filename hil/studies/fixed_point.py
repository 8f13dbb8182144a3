"""The linear check behind the learning results: the law the learning rule is driven to.

The learning rule's fixed point dJ/dtau = 0 is the PD law tau = Kp e - Kd v with
Kp = Q C2B / R and Kd = kappa S C1B / R; ``fixed_point_radius`` says whether its sampled closed
loop with the plant is stable.
"""

from __future__ import annotations

import numpy as np

from flexsim.gauge import tip_gains
from flexsim.params import BeamParams
from hil.core.plant import Plant, PlantConfig
from hil.studies.paper_cases import COMMON_CONTROLLER_SETTINGS, PaperCase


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
    eigenvalues = eigenvalues[np.abs(eigenvalues + 1.0) > 1e-6]
    return eigenvalues[np.argsort(-np.abs(eigenvalues), kind="stable")]
