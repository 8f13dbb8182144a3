"""The controller node core: frames in, frames out, never crashing on bad input."""

import can
import pytest

from firmware_model.interface import ControllerState
from hil.closed_loop import ClosedLoop
from hil.controller_node import ControllerNode
from hil.plant_node import PlantNode
from hil.protocol import Decoder, Encoder
from hil.simulate import SimSettings, prepare


def _node(kind="float"):
    parts = prepare(SimSettings(controller=kind, duration_s=1.0))
    return ControllerNode(parts.controller), parts


def _enable(node, host, now_s=0.0):
    node.on_frame(host.encode("ModeCommand", {"command": 1}), now_s)


def test_sensor_frame_answered_with_torque_for_that_sample():
    node, _ = _node()
    host, plant = Encoder(0), Encoder(0)
    _enable(node, host)
    out = node.on_frame(plant.encode("SensorFrame", {"encoder_counts": 0}, counter=5), 0.001)
    signals = Decoder(0).decode(out[0]).signals
    assert Decoder(0).decode(out[0]).name == "TorqueCommand"
    assert signals["sample_counter"] == 5 and signals["controller_state"] == int(ControllerState.RUN)
    names = [Decoder(0, ["TelemetryCost", "TelemetryStatus", "TelemetryTiming", "HeartbeatController"]).decode(f)
             for f in node.poll(0.002)]
    assert {d.name for d in names if d} == {"TelemetryCost", "TelemetryStatus", "TelemetryTiming", "HeartbeatController"}


@pytest.mark.parametrize("frame", [
    can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=True),          # extended id
    can.Message(arbitration_id=0x111, data=bytes(8), is_extended_id=False),         # other node id
    can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False),         # unknown id
    can.Message(arbitration_id=0x110, data=bytes(3), is_extended_id=False),         # wrong length
    can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False),         # bad CRC
    can.Message(arbitration_id=0x110, is_remote_frame=True, dlc=8, is_extended_id=False),
])
def test_malformed_and_foreign_frames_are_counted_and_dropped(frame):
    node, _ = _node()
    _enable(node, Encoder(0))
    assert node.on_frame(frame, 0.001) == []
    c = node.counters()
    assert c["received"] == 2 and c["accepted"] == 1 and c["dropped"] == 1


def test_plant_truth_is_never_read():
    node, _ = _node()
    truth = Encoder(0).encode("PlantTruthAngles", {"sample_counter": 1, "tip_angle_rad": 1.0}, scaling=True)
    assert node.on_frame(truth, 0.0) == [] and node.counters()["ignored"] == 1


def test_sensor_timeout_latches_fault_in_run_only():
    node, _ = _node()
    node.poll(0.0)
    node.poll(10.0)
    assert node.state != ControllerState.FAULT  # not enabled: no timeout
    _enable(node, Encoder(0), 10.0)
    node.poll(10.0 + node.sensor_timeout_s / 2)
    assert node.state == ControllerState.RUN
    node.poll(10.0 + node.sensor_timeout_s)
    assert node.state == ControllerState.FAULT and node.stats.sensor_timeouts == 1


def test_param_commands_are_refused():
    node, _ = _node()
    node.on_frame(Encoder(0).encode("ParamCommand", {"param_id": 1, "param_value": 5}), 0.0)
    assert node.stats.refused == 1


@pytest.mark.parametrize("kind", ["fixed", "baseline"])
def test_cores_wired_directly_reproduce_closed_loop(kind):
    settings = SimSettings(controller=kind, duration_s=1.0)
    a = prepare(settings)
    expected = ClosedLoop(a.plant, a.controller, a.reference).run(1.0).torque_q15
    b = prepare(settings)
    plant, controller = PlantNode(b.plant, b.reference), ControllerNode(b.controller)
    _enable(controller, Encoder(0))
    for _ in range(len(expected)):
        for frame in plant.begin_sample(0.0):
            for answer in controller.on_frame(frame, 0.0):
                plant.on_frame(answer, 0.0)
        controller.poll(0.0)
        plant.end_sample()
    assert plant.log.torque_q15 == expected
