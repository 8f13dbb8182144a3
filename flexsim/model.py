"""Linear state-space model of the flexible link (Lagrange + assumed modes), two fidelities.

Generalised coordinates ``q = [theta, phi_1 .. phi_N]``: ``theta`` [rad] is the rigid-body angle
of the line through the hub, ``phi_n`` [m] the modal amplitudes, so the transverse displacement
measured from that line is ``z(xi, t) = sum_n psi_n(xi) phi_n(t)`` (``xi = x / L``, shapes from
:mod:`flexsim.modes`). State ``x = [q, q']``; one input ``torque_nm``; outputs
``hub_angle_rad``, ``tip_angle_rad`` and one ``strain_<i>`` per gauge.

``fidelity="exact"`` -- small-angle Lagrangian with the full consistent mass matrix:
    ``M00 = J0 + rho A L^3/3 + m_l L^2``,
    ``M0n = J0 psi_n'(0)/L + rho A L^2 int xi psi_n + m_l L psi_n(1)``,
    ``Mnm = J0 psi_n'(0) psi_m'(0)/L^2 + rho A L int psi_n psi_m + m_l psi_n(1) psi_m(1)``,
    ``Knm = EI/L^3 int psi_n'' psi_m''``; the torque acts on the hub angle
    ``theta + sum psi_n'(0) phi_n / L``, which is also the hub output.
``fidelity="paper"`` -- Eq. 2-3 of Register, Book & Alford as printed: diagonal ``N~n``
    (no tip-mass term, ``J0 psi_n'(0)^2`` without 1/L^2), ``A~n = J0 psi_n'(0) + rho A L^2 int xi psi_n``
    (no tip-mass term, no 1/L), diagonal ``Kn``, input ``[1, psi_n'(0)/L]`` and hub output
    ``theta + sum psi_n'(0) phi_n`` (no 1/L). With N = 2 this is Eq. 3 entry for entry.

Both: tip angle ``theta + sum psi_n(1) phi_n / L``; surface strain at gauge ``xi_i``
``(w/2) * sum psi_n''(xi_i) phi_n / L^2`` [-]. Damping: modal damping ratios are applied to the
model's own undamped eigenmodes (``C = M Phi diag(2 zeta omega) Phi^T M``, rigid mode undamped),
and hub viscous friction ``-b * hub rate`` enters where the torque does. Coulomb and static hub
friction are not linear; :mod:`flexsim.friction` integrates them on top of this model.

Drive: the input ``torque_nm`` is the drive's (motor) torque; the hub receives ``gear_ratio``
times it, so ``B = M^-1 * input_vector * gear_ratio``. ``J0`` is ``total_hub_inertia_kgm2`` (hub
plus the reflected rotor ``gear_ratio**2 * rotor_inertia_kgm2``) everywhere, mode shapes included.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg import eigh

from flexsim.modes import Basis, ModeSet, mode_set
from flexsim.params import BeamParams
from flexsim.statespace import StateSpace

Fidelity = Literal["exact", "paper"]
FIDELITIES: tuple[str, ...] = ("exact", "paper")
MAX_GAUGES = 4
MAX_MODEL_MODES = 40


@dataclass(frozen=True)
class FlexibleLinkModel:
    """A built model: second-order matrices, the state space and the data behind them.

    mass_matrix [kg m^2 / kg m / kg], stiffness_matrix, damping_matrix: in ``q`` coordinates.
    input_vector: generalised force per N*m of torque at the hub (``ss.b`` adds the gear ratio).
    hub_row, tip_row: output rows on ``q`` [rad per coordinate]; strain_rows: shape (gauges, N+1) [-].
    natural_frequencies_hz: undamped flexible natural frequencies of this model, ascending.
    """

    params: BeamParams
    fidelity: str
    basis: str
    gauge_xi: tuple[float, ...]
    modes: ModeSet
    mass_matrix: np.ndarray
    stiffness_matrix: np.ndarray
    damping_matrix: np.ndarray
    input_vector: np.ndarray
    hub_row: np.ndarray
    tip_row: np.ndarray
    strain_rows: np.ndarray
    natural_frequencies_hz: np.ndarray
    ss: StateSpace


def _check_inputs(fidelity: str, gauge_xi: tuple[float, ...]) -> None:
    if fidelity not in FIDELITIES:
        raise ValueError(f"fidelity = {fidelity!r} is not allowed; choose one of {', '.join(FIDELITIES)}")
    if not 1 <= len(gauge_xi) <= MAX_GAUGES:
        raise ValueError(f"gauge_xi has {len(gauge_xi)} gauges; allowed 1..{MAX_GAUGES}")
    for xi in gauge_xi:
        if not isinstance(xi, (int, float)) or not 0.0 <= xi <= 1.0:
            raise ValueError(f"gauge_xi[i] = {xi!r} is out of range; allowed 0 <= xi <= 1")


def _mass_stiffness_input(params: BeamParams, modes: ModeSet, fidelity: str) -> tuple[np.ndarray, ...]:
    """(M, K, input vector, hub row) in ``q`` coordinates for ``fidelity``."""
    n = modes.n_modes
    L, rho_a, j0, m_tip = params.length_m, params.mass_per_length_kgm, params.total_hub_inertia_kgm2, params.tip_mass_kg
    slope0 = modes.values(0.0, 1)[:, 0]
    tip = modes.values(1.0)[:, 0]
    moment = modes.first_moment()
    gram = modes.gram()
    stiffness = params.flexural_rigidity_nm2 / L**3 * modes.gram(2)
    mass = np.zeros((n + 1, n + 1))
    mass[0, 0] = params.rigid_inertia_kgm2
    input_vector = np.concatenate(([1.0], slope0 / L))
    if fidelity == "exact":
        coupling = j0 * slope0 / L + rho_a * L**2 * moment + m_tip * L * tip
        flexible = j0 * np.outer(slope0, slope0) / L**2 + rho_a * L * gram + m_tip * np.outer(tip, tip)
        hub_row = input_vector.copy()
    else:
        coupling = j0 * slope0 + rho_a * L**2 * moment
        flexible = np.diag(j0 * slope0**2 + rho_a * L * np.diag(gram))
        stiffness = np.diag(np.diag(stiffness))
        hub_row = np.concatenate(([1.0], slope0))
    mass[0, 1:] = mass[1:, 0] = coupling
    mass[1:, 1:] = flexible
    k = np.zeros((n + 1, n + 1))
    k[1:, 1:] = stiffness
    return mass, k, input_vector, hub_row


def _damping_ratios(params: BeamParams, n_modes: int) -> tuple[float, ...]:
    """Per-mode damping ratios for a model of ``n_modes`` (a scalar ratio is repeated)."""
    if n_modes == params.n_modes:
        return params.damping_ratios
    if isinstance(params.modal_damping, tuple):
        raise ValueError(
            f"n_modes = {n_modes} differs from BeamParams.n_modes = {params.n_modes} while modal_damping "
            "is per mode; use a scalar modal_damping"
        )
    return (float(params.modal_damping),) * n_modes


def _damping(params: BeamParams, mass: np.ndarray, stiffness: np.ndarray, input_vector: np.ndarray, hub_row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(damping matrix, undamped flexible frequencies [rad/s]) of the second-order model."""
    eigvals, shapes = eigh(stiffness, mass)  # shapes are mass-normalised: Phi^T M Phi = I
    omega = np.sqrt(np.clip(eigvals, 0.0, None))
    ratios = np.concatenate(([0.0], _damping_ratios(params, mass.shape[0] - 1)))
    modal = mass @ shapes @ np.diag(2.0 * ratios * omega) @ shapes.T @ mass
    friction = params.hub_friction_nms * np.outer(input_vector, hub_row)
    return modal + friction, omega[1:]


