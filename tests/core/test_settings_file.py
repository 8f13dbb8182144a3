"""Settings files: a round trip keeps every field; bad keys and values name the file, the field and the range."""

import pytest

from firmware_model.config import ControllerConfig, FixedFormats
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.plant import Plant
from hil.core.settings_file import ControllerSettings, dump_settings, load_settings

SETTINGS = ControllerSettings(
    beam=BeamParams(length_m=0.6, n_modes=4, modal_damping=0.005, gear_ratio=3.0, rotor_inertia_kgm2=1e-5),
    controller={"cost": "extended", "q": 0.2, "s": 0.12, "tip_blend": 0.5, "c3b": -1.0, "learning_rate": 0.05,
                "weight_seed": 0, "formats": {"weight_frac_bits": 22, "master_frac_bits": 44}},
    gauge_xi=(0.05, 0.55), torque_limit_nm=1.5, margins={"settling_time_s": 1.18, "meets_margins": True},
)


def test_round_trip_and_the_configuration(tmp_path):
    path = dump_settings(SETTINGS, tmp_path / "settings.toml", comment="test")
    loaded = load_settings(path)
    assert loaded == SETTINGS and loaded.gear_ratio == 3.0
    config = loaded.controller_config()
    assert config == controller_config_for(Plant(SETTINGS.plant_config()), **SETTINGS.controller_settings())
    assert config.torque_limit_nm == 1.5 and config.gauge_count == 2 and config.q == 0.2
    assert config.formats == FixedFormats(weight_frac_bits=22, master_frac_bits=44)


def test_weights_beside_the_file(tmp_path):
    from firmware_model.weights import initial_weights

    initial_weights(ControllerConfig(weight_seed=3)).save(tmp_path / "w.npz")
    path = dump_settings(ControllerSettings(BeamParams(), {}, weights_path=str(tmp_path / "w.npz")),
                         tmp_path / "s.toml")
    assert 'weights = "w.npz"' in path.read_text()
    assert load_settings(path).weights_path == str(tmp_path / "w.npz")


