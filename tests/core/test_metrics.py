"""Metrics against closed-form step responses; the settling verdict on synthetic runs that must pass or fail."""

import math

import numpy as np
import pytest

from hil.core.metrics import (
    CHATTER_FRACTION,
    DWELL_MIN_S,
    VerdictBasis,
    run_metrics,
    step_metrics,
    torque_high_pass,
)

DT = 1e-4
PERIOD_S = 0.008
STEP_RAD = 0.5
HALF_S = 10.0
BASIS = VerdictBasis(first_mode_hz=2.2, torque_limit_nm=2.0)


def _time(duration_s: float) -> np.ndarray:
    return np.arange(0.0, duration_s, DT)


def _second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), zeta < 1."""
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))


def _square_run(n_steps: int, response, torque=None, half_s: float = HALF_S, extra_s: float = 0.0):
    """A square-wave run of ``n_steps`` steps of ``STEP_RAD``; ``response(tau)`` is the unit response
    ``tau`` seconds after a step (a function of the time since the step and the step index)."""
    t = np.arange(0.0, n_steps * half_s + extra_s - 1e-9, PERIOD_S)
    index = np.minimum((t // half_s).astype(int), n_steps)
    ref = np.where(index % 2 == 0, STEP_RAD, 0.0)
    since = t - index * half_s
    before = np.where(index % 2 == 0, 0.0, STEP_RAD)
    y = before + (ref - before) * response(since, index)
    tau = np.zeros_like(t) if torque is None else torque(t, since)
    return t, y, ref, tau


def _clean(since, index):
    return _second_order(since, 0.7, 4.0)


def test_first_order_rise_and_settling_match_closed_form():
    tau = 0.3
    t = _time(5.0)
    y = 0.5 * (1.0 - np.exp(-t / tau))
    m = step_metrics(t, y, np.zeros_like(t), 0.0, 0.5, BASIS)
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=2 * DT)
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), abs=2 * DT)
    assert m.overshoot_pct == 0.0
    assert m.undershoot_pct == 0.0
    assert m.settled  # inside the band from 1.17 s; the dwell is the last 3 s


def test_second_order_overshoot_matches_closed_form():
    zeta, wn = 0.3, 4.0
    t = _time(10.0)
    m = step_metrics(t, -2.0 * _second_order(t, zeta, wn), np.zeros_like(t), 0.0, -2.0, BASIS)  # negative step
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.overshoot_pct == pytest.approx(expected, rel=1e-3)


def test_nonminimum_phase_dip_is_the_undershoot():
    b = 3.0
    t = _time(12.0)
    z = 1 - (1 + b) * np.exp(-t) + b * np.exp(-2 * t)
    m = step_metrics(t, 0.2 + 0.4 * z, np.zeros_like(t), 0.2, 0.6, BASIS)
    assert m.undershoot_pct == pytest.approx(100 * ((1 + b) ** 2 / (4 * b) - 1), rel=1e-4)


def test_clean_square_wave_converges_over_the_last_three_steps():
    t, y, ref, tau = _square_run(5, _clean, torque=lambda t, since: 0.8 * np.exp(-since))
    run = run_metrics(t, y, ref, tau, BASIS)
    assert [round(s.step_rad, 6) for s in run.steps] == [0.5, -0.5, 0.5, -0.5, 0.5]
    assert run.converged is True and run.verdict == "converged"
    assert run.verdict_steps == (3, 5)
    assert run.verdict_window_s == pytest.approx((20.0, 50.0 - PERIOD_S))
    assert run.horizon == "verdict over steps 3..5 of 5, t = 20..49.992 s (dwell 3 s): converged"
    assert all(s.settled and s.reason == "settled" for s in run.steps)
    assert run.peak_torque_nm == pytest.approx(0.8)
    assert run.rms_error_rad == pytest.approx(np.sqrt(np.mean((ref - y) ** 2)))


def test_sustained_oscillation_in_the_band_centre_fails():
    """±0.1 rad at 1.7 Hz about the setpoint: every sample's old verdict sample may land inside, the dwell never."""
    def response(since, index):
        return _second_order(since, 0.7, 4.0) + 0.1 / STEP_RAD * np.sin(2 * np.pi * 1.7 * since)

    run = run_metrics(*_square_run(5, response), BASIS)
    assert run.converged is False and run.verdict == "not converged"
    assert all(s.reason.startswith("left the 2 % band") for s in run.steps[-3:])
    assert run.steps[-1].dwell_peak_to_peak_rad == pytest.approx(0.2, rel=0.01)


