"""Integrators: advance a continuous LTI plant one control period under a zero-order-hold torque.

Both integrators reduce to the affine map ``x_{k+1} = Phi x_k + Gamma * torque_nm`` because the
plant is linear and time invariant and the torque is held constant over the period:

- ``Rk4Integrator`` is the paper's method, classical fourth-order Runge-Kutta with a fixed
  sub-step (0.25 ms by default). One RK4 sub-step of ``x' = A x + B u`` with constant ``u`` is
  itself affine, ``x <- P x + Q u``; the per-period map is that sub-step applied ``n`` times,
  built once by applying the same recursion to the matrices. It is the same arithmetic method as
  an explicit sub-step loop (equal to rounding error), only faster.
- ``ZohIntegrator`` is the exact discretisation: ``expm([[A, B], [0, 0]] * T)`` holds ``Phi``
  and ``Gamma`` in its top block row. It needs no inverse of ``A``, so a singular ``A`` (the rigid
  body's double integrator, an undamped plant) is fine.
"""

from __future__ import annotations

import math
from abc import ABC
from typing import Literal

import numpy as np
import scipy.linalg

from flexsim.statespace import StateSpace

IntegratorName = Literal["rk4", "zoh"]

DEFAULT_SUBSTEP_S = 0.00025
"""The paper's RK4 sub-step (0.25 ms)."""

_WHOLE_TOLERANCE = 1e-9
"""Relative tolerance when checking that the period is a whole number of sub-steps."""

_STABILITY_MARGIN = 1e-6
"""A sub-step whose RK4 amplification ``|R(h lambda)|`` exceeds 1 by more than this is rejected.

Checked on the eigenvalues of ``A`` (not of the sub-step map, whose rigid-body Jordan block makes
numerical eigenvalues uncertain by ~sqrt(eps)); RK4 on an undamped mode inside its stability
interval has ``|R| < 1``, a rigid-body pair has ``R = 1``."""


