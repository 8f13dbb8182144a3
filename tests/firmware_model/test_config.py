"""ControllerConfig and FixedFormats validation: bad values name the field, value and range."""

from __future__ import annotations

import math

import pytest

from firmware_model.config import ControllerConfig, FixedFormats


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(q=-1.0), r"ControllerConfig\.q = -1\.0 is out of range; allowed 0\.0 <= q"),
        (dict(r=-0.1), r"ControllerConfig\.r = -0\.1"),
        (dict(s=-2.0), r"ControllerConfig\.s = -2\.0"),
        (dict(period_s=0.0), r"ControllerConfig\.period_s = 0\.0 is out of range; allowed 0\.0001 <= period_s <= 1\.0"),
        (dict(period_s=math.nan), r"period_s = nan is not a finite number"),
        (dict(velocity_estimator="kalman"), r"velocity_estimator = 'kalman' is not allowed; choose one of tustin, filtered, observer"),
        (dict(velocity_weight="s/T"), r"velocity_weight = 's/T' is not allowed; choose one of s, 2s/T"),
        (dict(tip_source="laser"), r"tip_source = 'laser' is not allowed; choose one of gauge, truth"),
        (dict(tip_gain_rad_per_count=(), strain_offset_counts=()), r"has 0 gauges; allowed 1\.\.4"),
        (dict(tip_gain_rad_per_count=(0.0,) * 5, strain_offset_counts=(0,) * 5), r"has 5 gauges"),
        (dict(tip_gain_rad_per_count=(0.0, 0.0)), r"strain_offset_counts has 1 entries; must equal"),
        (dict(velocity_filter_hz=62.6), r"velocity_filter_hz = 62\.6 is out of range"),
        (dict(sensor_timeout_s=0.001), r"sensor_timeout_s = 0\.001 is out of range; allowed 0\.008"),
        (dict(learning_rate=0.0), r"learning_rate = 0\.0"),
        (dict(hidden_units=0), r"hidden_units = 0"),
        (dict(torque_limit_nm=-0.5), r"torque_limit_nm = -0\.5"),
        (dict(q=True), r"q = True is not a finite number"),
    ],
)
def test_bad_values_raise_naming_field_value_and_range(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerConfig(**kwargs)


def test_defaults_are_valid_and_derived_values() -> None:
    config = ControllerConfig(period_s=0.01, encoder_counts_per_rev=4000)
    assert config.gauge_count == 1
    assert config.rad_per_count == pytest.approx(2 * math.pi / 4000)
    assert config.velocity_gain == 1.0
    assert ControllerConfig(period_s=0.01, velocity_weight="2s/T").velocity_gain == pytest.approx(200.0)


def test_fixed_formats_validation() -> None:
    with pytest.raises(ValueError, match="master_frac_bits = 10"):
        FixedFormats(weight_frac_bits=20, master_frac_bits=10)
    with pytest.raises(ValueError, match="activation_frac_bits = 16"):
        FixedFormats(activation_frac_bits=16)
