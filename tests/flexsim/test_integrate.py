"""Tests of flexsim.integrate: RK4 propagator vs explicit sub-steps, ZOH vs closed forms, RK4 vs ZOH."""

from __future__ import annotations

import numpy as np
import pytest

from flexsim.integrate import Rk4Integrator, ZohIntegrator, make_integrator
from flexsim.model import build_model
from flexsim.params import BeamParams
from flexsim.statespace import StateSpace

J1_KGM2 = 0.02
J2_KGM2 = 0.005
SPRING_NM_PER_RAD = 3.0
PERIOD_S = 0.008


def two_inertia(damping_nms: float = 0.0) -> StateSpace:
    """Hub inertia J1 (torque input) coupled to J2 by a torsional spring: rigid body + one mode.

    States [theta1, theta2, omega1, omega2]; A is singular (the rigid-body double integrator).
    """
    k, c = SPRING_NM_PER_RAD, damping_nms
    a = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-k / J1_KGM2, k / J1_KGM2, -c / J1_KGM2, c / J1_KGM2],
            [k / J2_KGM2, -k / J2_KGM2, c / J2_KGM2, -c / J2_KGM2],
        ]
    )
    b = np.array([[0.0], [0.0], [1.0 / J1_KGM2], [0.0]])
    c_out = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    return StateSpace(
        a, b, c_out, np.zeros((2, 1)),
        ("theta1_rad", "theta2_rad", "omega1_rad_s", "omega2_rad_s"),
        ("torque_nm",), ("theta1_rad", "theta2_rad"),
    )


def two_inertia_step_response(t_s: np.ndarray, torque_nm: float) -> np.ndarray:
    """Closed form of ``two_inertia()`` (undamped) from rest under constant torque: [theta1, theta2]."""
    total = J1_KGM2 + J2_KGM2
    omega2 = SPRING_NM_PER_RAD * (1.0 / J1_KGM2 + 1.0 / J2_KGM2)
    centre = torque_nm * t_s**2 / (2.0 * total)
    relative = -(torque_nm / J1_KGM2) / omega2 * (1.0 - np.cos(np.sqrt(omega2) * t_s))  # theta2 - theta1
    return np.stack([centre - J2_KGM2 / total * relative, centre + J1_KGM2 / total * relative], axis=1)


def explicit_rk4(ss: StateSpace, x: np.ndarray, torque_nm: float, h_s: float, substeps: int) -> np.ndarray:
    """Textbook RK4 stages k1..k4, ``substeps`` times — the reference for the precomputed propagator."""
    b = ss.b[:, 0] * torque_nm
    for _ in range(substeps):
        k1 = ss.a @ x + b
        k2 = ss.a @ (x + 0.5 * h_s * k1) + b
        k3 = ss.a @ (x + 0.5 * h_s * k2) + b
        k4 = ss.a @ (x + h_s * k3) + b
        x = x + h_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def torque_sequence(steps: int, seed: int = 1) -> np.ndarray:
    """A piecewise-constant random torque [N*m], one value per period."""
    return np.random.default_rng(seed).uniform(-0.5, 0.5, steps)


def test_rk4_propagator_equals_explicit_substep_loop() -> None:
    ss = two_inertia(damping_nms=0.002)
    rk4 = Rk4Integrator(ss, PERIOD_S)
    assert rk4.substeps == 32
    torques = torque_sequence(625)
    x_fast = np.array([0.1, -0.05, 0.3, 0.0])
    x_loop = x_fast.copy()
    for torque in torques:
        x_fast = rk4.step(x_fast, float(torque))
        x_loop = explicit_rk4(ss, x_loop, float(torque), 0.00025, 32)
    assert np.max(np.abs(x_fast - x_loop)) <= 1e-12 * np.max(np.abs(x_loop))


def test_zoh_matches_closed_form_with_singular_a() -> None:
    ss = two_inertia()
    assert np.linalg.matrix_rank(ss.a) < ss.n_states
    zoh = ZohIntegrator(ss, PERIOD_S)
    steps = 625
    states = zoh.simulate(np.zeros(4), np.full(steps, 0.2))
    exact = two_inertia_step_response(np.arange(steps + 1) * PERIOD_S, 0.2)
    assert np.max(np.abs(states[:, :2] - exact)) <= 1e-9 * np.max(np.abs(exact))


