"""The calibration estimator on synthetic records made from the model itself (known k, gain, offset, delay):
the least-squares ratios come back exactly without noise; dropped samples are placed by their period."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsim.calibration import (
    CalibrationRecord,
    DoubletPlan,
    ModelResponse,
    doublet_torques,
    estimate_calibration,
)
from flexsim.model import build_model
from flexsim.params import BeamParams

PERIOD_S = 0.008
COUNTS_PER_STRAIN = 32768.0 * 1e3  # 32.768 counts per microstrain
COUNTS_PER_REV = 2**24  # fine enough that the synthetic encoder is nearly exact


def _synthetic(k: float, gain: float, offset: float, delay: int, keep: np.ndarray | None = None) -> CalibrationRecord:
    """A record whose hub and strain are the model's response to ``k`` x the doublet delayed ``delay`` periods."""
    plan = DoubletPlan(pulse_nm=0.2)
    torques = doublet_torques(plan, PERIOD_S)
    response = ModelResponse(build_model(BeamParams()), PERIOD_S)
    shifted = np.concatenate((np.zeros(delay), torques[: len(torques) - delay]))
    hub, strain = response.outputs(k * shifted)
    encoder = np.floor(hub / (2 * math.pi / COUNTS_PER_REV)).astype(np.int64)
    adc = offset + gain * strain * COUNTS_PER_STRAIN
    rows = np.arange(len(torques)) if keep is None else keep
    return CalibrationRecord(torques[rows], encoder[rows], adc[rows], plan.rest_periods(PERIOD_S), PERIOD_S,
                             None if keep is None else rows)


@pytest.mark.parametrize("k, gain, delay", [(0.9, 1.1, 0), (-1.2, -0.8, 1), (1.0, 1.0, 2)])
def test_the_ratios_come_back_from_a_noise_free_record(k, gain, delay) -> None:
    record = _synthetic(k, gain, offset=655.0, delay=delay)
    found = estimate_calibration(record, ModelResponse(build_model(BeamParams()), PERIOD_S), COUNTS_PER_STRAIN,
                                 COUNTS_PER_REV)
    assert found.delay_periods == delay
    assert found.torque_sign == (1 if k > 0 else -1)
    assert found.torque_constant_scale == pytest.approx(abs(k), rel=1e-4)
    assert found.gauge_polarity == ((1,) if gain > 0 else (-1,))
    assert found.gauge_gain[0] == pytest.approx(abs(gain), rel=1e-4)
    assert found.gauge_offset_counts == (pytest.approx(655.0),) and found.encoder_zero_counts == 0


def test_dropped_samples_are_placed_in_their_periods() -> None:
    """Every 7th sample lost: the command of the row before holds over the gap, and the estimate is unchanged."""
    full = np.arange(len(doublet_torques(DoubletPlan(pulse_nm=0.2), PERIOD_S)))
    keep = full[(full % 7 != 3) | (full < 125)]
    record = _synthetic(0.9, 1.1, 0.0, 0, keep)
    held = record.held_torques()
    assert len(held) == full[-1] + 1 and np.array_equal(held[keep], record.torque_nm)
    lost = np.setdiff1d(full, keep)
    assert np.array_equal(held[lost], held[lost - 1])
    # no sample lost at a torque edge here, so the held torque is the one the synthetic plant saw
    assert np.array_equal(held, doublet_torques(DoubletPlan(pulse_nm=0.2), PERIOD_S))
    found = estimate_calibration(record, ModelResponse(build_model(BeamParams()), PERIOD_S), COUNTS_PER_STRAIN,
                                 COUNTS_PER_REV)
    assert found.torque_constant_scale == pytest.approx(0.9, rel=1e-4)
    assert found.gauge_gain[0] == pytest.approx(1.1, rel=1e-4)


def test_the_doublet_rests_pulses_both_ways_and_settles() -> None:
    torques = doublet_torques(DoubletPlan(pulse_nm=0.3, pulse_s=0.04, rest_s=0.08, settle_s=0.016), PERIOD_S)
    assert list(torques) == [0.0] * 10 + [0.3] * 5 + [-0.3] * 5 + [0.0] * 2
    with pytest.raises(ValueError, match="DoubletPlan.pulse_nm"):
        DoubletPlan(pulse_nm=0.0)
