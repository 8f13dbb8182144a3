"""Scenario files: shipped ones load, overrides apply, bad keys stop before anything runs."""

import pytest

from hil.can.contract import PARAM_SCALE
from hil.rig.scenario import SCENARIO_DIR, builtin_scenario, load_scenario, scenario_from_dict, with_overrides


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    assert scenario.timing in ("realtime", "lockstep")


def test_overrides_and_fault_routing(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("""
controller = "float"
[beam]
length_m = 0.8
[[fault]]
kind = "bias"
sensor = "strain"
start_s = 1
end_s = 2
magnitude = 40
[[fault]]
kind = "saturation"
start_s = 1
end_s = 2
magnitude = 0.1
[[fault]]
kind = "drop"
node = "controller"
start_s = 0
end_s = 1
fraction = 0.1
""")
    scenario = load_scenario(path, length_m=0.4, timing="lockstep")
    assert scenario.settings.plant.beam.length_m == 0.4
    assert scenario.settings.controller == "float" and scenario.timing == "lockstep"
    assert scenario.settings.plant.strain_faults[0].magnitude == 40
    assert scenario.settings.plant.actuator_faults[0].kind == "saturation"
    assert scenario.faults_of("controller")[0].fraction == 0.1 and scenario.faults_of("plant") == ()


@pytest.mark.parametrize("data", [
    {"colour": "red"},
    {"timing": "sometimes"},
    {"beam": {"length_mm": 400}},
    {"plant": {"encoder_faults": []}},
    {"fault": [{"kind": "stuck", "sensor": "gyro", "start_s": 0, "end_s": 1}]},
    {"pass": {"expect_fault": "maybe"}},
    {"controller_settings": {"tip_source": "truth"}},
    {"duration_s": -1.0},
])
def test_bad_scenarios_raise(data):
    with pytest.raises(ValueError):
        scenario_from_dict(with_overrides(data))


def test_parameter_commands_are_ordered_and_carry_wire_values(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("""
duration_s = 5.0
[[parameters]]
name = "reset_weights"
at_s = 3.0
[[parameters]]
name = "q"
value = 2.5
at_s = 1.0
[[parameters]]
name = "learning_rate"
value = 0.05
""")
    commands = load_scenario(path).parameters
    assert [(c.name, c.raw_value, c.at_s) for c in commands] == [
        ("learning_rate", 50_000, None), ("q", 2_500_000, 1.0), ("reset_weights", 0, 3.0)]
    assert [c.param_id for c in commands] == [4, 1, 0]
    assert commands[0].value == 50_000 * PARAM_SCALE and commands[2].value is None
    assert [c.describe() for c in commands] == ["learning_rate = 0.05 (before enable)", "q = 2.5 (at 1 s)",
                                                "reset_weights (at 3 s)"]
    explicit = scenario_from_dict(with_overrides({"parameters": [{"name": "s", "value": 1, "at": "before_enable"}]}))
    assert explicit.parameters[0].at_s is None


def test_the_shipped_retune_scenario_writes_before_enable_and_mid_run():
    commands = load_scenario(builtin_scenario("retune")).parameters
    assert [(c.name, c.at_s) for c in commands] == [("learning_rate", None), ("learning_rate", 10.0),
                                                    ("reset_weights", 15.0)]


@pytest.mark.parametrize(("entry", "message"), [
    ({"name": "gain", "value": 1.0}, r"parameters\[0\]\.name = 'gain' is not allowed"),
    ({"name": "weight_seed", "value": 1}, r"parameters\[0\]\.name = 'weight_seed'"),
    ({"name": "q"}, r"parameters\[0\]\.value = None: q needs a finite number"),
    ({"name": "q", "value": "2"}, r"parameters\[0\]\.value = '2'"),
    ({"name": "q", "value": float("inf")}, r"parameters\[0\]\.value = inf"),
    ({"name": "q", "value": -1.0}, r"parameters\[0\]\.value = -1.0: ControllerConfig\.q = -1\.0 is out of range"),
    ({"name": "learning_rate", "value": 1e-10}, r"parameters\[0\]\.value = 1e-10: ControllerConfig\.learning_rate"),
    ({"name": "q", "value": 5000.0}, r"parameters\[0\]\.value = 5000.0 does not fit the ParamCommand"),
    ({"name": "reset_weights", "value": 1.0}, r"reset_weights takes no value"),
    ({"name": "q", "value": 1.0, "at": "after_enable"}, r"parameters\[0\]\.at = 'after_enable' is not allowed"),
    ({"name": "q", "value": 1.0, "at": "before_enable", "at_s": 1.0}, r"parameters\[0\]: give either"),
    ({"name": "q", "value": 1.0, "at_s": 0.0}, r"parameters\[0\]\.at_s = 0.0 is out of range"),
    ({"name": "q", "value": 1.0, "at_s": 4.0}, r"parameters\[0\]\.at_s = 4.0 is out of range; allowed 0 < at_s < "
                                               r"duration_s \(4\)"),
    ({"name": "q", "value": 1.0, "when": 1.0}, r"parameters\[0\]: unknown key\(s\) when"),
])
def test_bad_parameter_commands_raise_naming_the_field(entry, message):
    with pytest.raises(ValueError, match=message):
        scenario_from_dict(with_overrides({"duration_s": 4.0, "parameters": [entry]}))


def test_parameter_commands_must_be_a_list_and_suit_the_controller():
    with pytest.raises(ValueError, match=r"parameters must be a list of tables"):
        scenario_from_dict(with_overrides({"parameters": {"name": "q", "value": 1.0}}))
    with pytest.raises(ValueError, match=r"baseline controller takes only q, r, s"):
        scenario_from_dict(with_overrides({"controller": "baseline",
                                           "parameters": [{"name": "reset_weights", "at_s": 1.0}]}))
    baseline = scenario_from_dict(with_overrides({"controller": "baseline", "parameters": [{"name": "r", "value": 2}]}))
    assert baseline.parameters[0].raw_value == 2_000_000


def _with_changes(tmp_path, body, duration_s=4.0):
    path = tmp_path / "change.toml"
    path.write_text(f"duration_s = {duration_s}\n" + body)
    return load_scenario(path)


def test_plant_change_tables_reach_the_plant_config(tmp_path):
    scenario = _with_changes(tmp_path, "[[plant_change]]\nat_s = 2.0\ntip_mass_kg = 0.1\n"
                                       "[[plant_change]]\nat_s = 0.5\nramp_s = 1.0\nyoungs_modulus_pa = 60e9\n"
                                       "gauge_gain_scale = 0.9\n")
    changes = scenario.settings.plant.plant_changes
    assert [c.as_dict() for c in changes] == [
        {"at_s": 2.0, "ramp_s": 0.0, "tip_mass_kg": 0.1},
        {"at_s": 0.5, "ramp_s": 1.0, "youngs_modulus_pa": 60e9, "gauge_gain_scale": 0.9}]
    assert scenario_from_dict(scenario.data).settings.plant.plant_changes == changes  # the nodes rebuild the same


@pytest.mark.parametrize("body, message", [
    ("at_s = 2.0\ntip_mass_kg = 20.0\n", "scenario plant_change[0].tip_mass_kg = 20.0 is out of range; "
                                          "allowed 0 <= tip_mass_kg <= 10"),
    ("at_s = 2.0\ntip_mass = 0.1\n", "scenario plant_change[0]: unknown key(s) tip_mass"),
    ("at_s = 2.0\ntip_mass_kg = \"heavy\"\n", "scenario plant_change[0].tip_mass_kg = 'heavy' is not a finite number"),
    ("tip_mass_kg = 0.1\n", "scenario plant_change[0].at_s is missing; allowed 0 <= at_s < duration_s (4)"),
    ("at_s = 4.0\ntip_mass_kg = 0.1\n", "scenario plant_change[0].at_s = 4.0 is out of range; allowed 0 <= at_s < 4"),
    ("at_s = 1.0\nramp_s = -1.0\ntip_mass_kg = 0.1\n", "scenario plant_change[0].ramp_s = -1.0 is out of range"),
    ("at_s = 1.0\n", "scenario plant_change[0] sets no field"),
    ("at_s = 1.0\ntorque_constant_scale = 0.2\n", "allowed 0.5 <= torque_constant_scale <= 2"),
])
def test_a_bad_plant_change_is_one_line_naming_the_field_and_its_range(tmp_path, body, message):
    with pytest.raises(ValueError) as error:
        _with_changes(tmp_path, "[[plant_change]]\n" + body)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_plant_change_that_leaves_the_beams_range_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"at 1 s: BeamParams.static_friction_nm"):
        _with_changes(tmp_path, "[beam]\ncoulomb_friction_nm = 0.01\nstatic_friction_nm = 0.012\n"
                                "[[plant_change]]\nat_s = 1.0\ncoulomb_friction_nm = 0.02\n")
    with pytest.raises(ValueError, match=r"plant_change = 3 must be a list of tables \(\[\[plant_change\]\] in TOML\)"):
        _with_changes(tmp_path, "plant_change = 3\n")
    with pytest.raises(ValueError, match="plant: unknown key"):
        _with_changes(tmp_path, "[plant]\nplant_changes = []\n")
