"""hil.core.law_controller: the learning rule's fixed-point law run directly equals the sampled-loop analysis."""

import numpy as np
import pytest

from firmware_model.interface import ControllerState
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.law_controller import FixedLawController, LawGains
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.core.tuning_table import tuned_entry
from hil.studies.closed_loop import ClosedLoop
from hil.studies.fixed_point import fixed_point_law, fixed_point_step, settling_time


def _plant(gauge_xi):
    beam = BeamParams(length_m=0.4, n_modes=4, modal_damping=0.005)
    return Plant(PlantConfig(beam=beam, gauge_xi=gauge_xi, integrator="zoh", encoder_counts_per_rev=2**24))


def test_the_tuned_extended_law_in_closed_loop_follows_its_linear_step_response():
    entry = tuned_entry(0.4)
    plant = _plant(entry.gauge_xi)
    config = controller_config_for(plant, **entry.controller_settings)
    law = fixed_point_law(config)
    assert law.alpha < 1.0 and law.kw != 0.0  # the blend and the strain-rate term are exercised
    linear = fixed_point_step(plant, config, 0.5, 10.0)
    controller = FixedLawController(config, LawGains(law.kp, law.kd, law.kw, law.alpha))
    trajectory = ClosedLoop(_plant(entry.gauge_xi), controller, parse_reference("step:0.5"), record_telemetry=False).run(10.0)
    tip = trajectory.array("tip_rad")
    assert linear.settling_time_s is not None
    assert settling_time(trajectory.array("time_s"), tip, 0.5) == pytest.approx(linear.settling_time_s, abs=3 * 0.008)
    assert np.max(np.abs(tip - linear.tip_rad)) < 0.005 * 0.5


def test_no_torque_outside_run_and_no_parameters():
    plant = _plant((0.05,))
    controller = FixedLawController(controller_config_for(plant), LawGains(1.0, 0.1, 0.0, 1.0))
    loop = ClosedLoop(plant, controller, parse_reference("step:0.5"))
    loop.step()  # INIT: never enabled
    assert loop.trajectory.torque_q15 == [0] and controller.safety.state == ControllerState.INIT
    with pytest.raises(ValueError, match="no run-time parameter 'q'"):
        controller.set_parameter("q", 1.0)
    assert controller.reset_weights() is False


def test_the_full_state_law_in_closed_loop_follows_its_linear_step_response():
    """``FullStateLawController`` on a plant whose sensors are ideal: the sampled-loop analysis's step (tau = -K
    x_hat on the observer) to within a few periods and half a percent of the step."""
    from hil.core.full_state import full_state_settings
    from hil.core.law_controller import FullStateLawController

    beam = BeamParams(length_m=0.8, n_modes=4, modal_damping=0.005)
    config_of_plant = PlantConfig(beam=beam, gauge_xi=(0.05,), integrator="zoh", encoder_counts_per_rev=2**24)
    plant = Plant(config_of_plant)
    config = controller_config_for(plant, **full_state_settings(plant, 2, 3.0, 1e-3, 0.1))
    linear = fixed_point_step(plant, config, 0.5, 8.0)
    controller = FullStateLawController(config, fixed_point_law(config).state_gain)
    loop = ClosedLoop(Plant(config_of_plant), controller, parse_reference("square:0.5:16"), record_telemetry=False)
    trajectory = loop.run(16.0)  # the step at 8 s starts from rest at 0.5 rad with the observer settled
    tip = trajectory.array("tip_rad")[1000:]
    down = 0.5 - tip  # the step down, as a step up from 0
    assert linear.settling_time_s is not None
    assert settling_time(np.arange(len(down)) * 0.008, down, 0.5) == pytest.approx(linear.settling_time_s, abs=3 * 0.008)
    assert np.max(np.abs(down - linear.tip_rad)) < 0.005 * 0.5
    with pytest.raises(ValueError, match="6 states"):
        FullStateLawController(config, (1.0, 2.0))


def test_the_full_state_law_follows_its_analysis_when_the_gauge_clips():
    """1.6 m, the tuned 3-mode law (w = 17.8, q = 0.3): its steps bend the beam past the gauge's ADC range, and
    with the encoder-only correction on those samples the loop still settles as the (rail-free) analysis says
    (the clipped strain read as a measurement had it settle in 3.4 s against 1.5 s)."""
    from hil.core.full_state import full_state_settings
    from hil.core.law_controller import FullStateLawController

    beam = BeamParams(length_m=1.6, n_modes=4, modal_damping=0.005)
    config_of_plant = PlantConfig(beam=beam, gauge_xi=(0.05,), integrator="zoh", encoder_counts_per_rev=2**24)
    plant = Plant(config_of_plant)
    config = controller_config_for(plant, **full_state_settings(plant, 3, 10**1.25, 1e-3, 0.3))
    linear = fixed_point_step(plant, config, 0.5, 20.0)
    controller = FullStateLawController(config, fixed_point_law(config).state_gain)
    loop = ClosedLoop(Plant(config_of_plant), controller, parse_reference("square:0.5:40"), record_telemetry=False)
    trajectory = loop.run(40.0)  # the step at 20 s starts from rest at 0.5 rad
    strain = np.array(trajectory.array("strain_adc"))[2500:]
    assert np.sum(np.abs(strain) >= 32767) > 50  # the gauge is at its rail for a good part of the transient
    down = 0.5 - trajectory.array("tip_rad")[2500:]
    assert linear.settling_time_s is not None and linear.settling_time_s < 1.6
    assert settling_time(np.arange(len(down)) * 0.008, down, 0.5) == pytest.approx(linear.settling_time_s, abs=0.1)
