"""flexsim.plant_change: the change timeline and the state carried across a model change."""

import dataclasses

import numpy as np
import pytest

from flexsim.model import build_model
from flexsim.params import BeamParams
from flexsim.plant_change import (
    CHANGE_FIELDS,
    MAX_RAMP_STEPS,
    RAMP_STEP_S,
    PlantChange,
    coordinate_map,
    map_state,
    plant_events,
)

INITIAL = {name: 1.0 for name in CHANGE_FIELDS} | {"tip_mass_kg": 0.05, "youngs_modulus_pa": 71e9}


@pytest.mark.parametrize("values, message", [
    ({}, "sets no field"),
    ({"tip_mass": 0.1}, "PlantChange.tip_mass is not a field"),
    ({"tip_mass_kg": 20.0}, "PlantChange.tip_mass_kg = 20.0 is out of range; allowed 0.0 <= tip_mass_kg <= 10.0"),
    ({"torque_constant_scale": 0.3}, "allowed 0.5 <= torque_constant_scale <= 2.0"),
    ({"gauge_gain_scale": float("nan")}, "gauge_gain_scale = nan is not a finite number"),
])
def test_a_malformed_change_is_refused_naming_the_field_and_its_range(values, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        PlantChange.of(1.0, values)


def test_negative_times_are_refused():
    with pytest.raises(ValueError, match="PlantChange.at_s"):
        PlantChange.of(-1.0, {"tip_mass_kg": 0.1})
    with pytest.raises(ValueError, match="PlantChange.ramp_s"):
        PlantChange.of(1.0, {"tip_mass_kg": 0.1}, ramp_s=-2.0)


def test_a_step_is_one_event_and_a_ramp_moves_linearly_from_the_value_in_force():
    step = PlantChange.of(1.0, {"tip_mass_kg": 0.1})
    ramp = PlantChange.of(2.0, {"tip_mass_kg": 0.2}, ramp_s=1.0)
    events = plant_events((ramp, step), INITIAL)  # given out of order: sorted by time
    assert [e.time_s for e in events] == pytest.approx([1.0, 2.25, 2.5, 2.75, 3.0])
    assert [dict(e.values)["tip_mass_kg"] for e in events] == pytest.approx([0.1, 0.125, 0.15, 0.175, 0.2])
    assert [(e.change, e.final) for e in events] == [(1, True), (0, False), (0, False), (0, False), (0, True)]


def test_a_long_ramp_takes_at_most_max_ramp_steps():
    events = plant_events((PlantChange.of(0.0, {"youngs_modulus_pa": 56.8e9}, ramp_s=1000.0),), INITIAL)
    assert len(events) == MAX_RAMP_STEPS < 1000.0 / RAMP_STEP_S
    assert dict(events[-1].values)["youngs_modulus_pa"] == 56.8e9 and events[-1].time_s == 1000.0


def test_overlapping_changes_of_one_field_are_refused():
    changes = (PlantChange.of(0.0, {"tip_mass_kg": 0.2}, ramp_s=10.0), PlantChange.of(5.0, {"tip_mass_kg": 0.1}))
    with pytest.raises(ValueError, match=r"plant_change\[1\] sets tip_mass_kg at 5 s while plant_change\[0\]"):
        plant_events(changes, INITIAL)
    other_field = (changes[0], PlantChange.of(5.0, {"gauge_gain_scale": 0.9}))
    assert len(plant_events(other_field, INITIAL)) == 41


def _state(n_modes):
    x = np.zeros(2 * (n_modes + 1))
    x[:3] = (0.3, 0.01, -0.002)  # theta [rad], phi_1, phi_2 [m]
    x[n_modes + 1:n_modes + 4] = (0.5, 0.05, 0.1)
    return x


def test_a_stiffness_change_keeps_the_state_and_so_the_kinetic_energy_and_the_outputs():
    beam = BeamParams(n_modes=4)
    old, new = build_model(beam), build_model(dataclasses.replace(beam, youngs_modulus_pa=0.8 * beam.youngs_modulus_pa))
    x = _state(4)
    y = map_state(old, new, x)
    np.testing.assert_array_equal(y, x)
    rates = slice(5, 10)
    assert 0.5 * y[rates] @ new.mass_matrix @ y[rates] == pytest.approx(0.5 * x[rates] @ old.mass_matrix @ x[rates], rel=1e-12)
    np.testing.assert_allclose(new.ss.c @ y, old.ss.c @ x, rtol=1e-12)
    assert new.natural_frequencies_hz[0] == pytest.approx(old.natural_frequencies_hz[0] * np.sqrt(0.8), rel=1e-9)


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_a_tip_mass_change_keeps_the_hub_exactly_and_the_displacement_to_a_residual_that_shrinks_with_modes(factor):
    errors = []
    for n_modes in (2, 4, 8):
        beam = BeamParams(n_modes=n_modes)
        old, new = build_model(beam), build_model(dataclasses.replace(beam, tip_mass_kg=factor * beam.tip_mass_kg))
        x = _state(n_modes)
        y = map_state(old, new, x)
        size = n_modes + 1
        assert new.hub_row @ y[:size] == pytest.approx(old.hub_row @ x[:size], abs=1e-15)
        assert new.hub_row @ y[size:] == pytest.approx(old.hub_row @ x[size:], abs=1e-15)
        deflection = old.tip_row @ x[:size] - old.hub_row @ x[:size]  # tip minus hub angle [rad]
        errors.append(abs(new.tip_row @ y[:size] - old.tip_row @ x[:size]) / abs(deflection))
        assert not np.allclose(coordinate_map(old, new), np.eye(size))  # the shapes did change
    assert errors[0] > errors[1] > errors[2] and errors[2] < 1e-3


def test_models_of_different_mode_counts_cannot_be_mapped():
    with pytest.raises(ValueError, match="differ in modes"):
        coordinate_map(build_model(BeamParams(n_modes=2)), build_model(BeamParams(n_modes=3)))