def test_slow_drift_inside_the_band_fails_on_peak_to_peak():
    """A drift of 2.5 mrad/s from 7 s: at most 1.5 % of the step (inside the band) but 7.5 mrad p-p in the dwell."""
    drift_rad_s = 0.0025

    def response(since, index):
        return _second_order(since, 0.7, 4.0) + drift_rad_s / STEP_RAD * np.clip(since - 7.0, 0.0, None)

    run = run_metrics(*_square_run(5, response), BASIS)
    assert run.converged is False
    last = run.steps[-1]
    assert last.reason.startswith("peak-to-peak")
    assert last.dwell_peak_to_peak_rad == pytest.approx(drift_rad_s * (3.0 - PERIOD_S), rel=1e-3)


def test_torque_chatter_fails_and_a_slow_torque_does_not():
    """Tip clean in both; a ±0.3 N*m sample-to-sample torque chatter fails, a 0.5 N*m 0.5 Hz torque swing passes."""
    chatter = 0.3
    nyquist = _square_run(5, _clean, torque=lambda t, since: chatter * (-1.0) ** np.round(t / PERIOD_S))
    run = run_metrics(*nyquist, BASIS)
    assert run.converged is False
    assert all(s.reason.startswith("torque chatter") for s in run.steps[-3:])
    # a centred 13-sample average of an alternating sequence is ±a/13, so the residual is a (1 - 1/13)
    assert run.steps[-1].dwell_torque_hf_rms_nm == pytest.approx(chatter * (1 - 1 / 13), rel=0.01)
    assert run.chatter_limit_nm == pytest.approx(CHATTER_FRACTION * 2.0)
    slow = _square_run(5, _clean, torque=lambda t, since: 0.5 * np.sin(2 * np.pi * 0.5 * t))
    assert run_metrics(*slow, BASIS).converged is True


def test_forty_percent_overshoot_with_a_small_tail_fails():
    """Fig. 6-like: 40 % overshoot, decaying to a sustained 0.033 rad peak-to-peak oscillation."""
    zeta = -math.log(0.4) / math.sqrt(math.pi**2 + math.log(0.4) ** 2)  # 40 % overshoot

    def response(since, index):
        return _second_order(since, zeta, 6.0) + 0.0165 / STEP_RAD * np.sin(2 * np.pi * 2.2 * since)

    run = run_metrics(*_square_run(5, response), BASIS)
    assert run.overshoot_pct == pytest.approx(40.0 + 100 * 0.0165 / STEP_RAD, abs=3.5)
    assert run.converged is False
    assert run.steps[-1].dwell_peak_to_peak_rad == pytest.approx(0.033, rel=0.01)


def test_too_short_is_not_a_pass():
    run = run_metrics(*_square_run(2, _clean), BASIS)
    assert all(s.settled for s in run.steps)
    assert run.converged is None and run.verdict == "too short"
    assert run.verdict_steps is None and run.verdict_window_s is None
    assert "too short" in run.horizon and "2 complete step(s) of 2" in run.horizon


def test_a_single_step_reference_is_too_short():
    t = np.arange(0.0, 30.0, PERIOD_S)
    run = run_metrics(t, STEP_RAD * _second_order(t, 0.7, 4.0), np.full_like(t, STEP_RAD), np.zeros_like(t), BASIS)
    assert run.steps[0].settled and run.converged is None


def test_a_step_cut_short_by_the_run_end_is_listed_but_not_judged():
    """4 full steps then 1 s of a fifth, still in its transient: the verdict covers steps 2..4."""
    run = run_metrics(*_square_run(4, _clean, extra_s=1.0), BASIS)
    assert len(run.steps) == 5 and not run.steps[-1].complete and not run.steps[-1].settled
    assert run.converged is True and run.verdict_steps == (2, 4)
    assert run.settling_time_s == run.steps[3].settling_time_s  # the last complete step's figures


