"""End-to-end HIL runs as separate processes, on the UDS fallback (host) and on vcan0 (VM)."""

import dataclasses
import json
import threading
import time

import can
import numpy as np
import pytest

from firmware_model.interface import Command, ControllerState
from hil.can.contract import PARAM_SCALE, AckRequest, AckResult
from hil.can.protocol import Decoder, Encoder, database
from hil.can.secoc import SecOcSender, load_key, write_key_file
from hil.can.transport import open_bus
from hil.core.settings import prepare
from hil.core.trajectory import torque_nm_of
from hil.logs.mcap_log import frame_data, read_run
from hil.nodes.plant_node import modal_coordinates
from hil.rig.run import run_hil
from hil.rig.scenario import builtin_scenario, load_scenario, scenario_from_dict, with_overrides
from hil.studies.closed_loop import ClosedLoop

CHANNELS = [pytest.param("uds", id="uds"), pytest.param("vcan0", id="vcan0", marks=pytest.mark.vcan)]
MECHANICS = {"pass": {"require_converged": False}}
"""Runs of 2 s test the transport, not the control: too short for the verdict, so they opt out (visibly)."""


def _channel(name, tmp_path):
    return f"uds:{tmp_path / 'bus.sock'}" if name == "uds" else name


REALTIME_ATTEMPTS = 3


def _valid_realtime_run(scenario, channel, tmp_path):
    """A real-time run, repeated (up to ``REALTIME_ATTEMPTS``) only while the run itself says it is *invalid*:
    a harness overrun, a host stall beyond the watchdog horizon that says nothing about the code under
    test (a loaded host starves the single-CPU vcan VM). A valid run that fails is returned as it is."""
    for attempt in range(REALTIME_ATTEMPTS):
        out = tmp_path / f"attempt{attempt}"
        out.mkdir()
        result = run_hil(scenario, _channel(channel, out), out / "run")
        if not result.summary["invalid"]:
            return result
    return result


def _plant_torques(result):
    run = read_run(result.mcap)
    return [m.data["torque_q15"] for m in run.messages["/plant/truth"]], run


TRUTH_LIMIT_RAD = 8.388607


def test_every_logged_number_of_a_lockstep_run_is_the_in_process_loops(tmp_path):
    """Bit for bit against ``ClosedLoop`` (the same arithmetic without processes or bus): every ``/plant/truth``
    column, the torque of every TorqueCommand frame, and each PlantTruthAngles frame's bytes as cantools
    encodes the loop's own angles. Guards the fast paths of the tap, the MCAP writer and the frame codec."""
    scenario = scenario_from_dict(with_overrides({"name": "exact", "controller": "fixed", "duration_s": 3.0,
                                                  "timing": "lockstep", "plant": {"seed": 5}} | MECHANICS))
    result = run_hil(scenario, _channel("uds", tmp_path), tmp_path / "run")
    parts = prepare(scenario.settings)
    loop = ClosedLoop(parts.plant, parts.controller, parts.reference).run(3.0)
    run = read_run(result.mcap)
    truth = run.messages["/plant/truth"]
    assert result.passed, result.summary["failures"]
    assert len(truth) == len(loop.time_s) == 375
    for column in ("time_s", "reference_rad", "tip_rad", "hub_rad", "torque_q15", "applied_torque_nm"):
        assert [m.data[column] for m in truth] == list(getattr(loop, column)), column
    torque = database().get_message_by_name("TorqueCommand")
    answered = [torque.decode(frame_data(m.data), scaling=False)["torque_q15"] for m in run.messages["/can/frames"]
                if m.data["id"] == torque.frame_id]
    assert answered == loop.torque_q15
    angles = database().get_message_by_name("PlantTruthAngles")
    clamp = lambda angle: max(-TRUTH_LIMIT_RAD, min(TRUTH_LIMIT_RAD, angle))  # noqa: E731
    expected = [angles.encode({"sample_counter": k, "tip_angle_rad": clamp(tip), "hub_angle_rad": clamp(hub)})
                for k, (tip, hub) in enumerate(zip(loop.tip_rad, loop.hub_rad))]
    logged = [frame_data(m.data) for m in run.messages["/can/frames"] if m.data["id"] == angles.frame_id]
    assert logged == expected