@pytest.mark.parametrize("text, words", [
    ("colour = 1", ["unknown key(s) colour", "known: torque_limit_nm, gear_ratio"]),
    ("[controller]\nqq = 1", ["[controller]: unknown key(s) qq"]),
    ("[controller]\nq = -1.0", ["ControllerConfig.q = -1.0 is out of range", "0.0 <= q <= 1000000.0"]),
    ('[controller]\nq = "big"', ["q = 'big' has the wrong type"]),
    ("[controller]\ntorque_limit_nm = 1.0", ["[controller]: unknown key(s) torque_limit_nm"]),
    ("torque_limit_nm = 0.0", ["torque_limit_nm = 0.0 is out of range", "0.0001 <= torque_limit_nm <= 1000"]),
    ("gear_ratio = 0.5", ["gear_ratio = 0.5 is out of range", "1.0 <= gear_ratio <= 1000.0"]),
    ("[beam]\ngear_ratio = 2.0", ["gear_ratio is a top-level key"]),
    ("[beam]\nlength_m = 99.0", ["[beam]: BeamParams.length_m = 99.0 is out of range"]),
    ("gauge_xi = [1.5]", ["gauge_xi entry 1.5 is out of range", "0 < gauge_xi[i] < 1"]),
    ('weights = "none.npz"', ["weights = 'none.npz': no such file"]),
    ("q = ", ["not TOML"]),
    ("[friction_compensation]\ncolomb_nm = 0.1", ["[friction_compensation]: unknown key(s) colomb_nm", "known: enabled"]),
    ('[friction_compensation]\nenabled = "yes"', ["[friction_compensation].enabled = 'yes' has the wrong type"]),
    ("[friction_compensation]\ncoulomb_nm = 0.06\nstatic_nm = 0.01",
     ["[friction_compensation]: FrictionCompensation.static_nm = 0.01 is out of range", "0.06 <= static_nm <= 1000.0"]),
    ("[friction_compensation]\nvelocity_deadband_rad_s = 0.0", ["velocity_deadband_rad_s = 0.0 is out of range",
                                                               "0.0001 <= velocity_deadband_rad_s"]),
    ("torque_limit_nm = 1.0\n[friction_compensation]\nstatic_nm = 1.5",
     ["friction_compensation.static_nm = 1.5 is out of range", "0.0 <= friction_compensation.static_nm <= 1.0"]),
    ("friction_compensation = 1", ["friction_compensation = 1 must be a table"]),
    ("[controller.friction_compensation]\nenabled = true", ["[controller]: unknown key(s) friction_compensation"]),
])
def test_bad_files_name_the_field_and_its_range(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(ValueError) as err:
        load_settings(path)
    assert f"settings file {str(path)!r}" in str(err.value)
    for word in words:
        assert word in str(err.value)


def test_friction_compensation_table(tmp_path):
    """``[friction_compensation]`` reaches the ControllerConfig, survives a round trip, and is off without the table."""
    from firmware_model.config import FrictionCompensation

    table = {"enabled": True, "coulomb_nm": 0.06, "static_nm": 0.078, "stribeck_velocity_rad_s": 0.05,
             "velocity_deadband_rad_s": 0.03, "error_deadband_rad": 0.01}
    settings = ControllerSettings(beam=BeamParams(), controller={"q": 0.3, "friction_compensation": table})
    path = dump_settings(settings, tmp_path / "settings.toml")
    assert "[friction_compensation]\nenabled = true\ncoulomb_nm = 0.06" in path.read_text()
    loaded = load_settings(path)
    assert loaded == settings
    assert loaded.controller_config().friction_compensation == FrictionCompensation(**table)
    plain = dump_settings(ControllerSettings(beam=BeamParams(), controller={"q": 0.3}), tmp_path / "plain.toml")
    assert "[friction_compensation]" not in plain.read_text()
    assert load_settings(plain).controller_config().friction_compensation == FrictionCompensation()


def test_friction_compensation_of_a_beam():
    from flexsim.bench import realistic_bench
    from hil.core.settings_file import friction_compensation_of

    assert friction_compensation_of(BeamParams()) is None
    preset = realistic_bench()
    table = friction_compensation_of(preset.beam(BeamParams()))
    beam = BeamParams()
    assert table == {"enabled": True, "coulomb_nm": 0.06, "static_nm": preset.static_friction_nm,
                     "stribeck_velocity_rad_s": 0.05, "standstill_direction": "beam",
                     "deflection_gain_nm_per_rad": pytest.approx(400 * 3 * beam.flexural_rigidity_nm2 / beam.length_m),
                     "torque_deadband_nm": pytest.approx(0.1 * preset.static_friction_nm)}
    config = ControllerSettings(BeamParams(), {"friction_compensation": table}).controller_config()
    assert config.friction_compensation.enabled and config.friction_compensation.coulomb_nm == 0.06
    assert config.friction_compensation.standstill_direction == "beam"


def test_friction_standstill_direction_in_a_settings_file(tmp_path):
    """The new keys round-trip through a settings file; a bad direction is one line naming the field."""
    base = tmp_path / "s.toml"
    settings = ControllerSettings(BeamParams(), {"friction_compensation": {
        "enabled": True, "coulomb_nm": 0.01, "static_nm": 0.02, "standstill_direction": "beam",
        "deflection_gain_nm_per_rad": 300.0, "torque_deadband_nm": 0.002}})
    dump_settings(settings, base)
    fc = load_settings(base).controller_config().friction_compensation
    assert (fc.standstill_direction, fc.deflection_gain_nm_per_rad, fc.torque_deadband_nm) == ("beam", 300.0, 0.002)
    base.write_text(base.read_text().replace('"beam"', '"tip"'))
    with pytest.raises(ValueError, match=r"standstill_direction = 'tip' is not allowed; choose one of reference, beam"):
        load_settings(base)
