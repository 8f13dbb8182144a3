"""The shipped tuned-settings table: nearest-length rule, overrides, writing."""

import json

import pytest

from flexsim.params import BeamParams
from hil.core.plant import PlantConfig
from hil.core.tuning_table import GAUGE_POSITIONS, load_table, tuned_entry, with_tuned, write_entry


def _table(tmp_path):
    path = tmp_path / "tuned.json"
    write_entry({"length_m": 0.4, "gauges": 1, "controller_settings": {"q": 0.3, "s": 0.1}}, path)
    write_entry({"length_m": 0.8, "gauges": 2, "controller_settings": {"q": 0.1, "s": 0.12}, "weights": "w08.npz"}, path)
    return path


def test_nearest_shipped_length_wins_and_a_tie_takes_the_shorter(tmp_path):
    path = _table(tmp_path)
    assert tuned_entry(0.5, path).length_m == 0.4
    assert tuned_entry(0.7, path).length_m == 0.8
    assert tuned_entry(0.6, path).length_m == 0.4  # equidistant
    assert tuned_entry(5.0, path).length_m == 0.8
    assert tuned_entry(0.4, tmp_path / "absent.json") is None


def test_explicit_settings_override_the_entry_and_the_gauges_follow_it(tmp_path):
    path = _table(tmp_path)
    plant = PlantConfig(beam=BeamParams(length_m=0.75))
    tuned_plant, settings, entry = with_tuned(plant, {"q": 2.0}, path=path)
    assert settings == {"q": 2.0, "s": 0.12}
    assert tuned_plant.gauge_xi == GAUGE_POSITIONS[2]
    assert entry.weights_path == str(tmp_path / "w08.npz")
    one_gauge, _, _ = with_tuned(plant, {}, gauges=1, path=path)
    assert one_gauge.gauge_xi == GAUGE_POSITIONS[1]
    with pytest.raises(ValueError, match="gauges = 3"):
        with_tuned(plant, {}, gauges=3, path=path)


def test_writing_an_existing_length_replaces_its_row(tmp_path):
    path = _table(tmp_path)
    write_entry({"length_m": 0.4, "gauges": 2, "controller_settings": {"q": 0.25}}, path)
    rows = json.loads(path.read_text())["lengths"]
    assert [r["length_m"] for r in rows] == [0.4, 0.8]
    assert load_table(path)[0].controller_settings == {"q": 0.25}
