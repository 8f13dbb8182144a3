"""The full-state cost's observer and cost terms: float against an independent recursion, fixed against float."""

import numpy as np
import pytest

from firmware_model.c_params import config_from_dict, config_to_dict
from firmware_model.config import ENVELOPE_OFF, ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Measurement
from firmware_model.observer import (
    FixedObserverParams,
    FixedStateObserver,
    StateObserver,
    encoder_observer_matrices,
    full_state_derivative,
    observer_matrices,
    strain_at_rail,
)


def _config(**overrides) -> ControllerConfig:
    """A 4-state, 1-gauge full-state configuration with made-up but stable matrices."""
    t = 0.008
    a = ((1.0, 0.0, t, 0.0), (0.0, 0.99, 0.0, t), (0.0, 0.0, 1.0, 0.0), (0.0, -0.5, 0.0, 0.98))
    settings = dict(
        cost="full-state", tip_gain_rad_per_count=(1e-5,), strain_offset_counts=(10,),
        state_observer_a=a, state_observer_b=(3e-5, -3e-5, 8e-3, -8e-3),
        state_observer_c=((1.0, 0.1, 0.0, 0.0), (0.0, 400.0, 0.0, 0.0)),
        state_observer_l=((0.3, 1e-5), (0.01, 1e-3), (5.0, 1e-4), (-1.0, 0.05)),
        state_observer_l_encoder=(0.35, 0.02, 6.0, -1.5),
        state_weights=(2e4, 1e3, 50.0, -10.0), state_scales=(1.0, 0.05, 5.0, 0.5),
    )
    return ControllerConfig(**(settings | overrides))


def test_observer_is_the_current_estimate_recursion_on_the_reference_relative_state():
    config = _config()
    a, b = np.array(config.state_observer_a), np.array(config.state_observer_b)
    c, gain = np.array(config.state_observer_c), np.array(config.state_observer_l)
    observer = StateObserver(config)
    x_hat = np.zeros(4)  # independent: the absolute estimate, z = x_hat - r e_0
    rng = np.random.default_rng(1)
    desired = 0.0
    for k in range(40):
        desired = 0.5 if k >= 10 else 0.0
        y_abs = rng.normal(size=2) * (0.1, 20.0) + (desired, 0.0)
        tau = float(rng.normal())
        prior = a @ x_hat + b * tau
        x_hat = prior + gain @ (y_abs - c @ prior)
        z = observer.update(desired, y_abs - (desired, 0.0), tau)
        assert z == pytest.approx(x_hat - desired * np.eye(4)[0], abs=1e-12)
    assert full_state_derivative(config, z, 0.3) == pytest.approx(config.r * 0.3 + np.sum(
        np.array(config.state_weights) * b * z), rel=1e-12)
    f, g, _ = observer_matrices(config)
    assert f == pytest.approx((np.eye(4) - gain @ c) @ a) and g == pytest.approx((np.eye(4) - gain @ c) @ b)


def test_learning_signal_at_a_reference_step_is_taken_against_the_previous_reference():
    """The sample where r jumps: dJ/dtau is that of the absolute estimate minus the old r (the torque of the
    step before was computed for it), so the jump W_0 b_0 dr is not in it; elsewhere the shift is 0."""
    config = _config()
    a, b = np.array(config.state_observer_a), np.array(config.state_observer_b)
    c, gain = np.array(config.state_observer_c), np.array(config.state_observer_l)
    observer = StateObserver(config)
    x_hat = np.zeros(4)
    weights_b = np.array(config.state_weights) * b
    rng = np.random.default_rng(2)
    previous = 0.0
    for k in range(20):
        desired = 0.5 if k >= 10 else 0.0
        y_abs = rng.normal(size=2) * (0.1, 20.0) + (desired, 0.0)
        prior = a @ x_hat + b * 0.2
        x_hat = prior + gain @ (y_abs - c @ prior)
        z = observer.update(desired, y_abs - (desired, 0.0), 0.2)
        expected = config.r * 0.2 + weights_b @ (x_hat - previous * np.eye(4)[0])
        assert observer.shift_rad == (0.5 if k == 10 else 0.0)
        assert full_state_derivative(config, z, 0.2, observer.shift_rad) == pytest.approx(expected, rel=1e-12)
        previous = desired


