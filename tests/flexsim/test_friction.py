"""Tests of flexsim.friction: the Stribeck curve, stick-slip against analytic cases, energy, convergence order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsim.friction import HubFriction, StickSlipIntegrator
from flexsim.model import FlexibleLinkModel, build_model
from flexsim.params import BeamParams
from flexsim.statespace import StateSpace

PERIOD_S = 0.008
INERTIA_KGM2 = 0.05
COULOMB_NM = 0.07
STATIC_NM = 1.3 * COULOMB_NM


def rigid_body() -> StateSpace:
    """A hub of inertia ``INERTIA_KGM2`` and nothing else: states [angle, rate]."""
    return StateSpace(
        np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0 / INERTIA_KGM2]]), np.eye(2), np.zeros((2, 1)),
        ("angle_rad", "rate_rad_s"), ("torque_nm",), ("angle_rad", "rate_rad_s"),
    )


def rigid_integrator(static_nm: float = COULOMB_NM, substep_s: float = 0.00025) -> StickSlipIntegrator:
    friction = HubFriction(COULOMB_NM, static_nm, 0.01)
    rate_row, torque_column = np.array([0.0, 1.0]), np.array([0.0, 1.0 / INERTIA_KGM2])
    return StickSlipIntegrator(rigid_body(), rate_row, torque_column, friction, PERIOD_S, substep_s)


def hub_angle_and_rate(model: FlexibleLinkModel, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    size = model.ss.n_states // 2
    return states[:, :size] @ model.hub_row, states[:, size:] @ model.hub_row


def energy_j(model: FlexibleLinkModel, states: np.ndarray) -> np.ndarray:
    """Kinetic plus strain energy [J] of each state row."""
    size = model.ss.n_states // 2
    q, rate = states[:, :size], states[:, size:]
    kinetic = 0.5 * np.einsum("ki,ij,kj->k", rate, model.mass_matrix, rate)
    return kinetic + 0.5 * np.einsum("ki,ij,kj->k", q, model.stiffness_matrix, q)


def test_stribeck_curve_values() -> None:
    friction = HubFriction(0.06, 0.078, 0.05)
    assert friction.sliding_nm(1e-12) == pytest.approx(0.078, rel=1e-15)
    assert friction.sliding_nm(0.05) == pytest.approx(0.06 + 0.018 / math.e, rel=1e-15)
    assert friction.sliding_nm(100 * 0.05) == 0.06
    assert friction.torque_nm(0.05) == -friction.torque_nm(-0.05) < 0.0
    assert friction.torque_nm(0.0) == 0.0
    assert friction.sliding_nm(0.02) > friction.sliding_nm(0.04) > friction.sliding_nm(0.08)


def test_coulomb_friction_stops_a_spinning_hub_at_the_analytic_time_and_angle() -> None:
    # Switching only at sub-step ends would be off by up to Tc h / J = 4e-4 rad/s and (Tc / J) h^2 / 2 = 4e-8 rad.
    rate0 = 2.0
    states = rigid_integrator().simulate(np.array([0.0, rate0]), np.zeros(250))
    t_s = np.arange(251) * PERIOD_S
    stop_s, stop_angle_rad = INERTIA_KGM2 * rate0 / COULOMB_NM, INERTIA_KGM2 * rate0**2 / (2.0 * COULOMB_NM)
    assert stop_s % 0.00025 > 1e-5  # the stop falls inside a sub-step
    np.testing.assert_allclose(states[:, 1], np.maximum(rate0 - COULOMB_NM * t_s / INERTIA_KGM2, 0.0), rtol=0.0, atol=1e-12)
    assert np.all(states[t_s > stop_s, 1] == 0.0)
    assert states[-1, 0] == pytest.approx(stop_angle_rad, rel=1e-12)


def test_coulomb_stop_of_a_stiff_beam_is_within_its_quasi_static_deflection() -> None:
    # The rigid-body answer with J_total; the flexible mode moves the hub by about (Tc / J) / w1^2 at the stop.
    params = BeamParams(youngs_modulus_pa=1e12, width_m=0.004, n_modes=1,
                        coulomb_friction_nm=COULOMB_NM, static_friction_nm=COULOMB_NM)
    model = build_model(params)
    total_kgm2, rate0 = params.rigid_inertia_kgm2, 2.0
    x0 = np.zeros(4)
    x0[2] = rate0
    states = StickSlipIntegrator.for_model(model, PERIOD_S).simulate(x0, np.zeros(150))
    hub, rate = hub_angle_and_rate(model, states)
    deflection_rad = COULOMB_NM / total_kgm2 / (2.0 * math.pi * model.natural_frequencies_hz[0]) ** 2
    assert abs(hub[-1] - total_kgm2 * rate0**2 / (2.0 * COULOMB_NM)) < deflection_rad
    assert np.all(np.abs(rate[100:]) < 1e-12) and np.ptp(hub[100:]) < 1e-12  # stuck for good after 0.8 s (stop at 0.65 s)


def test_torque_below_static_friction_leaves_the_hub_at_rest_and_above_breaks_away() -> None:
    params = BeamParams(coulomb_friction_nm=COULOMB_NM, static_friction_nm=STATIC_NM, stribeck_velocity_rad_s=0.05)
    model = build_model(params)
    integrator = StickSlipIntegrator.for_model(model, PERIOD_S)
    below = integrator.simulate(np.zeros(6), np.full(1250, 0.99 * STATIC_NM))  # 10 s
    hub, _ = hub_angle_and_rate(model, below)
    assert np.max(np.abs(hub)) < 1e-9
    above = integrator.simulate(np.zeros(6), np.full(125, 1.01 * STATIC_NM))
    hub, rate = hub_angle_and_rate(model, above)
    assert np.all(rate[1:] > 0.0) and hub[-1] > 1e-3


def test_stuck_hub_holds_while_the_beam_vibrates() -> None:
    model = build_model(BeamParams(coulomb_friction_nm=0.3, static_friction_nm=0.4))
    x0 = np.zeros(6)
    x0[1] = 2e-3  # first mode deflected, hub at rest
    integrator = StickSlipIntegrator.for_model(model, PERIOD_S)
    states = integrator.simulate(x0, np.zeros(250))
    hub, rate = hub_angle_and_rate(model, states)
    tip = states[:, :3] @ model.tip_row
    assert np.ptp(hub) < 1e-12 and np.max(np.abs(rate)) < 1e-12
    assert np.ptp(tip) > 1e-3  # the modes still move


def test_breakaway_from_a_vibrating_beam_happens_when_the_holding_torque_reaches_static_friction() -> None:
    # While stuck, a constant torque only shifts the holding torque: lambda(t) = reaction(t) - u.
    model = build_model(BeamParams(coulomb_friction_nm=COULOMB_NM, static_friction_nm=STATIC_NM))
    x0 = np.zeros(6)
    x0[1] = 2e-3
    integrator = StickSlipIntegrator.for_model(model, PERIOD_S)
    stuck = integrator.simulate(x0, np.zeros(50))
    torque_nm = -0.08
    holding = np.abs([integrator.holding_torque_nm(s, torque_nm) for s in stuck])
    breakaway = int(np.argmax(holding > STATIC_NM))  # first period boundary past the breakaway
    assert holding[0] < STATIC_NM and breakaway > 2
    hub, rate = hub_angle_and_rate(model, integrator.simulate(x0, np.full(50, torque_nm)))
    assert np.ptp(hub[:breakaway]) < 1e-12 and np.max(np.abs(rate[:breakaway])) < 1e-12
    assert np.all(rate[breakaway:] < 0.0) and hub[-1] < hub[0] - 1e-4


def test_energy_never_increases_with_friction_and_no_input() -> None:
    params = BeamParams(coulomb_friction_nm=0.03, static_friction_nm=0.04, stribeck_velocity_rad_s=0.05)
    model = build_model(params)  # no damping: friction is the only loss
    x0 = np.array([0.0, 1e-3, -1e-4, 0.5, 0.0, 0.0])
    integrator = StickSlipIntegrator.for_model(model, PERIOD_S)
    states = integrator.simulate(x0, np.zeros(625))
    energy = energy_j(model, states)
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    _, rate = hub_angle_and_rate(model, states)
    assert energy[-1] < 0.5 * energy[0] and np.any(np.abs(rate) < 1e-12)


def test_stick_slip_keeps_fourth_order_through_many_switches() -> None:
    params = BeamParams(coulomb_friction_nm=0.06, static_friction_nm=0.078, stribeck_velocity_rad_s=0.05, modal_damping=0.01)
    model = build_model(params)
    torques = np.random.default_rng(1).uniform(-0.15, 0.15, 100)
    substeps_s = (0.00025, 0.000125, 0.0000625)
    runs = [StickSlipIntegrator.for_model(model, PERIOD_S, h).simulate(np.zeros(6), torques) for h in substeps_s]
    _, rate = hub_angle_and_rate(model, runs[-1])
    assert np.sum(np.abs(rate) < 1e-12) > 10 and np.sum(np.diff(np.sign(rate)) != 0) > 10
    ratio = np.max(np.abs(runs[0] - runs[2])) / np.max(np.abs(runs[1] - runs[2]))
    assert 12.0 <= ratio <= 22.0  # (1 - 2**-8) / (2**-4 - 2**-8) = 17 for fourth order


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"coulomb_nm": -0.1}, "coulomb_nm"), ({"static_nm": 0.01}, "static_nm"), ({"stribeck_rad_s": 0.0}, "stribeck_rad_s")],
)
def test_friction_rejects_bad_parameters(kwargs: dict, field: str) -> None:
    values = {"coulomb_nm": 0.05, "static_nm": 0.06, "stribeck_rad_s": 0.01} | kwargs
    with pytest.raises(ValueError, match=f"HubFriction.{field}"):
        HubFriction(**values)


def test_integrator_rejects_bad_arguments() -> None:
    friction = HubFriction(0.05, 0.06, 0.01)
    with pytest.raises(ValueError, match="hub torque"):
        StickSlipIntegrator(rigid_body(), np.array([0.0, 1.0]), np.array([0.0, -1.0]), friction, PERIOD_S)
    with pytest.raises(ValueError, match="not a whole number"):
        StickSlipIntegrator(rigid_body(), np.array([0.0, 1.0]), np.array([0.0, 20.0]), friction, PERIOD_S, 0.0003)
    with pytest.raises(ValueError, match=r"expected \(2,\)"):
        rigid_integrator().step(np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="torque_nm"):
        rigid_integrator().step(np.zeros(2), float("nan"))
