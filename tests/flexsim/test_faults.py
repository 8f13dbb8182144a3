"""Tests of flexsim.faults: windows, stuck/dropout/bias/noise on codes, actuator saturation limit."""

from __future__ import annotations

import numpy as np
import pytest

from flexsim.faults import ActuatorFaults, Fault, SensorFaults


def run(faults: SensorFaults, codes: list[int], dt_s: float = 0.01) -> list[int | None]:
    """Apply ``faults`` to ``codes`` sampled every ``dt_s``."""
    return [faults.apply(code, k * dt_s) for k, code in enumerate(codes)]


def test_window_is_half_open() -> None:
    fault = Fault("bias", 0.1, 0.2, 3.0)
    assert [fault.active(t) for t in (0.0999, 0.1, 0.1999, 0.2)] == [False, True, True, False]


def test_stuck_holds_last_good_code_then_recovers() -> None:
    out = run(SensorFaults([Fault("stuck", 0.025, 0.055)]), [10, 11, 12, 13, 14, 15, 16, 17])
    assert out == [10, 11, 12, 12, 12, 12, 16, 17]


def test_dropout_returns_none_and_wins_over_bias() -> None:
    faults = SensorFaults([Fault("dropout", 0.015, 0.035), Fault("bias", 0.0, 1.0, 5.0)])
    assert run(faults, [0, 1, 2, 3, 4]) == [5, 6, None, None, 9]


def test_bias_rounds_to_whole_counts() -> None:
    assert run(SensorFaults([Fault("bias", 0.0, 1.0, -2.6)]), [100, 100]) == [97, 97]


def test_noise_burst_statistics_and_determinism() -> None:
    codes = [0] * 4000
    burst = [Fault("noise_burst", 0.0, 100.0, 20.0)]
    first = np.array(run(SensorFaults(burst, seed=7), codes), dtype=float)
    assert np.array_equal(first, run(SensorFaults(burst, seed=7), codes))
    assert not np.array_equal(first, run(SensorFaults(burst, seed=8), codes))
    # mean of 4000 samples: std error 20/sqrt(4000) = 0.32 counts; rounding adds 1/12 count^2 of variance
    assert abs(first.mean()) < 1.5
    assert np.sqrt(20.0**2 + 1.0 / 12.0) == pytest.approx(first.std(), rel=0.05)


def test_actuator_saturation_takes_smallest_active_limit() -> None:
    faults = ActuatorFaults([Fault("saturation", 1.0, 2.0, 0.2), Fault("saturation", 1.5, 3.0, 0.1)])
    assert [faults.torque_limit_nm(t, 0.5) for t in (0.5, 1.2, 1.7, 2.5, 3.0)] == [0.5, 0.2, 0.1, 0.1, 0.5]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "glitch", "start_s": 0.0, "end_s": 1.0}, "kind"),
        ({"kind": "bias", "start_s": 1.0, "end_s": 1.0}, "end_s"),
        ({"kind": "bias", "start_s": -1.0, "end_s": 1.0}, "end_s"),
        ({"kind": "noise_burst", "start_s": 0.0, "end_s": 1.0, "magnitude": -1.0}, "magnitude"),
        ({"kind": "saturation", "start_s": 0.0, "end_s": 1.0, "magnitude": -0.1}, "magnitude"),
        ({"kind": "bias", "start_s": 0.0, "end_s": float("inf")}, "end_s"),
    ],
)
def test_rejects_bad_fault(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"Fault.{field}"):
        Fault(**kwargs)


def test_rejects_kinds_in_the_wrong_place() -> None:
    with pytest.raises(ValueError, match="saturation"):
        SensorFaults([Fault("saturation", 0.0, 1.0, 0.1)])
    with pytest.raises(ValueError, match="stuck"):
        ActuatorFaults([Fault("stuck", 0.0, 1.0)])
