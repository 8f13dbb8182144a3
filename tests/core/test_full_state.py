"""The full-state cost's design: reduced model, weights solved from a gain, learning fixed point."""

import dataclasses

import numpy as np
import pytest

from hil.core.full_state import (
    SCALE_MARGIN,
    design_gain,
    encoder_observer_gain,
    full_state_settings,
    input_scales,
    learned_gain,
    observer_gain,
    reduced_model,
    weights_for_gain,
)
from hil.core.lqr import lqr_gain
from hil.core.plant import Plant, PlantConfig
from hil.studies.tune import goal_beam


def _plant(length_m: float, n_modes: int = 4) -> Plant:
    beam = dataclasses.replace(goal_beam(length_m), n_modes=n_modes)
    return Plant(PlantConfig(beam=beam, gauge_xi=(0.05,), integrator="zoh"))


def test_reduced_model_with_every_mode_is_the_plant_model():
    """Kept modes = the model's: same eigenvalues, same torque -> tip and torque -> hub ZOH step responses."""
    plant = _plant(0.8, n_modes=2)
    model = reduced_model(plant, 2)
    assert np.sort_complex(np.linalg.eigvals(model.a)) == pytest.approx(
        np.sort_complex(np.linalg.eigvals(plant.integrator.phi)), abs=1e-9)
    ss = plant.model.ss
    x, z = np.zeros(ss.n_states), np.zeros(model.a.shape[0])
    for _ in range(50):  # unit torque for 50 periods
        x = plant.integrator.phi @ x + plant.integrator.gamma
        z = model.a @ z + model.b
        assert model.tip @ z == pytest.approx(ss.c[ss.output_index("tip_angle_rad")] @ x, rel=1e-9, abs=1e-15)
        assert model.c[0] @ z == pytest.approx(ss.c[ss.output_index("hub_angle_rad")] @ x, rel=1e-9, abs=1e-15)
    assert model.frequencies_hz == pytest.approx(tuple(plant.model.natural_frequencies_hz), rel=1e-9)


@pytest.mark.parametrize(("length_m", "modes"), [(0.4, 1), (0.8, 2), (2.0, 3)])
def test_weights_make_the_learning_fixed_point_the_chosen_gain(length_m, modes):
    model = reduced_model(_plant(length_m), modes)
    gain = lqr_gain(model.a, model.b, model.tip, 30.0)
    weights = weights_for_gain(model, gain, r=2.0)
    # independent: the fixed point of dJ/dtau = R tau + sum W_i b_i (A z + B tau) = 0 solved for tau
    g = weights * model.b
    rng = np.random.default_rng(0)
    for z in rng.normal(size=(5, model.a.shape[0])):
        tau = -(g @ model.a @ z) / (2.0 + g @ model.b)
        assert tau == pytest.approx(-gain @ z, rel=1e-9)
    assert learned_gain(model.a, model.b, weights, 2.0) == pytest.approx(gain, rel=1e-9)


def test_observer_gain_is_the_kalman_filter_with_a_stable_error_loop():
    plant = _plant(0.8)
    model = reduced_model(plant, 2)
    gain = observer_gain(model, 2 * np.pi / 16384)
    error = (np.eye(model.a.shape[0]) - gain @ model.c) @ model.a
    assert np.max(np.abs(np.linalg.eigvals(error))) < 1.0
    with pytest.raises(ValueError, match="torque_noise_nm"):
        observer_gain(model, 1e-3, 0.0)


def test_encoder_only_gain_is_the_filter_of_the_hub_row_alone():
    """Independent: the steady-state Kalman filter of (A, c_0) from its own Riccati equation (a fixed-point
    iteration of the prior covariance), and its error loop (I - l_e c_0) A stable."""
    from hil.core.full_state import STATE_NOISE, TORQUE_NOISE_NM

    plant = _plant(1.2)
    model = reduced_model(plant, 2)
    rad_per_count = 2 * np.pi / 16384
    gain = encoder_observer_gain(model, rad_per_count)
    a, c0 = model.a, model.c[:1]
    q = TORQUE_NOISE_NM**2 * np.outer(model.b, model.b) + STATE_NOISE * np.eye(a.shape[0])
    r = rad_per_count**2 / 12.0
    prior = np.eye(a.shape[0])
    for _ in range(200_000):
        post = prior - prior @ c0.T @ c0 @ prior / (c0 @ prior @ c0.T + r)
        prior_next = a @ post @ a.T + q
        if np.max(np.abs(prior_next - prior)) <= 1e-15 * np.max(np.abs(prior)):
            break
        prior = prior_next
    expected = (prior @ c0.T / (c0 @ prior @ c0.T + r))[:, 0]
    assert gain == pytest.approx(expected, rel=1e-5, abs=1e-9)
    error = (np.eye(a.shape[0]) - np.outer(gain, c0[0])) @ a
    assert np.max(np.abs(np.linalg.eigvals(error))) < 1.0
    settings = full_state_settings(plant, 2, 10.0)
    assert settings["state_observer_l_encoder"] == pytest.approx(tuple(gain), abs=0.0)


def test_settings_carry_a_valid_controller_config():
    from hil.core.configure import controller_config_for

    plant = _plant(0.8)
    config = controller_config_for(plant, **full_state_settings(plant, 2, 10.0))
    assert config.state_count == 6
    assert np.array(config.state_observer_a)[:, 0] == pytest.approx(np.eye(6)[:, 0], abs=0.0)
    assert design_gain(reduced_model(plant, 2), 10.0).shape == (6,)
    with pytest.raises(ValueError, match="flexible_modes"):
        reduced_model(plant, 4)


