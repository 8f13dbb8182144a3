"""simulate(): determinism, metrics vs run_metrics, recorded plant states, validation before running."""

import dataclasses

import numpy as np
import pytest

from firmware_model.weights import initial_weights
from flexsim.analysis import system_frequencies_hz
from flexsim.params import BeamParams
from hil.core.metrics import VerdictBasis, run_metrics
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings
from hil.studies.simulate import simulate

REALISTIC = PlantConfig(beam=BeamParams(length_m=0.4), realistic_sensors=True, seed=5)


def _settings(**changes) -> SimSettings:
    base = {"plant": REALISTIC, "controller": "float", "reference": "square:0.5:4", "duration_s": 4.0,
            "controller_settings": {"learning_rate": 0.03}}
    return SimSettings(**(base | changes))


def test_same_seed_same_run_and_other_seed_differs():
    first, second = simulate(_settings()), simulate(_settings())
    assert first.trajectory.torque_q15 == second.trajectory.torque_q15
    assert first.trajectory.tip_rad == second.trajectory.tip_rad
    other = simulate(_settings(plant=PlantConfig(beam=BeamParams(length_m=0.4), realistic_sensors=True, seed=6)))
    assert other.trajectory.strain_adc != first.trajectory.strain_adc


def test_metrics_equal_run_metrics_of_the_trajectory():
    result = simulate(_settings(controller="fixed"))
    t = result.trajectory
    basis = VerdictBasis(float(system_frequencies_hz(result.settings.plant.beam, 1)[0]), result.settings.plant.torque_limit_nm)
    expected = run_metrics(np.array(t.time_s), np.array(t.tip_rad), np.array(t.reference_rad), np.array(t.applied_torque_nm),
                           basis)
    assert result.metrics.first_mode_hz == pytest.approx(basis.first_mode_hz, rel=1e-12)  # model vs characteristic eq.
    assert dataclasses.replace(result.metrics, first_mode_hz=basis.first_mode_hz) == expected
    assert len(t.time_s) == round(4.0 / 0.008)


def test_plant_states_reproduce_recorded_hub_and_tip():
    result = simulate(_settings(duration_s=1.0))
    ss = result.plant.model.ss
    states = result.plant_states
    assert states.shape == (125, ss.n_states)
    np.testing.assert_array_equal(states[0], 0.0)
    np.testing.assert_allclose(states @ ss.c[ss.output_index("tip_angle_rad")], result.trajectory.tip_rad, rtol=0, atol=1e-15)
    np.testing.assert_allclose(states @ ss.c[ss.output_index("hub_angle_rad")], result.trajectory.hub_rad, rtol=0, atol=1e-15)


def test_controller_settings_reach_the_controller_config():
    result = simulate(_settings(controller_settings={"q": 2.0, "s": 0.5, "velocity_weight": "2s/T"}, duration_s=0.1))
    config = result.controller_config
    assert (config.q, config.s, config.velocity_weight) == (2.0, 0.5, "2s/T")
    assert config.period_s == REALISTIC.period_s


def test_weights_file_sets_the_initial_weights(tmp_path):
    plain = simulate(_settings(duration_s=1.0))
    weights = initial_weights(plain.controller_config)
    weights.hidden *= 3.0
    path = tmp_path / "w.npz"
    weights.save(path)
    loaded = simulate(_settings(duration_s=1.0, weights_path=str(path)))
    assert loaded.trajectory.torque_q15 != plain.trajectory.torque_q15


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"controller": "pid"}, "controller"),
        ({"duration_s": 0.0}, "duration_s"),
        ({"duration_s": float("nan")}, "duration_s"),
        ({"controller_settings": {"gain": 1.0}}, "gain"),
        ({"controller_settings": {"q": -1.0}}, "q"),
        ({"reference": "ramp:1"}, "ramp"),
        ({"reference": "step:0"}, "no step"),
        ({"weights_path": "/nonexistent/w.npz"}, "weights_path"),
    ],
)
def test_bad_settings_raise_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        simulate(_settings(**changes))
