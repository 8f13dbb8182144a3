"""The plant's stop executor and its truth records."""

import math

import pytest

from flexsim.stop_functions import StopFunction
from hil.core.plant import Plant, PlantConfig
from hil.nodes.safe_stop import MEAN_WINDOW_S, STANDSTILL_RAD_S, SafeStop, StopRecord, q15_of

PERIOD_S = 0.008


def _record(rates_rad_s, start_s=1.0):
    """A record fed the truth of a hub moving at ``rates_rad_s`` (one per period), integrated exactly."""
    record = StopRecord("watchdog", "SS2", start_s, rates_rad_s[0], 0.0, PERIOD_S)
    angle = 0.0
    for k, rate in enumerate(rates_rad_s):
        record.observe(start_s + k * PERIOD_S, angle, rate)
        angle += rate * PERIOD_S
    return record


def test_standstill_is_the_period_after_the_last_moving_sample():
    record = _record([0.5] * 50 + [0.002] * 200)
    assert record.standstill_s == pytest.approx(50 * PERIOD_S)
    window = round(MEAN_WINDOW_S / PERIOD_S)  # one moving period (0.004 rad) in the window is above 0.01 rad/s
    assert 0.5 * PERIOD_S > STANDSTILL_RAD_S * window * PERIOD_S > 0.002 * window * PERIOD_S
    assert record.settled_s == pytest.approx((50 + window) * PERIOD_S)  # the first window after the motion
    figures = record.as_dict()
    assert figures["drift_rad"] == pytest.approx(0.002 * PERIOD_S * (250 - (50 + window) - 1))  # settled samples - 1
    assert figures["stopping_angle_rad"] > 50 * 0.5 * PERIOD_S - 1e-12


def test_a_hub_still_moving_at_the_end_has_no_standstill():
    record = _record([0.5] * 30)
    assert record.standstill_s is None and record.settled_s is None and record.as_dict()["drift_rad"] is None


def test_a_ringing_hub_below_a_count_settles_though_its_rate_exceeds_the_threshold():
    """The undamped beam's second mode: 23 Hz, 0.02 rad/s of hub rate, 0.14 mrad of angle."""
    rates = [0.02 * math.cos(2 * math.pi * 23.3 * k * PERIOD_S) for k in range(300)]
    record = StopRecord("watchdog", "SS2", 0.0, 0.02, 0.0, PERIOD_S)
    for k, rate in enumerate(rates):
        record.observe(k * PERIOD_S, 0.02 / (2 * math.pi * 23.3) * math.sin(2 * math.pi * 23.3 * k * PERIOD_S), rate)
    assert record.standstill_s is None or record.standstill_s > 2.0  # crossing 0.01 rad/s to the end (2.4 s)
    assert record.settled_s == pytest.approx(round(MEAN_WINDOW_S / PERIOD_S) * PERIOD_S)  # the first full window


def test_an_unknown_cause_is_refused_and_an_sto_overrides_ss2():
    stop = SafeStop(Plant(PlantConfig()))
    sample = stop.plant.sample()
    with pytest.raises(ValueError, match="cause = 'typo' is not allowed"):
        stop.start("typo", StopFunction.SS2, sample)
    assert stop.start("watchdog", StopFunction.SS2, sample) and not stop.start("conflict", StopFunction.SS1, sample)
    assert stop.start("drive", StopFunction.STO, sample) and stop.records[-1].function == "SS2+STO"
    assert stop.summary()["stop_requests"] == {"watchdog": 1, "conflict": 1, "drive": 1}


@pytest.mark.parametrize(("torque_nm", "q15"), [(0.0, 0), (1.0, 16384), (-2.0, -32768), (2.0, 32767), (5.0, 32767)])
def test_q15_of_rounds_and_saturates(torque_nm, q15):
    assert q15_of(torque_nm, 2.0) == q15
