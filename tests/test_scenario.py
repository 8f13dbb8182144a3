"""Scenario files: shipped ones load, overrides apply, bad keys stop before anything runs."""

import pytest

from hil.scenario import SCENARIO_DIR, load_scenario, scenario_from_dict, with_overrides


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
