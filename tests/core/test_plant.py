"""hil.core.plant with the bench physics: defaults untouched, friction, gear, motor encoder, gauge errors wired."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsim.bench import realistic_bench
from flexsim.friction import StickSlipIntegrator
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig, with_bench


def run(plant: Plant, command_nm: float, periods: int) -> list[float]:
    """Hub angles [rad] at the start of each period under a constant command."""
    hubs = []
    for _ in range(periods):
        hubs.append(plant.sample().hub_angle_rad)
        plant.advance(command_nm)
    return hubs


def test_default_plant_is_moved_by_its_linear_integrator() -> None:
    plant = Plant(PlantConfig())
    assert plant.propagator is plant.integrator
    assert plant.encoder.counts_per_rev == 16384
    assert plant.actuator.torque_constant_scale == 1.0
    assert all(g.gain_scale == 1.0 and g.offset_drift_counts_s == 0.0 for g in plant.gauges)


def test_explicit_defaults_run_bit_for_bit_like_the_default() -> None:
    beam = BeamParams(coulomb_friction_nm=0.0, static_friction_nm=0.0, gear_ratio=1.0, rotor_inertia_kgm2=0.0)
    explicit = PlantConfig(beam=beam, torque_constant_scale=1.0, gauge_gain_scale=1.0, gauge_offset_drift_counts_s=0.0,
                           realistic_sensors=True)
    a, b = Plant(explicit), Plant(PlantConfig(realistic_sensors=True))
    for k in range(200):
        command = 0.3 * math.sin(0.05 * k)
        sa, sb = a.sample(), b.sample()
        assert (sa.encoder_counts, sa.strain_adc) == (sb.encoder_counts, sb.strain_adc)
        assert a.advance(command) == b.advance(command)
    np.testing.assert_array_equal(a.state, b.state)


def test_bench_plant_sticks_below_breakaway_and_moves_above_it() -> None:
    config = with_bench(PlantConfig(), realistic_bench())
    plant = Plant(config)
    assert isinstance(plant.propagator, StickSlipIntegrator)
    breakaway_nm = config.beam.static_friction_nm / config.torque_constant_scale  # command that reaches Ts at the hub
    hubs = run(plant, 0.98 * breakaway_nm, 250)
    assert max(abs(h) for h in hubs) < 1e-9
    assert run(Plant(config), 1.02 * breakaway_nm, 250)[-1] > 1e-3


def test_with_bench_sets_actuator_and_gauge_errors() -> None:
    plant = Plant(with_bench(PlantConfig(gauge_xi=(0.05, 0.5), realistic_sensors=True), realistic_bench()))
    assert plant.actuator.torque_constant_scale == 0.95
    assert [(g.gain_scale, g.offset_drift_counts_s) for g in plant.gauges] == [(1.01, 0.05)] * 2
    assert plant.advance(0.2) == pytest.approx(0.19, rel=1e-15)


def test_zoh_with_dry_friction_is_rejected() -> None:
    with pytest.raises(ValueError, match="integrator = 'zoh' with Coulomb"):
        PlantConfig(beam=BeamParams(coulomb_friction_nm=0.05, static_friction_nm=0.05), integrator="zoh")


def test_gear_multiplies_the_hub_torque() -> None:
    direct, geared = Plant(PlantConfig()), Plant(PlantConfig(beam=BeamParams(gear_ratio=3.0)))
    hub_direct, hub_geared = run(direct, 0.1, 25)[-1], run(geared, 0.1, 25)[-1]
    assert hub_geared == pytest.approx(3.0 * hub_direct, rel=1e-12)


def test_encoder_on_the_motor_counts_gear_times_per_hub_revolution() -> None:
    config = PlantConfig(beam=BeamParams(gear_ratio=2.5), encoder_counts_per_rev=4096, encoder_on_motor=True)
    plant = Plant(config)
    assert config.hub_counts_per_rev == plant.encoder.counts_per_rev == 10240
    assert controller_config_for(plant).encoder_counts_per_rev == 10240  # the controller reads hub counts
    assert Plant(PlantConfig(beam=BeamParams(gear_ratio=2.5), encoder_counts_per_rev=4096)).encoder.counts_per_rev == 4096
    with pytest.raises(ValueError, match="whole number"):
        PlantConfig(beam=BeamParams(gear_ratio=2.3), encoder_counts_per_rev=4095, encoder_on_motor=True)