@pytest.mark.parametrize("channel", CHANNELS)
def test_lockstep_run_reproduces_closed_loop_bit_for_bit(channel, tmp_path):
    scenario = scenario_from_dict(with_overrides({"name": "exact", "controller": "fixed", "duration_s": 2.0,
                                                  "timing": "lockstep", "plant": {"seed": 3}} | MECHANICS))
    result = run_hil(scenario, _channel(channel, tmp_path), tmp_path / "run")
    parts = prepare(scenario.settings)
    expected = ClosedLoop(parts.plant, parts.controller, parts.reference).run(2.0).torque_q15
    torques, run = _plant_torques(result)
    assert result.passed, result.summary["failures"]
    assert torques == expected
    sent = [m.data["torque_q15"] for m in run.messages["/can/TorqueCommand"]]
    assert len(sent) == len(expected)
    assert run.complete and "run_config" in run.metadata and "flexlink.dbc" in run.attachments


@pytest.mark.parametrize("channel", CHANNELS)
def test_odrive_profile_lockstep_run_equals_the_in_process_loop_with_float32_torque(channel, tmp_path):
    """The controller speaks CANSimple to the emulated ODrive, strain from the gauge node's GaugeFrame;
    position travels as float32 rev (exact here), torque as float32 N*m: the in-process loop with the
    same float32 torque must come out bit for bit."""
    from hil.nodes.drives.emulated_odrive import float32

    scenario = scenario_from_dict(with_overrides({"name": "odrive", "controller": "fixed", "duration_s": 2.0,
                                                  "timing": "lockstep", "plant": {"seed": 3, "torque_limit_nm": 1.7}}
                                                 | MECHANICS, drive="odrive"))
    result = run_hil(scenario, _channel(channel, tmp_path), tmp_path / "run")
    parts = prepare(scenario.settings)
    expected = ClosedLoop(parts.plant, parts.controller, parts.reference, drive_torque_nm=float32).run(2.0)
    torques, run = _plant_torques(result)
    assert result.passed, result.summary["failures"]
    assert torques == expected.torque_q15
    applied = [m.data["applied_torque_nm"] for m in run.messages["/plant/truth"]]
    assert applied == expected.applied_torque_nm
    ids = {m.data["id"] for m in run.messages["/can/frames"]}
    assert {(1 << 5) | 0x09, (1 << 5) | 0x0E, 0x6A0} <= ids  # estimates, Set_Input_Torque, GaugeFrame
    assert 0x690 not in ids  # no flexlink SensorFrame in this profile


@pytest.mark.parametrize("channel", CHANNELS)
def test_cia402_profile_lockstep_run_equals_the_in_process_loop_with_permille_torque(channel, tmp_path):
    """The controller is the CANopen master of the emulated CiA 402 drive (SDO configuration, SYNC
    paced by the answers, TPDO position in increments, RPDO torque in ‰ of the 1 N*m rated torque),
    strain from the gauge node's GaugeFrame paired by the SYNC counter: the in-process loop with the
    same ‰ quantisation must come out bit for bit (the increments are the encoder counts)."""
    from hil.nodes.drives.cia402 import drive_torque_nm

    scenario = scenario_from_dict(with_overrides({"name": "cia402", "controller": "fixed", "duration_s": 2.0,
                                                  "timing": "lockstep", "plant": {"seed": 3, "torque_limit_nm": 1.7}}
                                                 | MECHANICS, drive="cia402"))
    result = run_hil(scenario, _channel(channel, tmp_path), tmp_path / "run")
    parts = prepare(scenario.settings)
    expected = ClosedLoop(parts.plant, parts.controller, parts.reference,
                          drive_torque_nm=drive_torque_nm(1.0, 1700)).run(2.0)
    _, run = _plant_torques(result)
    assert result.passed, result.summary["failures"]
    applied = [m.data["applied_torque_nm"] for m in run.messages["/plant/truth"]]
    assert applied == expected.applied_torque_nm
    ids = {m.data["id"] for m in run.messages["/can/frames"]}
    assert {0x080, 0x181, 0x281, 0x201, 0x581, 0x601, 0x701, 0x6A0} <= ids  # SYNC, TPDO1/2, RPDO1, SDO, heartbeat, gauge
    assert 0x690 not in ids  # no flexlink SensorFrame in this profile


