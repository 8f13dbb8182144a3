"""The fixed-gain baseline: its law recomputed by hand, clamping, safety, gain validation."""

from __future__ import annotations

import math

import pytest

from firmware_model.baseline import BaselineController, BaselineGains
from firmware_model.config import ControllerConfig
from firmware_model.interface import ControllerState, FaultCode, Measurement

CONFIG = ControllerConfig(tip_gain_rad_per_count=(3e-4,), strain_offset_counts=(-20,), velocity_estimator="filtered",
                          velocity_filter_hz=15.0)
GAINS = BaselineGains(kp_nm_per_rad=0.6, kd_nm_s_per_rad=0.04, ks_nm_s_per_count=-2e-5)


def test_law_matches_hand_computation() -> None:
    ctl = BaselineController(CONFIG, GAINS)
    ctl.enable()
    ctl.step(Measurement(100, (10,), 600))
    cmd = ctl.step(Measurement(130, (40,), 600))
    rpc, T = CONFIG.rad_per_count, CONFIG.period_s
    a = 1 - math.exp(-2 * math.pi * 15.0 * T)
    v = a * (30 * rpc / T)  # filtered: v_0 = 0, v_1 = a * raw
    sdot = 30 / T
    e = 600 * rpc - (130 * rpc + 3e-4 * (40 + 20))
    tau = 0.6 * e - 0.04 * v + 2e-5 * sdot
    assert abs(tau) < CONFIG.torque_limit_nm
    assert ctl.torque_nm == pytest.approx(tau, rel=1e-12)
    assert cmd.torque_q15 == math.floor(tau / CONFIG.torque_limit_nm * 32768 + 0.5)
    t = ctl.telemetry()
    assert t["e_tip_rad"] == pytest.approx(e) and t["strain_rate_counts_s"] == pytest.approx(sdot)


def test_torque_is_clamped_and_counted() -> None:
    ctl = BaselineController(CONFIG, BaselineGains(100.0, 0.0))
    ctl.enable()
    cmd = ctl.step(Measurement(0, (-20,), 2000))
    assert cmd.torque_q15 == 32767 and ctl.torque_nm == CONFIG.torque_limit_nm
    cmd = ctl.step(Measurement(0, (-20,), -2000))
    assert cmd.torque_q15 == -32768 and ctl.torque_nm == -CONFIG.torque_limit_nm
    assert ctl.telemetry()["torque_clamps"] == 2


def test_cost_uses_the_previous_commanded_torque() -> None:
    ctl = BaselineController(CONFIG, BaselineGains(0.5, 0.0))
    ctl.enable()
    m = Measurement(0, (-20,), 1000)
    first = ctl.step(m)
    ctl.step(m)
    tau_prev = first.torque_q15 / 32768 * CONFIG.torque_limit_nm
    assert ctl.telemetry()["cost_torque"] == pytest.approx(0.5 * CONFIG.r * tau_prev**2)


def test_safety_machine() -> None:
    ctl = BaselineController(CONFIG, GAINS)
    m = Measurement(0, (-20,), 3000)
    assert ctl.step(m).torque_q15 == 0 and ctl.step(m).state == ControllerState.INIT
    ctl.enable()
    assert ctl.step(m).torque_q15 != 0
    ctl.disable()
    cmd = ctl.step(m)
    assert (cmd.torque_q15, cmd.state) == (0, ControllerState.READY)
    ctl.enable()
    ctl.on_sensor_timeout()
    ctl.enable()
    cmd = ctl.step(m)
    assert (cmd.torque_q15, cmd.state) == (0, ControllerState.FAULT)
    assert ctl.telemetry()["fault_code"] == FaultCode.SENSOR_TIMEOUT
    ctl.reset()
    assert ctl.front_end.velocity.difference.previous is None
    assert ctl.step(m).state == ControllerState.READY


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(kp_nm_per_rad=-1.0, kd_nm_s_per_rad=0.0), "kp_nm_per_rad"),
        (dict(kp_nm_per_rad=1.0, kd_nm_s_per_rad=-0.1), "kd_nm_s_per_rad"),
        (dict(kp_nm_per_rad=1.0, kd_nm_s_per_rad=0.1, ks_nm_s_per_count=float("nan")), "ks_nm_s_per_count"),
    ],
)
def test_bad_gains_name_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        BaselineGains(**kwargs)
