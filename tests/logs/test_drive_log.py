"""``hil.logs.drive_log``: a deploy run's drive frames decoded onto topics — against the emulated drive's own
plant (within one encoder count), against the raw frames, through the PDO mapping the master wrote, and every
message valid against its schema."""

from __future__ import annotations

import json
import math
import struct

import can
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from hil.logs.drive_log import (
    COMMAND_TOPIC,
    FEEDBACK_TOPIC,
    CiA402Topics,
    DriveGeometry,
    ODriveTopics,
    drive_topics,
    odrive_dbc_path,
)
from hil.logs.mcap_log import frame_of, read_run
from hil.logs.report import metadata_values
from hil.nodes.drives import cansimple, cia301

COUNTS_PER_REV = 16384
ONE_COUNT_RAD = 2 * math.pi / COUNTS_PER_REV


def _feedback(mcap):
    return read_run(mcap).messages[FEEDBACK_TOPIC]


def test_the_decoded_hub_angle_is_the_plants_within_one_encoder_count(deploy_mcap):
    profile, mcap, summary, steps = deploy_mcap
    feedback = _feedback(mcap)
    assert len(feedback) >= summary["steps"] > 50
    decoded = np.array([m.data["hub_rad"] for m in feedback])
    truth = steps["hub_rad"][:len(decoded)]  # sample k of the plant = the k-th feedback frame on the bus
    assert len(truth) == len(decoded)
    assert np.ptp(truth) > 50 * ONE_COUNT_RAD  # the hub moved: the comparison means something
    assert np.max(np.abs(decoded - truth)) < ONE_COUNT_RAD
    running = "CLOSED_LOOP_CONTROL" if profile == "odrive" else "OPERATION ENABLED"
    states = [m.data["drive_state"] for m in feedback]  # an ODrive's state is its heartbeat's (every 100 ms)
    assert set(states) <= {"", running, "IDLE"} and states.count(running) > 0.8 * len(states)
    assert not any(m.data["drive_fault"] for m in feedback)


def test_the_feedback_is_the_raw_frame_through_the_drives_own_units(deploy_mcap):
    profile, mcap, _, _ = deploy_mcap
    run = read_run(mcap)
    feedback = run.messages[FEEDBACK_TOPIC]
    drive_node = metadata_values(run, "run_config")["drive"]["node_id"]
    if profile == "odrive":
        raw = [struct.unpack_from("<ff", frame_of(m.data).data) for m in run.messages["/can/frames"]
               if m.data["id"] == cansimple.arbitration_id(drive_node, cansimple.CMD_GET_ENCODER_ESTIMATES)]
        expected = [(pos * 2 * math.pi, vel * 2 * math.pi) for pos, vel in raw]
    else:
        tpdo1 = [struct.unpack_from("<Hi", frame_of(m.data).data)[1] for m in run.messages["/can/frames"]
                 if m.data["id"] == cia301.TPDO1_BASE + drive_node]
        tpdo2 = [struct.unpack_from("<i", frame_of(m.data).data)[0] for m in run.messages["/can/frames"]
                 if m.data["id"] == cia301.TPDO2_BASE + drive_node]
        expected = [(p * ONE_COUNT_RAD, v * ONE_COUNT_RAD) for p, v in zip(tpdo1, tpdo2)]
    got = [(m.data["hub_rad"], m.data["hub_velocity_rad_s"]) for m in feedback]
    assert len(got) == len(expected) > 100
    assert np.allclose(np.array(got, dtype=float), np.array(expected), rtol=0, atol=1e-12)


def test_every_drive_frame_is_decoded_and_the_torque_command_is_the_controllers(deploy_mcap):
    profile, mcap, _, _ = deploy_mcap
    run = read_run(mcap)
    topics = drive_topics(metadata_values(run, "run_config"))
    frames = [frame_of(m.data) for m in run.messages["/can/frames"]]
    owned = [f for f in frames if topics.owns(f)]
    for frame in owned:
        topics.decode(frame)
    assert len(owned) > 400 and topics.malformed == 0 and topics.decoded == len(owned)
    commands = [m.data for m in run.messages[COMMAND_TOPIC] if m.data["enabled"]]
    config = metadata_values(run, "run_config")
    limit_nm = config["torque_limit_nm"]
    q15 = [m.data["torque_q15"] for m in run.messages["/can/TorqueCommand"]]  # the DBC's fraction of the limit
    resolution_nm = 1e-6 if profile == "odrive" else 1e-3  # float32 N*m; cia402: 1 permille of the 1 N*m rated
    sent = [c["torque_nm"] for c in commands][:len(q15)]
    assert len(sent) > 50
    assert np.max(np.abs(np.array(sent) - np.array(q15[:len(sent)]) * limit_nm)) <= resolution_nm / 2 + 1e-9


