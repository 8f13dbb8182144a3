"""Velocity estimators and sensor conversion against closed forms.

Tustin (paper Eq. 5) has transfer function (2/T)(z-1)/(z+1). On y = A cos(w t) sampled at T,
started at a turning point (so the x = y_0/T start is the steady state), it returns exactly
``(2/T) tan(wT/2) / w`` times the true derivative: zero phase error and a gain (warping)
error ``A |(2/T) tan(wT/2) - w|``, about ``A w^3 T^2 / 12`` for small wT (0.52 % of the
amplitude w A at 5 Hz and T = 8 ms; 9 % at 20 Hz).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.config import ControllerConfig
from firmware_model.estimators import (
    BackwardDifference,
    FilteredVelocity,
    SensorFrontEnd,
    TrackingObserver,
    TustinVelocity,
    make_velocity_estimator,
    observer_gains,
)
from firmware_model.interface import Measurement

T = 0.008


def run(estimator: object, samples: np.ndarray) -> np.ndarray:
    return np.array([estimator.update(float(y)) for y in samples])


@pytest.mark.parametrize("freq_hz", [1.0, 5.0, 20.0])
def test_tustin_on_a_cosine_is_the_warped_exact_derivative(freq_hz: float) -> None:
    amplitude, w = 0.3, 2 * math.pi * freq_hz
    t = np.arange(400) * T
    v = run(TustinVelocity(T), amplitude * np.cos(w * t))
    exact = -amplitude * w * np.sin(w * t)
    bound = amplitude * abs(2 / T * math.tan(w * T / 2) - w)
    assert np.max(np.abs(v - exact)) <= bound * (1 + 1e-9) + 1e-9
    assert np.max(np.abs(v - exact)) >= 0.9 * bound  # the bound is attained, not loose
    assert np.allclose(v, exact * (2 / T) * math.tan(w * T / 2) / w, rtol=0, atol=1e-9)


def test_tustin_warping_bound_is_second_order_in_the_period() -> None:
    amplitude, w = 1.0, 2 * math.pi * 1.0
    t = np.arange(300) * T
    error = np.max(np.abs(run(TustinVelocity(T), amplitude * np.cos(w * t)) + amplitude * w * np.sin(w * t)))
    assert error == pytest.approx(amplitude * w**3 * T**2 / 12, rel=0.01)


def test_tustin_started_off_a_turning_point_keeps_a_nyquist_ripple() -> None:
    """y = A sin(w t): x_0 = 0 misses the steady state by A tan(wT/2)/T, which never decays."""
    amplitude, w = 0.2, 2 * math.pi * 2.0
    k = np.arange(200)
    v = run(TustinVelocity(T), amplitude * np.sin(w * k * T))
    gain = 2 / T * math.tan(w * T / 2)
    expected = gain * amplitude * np.cos(w * k * T) - 2 * (-1.0) ** k * amplitude * math.tan(w * T / 2) / T
    assert np.allclose(v, expected, rtol=0, atol=1e-9)


def test_tustin_constant_gives_zero_and_reset_restarts() -> None:
    estimator = TustinVelocity(T)
    assert np.all(run(estimator, np.full(50, 1.234)) == 0.0)
    estimator.reset()
    assert estimator.state is None
    assert estimator.update(-4.0) == 0.0


def test_backward_difference() -> None:
    diff = BackwardDifference(T)
    assert diff.update(3.0) == 0.0
    assert diff.update(3.5) == pytest.approx(0.5 / T)
    diff.reset()
    assert diff.update(10.0) == 0.0


def test_filtered_on_a_ramp_is_its_closed_form() -> None:
    """y = c k T: v_0 = 0, v_k = c (1 - (1 - a)^k) for k >= 1, a = 1 - exp(-2 pi f_c T)."""
    cutoff_hz, slope = 7.0, 1.7
    k = np.arange(60)
    v = run(FilteredVelocity(T, cutoff_hz), slope * k * T)
    a = 1 - math.exp(-2 * math.pi * cutoff_hz * T)
    assert np.allclose(v, slope * (1 - (1 - a) ** k), rtol=0, atol=1e-12)


def test_filtered_sine_steady_state_matches_transfer_function() -> None:
    cutoff_hz, w = 10.0, 2 * math.pi * 3.0
    a = 1 - math.exp(-2 * math.pi * cutoff_hz * T)
    k = np.arange(600)
    v = run(FilteredVelocity(T, cutoff_hz), np.sin(w * k * T))
    z = np.exp(1j * w * T)
    response = a * (1 - 1 / z) / (T * (1 - (1 - a) / z))
    expected = np.imag(response * np.exp(1j * w * k * T))
    # transient (1 - a)^k is below 1e-12 after 300 samples
    assert np.allclose(v[300:], expected[300:], rtol=0, atol=1e-9)


def test_factory_follows_the_config() -> None:
    assert isinstance(make_velocity_estimator(ControllerConfig(velocity_estimator="tustin")), TustinVelocity)
    filtered = make_velocity_estimator(ControllerConfig(velocity_estimator="filtered", velocity_filter_hz=5.0))
    assert isinstance(filtered, FilteredVelocity)
    assert filtered.alpha == pytest.approx(1 - math.exp(-2 * math.pi * 5.0 * 0.008))


def two_gauge_config(**kwargs: object) -> ControllerConfig:
    return ControllerConfig(tip_gain_rad_per_count=(1e-4, -2e-4), strain_offset_counts=(100, -50), **kwargs)


def test_front_end_converts_per_docs() -> None:
    config = two_gauge_config(velocity_estimator="tustin")
    fe = SensorFrontEnd(config)
    fe.update(Measurement(encoder_counts=4096, strain_adc=(300, 150), setpoint_counts=8192))
    hub = 4096 * 2 * math.pi / 16384
    assert fe.hub_rad == pytest.approx(math.pi / 2)
    assert fe.strain_counts == [200.0, 200.0]
    assert fe.tip_rad == pytest.approx(hub + 1e-4 * 200 - 2e-4 * 200)
    assert fe.desired_rad == pytest.approx(math.pi)
    assert fe.e_tip_rad == pytest.approx(math.pi - fe.tip_rad)
    assert fe.v_hub_rad_s == 0.0 and fe.strain_rate_counts_s == 0.0
    fe.update(Measurement(encoder_counts=4100, strain_adc=(310, 150), setpoint_counts=8192))
    assert fe.strain_rate_counts_s == pytest.approx(10 / 0.008)
    # Tustin from x_0 = y_0/T: v_1 = -2 (-x_0 + 2 y_0/T) + 2 y_1/T = 2 (y_1 - y_0) / T
    assert fe.v_hub_rad_s == pytest.approx(2 * 4 * 2 * math.pi / 16384 / 0.008)


def test_front_end_truth_source_and_bad_measurements() -> None:
    fe = SensorFrontEnd(two_gauge_config(tip_source="truth"))
    fe.update(Measurement(0, (100, -50), 0, tip_truth_counts=-16384))
    assert fe.tip_rad == pytest.approx(-2 * math.pi)
    with pytest.raises(ValueError, match="tip_truth_counts"):
        fe.update(Measurement(0, (100, -50), 0))
    with pytest.raises(ValueError, match="strain_adc has 1 readings"):
        fe.update(Measurement(0, (100,), 0, tip_truth_counts=0))


# -- tracking observer --------------------------------------------------------------------------
@pytest.mark.parametrize("bandwidth_hz", [2.0, 20.0, 50.0])
def test_observer_gains_put_a_double_pole_at_exp_minus_w_t(bandwidth_hz: float) -> None:
    """The update matrix of (p, v) has trace 2r and determinant r**2: (z - r)**2, critically damped."""
    g1, g2 = observer_gains(T, bandwidth_hz)
    a = np.array([[1.0 - g1, T], [-g2 / T, 1.0]])
    r = math.exp(-2 * math.pi * bandwidth_hz * T)
    assert np.trace(a) == pytest.approx(2 * r, abs=1e-12)
    assert np.linalg.det(a) == pytest.approx(r * r, abs=1e-12)


@pytest.mark.parametrize("freq_hz", [0.5, 3.0, 15.0])
def test_observer_on_a_sinusoid_is_its_closed_form_transfer_function(freq_hz: float) -> None:
    """Steady state on y = sin(w k T): v = Im(H(e^{jwT}) e^{jwkT}), H(z) = (g2/T) z (z - 1) / (z - r)**2."""
    bandwidth_hz = 20.0
    w = 2 * math.pi * freq_hz
    k = np.arange(3000)
    v = run(TrackingObserver(T, bandwidth_hz), np.sin(w * k * T))
    _, g2 = observer_gains(T, bandwidth_hz)
    r = math.exp(-2 * math.pi * bandwidth_hz * T)
    z = np.exp(1j * w * T)
    h = g2 / T * z * (z - 1) / (z - r) ** 2
    expected = np.imag(h * np.exp(1j * w * k * T))
    assert np.allclose(v[2000:], expected[2000:], rtol=0, atol=1e-9 * abs(h))
    if freq_hz < 1.0:  # well inside the bandwidth: close to the true derivative
        assert abs(h) == pytest.approx(w, rel=0.01)


def test_observer_tracks_a_ramp_without_error_or_overshoot() -> None:
    """Type-2 loop: on y = u t the velocity converges to u exactly; critically damped, it never overshoots."""
    u = 1.7
    v = run(TrackingObserver(T, 20.0), 0.3 + u * np.arange(400) * T)
    assert abs(v[-1] - u) < 1e-9
    assert np.all(np.diff(v) >= -1e-12) and np.all(v <= u + 1e-9)


def test_observer_constant_angle_gives_zero_and_reset_restarts() -> None:
    obs = TrackingObserver(T, 20.0)
    assert all(obs.update(1.25) == 0.0 for _ in range(50))
    obs.update(2.0)
    obs.reset()
    assert obs.update(-3.0) == 0.0 and obs.position == -3.0


def test_observer_quantisation_noise_is_far_below_tustins() -> None:
    """A slow sinusoid through a 14-bit encoder: Tustin's pole at z = -1 turns every count step into a
    Nyquist ripple; the observer low-passes it. RMS error vs the true derivative after the start."""
    q = 2 * math.pi / 2**14
    k = np.arange(2500)
    y = 0.4 * np.sin(2 * math.pi * 0.5 * k * T)
    true = 0.4 * 2 * math.pi * 0.5 * np.cos(2 * math.pi * 0.5 * k * T)
    quantised = np.round(y / q) * q
    err_tustin = run(TustinVelocity(T), quantised)[250:] - true[250:]
    err_observer = run(TrackingObserver(T, 20.0), quantised)[250:] - true[250:]
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(err_observer) < 0.2 * rms(err_tustin)


def test_make_velocity_estimator_builds_the_observer_by_default() -> None:
    obs = make_velocity_estimator(ControllerConfig(velocity_observer_hz=12.0))
    assert isinstance(obs, TrackingObserver)
    assert obs.g1 == pytest.approx(observer_gains(ControllerConfig().period_s, 12.0)[0])
