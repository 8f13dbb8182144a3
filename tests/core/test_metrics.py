"""Metrics against closed-form step responses."""

import math

import numpy as np
import pytest

from hil.core.metrics import run_metrics, step_metrics

DT = 1e-4


def _time(duration_s: float) -> np.ndarray:
    return np.arange(0.0, duration_s, DT)


def test_first_order_rise_and_settling_match_closed_form():
    tau = 0.3
    t = _time(5.0)
    y = 0.5 * (1.0 - np.exp(-t / tau))
    m = step_metrics(t, y, 0.0, 0.5)
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=2 * DT)
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), abs=2 * DT)
    assert m.overshoot_pct == 0.0
    assert m.undershoot_pct == 0.0
    assert m.settled


def test_second_order_overshoot_matches_closed_form():
    zeta, wn = 0.3, 4.0
    wd = wn * math.sqrt(1 - zeta**2)
    t = _time(10.0)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = step_metrics(t, -2.0 * y, 0.0, -2.0)  # a negative step is scored the same way
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.overshoot_pct == pytest.approx(expected, rel=1e-3)


def test_nonminimum_phase_dip_is_the_undershoot():
    b = 3.0
    t = _time(12.0)
    z = 1 - (1 + b) * np.exp(-t) + b * np.exp(-2 * t)
    m = step_metrics(t, 0.2 + 0.4 * z, 0.2, 0.6)
    assert m.undershoot_pct == pytest.approx(100 * ((1 + b) ** 2 / (4 * b) - 1), rel=1e-4)


def test_unsettled_response_has_no_settling_time_and_does_not_converge():
    t = _time(4.0)
    y = 1 - np.cos(3 * t)  # undamped oscillation about the reference
    m = step_metrics(t, y, 0.0, 1.0)
    assert m.settling_time_s is None
    run = run_metrics(t, y, np.ones_like(t), np.zeros_like(t))
    assert not run.converged


def test_square_wave_run_splits_into_steps_and_converges():
    tau, half = 0.2, 5.0
    t = np.arange(0.0, 20.0, 0.008)
    ref = np.where((t % (2 * half)) < half, 0.5, 0.0)
    y = np.zeros_like(t)
    for i in range(1, len(t)):  # exact first-order lag of the piecewise-constant reference
        a = math.exp(-(t[i] - t[i - 1]) / tau)
        y[i] = a * y[i - 1] + (1 - a) * ref[i - 1]
    torque = np.gradient(y)
    run = run_metrics(t, y, ref, torque)
    assert [round(s.step_rad, 6) for s in run.steps] == [0.5, -0.5, 0.5, -0.5]
    assert run.converged
    assert run.peak_torque_nm == pytest.approx(np.max(np.abs(torque)))
    assert run.rms_error_rad == pytest.approx(np.sqrt(np.mean((ref - y) ** 2)))


def test_divergent_run_is_not_converged():
    t = np.arange(0.0, 10.0, 0.008)
    y = 0.5 * np.exp(t)  # grows without bound
    assert not run_metrics(t, y, np.full_like(t, 0.5), np.zeros_like(t)).converged


def test_bad_input_is_rejected():
    t = np.arange(0.0, 1.0, 0.008)
    with pytest.raises(ValueError, match="equal lengths"):
        run_metrics(t, t[:-1], t, t)
    with pytest.raises(ValueError, match="no step"):
        run_metrics(t, t, np.zeros_like(t), t)
    with pytest.raises(ValueError, match="non-zero"):
        step_metrics(t, t, 1.0, 1.0)
