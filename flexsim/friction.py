"""Coulomb and static (Stribeck) hub friction, and the stick-slip integrator that carries it.

Friction is a torque at the hub. It enters the assumed-modes model exactly where the drive torque
does (through ``input_vector``, so through the column ``M^-1 input_vector`` of the state space),
and it depends on the hub rate ``w = hub_row . q'`` (the rate the viscous term uses). Two regimes:

- **slip** (the hub turns in direction ``s = +-1``): the friction torque is the Stribeck curve
  ``-s * (Tc + (Ts - Tc) * exp(-(w / ws)**2))`` (viscous friction stays in the linear model);
- **stick** (the hub is at rest): the hub rate is held at zero by whatever friction torque that
  takes, as long as that torque stays within the static friction ``Ts``. The constraint
  ``w = 0`` couples to the modes: the beam keeps vibrating on a hub that does not turn. With the
  constraint written as ``c x = 0`` (``c`` the hub-rate row of the state) and ``f`` the hub-torque
  column, the holding torque is ``lambda(x) = -c (A x + B u) / (c f)`` and the constrained
  dynamics are ``x' = P (A x + B u)`` with the projector ``P = I - f c / (c f)``.

``StickSlipIntegrator`` advances one control period in fixed RK4 sub-steps and locates every
switch inside a sub-step: in slip, the zero crossing of the hub rate (Brent's method on the
length of the RK4 step); in stick, the instant the holding torque reaches ``Ts``. It stops there,
zeroes the hub rate exactly on entering stick (``x <- P x``: the residual rate of the located
crossing, ~1e-16 rad/s), decides stick or slip by comparing the holding torque with ``Ts`` and
goes on for the rest of the sub-step. Between switches both regimes are smooth, so the method
keeps RK4's fourth order; the switches are located to rounding.

Mode at the start of a period: a hub rate of magnitude at most ``STICK_RATE_RAD_S`` counts as
rest (stick if ``|lambda| <= Ts``, else slip in the direction of the net torque); any larger rate
slips in its own direction. Within a period the regime is carried from sub-step to sub-step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from flexsim.integrate import DEFAULT_SUBSTEP_S, Rk4Integrator
from flexsim.model import FlexibleLinkModel
from flexsim.statespace import StateSpace
from flexsim.validate import check_range

STICK_RATE_RAD_S = 1e-9
"""|hub rate| [rad/s] at or below which a period starts with the hub at rest."""

MAX_EVENTS_PER_SUBSTEP = 64
"""Stick/slip switches allowed in one sub-step before ``RuntimeError`` (a sub-step far too long)."""

_ROOT_RTOL = 4.0 * np.finfo(float).eps
_COULOMB_RATES = 8.0
"""Hub rate, in Stribeck velocities, beyond which the Stribeck term is below rounding (exp(-64))."""
_HALVINGS = 40
"""Halvings of a step searched for the first instant a slip from rest has moved."""

Derivative = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class HubFriction:
    """Dry friction at the hub (SI): Coulomb ``coulomb_nm`` <= static ``static_nm`` [N*m],
    Stribeck velocity ``stribeck_rad_s`` [rad/s]."""

    coulomb_nm: float
    static_nm: float
    stribeck_rad_s: float

    def __post_init__(self) -> None:
        check_range("HubFriction", "coulomb_nm", self.coulomb_nm, 0.0, 1e3)
        check_range("HubFriction", "static_nm", self.static_nm, float(self.coulomb_nm), 1e3)
        check_range("HubFriction", "stribeck_rad_s", self.stribeck_rad_s, 1e-6, 1e3)

    def sliding_nm(self, rate_rad_s: float) -> float:
        """Magnitude of the sliding friction [N*m] at hub rate ``rate_rad_s``: Ts at 0+, Tc far above ws."""
        return self.coulomb_nm + (self.static_nm - self.coulomb_nm) * math.exp(-((rate_rad_s / self.stribeck_rad_s) ** 2))

    def torque_nm(self, rate_rad_s: float) -> float:
        """Friction torque [N*m] while slipping at ``rate_rad_s`` (0 at exactly zero rate, where stick decides)."""
        if rate_rad_s == 0.0:
            return 0.0
        return -math.copysign(self.sliding_nm(rate_rad_s), rate_rad_s)


class StickSlipIntegrator:
    """One control period of a linear plant with dry friction at its hub (see the module docstring).

    ss: the linear plant (viscous friction included), one input held over the period.
    hub_rate_row: ``c``, the hub rate [rad/s] as ``c @ x``. hub_torque_column: ``f``, ``x'`` per
    N*m of torque at the hub. friction: the dry friction. period_s: a whole number of ``substep_s``
    [s], which must keep RK4 stable (the checks of ``flexsim.integrate.Rk4Integrator``).
    """

    def __init__(
        self,
        ss: StateSpace,
        hub_rate_row: np.ndarray,
        hub_torque_column: np.ndarray,
        friction: HubFriction,
        period_s: float,
        substep_s: float = DEFAULT_SUBSTEP_S,
    ) -> None:
        substeps = Rk4Integrator(ss, period_s, substep_s).substeps  # validates the sub-step and RK4 stability
        self._c = np.asarray(hub_rate_row, dtype=float)
        self._f = np.asarray(hub_torque_column, dtype=float)
        authority = float(self._c @ self._f)
        if not authority > 0.0:
            raise ValueError(f"StickSlipIntegrator: hub torque changes the hub rate by {authority!r} per N*m*s; allowed > 0")
        self._a = ss.a
        self._b = ss.b[:, 0]
        self._projector = np.eye(ss.n_states) - np.outer(self._f, self._c) / authority
        self._stick_a = self._projector @ ss.a
        self._stick_b = self._projector @ self._b
        self._stick_p, self._stick_q = Rk4Integrator.substep_map(self._stick_a, self._stick_b, substep_s)
        self._slip_p, self._slip_q = Rk4Integrator.substep_map(ss.a, self._b, substep_s)
        self._slip_qf = Rk4Integrator.substep_map(ss.a, self._f, substep_s)[1]
        self._authority = authority
        self._stuck_period = self._stuck_period_maps(substeps)
        self.friction = friction
        self.period_s = float(period_s)
        self.substep_s = float(substep_s)
        self.substeps = substeps

    def _stuck_period_maps(self, substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A whole period with the hub held: (holding torque at each sub-step end as ``H x + g u``: H, g;
        the end state as ``P x + q u``: P, q)."""
        n = self._a.shape[0]
        phi, gamma = np.eye(n), np.zeros(n)
        rows, offsets = [], []
        for _ in range(substeps):
            phi = self._stick_p @ phi
            gamma = self._stick_p @ gamma + self._stick_q
            rows.append(-(self._c @ self._a @ phi) / self._authority)
            offsets.append(-float(self._c @ self._a @ gamma + self._c @ self._b) / self._authority)
        return np.array(rows), np.array(offsets), phi, gamma

    @classmethod
    def for_model(cls, model: FlexibleLinkModel, period_s: float, substep_s: float = DEFAULT_SUBSTEP_S) -> StickSlipIntegrator:
        """The integrator of ``model`` with the dry friction of ``model.params``."""
        p = model.params
        size = model.ss.n_states // 2
        hub_rate_row = np.concatenate((np.zeros(size), model.hub_row))
        hub_torque_column = np.concatenate((np.zeros(size), np.linalg.solve(model.mass_matrix, model.input_vector)))
        friction = HubFriction(p.coulomb_friction_nm, p.static_friction_nm, p.stribeck_velocity_rad_s)
        return cls(model.ss, hub_rate_row, hub_torque_column, friction, period_s, substep_s)

    def holding_torque_nm(self, x: np.ndarray, torque_nm: float) -> float:
        """Friction torque [N*m] that keeps the hub rate of ``x`` constant under ``torque_nm``."""
        return -float(self._c @ (self._a @ x + self._b * torque_nm)) / self._authority

    def step(self, x: np.ndarray, torque_nm: float) -> np.ndarray:
        """The state one period after ``x`` with ``torque_nm`` [N*m] held constant."""
        n = self._a.shape[0]
        if x.shape != (n,):
            raise ValueError(f"StickSlipIntegrator.step: x has shape {x.shape}; expected ({n},)")
        if not math.isfinite(torque_nm):
            raise ValueError(f"StickSlipIntegrator.step: torque_nm = {torque_nm!r} is not finite")
        regime = self._start_regime(x, torque_nm)
        if regime == 0:
            x = self._projector @ x
            holding, offsets, phi, gamma = self._stuck_period
            if np.max(np.abs(holding @ x + offsets * torque_nm)) <= self.friction.static_nm:
                return phi @ x + gamma * torque_nm  # held at every sub-step end: the whole period at once
        for _ in range(self.substeps):
            x, regime = self._substep(x, torque_nm, regime)
        return x

    def simulate(self, x0: np.ndarray, torques_nm: np.ndarray) -> np.ndarray:
        """States at every period boundary (row ``k`` at ``k * period_s``), ``torques_nm[k]`` held over period ``k``."""
        states = np.empty((len(torques_nm) + 1, x0.shape[0]))
        states[0] = x0
        for k, torque_nm in enumerate(torques_nm):
            states[k + 1] = self.step(states[k], float(torque_nm))
        return states

    def _rest_regime(self, x: np.ndarray, torque_nm: float) -> int:
        """0 (stick) when the holding torque is within the static friction, else the direction of the net torque."""
        holding_nm = self.holding_torque_nm(x, torque_nm)
        if abs(holding_nm) <= self.friction.static_nm:
            return 0
        return -1 if holding_nm > 0.0 else 1

    def _start_regime(self, x: np.ndarray, torque_nm: float) -> int:
        """The regime at a period boundary: rest within ``STICK_RATE_RAD_S``, else the direction of the rate."""
        rate = float(self._c @ x)
        if abs(rate) <= STICK_RATE_RAD_S:
            return self._rest_regime(x, torque_nm)
        return 1 if rate > 0.0 else -1

    def _substep(self, x: np.ndarray, torque_nm: float, regime: int) -> tuple[np.ndarray, int]:
        """One sub-step from ``x`` in ``regime``, through every switch inside it."""
        left_s = self.substep_s
        for _ in range(MAX_EVENTS_PER_SUBSTEP):
            if regime == 0:
                x, used_s, regime = self._stick(x, torque_nm, left_s)
            else:
                x, used_s, regime = self._slip(x, torque_nm, left_s, regime)
            if used_s >= left_s:
                return x, regime
            left_s -= used_s
        raise RuntimeError(
            f"StickSlipIntegrator: more than {MAX_EVENTS_PER_SUBSTEP} stick/slip switches in one sub-step; use a smaller substep_s"
        )

    def _stick(self, x: np.ndarray, torque_nm: float, left_s: float) -> tuple[np.ndarray, float, int]:
        """Hub held: advance ``left_s`` or up to breakaway. Returns (state, time used [s], next regime)."""
        if left_s == self.substep_s:
            end = self._stick_p @ x + self._stick_q * torque_nm
        else:
            end = _rk4(self._stick_derivative(torque_nm), x, left_s)
        static_nm = self.friction.static_nm
        if abs(self.holding_torque_nm(end, torque_nm)) <= static_nm:
            return end, left_s, 0
        derivative = self._stick_derivative(torque_nm)

        def excess(t_s: float) -> float:
            return abs(self.holding_torque_nm(_rk4(derivative, x, t_s), torque_nm)) - static_nm

        at_s = 0.0 if excess(0.0) >= 0.0 else brentq(excess, 0.0, left_s, xtol=1e-18, rtol=_ROOT_RTOL)
        out = _rk4(derivative, x, at_s) if at_s > 0.0 else x
        return out, at_s, -1 if self.holding_torque_nm(out, torque_nm) > 0.0 else 1

    def _slip(self, x: np.ndarray, torque_nm: float, left_s: float, direction: int) -> tuple[np.ndarray, float, int]:
        """Hub turning in ``direction``: advance ``left_s`` or up to the rate's zero crossing."""
        derivative = self._slip_derivative(torque_nm, direction)
        end = self._slip_full(x, torque_nm, direction) if left_s == self.substep_s else _rk4(derivative, x, left_s)
        if direction * float(self._c @ end) > 0.0:
            return end, left_s, direction

        def moved(t_s: float) -> float:
            return direction * float(self._c @ _rk4(derivative, x, t_s))

        start_s = self._first_motion_s(moved, left_s) if direction * float(self._c @ x) <= 0.0 else 0.0
        if start_s is None:  # a breakaway that never develops: the hub stays at rest for the rest of the step
            return _rk4(self._stick_derivative(torque_nm), self._projector @ x, left_s), left_s, 0
        at_s = brentq(moved, start_s, left_s, xtol=1e-18, rtol=_ROOT_RTOL) if moved(left_s) < 0.0 else left_s
        out = self._projector @ _rk4(derivative, x, at_s)
        return out, at_s, self._rest_regime(out, torque_nm)

    @staticmethod
    def _first_motion_s(moved: Callable[[float], float], left_s: float) -> float | None:
        """A time in (0, left_s) at which a slip that started at rest has moved forward, or None."""
        t_s = left_s
        for _ in range(_HALVINGS):
            t_s *= 0.5
            if moved(t_s) > 0.0:
                return t_s
        return None

    def _slip_full(self, x: np.ndarray, torque_nm: float, direction: int) -> np.ndarray:
        """A whole RK4 sub-step in slip: the precomputed affine map while the friction is Coulomb to rounding.

        That is pure Coulomb friction, or a hub rate of at least ``_COULOMB_RATES`` Stribeck velocities
        at both ends of the step (``exp(-64)``: the Stribeck term is below rounding); else RK4 stage by stage.
        """
        end = self._slip_p @ x + self._slip_q * torque_nm - self._slip_qf * (direction * self.friction.coulomb_nm)
        if self.friction.static_nm == self.friction.coulomb_nm:
            return end
        fast_rad_s = _COULOMB_RATES * self.friction.stribeck_rad_s
        if direction * float(self._c @ x) >= fast_rad_s and direction * float(self._c @ end) >= fast_rad_s:
            return end
        return _rk4(self._slip_derivative(torque_nm, direction), x, self.substep_s)

    def _stick_derivative(self, torque_nm: float) -> Derivative:
        """``x' = P (A x + B u)``: the dynamics with the hub rate held."""
        drive = self._stick_b * torque_nm
        return lambda x: self._stick_a @ x + drive

    def _slip_derivative(self, torque_nm: float, direction: int) -> Derivative:
        """``x' = A x + B u - f s S(w)``: the dynamics sliding in ``direction`` (S even, so smooth through w = 0)."""
        drive = self._b * torque_nm
        sliding = self.friction.sliding_nm
        return lambda x: self._a @ x + drive - self._f * (direction * sliding(float(self._c @ x)))


def _rk4(derivative: Derivative, x: np.ndarray, h_s: float) -> np.ndarray:
    """One classical RK4 step of length ``h_s`` [s]."""
    k1 = derivative(x)
    k2 = derivative(x + 0.5 * h_s * k1)
    k3 = derivative(x + 0.5 * h_s * k2)
    k4 = derivative(x + h_s * k3)
    return x + h_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
