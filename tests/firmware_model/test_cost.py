"""The extended cost (docs/controller.md "Cost"): e_blend, the strain-rate term, their gradient.

dJ/dtau = -Q C2B e_blend + R tau_prev + kappa S C1B v + W C3B sdot_n, e_blend = alpha e_tip +
(1 - alpha) e_hub, sdot_n = strain rate of gauge 0 / strain_rate_scale_counts_s. Checked here
against hand computations from the measurements; ``cost="paper"`` (and the extended cost with
alpha = 1, W = 0) reproduce the paper's Eq. 4 / Eq. 9 controller bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from firmware_model.config import ENVELOPE_OFF, ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Measurement
from firmware_model.network import cost_derivative, cost_error_rad, strain_rate_cost

CONFIG = ControllerConfig(
    tip_gain_rad_per_count=(3e-4,), strain_offset_counts=(25,), q=1.5, r=0.8, s=0.3, c1b=0.9, c2b=1.1,
    tip_blend=0.35, strain_rate_weight=2.0, c3b=-0.6, learning_rate=0.05, **ENVELOPE_OFF,
)


def _drive(seed: int, steps: int) -> list[Measurement]:
    rng = random.Random(seed)
    enc, adc = 0, 25
    out = []
    for _ in range(steps):
        enc += rng.randint(-40, 40)
        adc = max(-2000, min(2000, adc + rng.randint(-150, 150)))
        out.append(Measurement(enc, (adc,), rng.choice([-900, 0, 900])))
    return out


def test_gradient_and_cost_terms_by_hand() -> None:
    e_tip, e_hub, tau, v, sdot_n = 0.2, -0.1, 0.4, 1.5, -0.7
    e_blend = 0.35 * 0.2 + 0.65 * -0.1
    assert cost_error_rad(CONFIG, e_tip, e_hub) == pytest.approx(e_blend)
    expected = -1.5 * 1.1 * e_blend + 0.8 * tau + 1.0 * 0.3 * 0.9 * v + 2.0 * -0.6 * sdot_n
    assert cost_derivative(CONFIG, e_blend, tau, v, sdot_n) == pytest.approx(expected)
    assert strain_rate_cost(CONFIG, sdot_n) == pytest.approx(0.5 * 2.0 * 0.49)
    paper = dataclasses.replace(CONFIG, cost="paper")
    assert cost_error_rad(paper, e_tip, e_hub) == e_tip
    assert strain_rate_cost(paper, sdot_n) == 0.0
    assert cost_derivative(paper, e_tip, tau, v, sdot_n) == pytest.approx(-1.5 * 1.1 * e_tip + 0.8 * tau + 0.27 * v)


def test_the_learned_law_fixed_point() -> None:
    """dJ/dtau = 0 at tau* = (Q C2B e_blend - kappa S C1B v - W C3B sdot_n) / R (docs/controller.md)."""
    for velocity_weight in ("s", "2s/T"):
        config = dataclasses.replace(CONFIG, velocity_weight=velocity_weight)
        kappa = 1.0 if velocity_weight == "s" else 2.0 / config.period_s
        e, v, sdot_n = 0.05, -0.3, 0.8
        tau_star = (1.5 * 1.1 * e - kappa * 0.3 * 0.9 * v - 2.0 * -0.6 * sdot_n) / 0.8
        assert cost_derivative(config, e, tau_star, v, sdot_n) == pytest.approx(0.0, abs=1e-12)


def test_fixed_gradient_is_the_law_on_its_own_signals() -> None:
    """dj_dtau_qs of every learning step against the formula on e_blend and sdot_n from the
    measurements, and v, tau_prev from the fixed telemetry: within a few Q20 LSB."""
    fixed = FixedController(CONFIG)
    fixed.enable()
    rpc = CONFIG.rad_per_count
    previous_adc, tau_prev, checked = None, 0.0, 0
    for m in _drive(3, 400):
        fixed.step(m)
        t = fixed.telemetry()
        strain = m.strain_adc[0] - 25
        e_hub = (m.setpoint_counts - m.encoder_counts) * rpc
        e_tip = e_hub - 3e-4 * strain
        sdot_n = 0.0 if previous_adc is None else (m.strain_adc[0] - previous_adc) / CONFIG.period_s / CONFIG.strain_rate_scale_counts_s
        if t["learn_steps"] > checked:
            e_blend = 0.35 * e_tip + 0.65 * e_hub
            expected = -1.5 * 1.1 * e_blend + 0.8 * tau_prev + 0.27 * t["v_hub_rad_s"] - 1.2 * sdot_n
            assert t["dj_dtau_qs"] / 2**20 == pytest.approx(expected, abs=1e-5)
            assert t["cost_strain_rate"] == pytest.approx(0.5 * 2.0 * sdot_n**2, abs=1e-5)
            assert t["cost_tip"] == pytest.approx(0.5 * 1.5 * e_blend**2, abs=1e-5)
            checked = t["learn_steps"]
        previous_adc, tau_prev = m.strain_adc[0], t["torque_nm"]
    assert checked == 399


@pytest.mark.parametrize("kind", [FixedController, FloatController])
def test_extended_with_alpha_one_and_no_strain_weight_is_the_paper_cost(kind) -> None:
    """alpha = 1, W = 0: e_blend = e_tip exactly and no fourth term, so the paper's controller bit for bit."""
    base = dataclasses.replace(CONFIG, tip_blend=1.0, strain_rate_weight=0.0)
    extended, paper = kind(base), kind(dataclasses.replace(base, cost="paper"))
    for ctl in (extended, paper):
        ctl.enable()
    for m in _drive(5, 300):
        assert extended.step(m) == paper.step(m)
    assert extended.telemetry() == paper.telemetry()