def test_every_message_of_a_deploy_run_validates_against_its_schema(deploy_mcap):
    profile, mcap, _, _ = deploy_mcap
    found = {}
    with open(mcap, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            entry = found.setdefault(channel.topic, (json.loads(schema.data), []))
            entry[1].append(json.loads(message.data))
    prefix = "/odrive/" if profile == "odrive" else "/cia402/"
    assert {FEEDBACK_TOPIC, COMMAND_TOPIC} <= set(found)
    assert len([t for t in found if t.startswith(prefix)]) >= 5
    for topic, (schema, payloads) in found.items():
        validator = jsonschema.Draft202012Validator(schema)
        for payload in payloads:
            validator.validate(payload)


NODE = 4


def _sdo_download(index, subindex, value, size=4):
    return cia301.sdo_download(NODE, index, subindex, value.to_bytes(size, "little"), 1.0)


def _sdo_upload_answer(index, subindex, value):
    return cia301.frame(cia301.SDO_TX_BASE + NODE, struct.pack("<BHBI", 0x43, index, subindex, value), 1.0)


def test_a_cia402_mapping_written_by_the_master_is_the_one_decoded():
    topics = CiA402Topics(NODE, DriveGeometry(COUNTS_PER_REV, gear_ratio=2.0))
    script = [_sdo_download(0x1A01, 0, 0, 1), _sdo_download(0x1A01, 1, 0x606C_0020),
              _sdo_download(0x1A01, 2, 0x6077_0010), _sdo_download(0x1A01, 0, 2, 1),
              _sdo_upload_answer(0x6076, 0, 1500)]  # rated torque 1.5 N*m
    cycle = [cia301.sync(7, 2.0), cia301.frame(cia301.TPDO1_BASE + NODE, struct.pack("<Hi", 0x0237, 8192), 2.001),
             cia301.frame(cia301.TPDO2_BASE + NODE, struct.pack("<ih", -4096, 400), 2.002)]
    records = [r for frame in script + cycle for r in topics.decode(frame)]
    feedback = [payload for topic, payload in records if topic == FEEDBACK_TOPIC]
    assert feedback == [{"direction": "rx", "timestamp_s": 2.001, "trigger": 7,
                         "hub_rad": pytest.approx(math.pi / 2),  # half a motor turn through a 2:1 gear
                         "hub_velocity_rad_s": pytest.approx(-math.pi / 4), "torque_actual_nm": pytest.approx(0.6),
                         "drive_state": "OPERATION ENABLED", "drive_fault": False}]
    tpdo2 = [payload for topic, payload in records if topic == "/cia402/TPDO2"]
    assert tpdo2[0]["velocity_actual_value"] == -4096 and tpdo2[0]["torque_actual_value"] == 400
    schema = topics.schema("/cia402/TPDO2")
    jsonschema.validate(tpdo2[0], schema)
    assert "0x6077:00 Torque actual value" in schema["properties"]["torque_actual_value"]["description"]


def test_a_cia402_fault_statusword_is_a_faulted_feedback_sample():
    topics = CiA402Topics(NODE, DriveGeometry(COUNTS_PER_REV))
    topics.decode(cia301.sync(1, 1.0))
    topics.decode(cia301.frame(cia301.TPDO1_BASE + NODE, struct.pack("<Hi", 0x0208, -16384), 1.001))
    records = topics.decode(cia301.frame(cia301.TPDO2_BASE + NODE, struct.pack("<i", 0), 1.002))
    (topic, payload), = [r for r in records if r[0] == FEEDBACK_TOPIC]
    assert payload["drive_state"] == "FAULT" and payload["drive_fault"] and payload["hub_rad"] == pytest.approx(-2 * math.pi)


def test_odrive_frames_decode_through_odrives_own_dbc():
    assert odrive_dbc_path().is_file() and odrive_dbc_path().name == "odrive-cansimple-0.6.10.dbc"
    topics = ODriveTopics(NODE, DriveGeometry(COUNTS_PER_REV, gear_ratio=4.0))
    topics.decode(cansimple.heartbeat(NODE, cansimple.AXIS_ERROR_DRV_FAULT, cansimple.AXIS_STATE_IDLE, 1.0))
    records = dict(topics.decode(cansimple.encoder_estimates(NODE, 2.0, -0.5, 1.5)))
    assert records["/odrive/Get_Encoder_Estimates"]["Pos_Estimate"] == 2.0
    assert records[FEEDBACK_TOPIC]["hub_rad"] == pytest.approx(math.pi)  # 2 motor turns through 4:1
    assert records[FEEDBACK_TOPIC]["hub_velocity_rad_s"] == pytest.approx(-math.pi / 4)
    assert records[FEEDBACK_TOPIC]["drive_state"] == "IDLE" and records[FEEDBACK_TOPIC]["drive_fault"]
    torque = dict(topics.decode(cansimple.set_input_torque(NODE, -0.25, 2.0)))
    assert torque[COMMAND_TOPIC]["torque_nm"] == -0.25 and torque["/odrive/Set_Input_Torque"]["direction"] == "tx"
    jsonschema.validate(records["/odrive/Get_Encoder_Estimates"], topics.schema("/odrive/Get_Encoder_Estimates"))


@pytest.mark.parametrize("topics, frame", [
    (CiA402Topics(NODE, DriveGeometry(COUNTS_PER_REV)), cia301.frame(cia301.TPDO1_BASE + NODE, b"\x37\x02", 1.0)),
    (CiA402Topics(NODE, DriveGeometry(COUNTS_PER_REV)), cia301.frame(cia301.SDO_TX_BASE + NODE, b"\x43\x00", 1.0)),
    (ODriveTopics(NODE, DriveGeometry(COUNTS_PER_REV)), cansimple.frame(NODE, cansimple.CMD_GET_ENCODER_ESTIMATES, b"\0" * 3)),
])
def test_malformed_drive_frames_are_counted_and_dropped(topics, frame):
    assert topics.owns(frame)
    assert topics.decode(frame) == []
    assert topics.counters() == {"drive_frames": 0, "drive_malformed": 1}


def test_other_nodes_frames_are_not_the_drives():
    assert not ODriveTopics(NODE, DriveGeometry(COUNTS_PER_REV)).owns(cansimple.set_input_torque(NODE + 1, 1.0))
    assert not CiA402Topics(NODE, DriveGeometry(COUNTS_PER_REV)).owns(
        can.Message(arbitration_id=cia301.TPDO1_BASE + NODE + 1, data=bytes(6), is_extended_id=False))
