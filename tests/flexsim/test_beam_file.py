"""Beam files: every BeamParams field round-trips; unknown keys, wrong types and ranges are refused by name."""

import pytest

from flexsim.beam_file import BEAM_FIELDS, beam_from_table, dump_beam, load_beam
from flexsim.params import BeamParams

GEARED = BeamParams(length_m=0.6, n_modes=3, modal_damping=(0.005, 0.01, 0.02), hub_inertia_kgm2=0.002,
                    coulomb_friction_nm=0.02, static_friction_nm=0.03, gear_ratio=10.0, rotor_inertia_kgm2=8e-5)


def test_dump_and_load_round_trip_every_field(tmp_path):
    path = dump_beam(GEARED, tmp_path / "arm.toml", comment="my arm")
    assert path.read_text().startswith("# my arm\n")
    assert load_beam(path) == GEARED
    assert set(BEAM_FIELDS) == set(BeamParams.__dataclass_fields__)


def test_keys_left_out_take_the_defaults(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text("length_m = 0.6\ngear_ratio = 5\n")
    assert load_beam(path) == BeamParams(length_m=0.6, gear_ratio=5.0)


@pytest.mark.parametrize("text, words", [
    ("length_mm = 600", ["unknown key(s) length_mm", "known: hub_inertia_kgm2", "gear_ratio"]),
    ("length_m = 20.0", ["length_m = 20.0 is out of range", "0.05 <= length_m <= 10.0"]),
    ("static_friction_nm = 0.01\ncoulomb_friction_nm = 0.02", ["static_friction_nm", "0.02 <= static_friction_nm"]),
    ('length_m = "long"', ["length_m = 'long' has the wrong type", "a number"]),
    ("n_modes = 2.5", ["n_modes = 2.5 has the wrong type", "an integer"]),
    ("length_m = ", ["not TOML"]),
])
def test_bad_files_name_the_file_the_key_and_the_range(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(ValueError) as err:
        load_beam(path)
    assert f"beam file {str(path)!r}" in str(err.value)
    for word in words:
        assert word in str(err.value)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(ValueError, match="beam file .*nope.toml"):
        load_beam(tmp_path / "nope.toml")


def test_a_table_is_checked_the_same_way():
    assert beam_from_table({"length_m": 0.8}, "scenario [beam]") == BeamParams(length_m=0.8)
    with pytest.raises(ValueError, match=r"scenario \[beam\]: unknown key\(s\) colour"):
        beam_from_table({"colour": 1}, "scenario [beam]")