def test_the_dwell_grows_with_the_first_mode_period():
    """Settled from about 5 s into a 10 s step: enough for a 3 s dwell, not for 1.5 periods of a 0.2 Hz mode."""
    def response(since, index):
        return np.where(since < 5.0, 0.5, 1.0)

    run = _square_run(5, response)
    assert run_metrics(*run, BASIS).converged is True
    slow_mode = VerdictBasis(first_mode_hz=0.2, torque_limit_nm=2.0)
    assert slow_mode.dwell_s == pytest.approx(7.5)
    assert run_metrics(*run, slow_mode).converged is False
    assert BASIS.dwell_s == DWELL_MIN_S


def test_a_step_shorter_than_the_dwell_cannot_settle():
    run = run_metrics(*_square_run(5, _clean, half_s=2.0), BASIS)
    assert run.converged is False
    assert run.steps[-1].reason.startswith("step shorter than the 3 s dwell")


def test_divergent_run_is_diverged_even_when_short():
    t = np.arange(0.0, 10.0, PERIOD_S)
    run = run_metrics(t, 0.5 * np.exp(t), np.full_like(t, 0.5), np.zeros_like(t), BASIS)
    assert run.converged is False and run.verdict == "diverged"


def test_high_pass_removes_a_ramp_and_keeps_nyquist():
    t = np.arange(0.0, 2.0, PERIOD_S)
    ramp = 0.3 + 0.7 * t
    assert np.max(np.abs(torque_high_pass(t, ramp)[10:-10])) < 1e-12  # a centred mean of a ramp is the ramp
    alternating = (-1.0) ** np.arange(len(t))
    assert np.max(np.abs(torque_high_pass(t, alternating)[10:-10])) == pytest.approx(1 - 1 / 13)


def test_bad_input_is_rejected():
    t = np.arange(0.0, 1.0, 0.008)
    with pytest.raises(ValueError, match="equal lengths"):
        run_metrics(t, t[:-1], t, t, BASIS)
    with pytest.raises(ValueError, match="no step"):
        run_metrics(t, t, np.zeros_like(t), t, BASIS)
    with pytest.raises(ValueError, match="non-zero"):
        step_metrics(t, t, t, 1.0, 1.0, BASIS)
    with pytest.raises(ValueError, match=r"VerdictBasis.first_mode_hz = 0 .*first_mode_hz > 0"):
        VerdictBasis(0, 2.0)
    with pytest.raises(ValueError, match="torque_limit_nm"):
        VerdictBasis(1.0, float("nan"))


def test_a_step_the_controller_did_not_drive_is_not_scored():
    from firmware_model.interface import ControllerState

    t = np.arange(0.0, 40.0, 0.008)
    ref = np.where((t // 10.0) % 2 == 0, 0.5, 0.0)
    tip = np.where(t < 10.0, 0.5 * (1 - np.exp(-t / 0.3)), 0.0)  # from 10 s on the arm rests at 0: the 0.5 -> 0 steps
    basis = VerdictBasis(2.2, 2.0)
    unknown = run_metrics(t, tip, ref, np.zeros_like(t), basis)
    assert unknown.steps[1].settled and unknown.steps[1].settling_time_s == 0.0  # what main printed: "settling 0.0 s"
    state = np.where(t < 10.0, ControllerState.RUN, ControllerState.FAULT)
    scored = run_metrics(t, tip, ref, np.zeros_like(t), basis, state)
    first, *faulted = scored.steps
    assert not first.reason.startswith("not scored") and first.settling_time_s is not None  # driven: scored
    for step in faulted:
        assert not step.settled and step.settling_time_s is None and step.overshoot_pct is None
        assert step.reason == "not scored: the controller was in FAULT, not RUN, for 10 s of this step"
    data = scored.as_dict()
    assert data["settling_time_s"] is None and data["settling_time_s_reason"] == faulted[-1].reason
    assert data["steps"][3]["overshoot_pct_reason"] == faulted[-1].reason
    assert scored.verdict == "not converged"


def test_an_absent_figure_of_a_scored_step_says_why():
    t = np.arange(0.0, 10.0, 0.008)
    data = run_metrics(t, np.zeros_like(t), np.full_like(t, 0.5), np.zeros_like(t), VerdictBasis(2.2, 2.0)).as_dict()
    assert data["settling_time_s"] is None and data["rise_time_s"] is None
    assert data["settling_time_s_reason"] == "the tip is outside the 2 % band at the end of the step"
    assert data["rise_time_s_reason"] == "the tip never reached 90 % of the step"
    assert "overshoot_pct_reason" not in data
