"""Independent finite-element model of the link: a check on the assumed-modes solution.

Euler-Bernoulli (Hermite cubic) beam elements with consistent mass, written in the inertial
frame for small angles: each node has a transverse displacement ``v`` [m] and a slope ``v'`` [rad].
The root node is pinned to the hub (``v_0 = 0``) and its slope is the hub angle, which carries
the hub inertia J0 and the torque; the tip node's displacement carries the tip mass. No rigid-body
coordinate and no mode shapes are used. Zeros come from the second-order pencil
``[[K + s^2 M, -b], [c, 0]]`` (in ``lambda = s^2``), a different route from the state-space
Rosenbrock pencil of :mod:`flexsim.analysis`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eig, eigh

from flexsim.params import BeamParams

MIN_ELEMENTS = 40
_INFINITE_RATIO = 1e-9


@dataclass(frozen=True)
class FemModel:
    """Assembled FEM matrices (DOFs: hub slope, then (v, v') for nodes 1..n).

    mass_matrix, stiffness_matrix: shape (2n+1, 2n+1); input_vector: torque -> DOF forces;
    hub_row, tip_row: hub angle [rad] and tip angle v_n/L [rad] as rows on the DOFs.
    """

    params: BeamParams
    n_elements: int
    mass_matrix: np.ndarray
    stiffness_matrix: np.ndarray
    input_vector: np.ndarray
    hub_row: np.ndarray
    tip_row: np.ndarray


def _element_matrices(params: BeamParams, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(stiffness, consistent mass) of one Hermite beam element of ``length_m``, DOFs (v1, t1, v2, t2)."""
    le = length_m
    k = params.flexural_rigidity_nm2 / le**3 * np.array(
        [[12, 6 * le, -12, 6 * le], [6 * le, 4 * le**2, -6 * le, 2 * le**2],
         [-12, -6 * le, 12, -6 * le], [6 * le, 2 * le**2, -6 * le, 4 * le**2]]
    )
    m = params.mass_per_length_kgm * le / 420.0 * np.array(
        [[156, 22 * le, 54, -13 * le], [22 * le, 4 * le**2, 13 * le, -3 * le**2],
         [54, 13 * le, 156, -22 * le], [-13 * le, -3 * le**2, -22 * le, 4 * le**2]]
    )
    return k, m


def build_fem(params: BeamParams, n_elements: int = 60) -> FemModel:
    """Assemble the FEM of ``params`` with ``n_elements`` equal elements (at least 40)."""
    if not isinstance(n_elements, int) or n_elements < MIN_ELEMENTS:
        raise ValueError(f"n_elements = {n_elements!r} is out of range; allowed n_elements >= {MIN_ELEMENTS}")
    full = 2 * (n_elements + 1)
    k_full = np.zeros((full, full))
    m_full = np.zeros((full, full))
    k_e, m_e = _element_matrices(params, params.length_m / n_elements)
    for e in range(n_elements):
        dofs = slice(2 * e, 2 * e + 4)
        k_full[dofs, dofs] += k_e
        m_full[dofs, dofs] += m_e
    m_full[1, 1] += params.total_hub_inertia_kgm2
    m_full[-2, -2] += params.tip_mass_kg
    keep = slice(1, full)  # drop v_0 (pinned root)
    size = full - 1
    hub_row = np.zeros(size)
    hub_row[0] = 1.0
    tip_row = np.zeros(size)
    tip_row[-2] = 1.0 / params.length_m
    return FemModel(params, n_elements, m_full[keep, keep], k_full[keep, keep], hub_row.copy(), hub_row, tip_row)


def natural_frequencies_hz(fem: FemModel, count: int = 4) -> np.ndarray:
    """The first ``count`` flexible natural frequencies [Hz] (the rigid mode at 0 is skipped)."""
    omega_sq = eigh(fem.stiffness_matrix, fem.mass_matrix, eigvals_only=True)
    return np.sqrt(np.clip(omega_sq[1 : count + 1], 0.0, None)) / (2.0 * np.pi)


def zeros_squared(fem: FemModel, output_row: np.ndarray) -> np.ndarray:
    """Finite ``lambda = s^2`` [1/s^2] at which torque -> ``output_row`` has a zero, sorted by |lambda|."""
    size = fem.mass_matrix.shape[0]
    system = np.zeros((size + 1, size + 1))
    system[:size, :size] = fem.stiffness_matrix
    system[:size, size] = -fem.input_vector
    system[size, :size] = output_row
    descriptor = np.zeros_like(system)
    descriptor[:size, :size] = -fem.mass_matrix
    alpha, beta = eig(system, descriptor, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > _INFINITE_RATIO * np.abs(alpha)
    lam = alpha[finite] / beta[finite]
    return lam[np.argsort(np.abs(lam))]


def tip_zeros_squared(fem: FemModel) -> np.ndarray:
    """``s^2`` of the torque -> tip angle zeros [1/s^2]; positive real values are real-axis pairs."""
    return zeros_squared(fem, fem.tip_row)


def hub_zeros_squared(fem: FemModel) -> np.ndarray:
    """``s^2`` of the torque -> hub angle zeros [1/s^2]; negative values are j-omega-axis pairs."""
    return zeros_squared(fem, fem.hub_row)