def test_zoh_matches_damped_oscillator_closed_form() -> None:
    omega_rad_s, zeta = 40.0, 0.1
    ss = StateSpace(
        np.array([[0.0, 1.0], [-omega_rad_s**2, -2.0 * zeta * omega_rad_s]]), np.array([[0.0], [1.0]]),
        np.array([[1.0, 0.0]]), np.zeros((1, 1)), ("x_m", "v_m_s"), ("force_n",), ("x_m",),
    )
    zoh = ZohIntegrator(ss, 0.001)
    states = zoh.simulate(np.zeros(2), np.ones(1000))
    t_s = np.arange(1001) * 0.001
    omega_d = omega_rad_s * np.sqrt(1.0 - zeta**2)
    envelope = np.exp(-zeta * omega_rad_s * t_s)
    exact = (1.0 - envelope * (np.cos(omega_d * t_s) + zeta * omega_rad_s / omega_d * np.sin(omega_d * t_s))) / omega_rad_s**2
    assert np.max(np.abs(states[:, 0] - exact)) <= 1e-10 * np.max(np.abs(exact))


@pytest.mark.parametrize("damping_nms", [0.0, 0.002])
def test_rk4_and_zoh_agree_over_five_seconds(damping_nms: float) -> None:
    ss = two_inertia(damping_nms)
    torques = torque_sequence(625, seed=2)
    x0 = np.array([0.0, 0.01, 0.0, 0.0])
    rk4 = make_integrator("rk4", ss, PERIOD_S).simulate(x0, torques)
    zoh = make_integrator("zoh", ss, PERIOD_S).simulate(x0, torques)
    assert np.max(np.abs(rk4 - zoh)) <= 1e-6 * np.max(np.abs(zoh))


def test_rk4_error_is_fourth_order_in_the_substep() -> None:
    ss = two_inertia()
    zoh = ZohIntegrator(ss, PERIOD_S)
    x0 = np.array([0.0, 0.02, 0.0, 0.0])
    errors = []
    for substep_s in (0.002, 0.001):
        rk4 = Rk4Integrator(ss, PERIOD_S, substep_s)
        errors.append(np.max(np.abs(rk4.simulate(x0, np.zeros(100)) - zoh.simulate(x0, np.zeros(100)))))
    assert 12.0 <= errors[0] / errors[1] <= 20.0  # 2**4 = 16


def test_rejects_period_that_is_not_whole_substeps() -> None:
    with pytest.raises(ValueError, match="not a whole number of substep_s"):
        Rk4Integrator(two_inertia(), 0.008, 0.0003)


def test_rejects_unstable_rk4_substep() -> None:
    # mode at sqrt(3 * 250) = 27.4 rad/s: h * omega = 0.11 * 27.4 = 3.0 > 2.83
    with pytest.raises(ValueError, match="unstable"):
        Rk4Integrator(two_inertia(), 0.11, 0.11)
    Rk4Integrator(two_inertia(), 0.1, 0.1)  # h * omega = 2.74, still stable


@pytest.mark.parametrize("period_s", [0.0, -0.008, float("nan"), 2.0])
def test_rejects_bad_period(period_s: float) -> None:
    for name in ("rk4", "zoh"):
        with pytest.raises(ValueError, match="period_s"):
            make_integrator(name, two_inertia(), period_s)


def test_rejects_bad_arguments() -> None:
    ss = two_inertia()
    with pytest.raises(ValueError, match="euler"):
        make_integrator("euler", ss, PERIOD_S)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"expected \(4,\)"):
        ZohIntegrator(ss, PERIOD_S).step(np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="torque_nm"):
        ZohIntegrator(ss, PERIOD_S).step(np.zeros(4), float("inf"))
    two_inputs = StateSpace(ss.a, np.hstack([ss.b, ss.b]), ss.c, np.zeros((2, 2)), ss.state_names, ("u1", "u2"), ss.output_names)
    with pytest.raises(ValueError, match="2 inputs"):
        ZohIntegrator(two_inputs, PERIOD_S)


@pytest.mark.parametrize(("length_m", "n_modes"), [(0.4, 2), (1.2, 2), (1.2, 4)])
def test_rk4_and_zoh_agree_on_the_beam_model(length_m: float, n_modes: int) -> None:
    # (0.4 m with 4 modes needs a 62.5 us sub-step for 1e-6: its 154 Hz mode has h*omega = 0.24 at 0.25 ms)
    ss = build_model(BeamParams(length_m=length_m, n_modes=n_modes)).ss
    torques = torque_sequence(625, seed=3)
    x0 = np.zeros(ss.n_states)
    rk4 = make_integrator("rk4", ss, PERIOD_S).simulate(x0, torques)
    zoh = make_integrator("zoh", ss, PERIOD_S).simulate(x0, torques)
    assert np.max(np.abs(rk4 - zoh)) <= 1e-6 * np.max(np.abs(zoh))