@pytest.mark.parametrize(("field", "value", "match"), [
    ("state_weights", (1.0,), "2..8"),
    ("state_observer_a", ((1.0, 0.0), (0.0, 1.0)), "state_observer_a must be 4 x 4"),
    ("state_scales", (1.0, 0.0, 1.0, 1.0), "state_scales"),
    ("state_observer_c", ((0.5, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)), "rigid angle"),
    ("state_observer_l_encoder", (0.3, 0.0), "state_observer_l_encoder has 2 entries"),
])
def test_bad_full_state_configuration_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        _config(**{field: value})


def test_a_gauge_at_its_rail_is_corrected_with_the_encoder_alone():
    """On a rail sample the update is the encoder-only filter's recursion (independent: hub row and l_e), whatever
    the strain reads; otherwise the full one. Fixed point follows the float on both kinds of sample."""
    config = _config()
    a, b = np.array(config.state_observer_a), np.array(config.state_observer_b)
    c, gain = np.array(config.state_observer_c), np.array(config.state_observer_l)
    l_e = np.array(config.state_observer_l_encoder)
    observer = StateObserver(config)
    fixed = FixedStateObserver(FixedObserverParams.from_config(config))
    s = config.formats.signal_frac_bits
    x_hat = np.zeros(4)
    rng = np.random.default_rng(3)
    for k in range(60):
        rail = k % 3 == 1
        y = np.array([round(rng.normal() * 0.05 * 2**s) / 2**s, round(rng.normal() * 20.0)])  # exact in fixed point
        tau = round(rng.normal() * 0.5 * 2**s) / 2**s
        prior = a @ x_hat + b * tau
        x_hat = prior + (l_e * (y[0] - c[0] @ prior) if rail else gain @ (y - c @ prior))
        z = observer.update(0.0, y, tau, rail)
        assert z == pytest.approx(x_hat, abs=1e-12)
        fixed.update(0, round(y[0] * 2**s), [round(y[1])], round(tau * 2**s), None, rail)
        assert np.max(np.abs(np.array(fixed.z_qs) / 2**s - z)) <= 1e-4  # each product rounded: ~1e-5 here
    f_e, g_e, _ = encoder_observer_matrices(config)
    assert f_e == pytest.approx((np.eye(4) - np.outer(l_e, c[0])) @ a) and g_e == pytest.approx((np.eye(4) - np.outer(l_e, c[0])) @ b)
    assert strain_at_rail((-32768,)) and strain_at_rail((5, 32767)) and not strain_at_rail((-32767, 32766))


def test_config_round_trips_through_its_dict():
    config = _config()
    assert config_from_dict(config_to_dict(config)) == config


def _drive(controller, steps: int = 1500) -> list[float]:
    """Drive with a plausible signal: hub following a filtered square wave, strain from it; torques out."""
    torques = []
    hub = 0.0
    for k in range(steps):
        desired = 0.3 if (k // 400) % 2 else -0.2
        hub += 0.02 * (desired - hub)
        m = Measurement(encoder_counts=round(hub / controller.config.rad_per_count),
                        setpoint_counts=round(desired / controller.config.rad_per_count),
                        strain_adc=(10 + round(300 * np.sin(0.05 * k)),))
        torques.append(controller.step(m).torque_q15)
    return torques


def test_fixed_point_controller_follows_the_float_one():
    config = _config(**ENVELOPE_OFF)
    float_c, fixed_c = FloatController(config), FixedController(config)
    for c in (float_c, fixed_c):
        c.enable()
    a, b = np.array(_drive(float_c)), np.array(_drive(fixed_c))
    assert np.max(np.abs(a - b)) <= 0.01 * 32768
    assert np.max(np.abs(fixed_c.observer.z_qs[0] / 2**20 - float_c.observer.z[0])) < 1e-4
    assert fixed_c.observer.shift_qs == 0 and float_c.observer.shift_rad == 0.0  # the last step kept r
    assert np.std(a) > 100  # the drive moves the command (the comparison is not between two zeros)

