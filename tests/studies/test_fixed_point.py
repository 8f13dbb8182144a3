"""The fixed-point law's sampled closed loop against independent computations."""

import numpy as np
import pytest

from firmware_model.baseline import BaselineController, BaselineGains
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.studies.closed_loop import ClosedLoop
from hil.studies.fixed_point import (
    analyse_fixed_point,
    analyse_loop,
    fixed_point_law,
    fixed_point_radius,
    fixed_point_step,
    settling_time,
)
from hil.studies.paper_cases import PAPER_CASES

PERIOD_S = 0.008


def _plant(length_m: float, **beam) -> Plant:
    return Plant(PlantConfig(beam=BeamParams(length_m=length_m, **beam), integrator="zoh", encoder_counts_per_rev=2**24))


@pytest.mark.parametrize("case", PAPER_CASES, ids=lambda c: c.name)
def test_paper_cost_with_tustin_equals_the_original_derivation(case):
    beam = BeamParams(length_m=case.length_m, modal_damping=case.modal_damping, hub_friction_nms=case.hub_friction_nms)
    analysis = analyse_fixed_point(PlantConfig(beam=beam), {"q": case.q, "r": case.r, "s": case.s, "velocity_estimator": "tustin"})
    assert analysis.radius == pytest.approx(fixed_point_radius(case), abs=1e-9)
    assert all(abs(z + 1.0) > 1e-6 for z in analysis.eigenvalues)  # the estimator's own pole is left out


def _closed_loop_growth_rate(plant: Plant, config, kp: float, kd: float, seconds: tuple[float, float]) -> float:
    """Envelope growth rate [1/s] of the tip error with the firmware's fixed-gain law on the plant."""
    controller = BaselineController(config, BaselineGains(kp, kd, 0.0))
    trajectory = ClosedLoop(plant, controller, parse_reference("step:0.01"), record_telemetry=False).run(seconds[1] + 2.0)
    error = np.abs(trajectory.array("reference_rad") - trajectory.array("tip_rad"))
    time_s = trajectory.array("time_s")

    def envelope(t: float) -> float:
        return float(error[(time_s >= t - 1.0) & (time_s < t + 1.0)].max())

    return float(np.log(envelope(seconds[1]) / envelope(seconds[0])) / (seconds[1] - seconds[0]))


@pytest.mark.parametrize("estimator", ["tustin", "filtered"])
def test_growth_rate_of_a_time_domain_run_matches_the_dominant_eigenvalue(estimator):
    # Q = R = 1, S = 0.2 at 0.4 m undamped: the fixed point is unstable (max|z| ~ 1.002, issue 10).
    plant = _plant(0.4)
    config = controller_config_for(plant, q=1.0, r=1.0, s=0.2, velocity_estimator=estimator)
    analysis = analyse_loop(plant, config)
    predicted = np.log(analysis.radius) / PERIOD_S
    assert predicted > 0.1
    measured = _closed_loop_growth_rate(plant, config, 1.0, 0.2, (5.0, 15.0))
    assert measured == pytest.approx(predicted, rel=0.05)


def test_linear_step_response_matches_the_firmware_law_in_closed_loop():
    plant = _plant(0.4, modal_damping=0.005)
    config = controller_config_for(plant, q=0.5, r=1.0, s=0.15, velocity_estimator="filtered")
    linear = fixed_point_step(plant, config, 0.5, 10.0)
    controller = BaselineController(config, BaselineGains(0.5, 0.15, 0.0))
    trajectory = ClosedLoop(_plant(0.4, modal_damping=0.005), controller, parse_reference("step:0.5"),
                            record_telemetry=False).run(10.0)
    measured = settling_time(trajectory.array("time_s"), trajectory.array("tip_rad"), 0.5)
    assert linear.settling_time_s is not None
    assert measured == pytest.approx(linear.settling_time_s, abs=3 * PERIOD_S)
    assert np.max(np.abs(trajectory.array("tip_rad") - linear.tip_rad)) < 0.005 * 0.5


