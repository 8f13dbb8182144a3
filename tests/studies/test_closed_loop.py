"""In-process closed loop: determinism, consistency with open-loop integration, dropout timeout."""

import numpy as np
import pytest

from firmware_model.float_controller import FloatController
from firmware_model.interface import ControllerState
from flexsim.faults import Fault
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.core.trajectory import setpoint_counts
from hil.studies.closed_loop import ClosedLoop


def _loop(plant_config: PlantConfig, **settings) -> ClosedLoop:
    plant = Plant(plant_config)
    config = controller_config_for(plant, **settings)
    return ClosedLoop(plant, FloatController(config), parse_reference("square:0.5:4"))


def test_same_seed_gives_identical_trajectories():
    config = PlantConfig(beam=BeamParams(length_m=0.4), realistic_sensors=True, seed=3)
    first = _loop(config, learning_rate=0.03).run(4.0)
    second = _loop(config, learning_rate=0.03).run(4.0)
    assert first.torque_q15 == second.torque_q15
    assert first.tip_rad == second.tip_rad
    assert any(q != 0 for q in first.torque_q15)


def test_recorded_tip_matches_open_loop_integration_of_recorded_torques():
    loop = _loop(PlantConfig(beam=BeamParams(length_m=0.8)), learning_rate=0.03)
    trajectory = loop.run(3.0)
    ss = loop.plant.model.ss
    states = loop.plant.integrator.simulate(np.zeros(ss.n_states), trajectory.array("applied_torque_nm"))
    tip = states[:-1] @ ss.c[ss.output_index("tip_angle_rad")]
    np.testing.assert_allclose(trajectory.array("tip_rad"), tip, rtol=0, atol=1e-12)


def test_sensor_dropout_longer_than_timeout_faults_the_controller_and_zeroes_torque():
    dropout = (Fault("dropout", 1.0, 2.0),)
    loop = _loop(PlantConfig(encoder_faults=dropout), learning_rate=0.03, sensor_timeout_s=0.04)
    trajectory = loop.run(1.5)
    time_s = trajectory.array("time_s")
    states = np.array(trajectory.state)
    fault_after = time_s[np.argmax(states == ControllerState.FAULT)]
    last_sample_s = 0.992  # the last period that started before the dropout window
    assert fault_after == pytest.approx(last_sample_s + 0.04, abs=1e-9)
    assert np.all(np.array(trajectory.torque_q15)[time_s >= fault_after] == 0)
    assert np.all(states[time_s < 1.0] == ControllerState.RUN)


def test_setpoint_counts_round_to_nearest():
    assert setpoint_counts(0.5, 16384) == round(0.5 * 16384 / (2 * np.pi))
    assert setpoint_counts(-0.5, 16384) == -setpoint_counts(0.5, 16384)


def test_the_controller_steps_on_the_encoder_counts_minus_the_calibrations_zero():
    """The arm at rest away from the power-up zero (a rigid rotation), the calibration's zero = its count there: the
    controller sees 0 counts at rest, as the HIL controller node's measurement (counts - zero) is."""
    plant = Plant(PlantConfig())
    start_rad = 0.3
    plant.state[0] = start_rad
    zero = int(np.floor(start_rad / (2 * np.pi / plant.encoder.counts_per_rev)))
    seen = []

    class Recording(FloatController):
        def step(self, measurement):
            seen.append(measurement.encoder_counts)
            return super().step(measurement)

    config = controller_config_for(plant, learning_rate=0.03)
    ClosedLoop(plant, Recording(config), parse_reference("square:0.5:4"), encoder_zero_counts=zero).run(0.008)
    assert zero > 700 and seen == [0]
