"""``deploy calibrate`` on emulated rigs with known errors: the estimate recovers the gauge offset, gain and
polarity, the encoder zero and the torque constant within tolerances derived from the gauge noise and the
encoder quantisation; a reversed torque sign is refused with one line saying what to swap."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flexsim.bench import realistic_bench
from flexsim.calibration import ModelResponse, doublet_torques
from hil.core.plant import Plant, PlantConfig, with_bench
from hil.rig.calibrate import TorqueSignReversed, calibration_of, estimate, plan_for, record_in_process

HUB_LIMIT_RAD = math.pi
GAUGE_NOISE_COUNTS = 1e-6 * 1000.0 / (5.0 / 2**16)
"""The realistic gauge's noise at the ADC [counts rms]: 1 uV at the input x 1000 over a 76.3 uV LSB."""


def _rig(**errors) -> PlantConfig:
    """The realistic bench (dry friction, torque constant 5 % low, gauge +1 %, drift) with ``errors`` on top."""
    return replace(with_bench(PlantConfig(realistic_sensors=True), realistic_bench()), **errors)


def _tolerances(config: PlantConfig, rest: int, travel_counts: int, scale: float) -> dict[str, float]:
    """Allowed errors from first principles: the tare's noise over the rest phase (4 sigma) and the rounding of the
    truth to a whole count; the torque scale's relative error from one encoder count of quantisation over the
    hub's travel; the gauge gain's from that and the gauge noise over the model's strain response (4 sigma)."""
    plant = Plant(config)
    _, strain = ModelResponse(plant.model, config.period_s).outputs(
        scale * doublet_torques(plan_for(config, HUB_LIMIT_RAD), config.period_s))
    strain_counts = strain[:, 0] * plant.gauges[0].counts_per_strain
    torque_rel = 1.0 / travel_counts
    return {"offset_counts": 4 * math.sqrt(GAUGE_NOISE_COUNTS**2 + 1 / 12) / math.sqrt(rest) + 0.5,
            "torque_rel": torque_rel,
            "gain_rel": torque_rel + 4 * GAUGE_NOISE_COUNTS / math.sqrt(float(strain_counts @ strain_counts))}


@pytest.mark.parametrize("errors", [
    {},
    {"gauge_gain_scale": 1.15, "torque_constant_scale": 0.9},
    {"gauge_gain_scale": -0.85},  # the bridge wired the other way round
], ids=["bench", "gain-and-torque-error", "reversed-gauge"])
def test_calibration_recovers_the_rigs_errors(errors) -> None:
    config = _rig(**errors)
    plan = plan_for(config, HUB_LIMIT_RAD)
    plant = Plant(config)
    start_rad = 0.3
    plant.state[0] = start_rad  # the arm at rest away from the power-up zero: a rigid rotation, no strain
    assert plant.sample().hub_angle_rad == pytest.approx(start_rad)
    found = estimate(record_in_process(plant, plan), config)
    truth_gain, truth_scale = config.gauge_gain_scale, config.torque_constant_scale
    tol = _tolerances(config, plan.rest_periods(config.period_s), found.hub_travel_counts, truth_scale)
    assert found.encoder_zero_counts == math.floor(start_rad / (2 * math.pi / config.encoder_counts_per_rev))
    assert abs(found.gauge_offset_counts[0] - plant.gauges[0].offset_counts) <= tol["offset_counts"]
    assert found.gauge_polarity == (1 if truth_gain > 0 else -1,)
    assert found.gauge_gain[0] == pytest.approx(abs(truth_gain), rel=tol["gain_rel"])
    assert found.torque_sign == 1
    assert found.torque_constant_scale == pytest.approx(truth_scale, rel=tol["torque_rel"])
    calibration = calibration_of(found, plan.pulse_nm)
    assert calibration.gauge_offset_counts == (round(found.gauge_offset_counts[0]),)
    assert calibration.gauge_polarity == found.gauge_polarity


def test_an_ideal_rig_is_recovered_to_the_quantisation() -> None:
    """No noise, no friction, the exact torque constant and gauge: only the encoder's counts limit the estimate."""
    config = PlantConfig(gauge_gain_scale=1.2, torque_constant_scale=0.8)
    plan = plan_for(config, HUB_LIMIT_RAD)
    found = estimate(record_in_process(Plant(config), plan), config)
    assert found.gauge_offset_counts == (0.0,) and found.encoder_zero_counts == 0 and found.delay_periods == 0
    assert found.torque_constant_scale == pytest.approx(0.8, rel=1.0 / found.hub_travel_counts)
    assert found.gauge_gain[0] == pytest.approx(1.2, rel=1.0 / found.hub_travel_counts)


def test_a_reversed_torque_sign_is_refused_with_what_to_swap() -> None:
    config = _rig(torque_constant_scale=-0.95)
    plan = plan_for(config, HUB_LIMIT_RAD)
    found = estimate(record_in_process(Plant(config), plan), config)
    assert found.torque_sign == -1
    assert found.torque_constant_scale == pytest.approx(0.95, rel=1.0 / found.hub_travel_counts)
    with pytest.raises(TorqueSignReversed) as refused:
        calibration_of(found, plan.pulse_nm)
    message = str(refused.value)
    assert "\n" not in message and "swap two motor phases" in message and "nothing was written" in message


def test_a_pulse_that_would_travel_too_far_is_refused_before_anything_moves() -> None:
    with pytest.raises(ValueError, match="predicts .* rad of hub travel"):
        plan_for(PlantConfig(), hub_angle_limit_rad=0.01)
    with pytest.raises(ValueError, match="pulse_nm = 3.0 is out of range"):
        plan_for(PlantConfig(), HUB_LIMIT_RAD, pulse_nm=3.0)


def test_a_hub_held_by_friction_is_told_not_guessed() -> None:
    config = _rig()
    plan = replace(plan_for(config, HUB_LIMIT_RAD), pulse_nm=0.5 * config.beam.static_friction_nm)
    with pytest.raises(ValueError, match=r"moved the hub [01] counts; at least 8"):
        estimate(record_in_process(Plant(config), plan), config)
