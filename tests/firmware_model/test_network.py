"""The float network math: forward pass, Eq. 9 cost derivative, backprop vs finite differences."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from firmware_model.config import NETWORK_INPUTS, ControllerConfig
from firmware_model.network import (
    TanhNetwork,
    augmented_hidden,
    augmented_inputs,
    cost_derivative,
    cost_terms,
    weight_checksum,
    weight_norm,
)
from firmware_model.weights import Weights

LIMIT_NM = 0.7


def random_weights(seed: int, hidden_units: int = 8, scale: float = 0.6) -> Weights:
    rng = np.random.default_rng(seed)
    return Weights(
        rng.uniform(-scale, scale, (hidden_units, NETWORK_INPUTS + 1)),
        rng.uniform(-scale, scale, hidden_units + 1),
    )


def random_inputs(seed: int) -> np.ndarray:
    x_aug = augmented_inputs()
    x_aug[:NETWORK_INPUTS] = np.random.default_rng(seed).uniform(-1.0, 1.0, NETWORK_INPUTS)
    return x_aug


def reference_output(weights: Weights, x_aug: np.ndarray) -> float:
    """Independent forward pass written straight from docs/controller.md step 6."""
    hidden = np.tanh(weights.hidden[:, :NETWORK_INPUTS] @ x_aug[:NETWORK_INPUTS] + weights.hidden[:, NETWORK_INPUTS])
    return float(np.tanh(weights.output[:-1] @ hidden + weights.output[-1]))


def test_forward_matches_independent_formula() -> None:
    weights = random_weights(1)
    x_aug = random_inputs(2)
    h_aug = augmented_hidden(8)
    o = TanhNetwork(weights).forward(x_aug, h_aug)
    assert o == pytest.approx(reference_output(weights, x_aug), rel=1e-14, abs=1e-15)
    assert h_aug[-1] == 1.0
    assert np.allclose(h_aug[:-1], np.tanh(weights.hidden @ x_aug), rtol=1e-14, atol=1e-15)


def one_step_cost(config: ControllerConfig, weights: Weights, x_aug: np.ndarray, e_k: float, v_k: float, tau0: float) -> float:
    """J_k(w) through tau_{k-1}(w), linearised plant of Eq. 6-7 around the recorded tau0."""
    tau = LIMIT_NM * reference_output(weights, x_aug)
    e = e_k + config.c2b * (tau0 - tau)
    v = v_k + config.velocity_gain * config.c1b * (tau - tau0)
    return 0.5 * (config.q * e * e + config.r * tau * tau + config.s * v * v)


@pytest.mark.parametrize("velocity_weight", ["s", "2s/T"])
@pytest.mark.parametrize("seed", [3, 4])
def test_backprop_is_the_gradient_of_the_one_step_cost(velocity_weight: str, seed: int) -> None:
    config = ControllerConfig(
        q=0.7, r=1.3, s=0.4, c1b=0.8, c2b=-1.5, velocity_weight=velocity_weight, torque_limit_nm=LIMIT_NM, period_s=0.01
    )
    weights = random_weights(seed)
    x_aug = random_inputs(seed + 100)
    e_k, v_k = 0.35, -0.8
    network = TanhNetwork(weights)
    h_aug = augmented_hidden(8)
    o = network.forward(x_aug, h_aug)
    tau0 = LIMIT_NM * o
    network.gradient(x_aug, h_aug, o, cost_derivative(config, e_k, tau0, v_k), LIMIT_NM)
    analytic = np.concatenate([network.grad_hidden.ravel(), network.grad_output])

    step = 1e-6
    numeric = np.empty_like(analytic)
    flat_views = [weights.hidden.reshape(-1), weights.output]
    index = 0
    for view in flat_views:
        for j in range(view.size):
            saved = view[j]
            view[j] = saved + step
            j_plus = one_step_cost(config, weights, x_aug, e_k, v_k, tau0)
            view[j] = saved - step
            j_minus = one_step_cost(config, weights, x_aug, e_k, v_k, tau0)
            view[j] = saved
            numeric[index] = (j_plus - j_minus) / (2 * step)
            index += 1
    assert np.linalg.norm(analytic) > 1e-3  # a real, non-degenerate gradient
    assert np.linalg.norm(analytic - numeric) / np.linalg.norm(numeric) < 1e-6


def test_cost_derivative_velocity_weight_factor() -> None:
    base = dict(q=1.0, r=0.0, s=0.5, c1b=2.0, c2b=1.0, period_s=0.008)
    plain = cost_derivative(ControllerConfig(**base, velocity_weight="s"), 0.0, 0.0, 1.0)
    printed = cost_derivative(ControllerConfig(**base, velocity_weight="2s/T"), 0.0, 0.0, 1.0)
    assert plain == pytest.approx(0.5 * 2.0)
    assert printed == pytest.approx(2.0 / 0.008 * 0.5 * 2.0)


def test_cost_terms_are_eq4() -> None:
    config = ControllerConfig(q=2.0, r=3.0, s=5.0)
    assert cost_terms(config, 0.1, -0.2, 0.3) == pytest.approx((0.5 * 2 * 0.01, 0.5 * 3 * 0.04, 0.5 * 5 * 0.09))


def test_descend_subtracts_scaled_gradient() -> None:
    weights = random_weights(5)
    before = weights.copy()
    network = TanhNetwork(weights)
    x_aug, h_aug = random_inputs(6), augmented_hidden(8)
    o = network.forward(x_aug, h_aug)
    network.gradient(x_aug, h_aug, o, 0.9, LIMIT_NM)
    network.descend(0.25)
    assert np.allclose(weights.hidden, before.hidden - 0.25 * network.grad_hidden, rtol=0, atol=1e-15)
    assert np.allclose(weights.output, before.output - 0.25 * network.grad_output, rtol=0, atol=1e-15)
    assert not np.array_equal(weights.hidden, before.hidden)


def test_checksum_is_crc32_of_both_arrays_and_sees_one_ulp() -> None:
    weights = random_weights(7)
    expected = zlib.crc32(weights.hidden.tobytes() + weights.output.tobytes())
    assert weight_checksum(weights) == expected
    weights.output[3] = np.nextafter(weights.output[3], np.inf)
    assert weight_checksum(weights) != expected


def test_weight_norm() -> None:
    weights = random_weights(8)
    expected = np.sqrt(np.sum(weights.hidden**2) + np.sum(weights.output**2))
    assert weight_norm(weights) == pytest.approx(expected, rel=1e-14)
