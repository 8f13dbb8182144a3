"""hil.core.observer_lqr: the Kalman-filter LQR's closed loop has the designed poles and its estimate converges."""

import numpy as np
import pytest

from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.controllers import build_controller, lqr_design_gain
from hil.core.observer_lqr import ObserverLqrController, observer_design
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.studies.closed_loop import ClosedLoop


def _plant(length_m=0.4, realistic=True):
    return Plant(PlantConfig(beam=BeamParams(length_m=length_m, n_modes=4, modal_damping=0.005), realistic_sensors=realistic))


@pytest.fixture(scope="module")
def design():
    plant = _plant()
    return observer_design(plant, lqr_design_gain(controller_config_for(plant), plant))


def test_the_closed_loop_eigenvalues_are_the_regulators_and_the_estimators(design):
    """Separation principle: the loop of plant + correct/predict + -K x_hat, built column by column from the
    controller's own functions, has eig(Phi - Gamma K) and eig((I - L C) Phi)."""
    n = design.phi.shape[0]

    def step(z):
        x, prior = z[:n], z[n:]
        posterior = design.correct(prior, design.c @ x)
        u = float(-design.gain @ posterior)
        return np.concatenate((design.phi @ x + design.gamma * u, design.predict(posterior, u)))

    loop = np.column_stack([step(e) for e in np.eye(2 * n)])
    regulator = np.linalg.eigvals(design.phi - np.outer(design.gamma, design.gain))
    estimator = np.linalg.eigvals((np.eye(n) - design.filter_gain @ design.c) @ design.phi)
    expected = np.sort_complex(np.concatenate((regulator, estimator)))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(loop)), expected, atol=1e-7)
    np.testing.assert_allclose(np.sort_complex(design.estimator_poles()), np.sort_complex(estimator), atol=1e-12)
    assert np.max(np.abs(expected)) < 1.0


def test_the_estimate_converges_to_the_true_state_on_the_nominal_plant(design):
    plant = _plant()
    config = controller_config_for(plant)
    controller = ObserverLqrController(config, design, tuple(g.counts_per_strain for g in plant.gauges),
                                       tuple((g.code_min, g.code_max) for g in plant.gauges))
    controller.prior[0] = 0.1  # start 0.1 rad off, and with a deflection that is not there
    controller.prior[1] = 0.002
    loop = ClosedLoop(plant, controller, parse_reference("step:0.5"), record_telemetry=False)
    controller.enable()
    tip_row = plant.model.tip_row
    errors = []
    size = len(tip_row)
    for _ in range(500):  # 4 s; the posterior estimate is of the state at the sample instant
        sample = loop.step()
        errors.append(abs(tip_row @ (controller.estimate[:size] - sample.state[:size])))
    counts = plant.encoder.rad_per_count
    assert errors[0] > 0.05
    assert max(errors[100:150]) < 10 * counts  # the start-up error is gone after 1 s (estimator |z| <= 0.95) ...
    assert max(errors[-125:]) < 0.25 * counts  # ... and at rest the estimate is within a quarter of an encoder count


def test_sim_builds_it_by_name_and_it_settles_a_step():
    plant = _plant()
    controller = build_controller("observer-lqr", controller_config_for(plant), plant)
    assert isinstance(controller, ObserverLqrController)
    trajectory = ClosedLoop(plant, controller, parse_reference("step:0.5"), record_telemetry=False).run(4.0)
    tip = trajectory.array("tip_rad")
    assert np.all(np.abs(tip[-125:] - 0.5) < 0.02 * 0.5)


def test_a_gauge_at_its_adc_rail_is_left_out_and_the_encoder_alone_corrects(design):
    plant = _plant()
    gauge = plant.gauges[0]
    controller = ObserverLqrController(controller_config_for(plant), design, (gauge.counts_per_strain,),
                                       ((gauge.code_min, gauge.code_max),))
    from firmware_model.interface import Measurement

    prior = controller.prior.copy()
    railed = Measurement(encoder_counts=10, strain_adc=(gauge.code_max,), setpoint_counts=0)
    controller.step(railed)
    y = controller.measurement_vector(railed)
    np.testing.assert_array_equal(controller.estimate, design.correct(prior, y, gauges=False))
    assert controller.rail_samples == 1 and not np.allclose(controller.estimate, design.correct(prior, y))
    assert np.max(np.abs(design.estimator_poles(gauges=False))) < 1.0  # the encoder alone observes every mode