@pytest.mark.parametrize("change", [{"tip_blend": 0.0}, {"strain_rate_weight": 5.0}])
def test_extended_terms_change_what_is_learned(change) -> None:
    paper = FixedController(dataclasses.replace(CONFIG, cost="paper"))
    extended = FixedController(dataclasses.replace(CONFIG, **change))
    for ctl in (paper, extended):
        ctl.enable()
    drive = _drive(7, 300)
    assert [paper.step(m).torque_q15 for m in drive] != [extended.step(m).torque_q15 for m in drive]


def test_float_and_fixed_agree_on_the_extended_cost() -> None:
    """Same weights, same drive, learning on: torques within 4 LSB, cost terms within 1e-4."""
    fixed, flt = FixedController(CONFIG), FloatController(CONFIG)
    for ctl in (fixed, flt):
        ctl.enable()
    for m in _drive(11, 300):
        a, b = fixed.step(m), flt.step(m)
        assert abs(a.torque_q15 - b.torque_q15) <= 4
        tf, tl = fixed.telemetry(), flt.telemetry()
        for key in ("cost_tip", "cost_strain_rate"):
            assert tf[key] == pytest.approx(tl[key], abs=1e-4), key


@pytest.mark.parametrize("kwargs, message", [
    (dict(cost="quadratic"), r"cost = 'quadratic' is not allowed; choose one of paper, extended"),
    (dict(tip_blend=1.5), r"tip_blend = 1\.5 is out of range; allowed 0\.0 <= tip_blend <= 1\.0"),
    (dict(strain_rate_weight=-0.1), r"strain_rate_weight = -0\.1 is out of range; allowed 0\.0 <= strain_rate_weight"),
    (dict(c3b=math.inf), r"c3b = inf is not a finite number"),
    (dict(velocity_observer_hz=70.0), r"velocity_observer_hz = 70\.0 is out of range; allowed 0\.01 <= velocity_observer_hz <= 62\.5"),
])
def test_new_fields_are_validated(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerConfig(**kwargs)
