"""write_sim_log: read back with the mcap library's own reader; messages equal the trajectory."""

import json
import time

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from flexsim.faults import Fault
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings
from hil.logs.schemas import PLANT_TRUTH_TOPIC, TIMING_TOPIC
from hil.logs.sim_log import CONTROLLER_TOPIC, SENSORS_TOPIC, STATE_TOPIC, write_sim_log
from hil.studies.simulate import simulate

SETTINGS = SimSettings(
    plant=PlantConfig(realistic_sensors=True, seed=2, encoder_faults=(Fault("dropout", 0.2, 0.24),)),
    controller="fixed",
    controller_settings={"q": 1.5, "learning_rate": 0.02},
    reference="square:0.5:1",
    duration_s=0.8,
)


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    result = simulate(SETTINGS)
    path = write_sim_log(result, tmp_path_factory.mktemp("log") / "run.mcap")
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        messages: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id] for c in summary.channels}
    return result, messages, metadata, schemas


def test_every_topic_has_one_message_per_period_stamped_with_sim_time(logged):
    result, messages, _, _ = logged
    periods = len(result.trajectory.time_s)
    start_ns = messages[PLANT_TRUTH_TOPIC][0][0]
    assert abs(start_ns * 1e-9 - time.time()) < 3600  # a real time base: the file's creation, not 1970
    for topic in (PLANT_TRUTH_TOPIC, TIMING_TOPIC, STATE_TOPIC, SENSORS_TOPIC, CONTROLLER_TOPIC):
        stamps = [stamp - start_ns for stamp, _ in messages[topic]]
        assert stamps == [round(k * 0.008 * 1e9) for k in range(periods)], topic


def test_plant_truth_and_modal_state_equal_the_run(logged):
    result, messages, _, _ = logged
    rows = [data for _, data in messages[PLANT_TRUTH_TOPIC]]
    t = result.trajectory
    assert [r["tip_rad"] for r in rows] == t.tip_rad
    assert [r["hub_rad"] for r in rows] == t.hub_rad
    assert [r["reference_rad"] for r in rows] == t.reference_rad
    assert [r["sample"] for r in rows] == list(range(len(t.time_s)))
    names = result.plant.model.ss.state_names
    states = [data for _, data in messages[STATE_TOPIC]]
    np.testing.assert_array_equal([[r[n] for n in names] for r in states], result.plant_states)


def test_sensors_torque_and_telemetry_equal_the_run(logged):
    result, messages, _, _ = logged
    t = result.trajectory
    sensors = [data for _, data in messages[SENSORS_TOPIC]]
    assert [s["encoder_counts"] for s in sensors] == t.encoder_counts
    assert None in t.encoder_counts  # the dropout is logged as null
    assert [(s["strain_adc_0"],) for s in sensors] == t.strain_adc
    truth = [data for _, data in messages[PLANT_TRUTH_TOPIC]]
    assert [m["torque_q15"] for m in truth] == t.torque_q15
    assert [m["applied_torque_nm"] for m in truth] == t.applied_torque_nm
    telemetry = [data for _, data in messages[CONTROLLER_TOPIC]]
    assert [m["controller_state"] for m in telemetry] == t.state
    assert [{k: v for k, v in m.items() if k not in ("time_s", "controller_state")} for m in telemetry] == t.telemetry


def test_every_message_validates_against_its_topics_json_schema(logged):
    _, messages, _, schemas = logged
    assert set(messages) == {PLANT_TRUTH_TOPIC, TIMING_TOPIC, STATE_TOPIC, SENSORS_TOPIC, CONTROLLER_TOPIC}  # no empty channel
    for topic, rows in messages.items():
        assert schemas[topic].encoding == "jsonschema"
        schema = json.loads(schemas[topic].data)
        validator = jsonschema.Draft202012Validator(schema)
        assert set(schema["properties"]) == set(rows[0][1]), topic
        for _, data in rows:
            validator.validate(data)


def test_metadata_holds_settings_controller_config_metrics_and_version(logged):
    result, _, metadata, _ = logged
    settings = metadata["sim_settings"]
    assert settings["controller"] == "fixed" and float(settings["duration_s"]) == 0.8
    assert json.loads(settings["controller_settings"]) == {"q": 1.5, "learning_rate": 0.02}
    assert json.loads(settings["plant"])["encoder_faults"][0]["start_s"] == 0.2
    config = metadata["controller_config"]
    assert json.loads(config["q"]) == 1.5
    assert json.loads(config["tip_gain_rad_per_count"]) == list(result.controller_config.tip_gain_rad_per_count)
    assert config["velocity_weight"] == "s"  # strings are stored as they are
    assert json.loads(metadata["metrics"]["rms_error_rad"]) == result.metrics.rms_error_rad
    assert metadata["flexlink"]["package_version"]


def test_a_plant_change_is_logged_with_its_time_new_values_and_first_mode(tmp_path):
    from flexsim.plant_change import PlantChange
    from hil.logs.schemas import PLANT_CHANGE_SCHEMA, PLANT_CHANGE_TOPIC

    changes = (PlantChange.of(0.4, {"tip_mass_kg": 0.1}), PlantChange.of(0.2, {"gauge_gain_scale": 0.9}, ramp_s=0.3))
    settings = SimSettings(plant=PlantConfig(plant_changes=changes), controller="float", reference="square:0.5:1",
                           duration_s=0.8)
    result = simulate(settings)
    path = write_sim_log(result, tmp_path / "run.mcap")
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        logged = [(message.log_time, json.loads(message.data)) for _, channel, message in reader.iter_messages()
                  if channel.topic == PLANT_CHANGE_TOPIC]
        start_ns = next(m.log_time for _, c, m in make_reader(open(path, "rb")).iter_messages()
                        if c.topic == PLANT_TRUTH_TOPIC)
    records = [data for _, data in logged]
    for record in records:
        jsonschema.validate(record, PLANT_CHANGE_SCHEMA)
    # the 0.3-s ramp in ceil(0.3 / 0.25) = 2 steps (due at 0.35 and 0.5 s), each applied at the next 8-ms boundary
    assert [(r["time_s"], r["change"], r["final"]) for r in records] == [
        (pytest.approx(0.352), 1, False), (pytest.approx(0.4), 0, True), (pytest.approx(0.504), 1, True)]
    assert records[0]["gauge_gain_scale"] == pytest.approx(0.95) and records[-1]["gauge_gain_scale"] == 0.9
    assert records[1]["tip_mass_kg"] == 0.1
    assert records[1]["first_mode_hz"] == pytest.approx(float(result.plant.current_model.natural_frequencies_hz[0]))
    assert [stamp - start_ns for stamp, _ in logged] == [round(r["time_s"] * 1e9) for r in records]
