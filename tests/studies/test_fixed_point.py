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