def test_modes_above_nyquist_are_reported_apart():
    plant = _plant(0.4, n_modes=4)
    analysis = analyse_loop(plant, controller_config_for(plant, q=0.3, r=1.0, s=0.1, velocity_estimator="filtered"))
    frequencies = plant.model.natural_frequencies_hz
    assert analysis.above_nyquist_hz == pytest.approx([f for f in frequencies if f > 0.5 / PERIOD_S], rel=1e-6)
    assert len(analysis.above_nyquist) == 2 * len(analysis.above_nyquist_hz)
    assert len(analysis.below_nyquist) + len(analysis.above_nyquist) == len(analysis.eigenvalues)
    assert analysis.radius == max(abs(z) for z in analysis.below_nyquist)


def test_no_fixed_point_without_torque_weight():
    plant = _plant(0.4)
    with pytest.raises(ValueError, match="needs R > 0"):
        fixed_point_law(controller_config_for(plant, r=0.0))


# -- the full-state cost -----------------------------------------------------------------------
def _full_state_plant(length_m: float, n_modes: int, realistic: bool = False) -> tuple[PlantConfig, Plant]:
    import dataclasses

    from hil.studies.tune import goal_beam

    beam = dataclasses.replace(goal_beam(length_m), n_modes=n_modes)
    config = PlantConfig(beam=beam, gauge_xi=(0.05,), integrator="zoh", realistic_sensors=realistic)
    return config, Plant(config)


def test_full_state_fixed_point_is_the_gain_it_was_built_from():
    from hil.core.full_state import design_gain, full_state_settings, reduced_model

    _, plant = _full_state_plant(1.2, 4)
    config = controller_config_for(plant, **full_state_settings(plant, 3, 30.0))
    assert fixed_point_law(config).state_gain == pytest.approx(tuple(design_gain(reduced_model(plant, 3), 30.0)), rel=1e-9)


def test_full_state_loop_on_the_assumed_plant_obeys_the_separation_principle():
    """Plant = the observer's model: closed-loop eigenvalues = eig(A - B K) and eig((I - L C) A)."""
    from firmware_model.observer import observer_matrices
    from hil.core.full_state import design_gain, full_state_settings, reduced_model

    _, plant = _full_state_plant(0.8, 2)
    config = controller_config_for(plant, **full_state_settings(plant, 2, 100.0))
    analysis = analyse_loop(plant, config)
    model = reduced_model(plant, 2)
    gain = design_gain(model, 100.0)
    f, _, _ = observer_matrices(config)
    expected = np.concatenate((np.linalg.eigvals(model.a - np.outer(model.b, gain)), np.linalg.eigvals(f)))
    assert np.sort_complex(np.array(analysis.eigenvalues)) == pytest.approx(np.sort_complex(expected), abs=1e-9)
    step = fixed_point_step(plant, config, 0.5, 10.0)
    assert step.settling_time_s is not None and step.tip_rad[-1] == pytest.approx(0.5, abs=1e-3)


def test_full_state_learning_converges_to_the_design_gain():
    """A 600-s learning run from random weights (float, realistic sensors) on the assumed plant: the learned
    law (least squares of the learned torque on the observer's states over the last 100 s, unsaturated
    samples) produces within 20 % (RMS over those samples) of the design gain's torque."""
    from hil.core.full_state import full_state_settings
    from hil.core.settings import SimSettings, prepare
    from hil.studies.tune import goal_reference

    plant_config, plant = _full_state_plant(0.8, 2, realistic=True)
    settings = full_state_settings(plant, 2, 10.0, 1e-3) | {"learning_rate": 0.05}
    parts = prepare(SimSettings(plant=plant_config, controller="float", controller_settings=settings,
                                reference=goal_reference(0.8), duration_s=600.0))
    states, torques = [], []

    def record(k: int, total: int) -> None:
        states.append(parts.controller.observer.z.copy())
        torques.append(parts.controller.torque_nm)

    ClosedLoop(parts.plant, parts.controller, parts.reference, record_telemetry=False).run(600.0, record)
    design = np.array(fixed_point_law(parts.config).state_gain)
    z, tau = np.array(states)[-12500:], np.array(torques)[-12500:]
    unsaturated = np.abs(z @ design) < 0.5 * parts.config.torque_limit_nm
    learned = -np.linalg.lstsq(z[unsaturated], tau[unsaturated], rcond=None)[0]
    difference = np.sqrt(np.mean((z[unsaturated] @ (learned - design)) ** 2))
    assert difference <= 0.2 * np.sqrt(np.mean((z[unsaturated] @ design) ** 2))
    assert unsaturated.mean() > 0.9
