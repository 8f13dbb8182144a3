"""The shipped tuned-settings table: exact lengths (within 1 mm) of the built-in beam, overrides, writing."""

import json

import pytest

from flexsim.params import BeamParams
from hil.core.plant import PlantConfig
from hil.core.tuning_table import (
    GAUGE_POSITIONS,
    is_builtin_beam,
    load_table,
    shipped_entry,
    tuned_entry,
    with_tuned,
    write_entry,
)


def _table(tmp_path):
    path = tmp_path / "tuned.json"
    write_entry({"length_m": 0.4, "gauges": 1, "controller_settings": {"q": 0.3, "s": 0.1}}, path)
    write_entry({"length_m": 0.8, "gauges": 2, "controller_settings": {"q": 0.1, "s": 0.12}, "weights": "w08.npz"}, path)
    return path


def test_only_a_shipped_length_within_1_mm_has_an_entry(tmp_path):
    path = _table(tmp_path)
    assert tuned_entry(0.4, path).length_m == 0.4 and tuned_entry(0.8009, path).length_m == 0.8
    assert tuned_entry(0.3995, path).length_m == 0.4
    for length_m in (0.402, 0.5, 0.6, 5.0):
        assert tuned_entry(length_m, path) is None
    assert tuned_entry(0.4, tmp_path / "absent.json") is None


def test_only_the_built_in_beam_has_shipped_entries(tmp_path):
    path = _table(tmp_path)
    assert shipped_entry(BeamParams(length_m=0.8, n_modes=4, modal_damping=0.005, hub_friction_nms=0.01), path)
    assert is_builtin_beam(BeamParams(length_m=1.0))
    for beam in (BeamParams(length_m=0.6), BeamParams(length_m=0.4, gear_ratio=2.0),
                 BeamParams(length_m=0.4, coulomb_friction_nm=0.01, static_friction_nm=0.01),
                 BeamParams(length_m=0.4, tip_mass_kg=0.1)):
        assert shipped_entry(beam, path) is None, beam


def test_a_length_without_an_entry_is_refused_naming_the_way_out(tmp_path):
    with pytest.raises(ValueError, match=r"no shipped tuned settings for length_m = 0.6 m \(shipped, within 1 mm: "
                                         r"0.4, 0.8\); tune it \(`flexlink tune --length-m 0.6 --out DIR`"):
        with_tuned(PlantConfig(beam=BeamParams(length_m=0.6)), {}, path=_table(tmp_path))


def test_explicit_settings_override_the_entry_and_the_gauges_follow_it(tmp_path):
    path = _table(tmp_path)
    plant = PlantConfig(beam=BeamParams(length_m=0.8))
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
