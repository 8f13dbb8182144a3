"""write_sim_log: read back with the mcap library's own reader; messages equal the trajectory."""

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from flexsim.faults import Fault
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings
from hil.logs.sim_log import CONTROLLER_TOPIC, PLANT_TOPIC, SENSORS_TOPIC, TORQUE_TOPIC, write_sim_log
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
    for topic in (PLANT_TOPIC, SENSORS_TOPIC, TORQUE_TOPIC, CONTROLLER_TOPIC):
        stamps = [stamp for stamp, _ in messages[topic]]
        assert stamps == [round(k * 0.008 * 1e9) for k in range(periods)], topic


def test_plant_truth_and_modal_state_equal_the_run(logged):
    result, messages, _, _ = logged
    rows = [data for _, data in messages[PLANT_TOPIC]]
    t = result.trajectory
    assert [r["tip_angle_rad"] for r in rows] == t.tip_rad
    assert [r["hub_angle_rad"] for r in rows] == t.hub_rad
    assert [r["reference_rad"] for r in rows] == t.reference_rad
    names = result.plant.model.ss.state_names
    np.testing.assert_array_equal([[r[n] for n in names] for r in rows], result.plant_states)


def test_sensors_torque_and_telemetry_equal_the_run(logged):
    result, messages, _, _ = logged
    t = result.trajectory
    sensors = [data for _, data in messages[SENSORS_TOPIC]]
    assert [s["encoder_counts"] for s in sensors] == t.encoder_counts
    assert None in t.encoder_counts  # the dropout is logged as null
    assert [(s["strain_adc_0"],) for s in sensors] == t.strain_adc
    torque = [data for _, data in messages[TORQUE_TOPIC]]
    assert [m["torque_q15"] for m in torque] == t.torque_q15
    assert [m["applied_torque_nm"] for m in torque] == t.applied_torque_nm
    assert [m["controller_state"] for m in torque] == t.state
    telemetry = [data for _, data in messages[CONTROLLER_TOPIC]]
    assert [{k: v for k, v in m.items() if k != "time_s"} for m in telemetry] == t.telemetry


def test_schemas_are_json_schemas_covering_every_field(logged):
    _, messages, _, schemas = logged
    for topic in (PLANT_TOPIC, SENSORS_TOPIC, TORQUE_TOPIC, CONTROLLER_TOPIC):
        assert schemas[topic].encoding == "jsonschema"
        properties = json.loads(schemas[topic].data)["properties"]
        assert set(properties) == set(messages[topic][0][1]), topic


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