def test_lockstep_run_of_the_c_firmware_equals_the_fixed_point_model(tmp_path):
    """Software in the loop: the compiled C in the controller node, lock-step, against the Python model."""
    overrides = {"name": "c", "duration_s": 2.0, "timing": "lockstep", "plant": {"seed": 5}} | MECHANICS
    c_run = run_hil(scenario_from_dict(with_overrides(overrides | {"controller": "c"})),
                    _channel("uds", tmp_path / "c"), tmp_path / "c")
    fixed_run = run_hil(scenario_from_dict(with_overrides(overrides | {"controller": "fixed"})),
                        _channel("uds", tmp_path / "fixed"), tmp_path / "fixed")
    c_torques, _ = _plant_torques(c_run)
    fixed_torques, _ = _plant_torques(fixed_run)
    assert c_run.passed, c_run.summary["failures"]
    assert len(c_torques) == 250 and any(c_torques)
    assert c_torques == fixed_torques


@pytest.mark.parametrize("channel", CHANNELS)
def test_short_realtime_run(channel, tmp_path):
    scenario = scenario_from_dict(with_overrides({"name": "rt", "controller": "float", "duration_s": 2.0}))
    result = run_hil(scenario, _channel(channel, tmp_path), tmp_path / "run")
    s = result.summary
    assert s["exit_codes"]["plant"] == 0 and s["duration_s"] == pytest.approx(2.0)
    assert s["lateness_s"]["p50"] is not None and s["roundtrip_s"]["p50"] < 0.008
    assert s["frames"]["sent"] > 1500 and s["frames"]["bad_crc"] == 0


@pytest.mark.parametrize("channel", CHANNELS)
@pytest.mark.parametrize("name, detector", [("silent_controller", "plant_watchdog_trips"),
                                            ("silent_plant", "controller_sensor_timeouts")])
def test_watchdogs_act(channel, name, detector, tmp_path):
    scenario = load_scenario(builtin_scenario(name), duration_s=1.5, controller="float")
    result = _valid_realtime_run(scenario, channel, tmp_path)
    assert result.passed, result.summary["failures"]
    assert result.summary["faults_detected"][detector] >= 1


@pytest.mark.parametrize("channel", CHANNELS)
def test_malformed_and_foreign_frames_on_the_bus_are_counted(channel, tmp_path):
    scenario = scenario_from_dict(with_overrides({"name": "junk", "controller": "float", "duration_s": 1.5}))
    channel = _channel(channel, tmp_path)
    junk = [can.Message(arbitration_id=0x690, data=bytes(8), is_extended_id=False),   # bad CRC
            can.Message(arbitration_id=0x115, data=bytes(8), is_extended_id=False),   # other node id
            can.Message(arbitration_id=0x7E0, data=bytes(8), is_extended_id=False),   # unknown id
            can.Message(arbitration_id=0x688, data=bytes(2), is_extended_id=False)]   # wrong length

    done = threading.Event()

    def inject():
        bus = open_bus(channel)
        while not done.is_set():  # all through the run, which starts after about a second
            for frame in junk:
                bus.send(frame)
            time.sleep(0.05)
        bus.shutdown()

    if channel.startswith("uds:"):
        from hil.can.transport import start_broker
        broker = start_broker(channel[4:])
    thread = threading.Thread(target=inject)
    thread.start()
    try:
        result = run_hil(scenario, channel, tmp_path / "run")
    finally:
        done.set()
        thread.join()
        if channel.startswith("uds:"):
            broker.stop()
    frames = result.summary["frames"]
    assert result.summary["exit_codes"]["plant"] == 0
    assert frames["bad_crc"] >= 5 and frames["dropped"] >= 10
    assert frames["foreign"] == 0  # the nodes' receive filters keep foreign ids away from them
    assert result.summary["foreign_frames"] >= 10  # the tap, unfiltered, counts them