def build_model(
    params: BeamParams,
    fidelity: Fidelity = "exact",
    basis: Basis = "pinned",
    gauge_xi: tuple[float, ...] = (0.05,),
    n_modes: int | None = None,
) -> FlexibleLinkModel:
    """Build the state-space model of ``params`` (see the module docstring for the equations).

    fidelity: ``"exact"`` or ``"paper"``; basis: ``"pinned"`` (hub-inertia/tip-mass modes) or
    ``"clamped"``; gauge_xi: strain-gauge positions as fractions of the length (1..4 gauges);
    n_modes: overrides ``params.n_modes`` (1..40) for convergence studies -- the non-collocated
    tip zeros need about 16 modes to converge to 0.1 %, while ``BeamParams`` keeps the
    controller-sized 1..8.
    """
    gauge_xi = tuple(gauge_xi)
    _check_inputs(fidelity, gauge_xi)
    count = params.n_modes if n_modes is None else n_modes
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_MODEL_MODES:
        raise ValueError(f"n_modes = {count!r} is out of range; allowed 1 <= n_modes <= {MAX_MODEL_MODES}")
    modes = mode_set(params, basis, count)
    n = modes.n_modes
    mass, stiffness, input_vector, hub_row = _mass_stiffness_input(params, modes, fidelity)
    damping, omega = _damping(params, mass, stiffness, input_vector, hub_row)
    tip_row = np.concatenate(([1.0], modes.values(1.0)[:, 0] / params.length_m))
    curvature = modes.values(np.array(gauge_xi), 2).T / params.length_m**2
    strain_rows = np.hstack((np.zeros((len(gauge_xi), 1)), 0.5 * params.width_m * curvature))

    size = n + 1
    mass_inv = np.linalg.inv(mass)
    a = np.zeros((2 * size, 2 * size))
    a[:size, size:] = np.eye(size)
    a[size:, :size] = -mass_inv @ stiffness
    a[size:, size:] = -mass_inv @ damping
    b = np.concatenate((np.zeros(size), mass_inv @ (params.gear_ratio * input_vector)))[:, None]
    rows = np.vstack((hub_row, tip_row, strain_rows))
    c = np.hstack((rows, np.zeros_like(rows)))
    coords = ("theta_rad",) + tuple(f"phi_{i}_m" for i in range(1, n + 1))
    rates = ("theta_rate_rad_s",) + tuple(f"phi_{i}_rate_m_s" for i in range(1, n + 1))
    ss = StateSpace(
        a=a,
        b=b,
        c=c,
        d=np.zeros((c.shape[0], 1)),
        state_names=coords + rates,
        input_names=("torque_nm",),
        output_names=("hub_angle_rad", "tip_angle_rad") + tuple(f"strain_{i}" for i in range(len(gauge_xi))),
    )
    return FlexibleLinkModel(
        params=params,
        fidelity=fidelity,
        basis=basis,
        gauge_xi=gauge_xi,
        modes=modes,
        mass_matrix=mass,
        stiffness_matrix=stiffness,
        damping_matrix=damping,
        input_vector=input_vector,
        hub_row=hub_row,
        tip_row=tip_row,
        strain_rows=strain_rows,
        natural_frequencies_hz=omega / (2.0 * np.pi),
        ss=ss,
    )
