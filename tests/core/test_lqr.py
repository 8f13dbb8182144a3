"""The full-state LQR yardstick: its gain against value iteration, its controller against the linear simulation."""

import numpy as np
import pytest

from flexsim.params import BeamParams
from hil.core.lqr import REGULARISATION, best_lqr_weight, lqr_gain, lqr_step
from hil.core.plant import Plant, PlantConfig
from hil.core.settings import SimSettings
from hil.studies.simulate import simulate


def _plant(length_m: float) -> Plant:
    return Plant(PlantConfig(beam=BeamParams(length_m=length_m, n_modes=2, modal_damping=0.005), integrator="zoh"))


def _tip(plant: Plant) -> np.ndarray:
    ss = plant.model.ss
    return ss.c[ss.output_index("tip_angle_rad")]


def test_gain_equals_value_iteration_of_the_riccati_recursion():
    plant = _plant(0.4)
    phi, gamma, tip = plant.integrator.phi, plant.integrator.gamma, _tip(plant)
    weight = 100.0
    q = weight * np.outer(tip, tip) + REGULARISATION * np.eye(len(tip))
    p = q.copy()
    for _ in range(200000):
        k = (gamma @ p @ phi) / (1.0 + gamma @ p @ gamma)
        p_next = q + phi.T @ p @ phi - np.outer(phi.T @ p @ gamma, k)
        if np.max(np.abs(p_next - p)) < 1e-12 * np.max(np.abs(p)):
            break
        p = p_next
    assert lqr_gain(phi, gamma, tip, weight) == pytest.approx(k, rel=1e-5, abs=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(phi - np.outer(gamma, k)))) < 1.0


def test_non_positive_tip_weight_is_refused():
    plant = _plant(0.4)
    with pytest.raises(ValueError, match="tip_weight"):
        lqr_gain(plant.integrator.phi, plant.integrator.gamma, _tip(plant), 0.0)


def test_lqr_controller_in_the_closed_loop_matches_the_linear_saturating_step():
    result = simulate(SimSettings(plant=_plant(0.8).config, controller="lqr", reference="step:0.5", duration_s=10.0))
    plant = result.plant
    gain = result.controller.gain  # the built controller's gain must be the best grid weight's
    best = best_lqr_weight(plant.integrator.phi, plant.integrator.gamma, _tip(plant), 2.0, 0.008)
    assert gain == pytest.approx(lqr_gain(plant.integrator.phi, plant.integrator.gamma, _tip(plant), best.tip_weight))
    assert result.metrics.settling_time_s == pytest.approx(best.settling_time_s, abs=0.024)
    assert result.metrics.peak_torque_nm <= 2.0
    assert best.peak_demand_nm > 2.0  # the best law uses the limit: saturation is part of the yardstick


def test_a_weaker_weight_settles_slower_than_the_chosen_one():
    plant = _plant(0.8)
    args = (plant.integrator.phi, plant.integrator.gamma, _tip(plant))
    weak = lqr_step(*args, 1.0, 2.0, 0.008)
    strong = lqr_step(*args, 1000.0, 2.0, 0.008)
    assert weak.settling_time_s is not None and strong.settling_time_s is not None
    assert strong.settling_time_s < weak.settling_time_s
