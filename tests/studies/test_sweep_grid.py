"""Sweep axes: lists, ranges, TOML, grid and sample, settings as flexlink sim builds them."""

from __future__ import annotations

import pytest

from hil.core.tuning_table import with_tuned
from hil.studies.sweep_grid import OPTIONS, SweepSpec, load_toml, parse_values, points, settings_of


def test_lists_and_ranges():
    assert parse_values("q", "0.5,1") == (0.5, 1.0)
    assert parse_values("seed", "0-3") == (0, 1, 2, 3)
    assert parse_values("s", "0.1-0.3:3") == (0.1, 0.2, 0.3)
    assert parse_values("c3b", "-1,-0.5") == (-1.0, -0.5)
    assert parse_values("gauges", "1,2,1") == (1, 2)
    assert parse_values("cost", "paper, extended") == ("paper", "extended")
    assert parse_values("q", [0.5, "1-2:2"]) == (0.5, 1.0, 2.0)


@pytest.mark.parametrize(("name", "text", "message"), [
    ("q", "0.5,x", "neither a number nor a range"),
    ("q", "0.1-0.5", "needs a point count"),
    ("seed", "3-1", "ends below its start"),
    ("seed", "1.5", "not an integer"),
    ("cost", "mine", "choose one of paper, extended"),
    ("colour", "1", "unknown"),
])
def test_bad_values_say_what_is_wrong(name, text, message):
    with pytest.raises(ValueError, match=message):
        parse_values(name, text)


def test_grid_is_every_combination_and_the_sample_is_seeded():
    spec = SweepSpec({"length_m": (0.4, 0.8), "seed": (0, 1, 2)})
    grid = list(points(spec))
    assert len(grid) == spec.size == 6 and grid[1] == {"length_m": 0.4, "seed": 1}
    sample = SweepSpec(spec.axes, sample=4, sample_seed=3)
    assert list(points(sample)) == list(points(sample)) and len(list(points(sample))) == 4


def test_settings_start_from_the_tuned_entry_like_sim():
    point = {"length_m": 0.8, "q": 0.3, "ei_factor": 1.2, "tip_mass_factor": 0.5, "seed": 2}
    settings = settings_of(point, OPTIONS)
    plant, gains, _ = with_tuned(settings.plant, {"q": 0.3})
    assert settings.controller_settings == gains and settings.controller == "float"
    assert settings.plant.seed == 2 and settings.reference == "square:0.5:20"
    assert settings.plant.beam.youngs_modulus_pa == pytest.approx(1.2 * 71e9)
    assert settings.plant.beam.tip_mass_kg == pytest.approx(0.025)
    untuned = settings_of({"gauges": 2}, OPTIONS | {"untuned": True})
    assert untuned.controller_settings == {} and len(untuned.plant.gauge_xi) == 2


def test_toml_file(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text('[grid]\nlength_m = [0.4, 0.8]\nseed = "0-2"\n[sweep]\nduration_s = 10.0\nsample = 2\n')
    spec = load_toml(path)
    assert spec.axes == {"length_m": (0.4, 0.8), "seed": (0, 1, 2)} and spec.options["duration_s"] == 10.0
    assert spec.sample == 2
    path.write_text("[sweep]\nspeed = 3\n")
    with pytest.raises(ValueError, match="unknown \\[sweep\\] key"):
        load_toml(path)
