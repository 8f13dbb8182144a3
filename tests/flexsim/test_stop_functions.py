"""DriveStop on the default beam: judged from the simulator's truth, the drive fed only its encoder."""

from __future__ import annotations

import numpy as np
import pytest

from flexsim.integrate import make_integrator
from flexsim.model import build_model
from flexsim.params import BeamParams
from flexsim.sensors import HubEncoder
from flexsim.stop_functions import DriveStop, StopFunction, StopSettings

PERIOD_S = 0.008
STANDSTILL_RAD_S = 0.01
FULL_SPEED_RAD_S = 2.0
STOP_BOUND_S = 1.5
"""Measured 1.49 s from 2 rad/s (docs/safety.md); the goal of 1 s is not met on the undamped beam."""


def simulate(function: StopFunction, hub_rate_rad_s: float, duration_s: float = 4.0,
             settings: StopSettings | None = None) -> dict[str, np.ndarray]:
    """The arm turning rigidly at ``hub_rate_rad_s``, a stop started after 5 periods; truth per period."""
    model = build_model(BeamParams())
    integrator = make_integrator("rk4", model.ss, PERIOD_S, 0.00025)
    encoder = HubEncoder(16384)
    size = model.ss.n_states // 2
    state = np.zeros(model.ss.n_states)
    state[size] = hub_rate_rad_s
    hub_row = model.hub_row

    def encoder_rad(time_s: float) -> float:
        return encoder.read(float(hub_row @ state[:size]), time_s) * encoder.rad_per_count

    stop = DriveStop(PERIOD_S, settings)
    for k in range(5):
        stop.observe(encoder_rad(k * PERIOD_S))
        state = integrator.step(state, 0.0)
    start_s = 5 * PERIOD_S
    stop.start(function, encoder_rad(start_s), start_s)
    rows = []
    for k in range(round(duration_s / PERIOD_S)):
        t = start_s + k * PERIOD_S
        torque = stop.torque_nm(encoder_rad(t), t)
        rows.append((t - start_s, float(hub_row @ state[:size]), float(hub_row @ state[size:]), torque))
        state = integrator.step(state, torque)
    trace = np.array(rows)
    return {"time_s": trace[:, 0], "hub_rad": trace[:, 1], "rate_rad_s": trace[:, 2], "torque_nm": trace[:, 3],
            "stop": stop}


def stopping_time_s(trace: dict[str, np.ndarray]) -> float:
    """Time from the start after which |hub rate| (truth) stays below 0.01 rad/s."""
    moving = np.nonzero(np.abs(trace["rate_rad_s"]) >= STANDSTILL_RAD_S)[0]
    assert moving.size == 0 or moving[-1] + 1 < len(trace["time_s"]), "the hub never came to standstill"
    return 0.0 if moving.size == 0 else float(trace["time_s"][moving[-1] + 1])


@pytest.mark.parametrize("rate_rad_s", [FULL_SPEED_RAD_S, 0.5, -0.25])
def test_ss2_stops_the_hub_within_the_bound_and_holds_it(rate_rad_s: float) -> None:
    trace = simulate(StopFunction.SS2, rate_rad_s)
    stop_s = stopping_time_s(trace)
    assert stop_s < STOP_BOUND_S
    assert np.abs(trace["torque_nm"]).max() <= StopSettings().torque_limit_nm
    after = trace["time_s"] >= stop_s
    hub = trace["hub_rad"][after]
    assert hub.max() - hub.min() < 0.003  # no drift over the remaining >2.5 s (8 encoder counts)
    # the ramp from the encoder's speed estimate brakes: the arm travels about v0^2 / 2a plus the shaper's delay
    travel = trace["hub_rad"][-1] - trace["hub_rad"][0]
    assert np.sign(travel) == np.sign(rate_rad_s)
    assert abs(travel) < abs(rate_rad_s) * (abs(rate_rad_s) / 2 / 8.0 + 0.5 / 2.2)


def test_ss2_reports_its_standstill_from_the_encoder_after_the_truth() -> None:
    trace = simulate(StopFunction.SS2, FULL_SPEED_RAD_S)
    stop = trace["stop"]
    assert stop.active and stop.at_standstill and stop.started_at_s == pytest.approx(5 * PERIOD_S)
    assert stop.start_velocity_rad_s == pytest.approx(FULL_SPEED_RAD_S, abs=0.02)
    assert stopping_time_s(trace) - 0.3 <= stop.standstill_at_s - stop.started_at_s <= STOP_BOUND_S + 0.3


def test_sto_is_a_coast() -> None:
    trace = simulate(StopFunction.STO, -0.25, duration_s=1.0)
    assert not trace["torque_nm"].any()
    assert trace["rate_rad_s"] == pytest.approx(-0.25, abs=1e-9)  # rigid motion, no torque, no friction


def test_ss1_ends_in_torque_off_and_the_ringing_beam_moves_the_hub() -> None:
    trace = simulate(StopFunction.SS1, 0.5)
    stop = trace["stop"]
    assert stop.torque_off
    off = trace["time_s"] > stop.standstill_at_s - stop.started_at_s
    assert not trace["torque_nm"][off].any()
    assert trace["torque_nm"][~off].any()
    hub = trace["hub_rad"][off]
    assert hub.max() - hub.min() > 0.005  # why the flexlink plant stops with SS2 on the frictionless beam


def test_an_sto_overrides_a_running_ss2_and_a_second_start_does_not_restart() -> None:
    stop = DriveStop(PERIOD_S)
    for k in range(5):
        stop.observe(k * 0.016)
    stop.start(StopFunction.SS2, 0.08, 0.04)
    stop.start(StopFunction.SS1, 0.5, 0.2)
    assert stop.function == StopFunction.SS2 and stop.started_at_s == 0.04
    assert stop.torque_nm(0.096, 0.048) != 0.0
    stop.start(StopFunction.STO, 0.1, 0.056)
    assert stop.torque_off and stop.torque_nm(0.11, 0.056) == 0.0
    stop.reset()
    assert not stop.active and stop.started_at_s is None


@pytest.mark.parametrize(("field", "value"), [("deceleration_rad_s2", 0.0), ("torque_limit_nm", -1.0),
                                              ("velocity_gain_nm_s_per_rad", float("nan")), ("standstill_window_s", 20.0),
                                              ("shaper_hz", -1.0)])
def test_settings_out_of_range_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"StopSettings.{field} = .* allowed"):
        StopSettings(**{field: value})


def test_none_is_not_a_stop() -> None:
    with pytest.raises(ValueError, match="function = NONE"):
        DriveStop(PERIOD_S).start(StopFunction.NONE, 0.0, 0.0)
