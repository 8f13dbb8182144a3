"""Tests of flexsim.actuator: limit, quantisation, delay and the period-averaged first-order lag."""

from __future__ import annotations

import numpy as np
import pytest

from flexsim.actuator import Actuator
from flexsim.faults import Fault
from flexsim.integrate import ZohIntegrator
from flexsim.statespace import StateSpace

INERTIA_KGM2 = 0.02
PERIOD_S = 0.008


def test_ideal_actuator_only_limits() -> None:
    actuator = Actuator(torque_limit_nm=0.5)
    assert [actuator.apply(c) for c in (0.123456, -0.7, 0.9, -0.2)] == [0.123456, -0.5, 0.5, -0.2]


def test_quantisation_rounds_to_nearest_step_within_the_limit() -> None:
    actuator = Actuator(torque_limit_nm=0.5, resolution_nm=0.03)
    assert actuator.apply(0.044) == pytest.approx(0.03, abs=1e-15)
    assert actuator.apply(0.046) == pytest.approx(0.06, abs=1e-15)
    assert actuator.apply(-0.016) == pytest.approx(-0.03, abs=1e-15)
    assert actuator.apply(0.499) == 0.5  # 0.51 after rounding, clipped to the limit


def test_delay_shifts_the_command_sequence() -> None:
    commands = list(np.linspace(-0.4, 0.4, 9))
    actuator = Actuator(delay_periods=3)
    assert [actuator.apply(c) for c in commands] == [0.0, 0.0, 0.0] + commands[:6]
    actuator.reset()
    assert actuator.apply(0.1) == 0.0


def rigid_body_with_lag(lag_s: float) -> StateSpace:
    """States [angle, rate, torque]: the lagged torque tau' = (u - tau)/lag drives J * angle'' = tau."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / INERTIA_KGM2], [0.0, 0.0, -1.0 / lag_s]])
    b = np.array([[0.0], [0.0], [1.0 / lag_s]])
    return StateSpace(a, b, np.eye(3), np.zeros((3, 1)), ("angle_rad", "rate_rad_s", "torque_nm"), ("command_nm",), ("angle_rad", "rate_rad_s", "torque_nm"))


def test_period_average_carries_the_exact_impulse_of_the_lag() -> None:
    lag_s = 0.005
    commands = np.random.default_rng(4).uniform(-0.5, 0.5, 200)
    exact = ZohIntegrator(rigid_body_with_lag(lag_s), PERIOD_S).simulate(np.zeros(3), commands)
    actuator = Actuator(lag_s=lag_s, period_s=PERIOD_S)
    held = np.array([actuator.apply(float(c)) for c in commands])
    rate = np.concatenate(([0.0], np.cumsum(held) * PERIOD_S / INERTIA_KGM2))
    np.testing.assert_allclose(rate, exact[:, 1], rtol=0.0, atol=1e-12 * np.max(np.abs(exact[:, 1])))
    # the angle differs only by the shape of the torque inside each period: O(lag * T * dtau / J)
    angle = np.concatenate(([0.0], np.cumsum(rate[:-1] * PERIOD_S + 0.5 * held * PERIOD_S**2 / INERTIA_KGM2)))
    assert np.max(np.abs(angle - exact[:, 0])) < lag_s * PERIOD_S * 1.0 / INERTIA_KGM2 * 0.5


def test_lag_converges_to_a_constant_command() -> None:
    actuator = Actuator(lag_s=0.02)
    held = [actuator.apply(0.3) for _ in range(100)]
    t_s = (np.arange(100000) + 0.5) * PERIOD_S / 100000  # midpoint rule over the first period
    assert held[0] == pytest.approx(np.mean(0.3 * (1.0 - np.exp(-t_s / 0.02))), rel=1e-9)
    assert np.all(np.diff(held) >= 0.0)
    assert held[-1] == pytest.approx(0.3, rel=1e-12)


def test_saturation_fault_lowers_the_limit_in_its_window() -> None:
    actuator = Actuator(faults=[Fault("saturation", 0.016, 0.032, 0.1)])
    assert [actuator.apply(0.4) for _ in range(6)] == [0.4, 0.4, 0.1, 0.1, 0.4, 0.4]
    assert actuator.apply(0.4, time_s=0.02) == 0.1


def test_torque_constant_scale_acts_after_the_limit() -> None:
    actuator = Actuator(torque_limit_nm=0.5, torque_constant_scale=0.9)
    assert [actuator.apply(c) for c in (0.2, -0.7)] == [0.2 * 0.9, -0.5 * 0.9]
    lagged, exact = Actuator(lag_s=0.01, torque_constant_scale=1.1), Actuator(lag_s=0.01)
    for command in (0.3, -0.1, 0.2):
        assert lagged.apply(command) == pytest.approx(1.1 * exact.apply(command), rel=1e-12)


def test_default_torque_constant_is_exact() -> None:
    commands = np.random.default_rng(8).uniform(-0.6, 0.6, 50)
    default, explicit = Actuator(lag_s=0.003), Actuator(lag_s=0.003, torque_constant_scale=1.0)
    assert default.torque_constant_scale == 1.0
    assert [default.apply(float(c)) for c in commands] == [explicit.apply(float(c)) for c in commands]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"torque_constant_scale": 0.4}, "torque_constant_scale"),
        ({"torque_limit_nm": 0.0}, "torque_limit_nm"),
        ({"lag_s": -0.001}, "lag_s"),
        ({"resolution_nm": 1.0}, "resolution_nm"),
        ({"delay_periods": 1.5}, "delay_periods"),
        ({"period_s": float("nan")}, "period_s"),
    ],
)
def test_rejects_bad_parameters(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"Actuator.{field}"):
        Actuator(**kwargs)
    with pytest.raises(ValueError, match="command_nm"):
        Actuator().apply(float("inf"))
