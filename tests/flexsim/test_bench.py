"""Tests of flexsim.bench: the realistic bench preset's numbers and its hub-side part."""

from __future__ import annotations

import pytest

from flexsim.bench import BenchPreset, realistic_bench
from flexsim.params import BeamParams


def test_realistic_bench_numbers() -> None:
    preset = realistic_bench()
    assert preset.coulomb_friction_nm == pytest.approx(0.06, rel=1e-15)
    assert preset.static_friction_nm == pytest.approx(1.3 * 0.06, rel=1e-15)
    assert (preset.stribeck_velocity_rad_s, preset.torque_constant_scale) == (0.05, 0.95)
    assert (preset.gauge_gain_scale, preset.gauge_offset_drift_counts_s) == (1.01, 0.05)
    assert realistic_bench(0.5).coulomb_friction_nm == pytest.approx(0.015, rel=1e-15)


def test_preset_beam_sets_only_the_friction() -> None:
    base = BeamParams(length_m=0.8, hub_friction_nms=0.01)
    beam = realistic_bench().beam(base)
    assert beam.has_dry_friction and (beam.length_m, beam.hub_friction_nms, beam.gear_ratio) == (0.8, 0.01, 1.0)
    assert (beam.coulomb_friction_nm, beam.static_friction_nm, beam.stribeck_velocity_rad_s) == (
        pytest.approx(0.06), pytest.approx(0.078), 0.05)


@pytest.mark.parametrize(
    ("field", "value"),
    [("static_friction_nm", 0.01), ("torque_constant_scale", 3.0), ("gauge_gain_scale", 0.0), ("stribeck_velocity_rad_s", -1.0)],
)
def test_preset_rejects_bad_values(field: str, value: float) -> None:
    values = vars(realistic_bench()) | {field: value}
    with pytest.raises(ValueError, match=f"BenchPreset.{field}"):
        BenchPreset(**values)
    with pytest.raises(ValueError, match="torque_limit_nm"):
        realistic_bench(0.0)
