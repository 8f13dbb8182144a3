"""Tests of flexsim.gauge: modal tip gains and the Fig. 9 one-/two-gauge prediction."""

from __future__ import annotations

import numpy as np
import pytest

from flexsim.gauge import gauge_prediction, pulse_torques_nm, tip_gains
from flexsim.integrate import ZohIntegrator
from flexsim.model import build_model
from flexsim.params import BeamParams


def relative_rms(length_m: float, gauge_xi: tuple[float, ...]) -> float:
    """RMS prediction error over RMS deflection for a 4-mode beam of ``length_m``."""
    run = gauge_prediction(BeamParams(length_m=length_m, n_modes=4), gauge_xi=gauge_xi)
    return run.rms_error_rad / run.deflection_rms_rad


def test_second_gauge_reduces_error_at_1_4_m() -> None:
    one = gauge_prediction(BeamParams(length_m=1.4, n_modes=4), gauge_xi=(0.05,))
    two = gauge_prediction(BeamParams(length_m=1.4, n_modes=4), gauge_xi=(0.05, 0.5))
    assert one.rms_error_rad / one.deflection_rms_rad > 0.3  # one gauge misses half the deflection
    assert two.rms_error_rad < 0.1 * one.rms_error_rad
    assert two.max_error_rad < 0.1 * one.max_error_rad


def test_short_beam_is_predicted_better_than_long_beam() -> None:
    short, long = relative_rms(0.4, (0.05,)), relative_rms(1.4, (0.05,))
    assert short < 0.05
    assert short < 0.2 * long


def test_single_mode_model_is_predicted_exactly_with_the_row_ratio() -> None:
    model = build_model(BeamParams(length_m=1.4, n_modes=1))
    hub = model.ss.c[model.ss.output_index("hub_angle_rad")]
    tip = model.ss.c[model.ss.output_index("tip_angle_rad")]
    strain = model.ss.c[model.ss.output_index("strain_0")]
    assert tip_gains(model) == pytest.approx([(tip[1] - hub[1]) / strain[1]], rel=1e-12)
    run = gauge_prediction(BeamParams(length_m=1.4, n_modes=1))
    assert run.max_error_rad <= 1e-12 * run.deflection_rms_rad


@pytest.mark.parametrize("length_m", [0.8, 1.4])
def test_modal_gains_are_near_the_least_squares_optimum_of_the_run(length_m: float) -> None:
    params = BeamParams(length_m=length_m, n_modes=4)
    run = gauge_prediction(params)
    ss = build_model(params).ss
    states = ZohIntegrator(ss, 0.001).simulate(np.zeros(ss.n_states), pulse_torques_nm(10.0, 0.001, 0.1, 0.1))
    outputs = states @ ss.c.T
    deflection = outputs[:, 1] - outputs[:, 0]
    np.testing.assert_allclose(outputs[:, 1], run.tip_true_rad, rtol=1e-12, atol=1e-15)
    strain = outputs[:, 2:]
    best, *_ = np.linalg.lstsq(strain, deflection, rcond=None)
    best_rms = np.sqrt(np.mean((deflection - strain @ best) ** 2))
    assert best_rms <= run.rms_error_rad <= 1.2 * best_rms


def test_pulse_pair_has_zero_net_impulse() -> None:
    torques = pulse_torques_nm(10.0, 0.001, 0.1, 0.1)
    assert len(torques) == 10000
    assert np.sum(torques > 0) == 100 and np.sum(torques < 0) == 100
    assert np.argmax(torques < 0) == 5000
    assert abs(np.sum(torques)) < 1e-12


def test_rejects_gauges_that_cannot_separate_modes() -> None:
    with pytest.raises(ValueError, match="only 1 flexible modes"):
        tip_gains(build_model(BeamParams(n_modes=1), gauge_xi=(0.05, 0.5)))
    with pytest.raises(ValueError, match="cannot distinguish"):
        tip_gains(build_model(BeamParams(n_modes=2), gauge_xi=(0.3, 0.3)))


@pytest.mark.parametrize("duration_s", [5.0, 1000.0])
def test_rejects_bad_duration(duration_s: float) -> None:
    with pytest.raises(ValueError, match="duration_s"):
        gauge_prediction(BeamParams(), duration_s=duration_s)