def _check_positive_time(owner: str, name: str, value: float, high_s: float) -> None:
    """Raise ``ValueError`` unless ``0 < value <= high_s`` seconds (and finite)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} = {value!r} is not a finite number; allowed 0 < {name} <= {high_s}")
    if not 0.0 < value <= high_s:
        raise ValueError(f"{owner}.{name} = {value!r} is out of range; allowed 0 < {name} <= {high_s}")


def _single_input(owner: str, ss: StateSpace) -> None:
    """Raise ``ValueError`` unless the model has exactly one input (the hub torque)."""
    if ss.b.shape[1] != 1:
        raise ValueError(f"{owner}: the model has {ss.b.shape[1]} inputs; allowed exactly 1 (torque_nm)")


class Integrator(ABC):
    """Advance the plant state by one control period under a zero-order-hold torque.

    Subclasses fill ``phi`` (n x n) and ``gamma`` (n,) of ``x_{k+1} = phi x_k + gamma * torque_nm``.
    """

    period_s: float
    phi: np.ndarray
    gamma: np.ndarray

    def step(self, x: np.ndarray, torque_nm: float) -> np.ndarray:
        """The state one period (``period_s``) after ``x`` with ``torque_nm`` [N*m] held constant."""
        n = self.phi.shape[0]
        if x.shape != (n,):
            raise ValueError(f"{type(self).__name__}.step: x has shape {x.shape}; expected ({n},)")
        if not math.isfinite(torque_nm):
            raise ValueError(f"{type(self).__name__}.step: torque_nm = {torque_nm!r} is not finite")
        return self.phi @ x + self.gamma * torque_nm

    def simulate(self, x0: np.ndarray, torques_nm: np.ndarray) -> np.ndarray:
        """States at every period boundary: row ``k`` is the state at ``k * period_s``.

        ``torques_nm[k]`` [N*m] is held over period ``k``; the result has ``len(torques_nm) + 1`` rows.
        """
        states = np.empty((len(torques_nm) + 1, self.phi.shape[0]))
        states[0] = x0
        for k, torque_nm in enumerate(torques_nm):
            states[k + 1] = self.step(states[k], float(torque_nm))
        return states


class ZohIntegrator(Integrator):
    """Exact zero-order-hold discretisation with the matrix exponential (``scipy.linalg.expm``)."""

    def __init__(self, ss: StateSpace, period_s: float) -> None:
        _single_input("ZohIntegrator", ss)
        _check_positive_time("ZohIntegrator", "period_s", period_s, 1.0)
        n = ss.n_states
        augmented = np.zeros((n + 1, n + 1))
        augmented[:n, :n] = ss.a
        augmented[:n, n:] = ss.b
        exponential = scipy.linalg.expm(augmented * period_s)
        self.period_s = float(period_s)
        self.phi = exponential[:n, :n]
        self.gamma = exponential[:n, n]


class Rk4Integrator(Integrator):
    """Classical RK4 with a fixed sub-step, precomputed into a per-period propagator.

    ``period_s`` must be a whole number of ``substep_s``; the sub-step must keep RK4 stable on
    the fastest mode (``|h * omega| < 2.83`` for an undamped mode), else ``ValueError``.
    """

    def __init__(self, ss: StateSpace, period_s: float, substep_s: float = DEFAULT_SUBSTEP_S) -> None:
        _single_input("Rk4Integrator", ss)
        _check_positive_time("Rk4Integrator", "period_s", period_s, 1.0)
        _check_positive_time("Rk4Integrator", "substep_s", substep_s, period_s)
        ratio = period_s / substep_s
        substeps = round(ratio)
        if abs(ratio - substeps) > _WHOLE_TOLERANCE * ratio:
            raise ValueError(
                f"Rk4Integrator.period_s = {period_s!r} is not a whole number of substep_s = {substep_s!r} "
                f"(ratio {ratio:.9g}); allowed: period_s = n * substep_s for an integer n >= 1"
            )
        z = substep_s * np.linalg.eigvals(ss.a)
        amplification = float(np.max(np.abs(1.0 + z + z**2 / 2.0 + z**3 / 6.0 + z**4 / 24.0)))
        if amplification > 1.0 + _STABILITY_MARGIN:
            raise ValueError(
                f"Rk4Integrator.substep_s = {substep_s!r} makes RK4 unstable on this model "
                f"(amplification {amplification:.9g} > 1 on the fastest mode); allowed: a smaller substep_s"
            )
        p, q = self.substep_map(ss.a, ss.b[:, 0], substep_s)
        phi = np.eye(ss.n_states)
        gamma = np.zeros(ss.n_states)
        for _ in range(substeps):
            phi = p @ phi
            gamma = p @ gamma + q
        self.period_s = float(period_s)
        self.substep_s = float(substep_s)
        self.substeps = substeps
        self.phi = phi
        self.gamma = gamma

    @staticmethod
    def substep_map(a: np.ndarray, b: np.ndarray, h_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One RK4 step of ``x' = a x + b u`` (``u`` constant) as ``x <- P x + q u``.

        With ``M = h a``: ``P = I + M + M^2/2 + M^3/6 + M^4/24`` and
        ``q = h (I + M/2 + M^2/6 + M^3/24) b`` — the four stages k1..k4 expanded.
        """
        eye = np.eye(a.shape[0])
        m = h_s * a
        m2 = m @ m
        m3 = m2 @ m
        p = eye + m + m2 / 2.0 + m3 / 6.0 + (m3 @ m) / 24.0
        q = h_s * (eye + m / 2.0 + m2 / 6.0 + m3 / 24.0) @ b
        return p, q


def make_integrator(
    name: IntegratorName, ss: StateSpace, period_s: float, substep_s: float = DEFAULT_SUBSTEP_S
) -> Integrator:
    """The integrator called ``name`` ("rk4" or "zoh") for ``ss`` at control period ``period_s`` [s].

    ``substep_s`` [s] is the RK4 sub-step; the exact ZOH integrator ignores it.
    """
    if name == "rk4":
        return Rk4Integrator(ss, period_s, substep_s)
    if name == "zoh":
        return ZohIntegrator(ss, period_s)
    raise ValueError(f"make_integrator: name = {name!r} is not allowed; choose one of rk4, zoh")