def _send_until_accepted(channel, frame_of, done, acks):
    """Host side: send ``frame_of()`` every millisecond until a ParamAck reports it accepted."""
    bus = open_bus(channel)
    decoder = Decoder(0, ["ParamAck"])
    while not done.is_set():
        for frame in frame_of():
            bus.send(frame)
        received = bus.recv(timeout=0.001)
        ack = decoder.decode(received) if received is not None else None
        if ack is not None and ack.signals["request"] == AckRequest.PARAM_COMMAND:
            acks.append(ack.signals)
            if ack.signals["result"] == AckResult.ACCEPTED:
                break
    bus.shutdown()


def test_lockstep_run_with_a_host_learning_rate_write_equals_that_controller_in_process(tmp_path):
    """A ParamCommand (learning_rate) reaches the controller before enable; the torques are those of a
    controller built with that rate, and the plant's PlantTruthModal frames carry its modal coordinates."""
    raw = 300_000
    scenario = scenario_from_dict(with_overrides({"name": "param", "controller": "fixed", "duration_s": 2.0,
                                                  "timing": "lockstep", "plant": {"seed": 4}} | MECHANICS))
    channel = _channel("uds", tmp_path)
    host = Encoder(0)
    key_file = write_key_file(tmp_path / "secoc.key")  # the outside host holds the run's key
    secoc = SecOcSender(load_key(key_file))
    done, acks = threading.Event(), []
    from hil.can.transport import start_broker
    broker = start_broker(channel[4:])
    thread = threading.Thread(target=_send_until_accepted, args=(
        channel, lambda: secoc.secure("ParamCommand", host.encode("ParamCommand", {"param_id": 4, "param_value": raw})),
        done, acks))
    thread.start()
    try:
        result = run_hil(scenario, channel, tmp_path / "run", key_file=key_file)
    finally:
        done.set()
        thread.join()
        broker.stop()
    changed = dataclasses.replace(scenario.settings, controller_settings={**scenario.settings.controller_settings,
                                                                  "learning_rate": raw * PARAM_SCALE})
    parts = prepare(changed)
    expected = ClosedLoop(parts.plant, parts.controller, parts.reference).run(2.0).torque_q15
    default = prepare(scenario.settings)
    torques, run = _plant_torques(result)
    report = json.loads((tmp_path / "run" / "controller.json").read_text())
    # the orchestrator did not make this write: the run says so (it is the one failure)
    [failure] = result.summary["failures"]
    assert failure == f"bus attack seen: {report['param_accepted']} unexpected parameter changes"
    assert result.summary["key"] == "file"
    assert acks and acks[-1]["result"] == AckResult.ACCEPTED and acks[-1]["param_value"] == raw
    assert report["param_accepted"] >= 1
    assert torques == expected
    assert torques != ClosedLoop(default.plant, default.controller, default.reference).run(2.0).torque_q15

    plant = prepare(changed).plant
    expected_modal = {}
    for k, q15 in enumerate(torques):
        expected_modal[k] = [float(np.float32(q)) for q in modal_coordinates(plant.sample().state)]
        plant.advance(torque_nm_of(Command(q15, ControllerState.RUN), plant.config.torque_limit_nm))
    logged = {}
    for m in run.messages["/can/PlantTruthModal"]:
        logged.setdefault(m.data["sample_counter"], {})[m.data["mode_index"]] = m.data["modal_coordinate"]
    assert sorted(logged) == list(range(len(torques)))
    assert all([logged[k][i] for i in sorted(logged[k])] == expected_modal[k] for k in logged)
    assert sorted(logged[0]) == list(range(1, plant.model.params.n_modes + 1))


@pytest.mark.slow
def test_the_readme_demo_converges_over_three_learned_steps(tmp_path):
    """README command (1) in lock-step: 40 s of 10-s steps, tuned 0.4 m settings, learning from random weights."""
    scenario = scenario_from_dict(with_overrides({"name": "demo", "duration_s": 40.0, "timing": "lockstep"},
                                                 reference="square:0.5:20"))
    assert scenario.settings.controller_settings["cost"] == "extended"  # the shipped tuned entry, not the defaults
    result = run_hil(scenario, _channel("uds", tmp_path), tmp_path / "run")
    metrics = result.summary["metrics"]
    assert metrics["converged"], metrics
    assert len(metrics["steps"]) >= 4
