"""hil.core.plant with the bench physics (defaults untouched, friction, gear, motor encoder, gauge errors wired) and
the plant changes of a run."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexsim.bench import realistic_bench
from flexsim.fem import build_fem, natural_frequencies_hz
from flexsim.friction import StickSlipIntegrator
from flexsim.params import BeamParams
from flexsim.plant_change import PlantChange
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


# --- plant changes during a run (flexsim.plant_change) ---------------------------------------------------------------


def _dominant_hz(signal: np.ndarray, period_s: float) -> float:
    """The strongest frequency of ``signal`` [Hz]: Hann window, zero-padded FFT, parabolic peak interpolation."""
    x = (signal - signal.mean()) * np.hanning(len(signal))
    spectrum = np.abs(np.fft.rfft(x, 1 << 20))
    k = int(np.argmax(spectrum[1:])) + 1
    a, b, c = np.log(spectrum[k - 1:k + 2])
    return (k + 0.5 * (a - c) / (a - 2.0 * b + c)) / ((1 << 20) * period_s)


def test_after_a_tip_mass_step_the_arm_rings_at_the_new_beams_frequency_from_an_independent_fem():
    beam = BeamParams(n_modes=4)
    heavy = dataclasses.replace(beam, tip_mass_kg=2.0 * beam.tip_mass_kg)
    plant = Plant(PlantConfig(beam=beam, integrator="zoh", plant_changes=(PlantChange.of(10.0, {"tip_mass_kg": heavy.tip_mass_kg}),)))
    deflection = []
    for k in range(5000):  # 40 s: a 0.1-s pulse of 0.1 N*m, then free
        sample = plant.sample()
        deflection.append(sample.tip_angle_rad - sample.hub_angle_rad)
        plant.advance(0.1 if k < 12 else 0.0)
    deflection = np.array(deflection)
    before, after = deflection[13:1250], deflection[1250:]
    f_before, f_after = natural_frequencies_hz(build_fem(beam, 60), 1)[0], natural_frequencies_hz(build_fem(heavy, 60), 1)[0]
    assert f_after < 0.9 * f_before  # the change is visible: the test can tell the two apart
    assert _dominant_hz(before, 0.008) == pytest.approx(f_before, rel=5e-3)
    assert _dominant_hz(after, 0.008) == pytest.approx(f_after, rel=2e-3)
    assert [(c.time_s, dict(c.event.values)) for c in plant.changes_applied] == [(10.0, {"tip_mass_kg": 0.1})]
    assert plant.changes_applied[0].first_mode_hz == pytest.approx(f_after, rel=1e-4)
    assert plant.model.params.tip_mass_kg == beam.tip_mass_kg  # the design model stays the configuration's


def test_a_tip_mass_step_keeps_the_hub_angle_and_rate_and_the_tip_continuous():
    beam = BeamParams(n_modes=8)
    config = PlantConfig(beam=beam, integrator="zoh")
    changed = Plant(dataclasses.replace(config, plant_changes=(PlantChange.of(0.4, {"tip_mass_kg": 0.1}),)))
    for k in range(50):
        assert changed.sample().time_s == pytest.approx(k * 0.008)
        changed.advance(0.2)
    old_model, old_state = changed.current_model, changed.state.copy()
    sample = changed.sample()  # t = 0.4 s: the change applies here
    assert changed.current_model is not old_model
    hub_rate = lambda model, x: model.hub_row @ x[9:]  # noqa: E731
    assert sample.hub_angle_rad == pytest.approx(old_model.hub_row @ old_state[:9], abs=1e-15)
    assert hub_rate(changed.current_model, changed.state) == pytest.approx(hub_rate(old_model, old_state), abs=1e-14)
    deflection = old_model.tip_row @ old_state[:9] - old_model.hub_row @ old_state[:9]
    assert sample.tip_angle_rad == pytest.approx(old_model.tip_row @ old_state[:9], abs=1e-3 * abs(deflection))


def test_torque_constant_and_gauge_gain_change_at_their_time():
    changes = (PlantChange.of(0.08, {"torque_constant_scale": 0.7}), PlantChange.of(0.16, {"gauge_gain_scale": 0.85}))
    plant = Plant(PlantConfig(beam=BeamParams(n_modes=2), plant_changes=changes))
    applied, readings = [], []
    for _ in range(40):
        sample = plant.sample()
        readings.append((sample.strain_adc[0], sample.strain[0] * plant.gauges[0].counts_per_strain))
        applied.append(plant.advance(0.05))  # ideal gauges, inside the ADC range
    assert applied[:10] == [0.05] * 10 and applied[10:] == [pytest.approx(0.035)] * 30
    ratio = [adc / ideal for adc, ideal in readings[5:20] if abs(ideal) > 200]
    assert ratio and all(r == pytest.approx(1.0, abs=0.005) for r in ratio)
    late = [adc / ideal for adc, ideal in readings[20:] if abs(ideal) > 200]
    assert late and all(r == pytest.approx(0.85, abs=0.005) for r in late)


def test_plant_changes_through_an_invalid_beam_or_integrator_are_refused_when_configured():
    with pytest.raises(ValueError, match="at 1 s: BeamParams.static_friction_nm"):
        PlantConfig(beam=BeamParams(coulomb_friction_nm=0.01, static_friction_nm=0.013),
                    plant_changes=(PlantChange.of(1.0, {"coulomb_friction_nm": 0.02}),))
    with pytest.raises(ValueError, match="adds Coulomb/static hub friction to a zoh plant"):
        PlantConfig(integrator="zoh", plant_changes=(PlantChange.of(1.0, {"coulomb_friction_nm": 0.02,
                                                                          "static_friction_nm": 0.02}),))
    with pytest.raises(ValueError, match="allowed PlantChange entries"):
        PlantConfig(plant_changes=({"at_s": 1.0},))