def test_a_given_feedback_gain_is_the_fixed_point_and_its_weights_solve_for_it():
    """``feedback_gain`` replaces the LQR's: the analysed fixed point is that gain (1e-9), the weights are
    ``weights_for_gain`` of it, the input scales come from its own step; a wrong length is refused."""
    from hil.core.configure import controller_config_for
    from hil.studies.fixed_point import fixed_point_law

    plant = _plant(1.2)
    model = reduced_model(plant, 2)
    gain = design_gain(model, 10.0, 0.1) * np.array([1.2, 0.7, 1.1, 0.9, 1.3, 0.8])
    settings = full_state_settings(plant, 2, 10.0, 1e-3, 0.1, feedback_gain=gain)
    config = controller_config_for(plant, **settings)
    assert np.array(fixed_point_law(config).state_gain) == pytest.approx(gain, rel=1e-9)
    assert settings["state_weights"] == pytest.approx(tuple(weights_for_gain(model, gain)), rel=1e-12)
    assert settings["state_scales"] == pytest.approx(tuple(input_scales(model, gain, plant.config.torque_limit_nm)), rel=1e-12)
    assert settings["state_weights"] != full_state_settings(plant, 2, 10.0, 1e-3, 0.1)["state_weights"]
    with pytest.raises(ValueError, match="feedback_gain"):
        full_state_settings(plant, 2, 10.0, feedback_gain=gain[:-1])


def test_a_given_filter_gain_is_the_observers_and_leaves_the_fixed_point_and_weights_alone():
    """``filter_gain`` replaces the Kalman gain L in the settings (and so the observer's F = (I - L C) A of
    ``firmware_model.observer``, recomputed here); the weights, the fixed point and the encoder-only gain are those of
    the same design without it (W is solved from K, A and B alone); a wrong shape is refused."""
    from firmware_model.observer import observer_matrices
    from hil.core.configure import controller_config_for
    from hil.studies.fixed_point import fixed_point_law

    plant = _plant(1.2)
    model = reduced_model(plant, 2)
    rad_per_count = 2.0 * np.pi / plant.encoder.counts_per_rev
    scaled = observer_gain(model, rad_per_count, 1e-3) * np.linspace(0.6, 1.4, model.a.shape[0])[:, None]
    plain = full_state_settings(plant, 2, 10.0, 1e-3, 0.1)
    settings = full_state_settings(plant, 2, 10.0, 1e-3, 0.1, filter_gain=scaled)
    assert np.array(settings["state_observer_l"]) == pytest.approx(scaled, rel=1e-15)
    assert settings["state_weights"] == plain["state_weights"]
    assert settings["state_observer_l_encoder"] == plain["state_observer_l_encoder"]
    config = controller_config_for(plant, **settings)
    f, _, _ = observer_matrices(config)
    assert f == pytest.approx((np.eye(model.a.shape[0]) - scaled @ model.c) @ model.a, rel=1e-12, abs=1e-15)
    assert fixed_point_law(config).state_gain == pytest.approx(
        fixed_point_law(controller_config_for(plant, **plain)).state_gain, rel=1e-12)
    with pytest.raises(ValueError, match="filter_gain"):
        full_state_settings(plant, 2, 10.0, filter_gain=scaled[:, :1])


def _damping(eigenvalues: np.ndarray, period_s: float) -> np.ndarray:
    s_plane = np.log(eigenvalues.astype(complex)) / period_s
    return -s_plane.real / np.abs(s_plane)


def test_the_rate_weight_damps_the_flexible_modes_and_zero_is_the_tip_only_lqr():
    model = reduced_model(_plant(1.2), 3)
    assert design_gain(model, 10.0, 0.0) == pytest.approx(lqr_gain(model.a, model.b, model.tip, 10.0), rel=1e-12)
    damping = {}
    for rate in (0.0, 1.0):
        poles = np.linalg.eigvals(model.a - np.outer(model.b, design_gain(model, 10.0, rate)))
        damping[rate] = np.min(_damping(poles[np.abs(poles.imag) > 1e-9], 0.008))  # the oscillatory poles
    assert damping[1.0] > 1.5 * damping[0.0]
    with pytest.raises(ValueError, match="rate_weight"):
        design_gain(model, 10.0, -1.0)


def test_input_scales_keep_the_design_step_inside_the_margin():
    """Independent: the saturated step of tau = -K z on the reduced model; every state's peak is 1 / SCALE_MARGIN
    of its scale, so no state input clips in the step it was taken from."""
    plant = _plant(1.2)
    model = reduced_model(plant, 3)
    gain = design_gain(model, 3.0, 0.1)
    scales = input_scales(model, gain, 2.0)
    z, peak = -0.5 * np.eye(6 + 2)[0], np.zeros(8)
    for _ in range(1250):
        peak = np.maximum(peak, np.abs(z))
        z = model.a @ z + model.b * np.clip(-gain @ z, -2.0, 2.0)
    assert peak / scales == pytest.approx(np.full(8, 1.0 / SCALE_MARGIN), rel=1e-6)
    settings = full_state_settings(plant, 3, 3.0, 1e-3, 0.1)
    assert settings["state_scales"] == pytest.approx(tuple(scales), rel=1e-12)
