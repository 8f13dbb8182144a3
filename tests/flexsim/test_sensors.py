"""Tests of flexsim.sensors: encoder floor quantisation, strain bridge/amplifier/ADC chain."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexsim.faults import Fault
from flexsim.sensors import HubEncoder, StrainGauge


@given(st.floats(min_value=-100.0, max_value=100.0, allow_nan=False))
def test_encoder_count_brackets_the_angle(angle_rad: float) -> None:
    encoder = HubEncoder()
    counts = encoder.read(angle_rad, 0.0)
    step = 2.0 * math.pi / 16384
    # floor: counts * step <= angle < (counts + 1) * step (1e-12 rad slack for the float product)
    assert counts * step <= angle_rad + 1e-12
    assert angle_rad < (counts + 1) * step + 1e-12


def test_encoder_signs_and_full_turns() -> None:
    encoder = HubEncoder(counts_per_rev=4096)
    assert encoder.read(0.0, 0.0) == 0
    assert encoder.read(-1e-9, 0.0) == -1
    assert encoder.read(1e-9, 0.0) == 0
    assert encoder.read(2.0 * math.pi * 3 + 1e-9, 0.0) == 3 * 4096
    assert encoder.read(-2.0 * math.pi * 3 + 1e-9, 0.0) == -3 * 4096


def test_encoder_dropout_and_stuck() -> None:
    encoder = HubEncoder(faults=[Fault("stuck", 0.01, 0.02), Fault("dropout", 0.02, 0.03)])
    angles = [0.1, 0.2, 0.3]
    out = [encoder.read(a, t) for a, t in zip(angles, (0.0, 0.01, 0.02))]
    assert out == [math.floor(0.1 * 16384 / (2 * math.pi)), out[0], None]


def test_default_gauge_scale_is_32768_counts_per_1000_microstrain() -> None:
    gauge = StrainGauge()
    volts_per_strain = 5.0 * 2.0 / 4.0 * 1000.0  # quarter bridge times amplifier gain
    lsb_v = 5.0 / 2**16
    assert gauge.counts_per_strain == pytest.approx(volts_per_strain / lsb_v, rel=1e-12)
    assert gauge.counts_per_strain * 1000e-6 == pytest.approx(32768.0, rel=1e-12)
    assert gauge.offset_counts == 0
    assert gauge.read(500e-6, 0.0) == 16384
    assert gauge.read(-250e-6, 0.0) == -8192


def test_gauge_saturates_at_both_ends() -> None:
    gauge = StrainGauge()
    assert gauge.read(1000e-6, 0.0) == 32767
    assert gauge.read(5e-3, 0.0) == 32767
    assert gauge.read(-1000e-6, 0.0) == -32768
    assert gauge.read(-5e-3, 0.0) == -32768
    biased = StrainGauge(faults=[Fault("bias", 0.0, 1.0, 1000.0)])
    assert biased.read(990e-6, 0.5) == 32767


def test_ideal_gauge_is_within_half_a_count_of_the_line() -> None:
    gauge = StrainGauge(amplifier_offset_v=0.01, adc_bits=12)
    strains = np.random.default_rng(0).uniform(-900e-6, 900e-6, 500)
    readings = np.array([gauge.read(float(s), 0.0) for s in strains])
    line = gauge.counts_per_strain * strains + 0.01 / (5.0 / 2**12)
    assert np.max(np.abs(readings - line)) <= 0.5 + 1e-9
    assert gauge.offset_counts == round(0.01 / (5.0 / 2**12))


def test_realistic_gauge_noise_and_offset() -> None:
    gauge = StrainGauge.realistic(seed=3)
    assert gauge.offset_counts == round(0.05 / (5.0 / 2**16))  # 655
    readings = np.array([gauge.read(0.0, 0.0) for _ in range(4000)], dtype=float)
    noise_counts = 1e-6 * 1000.0 / (5.0 / 2**16)  # 13.1 counts
    assert readings.std() == pytest.approx(math.sqrt(noise_counts**2 + 1.0 / 12.0), rel=0.05)
    assert abs(readings.mean() - gauge.offset_counts) < 1.0  # std error 0.2 counts
    again = StrainGauge.realistic(seed=3)
    assert np.array_equal(readings, [again.read(0.0, 0.0) for _ in range(4000)])


def test_fault_does_not_shift_the_noise_stream() -> None:
    plain = StrainGauge.realistic(seed=5)
    faulty = StrainGauge.realistic(faults=[Fault("bias", 0.1, 0.2, 40.0)], seed=5)
    times = np.arange(30) * 0.01
    a = np.array([plain.read(100e-6, float(t)) for t in times])
    b = np.array([faulty.read(100e-6, float(t)) for t in times])
    inside = (times >= 0.1) & (times < 0.2)
    assert np.array_equal(b[~inside], a[~inside])
    assert np.array_equal(b[inside], a[inside] + 40)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"gauge_factor": 0.0}, "gauge_factor"),
        ({"adc_bits": 7}, "adc_bits"),
        ({"adc_bits": 16.0}, "adc_bits"),
        ({"amplifier_offset_v": 3.0}, "amplifier_offset_v"),
        ({"noise_std_v": -1e-6}, "noise_std_v"),
        ({"excitation_v": float("nan")}, "excitation_v"),
        ({"gain_scale": 0.0}, "gain_scale"),
        ({"offset_drift_counts_s": 2e3}, "offset_drift_counts_s"),
    ],
)
def test_gauge_rejects_bad_parameters(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"StrainGauge.{field}"):
        StrainGauge(**kwargs)


def test_rejects_bad_readings() -> None:
    with pytest.raises(ValueError, match="HubEncoder.counts_per_rev"):
        HubEncoder(counts_per_rev=0)
    with pytest.raises(ValueError, match="HubEncoder.angle_rad"):
        HubEncoder().read(float("nan"), 0.0)
    with pytest.raises(ValueError, match="StrainGauge.strain"):
        StrainGauge().read(2.0, 0.0)


def test_drawn_noise_is_what_the_reads_would_add() -> None:
    reading, drawing = StrainGauge.realistic(seed=5), StrainGauge.realistic(seed=5)
    codes = [reading.read(0.0, 0.008 * k) for k in range(50)]
    noise_v = drawing.draw_noise_v(50)
    expected = np.floor((drawing.amplifier_gain * noise_v + drawing.amplifier_offset_v) / drawing.lsb_v + 0.5)
    assert codes == expected.astype(int).tolist()
    assert len(set(codes)) > 3
    assert not StrainGauge(seed=5).draw_noise_v(4).any()


def test_gain_error_scales_the_reading_but_not_the_nominal_slope() -> None:
    gauge = StrainGauge(gain_scale=1.02)
    assert gauge.counts_per_strain == StrainGauge().counts_per_strain
    assert gauge.read(500e-6, 0.0) == round(1.02 * 16384)
    assert gauge.read(-250e-6, 0.0) == round(-1.02 * 8192)


def test_offset_drifts_linearly_from_time_zero() -> None:
    gauge = StrainGauge(amplifier_offset_v=0.01, offset_drift_counts_s=0.5)
    start = gauge.offset_counts
    assert [gauge.read(0.0, t) for t in (0.0, 10.0, 60.0, 600.0)] == [start, start + 5, start + 30, start + 300]
    assert gauge.offset_counts == start


def test_realistic_gauge_takes_the_gain_error_and_drift() -> None:
    gauge = StrainGauge.realistic(gain_scale=0.99, offset_drift_counts_s=-0.1)
    assert (gauge.gain_scale, gauge.offset_drift_counts_s, gauge.noise_std_v) == (0.99, -0.1, 1e-6)
