"""Euler-Bernoulli mode shapes of the link for two boundary-condition families.

Coordinates: ``xi = x / L`` in [0, 1]; a mode shape ``psi(xi)`` is dimensionless and its
derivatives are taken with respect to ``xi`` (so the physical slope is ``psi'(xi) / L`` per
metre of modal coordinate). The dimensionless eigenvalue ``beta`` gives the natural frequency
``omega = beta**2 * sqrt(EI / (rho A L**4))``.

Families (``basis``):

``"pinned"`` -- the beam root is pinned to a rotating hub of inertia J0, the free end carries
    the point mass m_l (the paper's "inertia-mass" boundary conditions):
    ``psi(0) = 0``, ``psi''(0) = -beta**4 a psi'(0)``, ``psi''(1) = 0``,
    ``psi'''(1) = -beta**4 mu psi(1)`` with ``a = J0/(rho A L^3)``, ``mu = m_l/(rho A L)``.
    These are the flexible modes of the whole hub-beam-mass system; they are orthogonal to the
    rigid rotation ``xi`` with respect to the full kinetic energy, so they are the exact system
    modes.
``"clamped"`` -- clamped at the hub, tip mass at the free end (``psi(0) = psi'(0) = 0``); the
    alternative assumed-modes basis (the hub-inertia limit a -> infinity).

Numerical form: ``psi = c1 exp(-beta xi) + c2 exp(-beta (1 - xi)) + c3 cos(beta xi) + c4 sin(beta xi)``.
Every term is bounded by 1 on [0, 1], so no ``cosh - cos`` cancellation occurs for high modes.
The boundary-condition rows are scaled to O(1) before the determinant is formed; roots are
bracketed on a fine beta grid and polished with Brent's method.

Normalisation: ``integral_0^1 psi_n(xi)**2 dxi = 1`` and the sign makes ``psi_n(1) >= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import brentq

from flexsim.params import BeamParams

Basis = Literal["pinned", "clamped"]
BASES: tuple[str, ...] = ("pinned", "clamped")

_BETA_STEP = 0.02
_BETA_START = 0.02
_QUADRATURE_POINTS = 160
_XI_NODES, _XI_WEIGHTS = np.polynomial.legendre.leggauss(_QUADRATURE_POINTS)
_XI_NODES = 0.5 * (_XI_NODES + 1.0)
_XI_WEIGHTS = 0.5 * _XI_WEIGHTS


def _terms(beta: np.ndarray, xi: float | np.ndarray, derivative: int) -> np.ndarray:
    """The four basis terms' ``derivative``-th xi-derivative divided by beta**derivative.

    beta: shape (m,); xi: scalar or shape (k,). Returns shape (m, k, 4) (k = 1 for scalar xi).
    """
    b = np.asarray(beta, dtype=float)[:, None]
    x = np.atleast_1d(np.asarray(xi, dtype=float))[None, :]
    phase = derivative * np.pi / 2.0
    return np.stack(
        (
            (-1.0) ** derivative * np.exp(-b * x),
            np.exp(-b * (1.0 - x)),
            np.cos(b * x + phase),
            np.sin(b * x + phase),
        ),
        axis=-1,
    )


def boundary_matrix(beta: np.ndarray, hub_inertia_ratio: float, tip_mass_ratio: float, basis: Basis) -> np.ndarray:
    """Scaled boundary-condition matrices, shape (len(beta), 4, 4); singular exactly at eigenvalues.

    Rows: ``psi(0) = 0``; the root condition (hub inertia or clamp); ``psi''(1) = 0``;
    the tip-mass shear condition. Each row is divided by a positive factor so it is O(1).
    """
    if basis not in BASES:
        raise ValueError(f"basis = {basis!r} is not allowed; choose one of {', '.join(BASES)}")
    beta = np.atleast_1d(np.asarray(beta, dtype=float))
    b = beta[:, None]
    g0 = [_terms(beta, xi, k)[:, 0, :] for xi, k in ((0.0, 0), (0.0, 1), (0.0, 2))]
    g1 = [_terms(beta, 1.0, k)[:, 0, :] for k in (0, 2, 3)]
    if basis == "pinned":
        hub = b**3 * hub_inertia_ratio
        root = (g0[2] + hub * g0[1]) / (1.0 + hub)
    else:
        root = g0[1]
    tip = b * tip_mass_ratio
    shear = (g1[2] + tip * g1[0]) / (1.0 + tip)
    return np.stack((g0[0], root, g1[1], shear), axis=1)


def characteristic_function(beta: np.ndarray, hub_inertia_ratio: float, tip_mass_ratio: float, basis: Basis) -> np.ndarray:
    """Determinant of :func:`boundary_matrix` (dimensionless); its positive roots are the eigenvalues."""
    return np.linalg.det(boundary_matrix(beta, hub_inertia_ratio, tip_mass_ratio, basis))


def eigenvalues(hub_inertia_ratio: float, tip_mass_ratio: float, n_modes: int, basis: Basis) -> np.ndarray:
    """The first ``n_modes`` dimensionless eigenvalues beta_n > 0, ascending.

    hub_inertia_ratio: J0 / (rho A L^3); tip_mass_ratio: m_l / (rho A L). Each root is
    bracketed by a sign change of the characteristic function on a grid of step 0.02 and
    polished with ``brentq`` to machine precision.
    """
    if n_modes < 1:
        raise ValueError(f"n_modes = {n_modes!r} is out of range; allowed n_modes >= 1")

    def f(beta: float) -> float:
        return float(characteristic_function(np.array([beta]), hub_inertia_ratio, tip_mass_ratio, basis)[0])

    # Roots are spaced by about pi; (n + 2) * pi always contains n of them.
    grid = np.arange(_BETA_START, (n_modes + 2) * np.pi, _BETA_STEP)
    values = characteristic_function(grid, hub_inertia_ratio, tip_mass_ratio, basis)
    change = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]
    roots = [brentq(f, grid[i], grid[i + 1], xtol=1e-14, rtol=4 * np.finfo(float).eps) for i in change[:n_modes]]
    if len(roots) < n_modes:
        raise ValueError(f"found only {len(roots)} of n_modes = {n_modes} eigenvalues below beta = {grid[-1]:.1f}")
    return np.array(roots)


@dataclass(frozen=True)
class ModeSet:
    """Normalised mode shapes of one boundary-condition family.

    basis: ``"pinned"`` or ``"clamped"``.
    betas: dimensionless eigenvalues, shape (n,).
    coefficients: shape (n, 4), the coefficients of the bounded exponential/trigonometric form.
    frequencies_rad_s: natural frequencies of the family's boundary-value problem [rad/s].
    """

    basis: str
    betas: np.ndarray
    coefficients: np.ndarray
    frequencies_rad_s: np.ndarray

    @property
    def n_modes(self) -> int:
        """Number of modes."""
        return len(self.betas)

    def values(self, xi: float | np.ndarray, derivative: int = 0) -> np.ndarray:
        """``d^k psi_n / d xi^k`` at ``xi`` (k = ``derivative``, 0..3); shape (n_modes, len(xi))."""
        if derivative not in (0, 1, 2, 3):
            raise ValueError(f"derivative = {derivative!r} is out of range; allowed 0..3")
        xi_arr = np.atleast_1d(np.asarray(xi, dtype=float))
        if np.any(xi_arr < 0.0) or np.any(xi_arr > 1.0):
            raise ValueError(f"xi = {xi!r} is out of range; allowed 0 <= xi <= 1")
        terms = _terms(self.betas, xi_arr, derivative)
        return self.betas[:, None] ** derivative * np.einsum("mkj,mj->mk", terms, self.coefficients)

    def gram(self, derivative: int = 0) -> np.ndarray:
        """``integral_0^1 psi_i^(k) psi_j^(k) dxi`` (Gauss-Legendre, 160 points), shape (n, n)."""
        v = self.values(_XI_NODES, derivative)
        return (v * _XI_WEIGHTS) @ v.T

    def first_moment(self) -> np.ndarray:
        """``integral_0^1 xi psi_n(xi) dxi``, shape (n,)."""
        return self.values(_XI_NODES) @ (_XI_WEIGHTS * _XI_NODES)


def mode_set(params: BeamParams, basis: Basis = "pinned", n_modes: int | None = None) -> ModeSet:
    """The first ``n_modes`` (default ``params.n_modes``) normalised modes of ``params``' link."""
    count = params.n_modes if n_modes is None else n_modes
    a, mu = params.hub_inertia_ratio, params.tip_mass_ratio
    betas = eigenvalues(a, mu, count, basis)
    matrices = boundary_matrix(betas, a, mu, basis)
    coefficients = np.array([np.linalg.svd(m)[2][-1] for m in matrices])
    raw = ModeSet(basis, betas, coefficients, betas**2 * params.frequency_scale_rad_s)
    norms = np.sqrt(np.diag(raw.gram()))
    signs = np.where(raw.values(1.0)[:, 0] < 0.0, -1.0, 1.0)
    return ModeSet(basis, betas, coefficients * (signs / norms)[:, None], raw.frequencies_rad_s)
