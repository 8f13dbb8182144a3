"""Poles, transmission zeros and the critical length of the flexible link (paper Figs. 1-3).

Zeros of a SISO channel ``u -> y_k`` are the finite generalised eigenvalues of the Rosenbrock
pencil ``([[A, B], [C_k, D_k]], [[I, 0], [0, 0]])``. For the undamped link they come in pairs
``+-j w`` (on the j-omega axis) or ``+-s`` (on the real axis); the number of real-axis pairs of the
torque -> tip channel grows with length, and the critical length is where the second such pair
appears (the paper: about 1.2 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eig

from flexsim.model import Fidelity, FlexibleLinkModel, build_model
from flexsim.modes import Basis, mode_set
from flexsim.params import BeamParams
from flexsim.statespace import StateSpace

_INFINITE_RATIO = 1e-9
_AXIS_TOL = 1e-6
SCAN_LENGTHS_M = (0.1, 3.0)


def _sorted(values: np.ndarray) -> np.ndarray:
    """Complex values sorted by |imag|, then real (a deterministic order for pairs)."""
    values = np.asarray(values, dtype=complex)
    return values[np.lexsort((values.real, np.round(np.abs(values.imag), 9), np.round(np.abs(values), 6)))]


def poles(ss: StateSpace) -> np.ndarray:
    """Eigenvalues of A [1/s], sorted by magnitude."""
    return _sorted(np.linalg.eigvals(ss.a))


def transmission_zeros(ss: StateSpace, output: str, input_index: int = 0) -> np.ndarray:
    """Finite zeros [1/s] of the channel ``input -> output``, sorted by magnitude."""
    row = ss.output_index(output)
    n = ss.n_states
    system = np.block([[ss.a, ss.b[:, [input_index]]], [ss.c[[row], :], ss.d[[row], [input_index]][:, None]]])
    descriptor = np.zeros_like(system)
    descriptor[:n, :n] = np.eye(n)
    alpha_beta = eig(system, descriptor, right=False, homogeneous_eigvals=True)
    alpha, beta = alpha_beta
    finite = np.abs(beta) > _INFINITE_RATIO * np.abs(alpha)
    return _sorted(alpha[finite] / beta[finite])


def tip_zeros(model: FlexibleLinkModel) -> np.ndarray:
    """Zeros of torque -> tip angle [1/s]."""
    return transmission_zeros(model.ss, "tip_angle_rad")


def hub_zeros(model: FlexibleLinkModel) -> np.ndarray:
    """Zeros of torque -> hub angle [1/s]."""
    return transmission_zeros(model.ss, "hub_angle_rad")


def rhp(values: np.ndarray) -> np.ndarray:
    """The entries with a real part above ``1e-6 * max(1, |value|)`` (right half plane)."""
    values = np.asarray(values, dtype=complex)
    return values[values.real > _AXIS_TOL * np.maximum(1.0, np.abs(values))]


def real_axis_pairs(zeros: np.ndarray) -> int:
    """Number of RHP zeros lying on the real axis (each is one ``+-s`` pair for an undamped link)."""
    right = rhp(zeros)
    return int(np.count_nonzero(np.abs(right.imag) <= _AXIS_TOL * np.abs(right)))


def system_frequencies_hz(params: BeamParams, n_frequencies: int = 4) -> np.ndarray:
    """The first natural frequencies of the hub-beam-mass system [Hz] (characteristic equation)."""
    return mode_set(params, "pinned", n_frequencies).frequencies_rad_s / (2.0 * np.pi)


def frequencies_vs_length(lengths_m: np.ndarray, params: BeamParams | None = None, n_frequencies: int = 4) -> np.ndarray:
    """Fig. 1: system natural frequencies [Hz], shape (len(lengths_m), n_frequencies)."""
    base = BeamParams() if params is None else params
    return np.array([system_frequencies_hz(base.with_length(float(L)), n_frequencies) for L in lengths_m])


def _tip_real_pairs(params: BeamParams, length_m: float, fidelity: Fidelity, basis: Basis) -> int:
    return real_axis_pairs(tip_zeros(build_model(params.with_length(length_m), fidelity, basis)))


def critical_length_m(
    fidelity: Fidelity = "exact",
    n_modes: int = 2,
    params: BeamParams | None = None,
    basis: Basis = "pinned",
    scan_step_m: float = 0.05,
    tolerance_m: float = 1e-6,
) -> float | None:
    """Shortest length [m] in 0.1-3 m at which the undamped torque -> tip channel has two real-axis zero pairs.

    The number of real-axis RHP tip zeros is scanned on a grid of ``scan_step_m`` and the first
    transition from fewer than two to two or more is bisected to ``tolerance_m``. ``None`` when
    there is no such transition in range: never two, or two already at 0.1 m (the exact model,
    whose tip zeros are all real at every length).
    Damping and friction of ``params`` are removed (the zero pattern is that of the conservative link).
    """
    base = (BeamParams() if params is None else params).with_modes(n_modes).undamped()
    lengths = np.arange(SCAN_LENGTHS_M[0], SCAN_LENGTHS_M[1] + 0.5 * scan_step_m, scan_step_m)
    previous = lengths[0]
    if _tip_real_pairs(base, previous, fidelity, basis) >= 2:
        return None
    for length in lengths[1:]:
        if _tip_real_pairs(base, length, fidelity, basis) >= 2:
            low, high = previous, length
            while high - low > tolerance_m:
                mid = 0.5 * (low + high)
                if _tip_real_pairs(base, mid, fidelity, basis) >= 2:
                    high = mid
                else:
                    low = mid
            return float(0.5 * (low + high))
        previous = length
    return None


@dataclass(frozen=True)
class Analysis:
    """Summary of one model: frequencies [Hz], poles and zeros [1/s]."""

    length_m: float
    fidelity: str
    modes: int
    natural_frequencies_hz: np.ndarray
    poles: np.ndarray
    tip_zeros: np.ndarray
    hub_zeros: np.ndarray
    rhp_tip_zeros: np.ndarray


def analyze(params: BeamParams, fidelity: Fidelity = "exact", basis: Basis = "pinned") -> Analysis:
    """Frequencies, poles and tip/hub zeros of the model of ``params``."""
    model = build_model(params, fidelity, basis)
    tips = tip_zeros(model)
    return Analysis(
        length_m=params.length_m,
        fidelity=fidelity,
        modes=params.n_modes,
        natural_frequencies_hz=model.natural_frequencies_hz,
        poles=poles(model.ss),
        tip_zeros=tips,
        hub_zeros=hub_zeros(model),
        rhp_tip_zeros=rhp(tips),
    )
