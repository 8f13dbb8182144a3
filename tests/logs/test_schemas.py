"""``hil.logs.schemas``: every message of a HIL run validates against its topic's JSON schema (as Foxglove and
any JSON-schema tool read it); the schemas carry the DBC's units and value names; the checks can fail."""

import base64
import json

import jsonschema
import pytest
from mcap.reader import make_reader

from hil.can.protocol import database
from hil.logs.schemas import PLANT_TRUTH_SCHEMA, TIMING_SCHEMA, can_frame_schema, decoded_schema


@pytest.fixture(scope="module")
def channels(hil_mcap):
    """topic -> (schema, [payload, ...]) of the shared lock-step run."""
    found = {}
    with open(hil_mcap, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            entry = found.setdefault(channel.topic, (json.loads(schema.data), []))
            entry[1].append(json.loads(message.data))
    return found


def test_every_message_of_a_hil_run_validates_against_its_schema(channels):
    expected = {"/can/frames", "/plant/truth", "/timing", "/can/TorqueCommand", "/can/SensorFrame",
                "/can/PlantTruthAngles", "/can/HeartbeatPlant", "/can/HeartbeatController"}
    assert expected <= set(channels)
    for topic, (schema, payloads) in channels.items():
        assert payloads, f"{topic}: an empty channel"
        validator = jsonschema.Draft202012Validator(schema, format_checker=jsonschema.FormatChecker())
        for payload in payloads:
            validator.validate(payload)


def test_raw_frames_are_base64_bytes_with_numeric_id_and_dlc(channels):
    _, frames = channels["/can/frames"]
    for frame in frames[:500]:
        data = base64.b64decode(frame["data"], validate=True)
        assert isinstance(frame["id"], int) and len(data) == frame["dlc"] <= 8


def test_decoded_schemas_carry_the_dbc_units_and_value_names():
    torque = decoded_schema("TorqueCommand")["properties"]
    assert "0 INIT, 1 READY, 2 RUN, 3 FAULT" in torque["controller_state"]["description"]
    assert torque["controller_state"]["type"] == "integer" and torque["torque_q15"]["type"] == "number"
    angles = decoded_schema("PlantTruthAngles")["properties"]
    assert "[rad]" in angles["tip_angle_rad"]["description"]
    for msg in database().messages:  # every message has one, covering every signal
        schema = decoded_schema(msg.name)
        assert set(schema["required"]) == {"direction", "timestamp_s", *(s.name for s in msg.signals)}
        assert set(schema["properties"]) == {*schema["required"], "out_of_range"}


@pytest.mark.parametrize(("schema", "bad"), [
    (PLANT_TRUTH_SCHEMA, {"sample": 0, "time_s": 0.0, "reference_rad": 0.5, "tip_rad": 0.1, "hub_rad": 0.1,
                          "torque_q15": 0.25, "applied_torque_nm": 0.5, "watchdog": False}),  # a fraction, not Q15 raw
    (TIMING_SCHEMA, {"sample": 1, "lateness_s": None, "roundtrip_s": "1 ms", "answered": True}),
    (can_frame_schema(), {"id": 0x688, "extended": False, "dlc": 9, "data": "AA==", "direction": "rx",
                          "timestamp_s": 1.0}),
    (decoded_schema("TorqueCommand"), {"direction": "rx", "timestamp_s": 1.0}),  # signals missing
])
def test_a_payload_that_breaks_its_schema_is_refused(schema, bad):
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def _plotted_fields(layout):
    return [path["value"] for panel in layout["configById"].values() for path in panel.get("paths", [])]


def test_the_shipped_foxglove_layout_plots_fields_that_hil_and_sim_logs_both_have(channels, tmp_path):
    from importlib.resources import files

    from hil.core.settings import SimSettings
    from hil.logs.mcap_log import read_run
    from hil.logs.sim_log import write_sim_log
    from hil.studies.simulate import simulate

    layout = json.loads(files("hil.logs").joinpath("foxglove_layout.json").read_text())
    sim = read_run(write_sim_log(simulate(SimSettings(duration_s=0.2)), tmp_path / "sim.mcap")).messages
    fields = _plotted_fields(layout)
    assert len(fields) >= 6
    for value in fields:
        topic, field = value.split(".", 1)
        assert field in channels[topic][1][0], f"HIL log: {value}"
        assert field in sim[topic][0].data, f"sim log: {value}"
    panels = json.dumps(layout["layout"])
    assert all(panel_id in panels for panel_id in layout["configById"])  # every panel is placed
