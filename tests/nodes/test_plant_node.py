"""The plant node core: sample frames, torque answers, the watchdog."""

import numpy as np

from flexsim.faults import Fault
from hil.can.protocol import Decoder, Encoder
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.nodes.plant_node import WATCHDOG_TIMEOUT_S, NodeState, PlantNode


def _node(**config):
    return PlantNode(Plant(PlantConfig(**config)), parse_reference("step:0.5"))


def _names(frames):
    decoder = Decoder(0)
    return [decoder.decode(f).name for f in frames]


def _torque(k, q15, encoder):
    return encoder.encode("TorqueCommand", {"torque_q15": q15, "sample_counter": k, "controller_state": 2})


def test_only_setpoint_and_sensor_frame_go_before_the_torque_and_truth_after_it():
    node = _node()
    assert _names(node.begin_sample(0.0)) == ["Setpoint", "SensorFrame"]
    after = _names(node.end_sample())
    assert after[0] == "PlantTruthAngles" and "PlantTruthModal" in after and "SensorFrame" not in after


def test_receive_filters_name_exactly_the_consumed_ids():
    node = PlantNode(Plant(PlantConfig()), parse_reference("step:0.5"), node_id=3)
    assert node.receive_filters() == [{"can_id": 0x688 + 3, "can_mask": 0x7FF, "extended": False},  # TorqueCommand
                                      {"can_id": 0x6D8 + 3, "can_mask": 0x7FF, "extended": False}]  # HeartbeatController


def test_modal_truth_is_decimated_to_one_set_per_8_ms_and_angles_stay_per_sample():
    node, controller = _node(period_s=0.001), Encoder(0)
    sets, angles = [], 0
    for k in range(32):
        node.begin_sample(0.0)
        node.on_frame(_torque(k, 0, controller), 0.0)
        names = _names(node.end_sample())
        angles += names.count("PlantTruthAngles")
        if "PlantTruthModal" in names:
            sets.append(k)
    assert angles == 32 and sets == [0, 8, 16, 24]


def test_answer_is_applied_and_stale_answers_dropped():
    node, controller = _node(), Encoder(0)
    node.begin_sample(0.0)
    node.on_frame(_torque(7, 1000, controller), 0.001)  # answers another sample
    assert node.stale_torque == 1 and node.awaiting_torque
    node.on_frame(_torque(0, 1000, controller), 0.002)
    assert node.answered and node.log.roundtrip_s == []
    node.end_sample()
    assert node.log.torque_q15 == [1000] and node.log.roundtrip_s[0] == 0.002


def test_watchdog_zeroes_torque_after_timeout_and_reports_fault():
    node, controller = _node(), Encoder(0)
    node.begin_sample(0.0)
    node.on_frame(_torque(0, 2000, controller), 0.0)
    node.end_sample()
    for _ in range(20):
        node.begin_sample(0.0)
        trip = node.end_sample()  # the frames of the sample that tripped, the heartbeat first
        if node.tripped:
            break
    silent_s = node.time_s - node.plant.config.period_s
    assert node.tripped and node.watchdog_trips == 1
    assert abs(silent_s - WATCHDOG_TIMEOUT_S) < node.plant.config.period_s + 1e-9
    assert node.log.torque_q15[-2] == 2000 and node.log.torque_q15[-1] == 0
    heartbeat = Decoder(0).decode(trip[0])
    assert heartbeat.name == "HeartbeatPlant" and heartbeat.signals["node_state"] == NodeState.FAULT


def test_dropout_sends_no_sensor_frame():
    node = _node(encoder_faults=(Fault("dropout", 0.0, 1.0),))
    assert "SensorFrame" not in _names(node.begin_sample(0.0)) and not node.awaiting_torque


def test_one_modal_truth_frame_per_mode_with_the_plant_state():
    node, controller = _node(), Encoder(0)
    for k in range(30):
        node.begin_sample(0.0)
        node.on_frame(_torque(k, 20000, controller), 0.0)
        node.end_sample()
    state = node.plant.state.copy()
    names = node.plant.model.ss.state_names
    node.begin_sample(0.0)
    frames = [Decoder(0).decode(f) for f in node.end_sample()]
    modal = [f.signals for f in frames if f.name == "PlantTruthModal"]
    phi = [state[names.index(f"phi_{i}_m")] for i in range(1, len(modal) + 1)]
    assert len(modal) == node.plant.model.params.n_modes >= 2
    assert [m["mode_index"] for m in modal] == list(range(1, len(modal) + 1))
    assert all(m["sample_counter"] == 30 for m in modal)
    assert [m["modal_coordinate"] for m in modal] == [float(np.float32(q)) for q in phi]
    assert any(abs(q) > 1e-6 for q in phi)  # the torque excited the modes


def _run_samples(node, lateness, answer, controller):
    """Run one sample per entry of ``lateness`` [s]; answer it when ``answer(k)`` is true."""
    for k, late_s in enumerate(lateness):
        node.begin_sample(0.0, late_s)
        if answer(k):
            node.on_frame(_torque(node.plant.periods, 1000, controller), 0.0)
        node.end_sample()


def _stall(stall_s, period_s=0.008, before=20, after=40):
    """Lateness of each sample when the plant process stalls ``stall_s`` once: the missed deadlines
    are caught up back to back (each one ``period_s`` less late), then on time again."""
    catch_up = [stall_s - i * period_s for i in range(int(stall_s / period_s) + 1)]
    return [0.0001] * before + catch_up + [0.0001] * after


def test_a_host_stall_beyond_the_watchdog_horizon_is_a_harness_overrun():
    """A 70 ms stall of the plant: the samples it started late go unanswered (the loop ends each at the next,
    already passed deadline), the watchdog trips — and the trip is the harness's, not the controller's."""
    node, controller = _node(), Encoder(0)
    lateness = _stall(0.070)
    late = {k for k, s in enumerate(lateness) if s > node.plant.config.period_s}
    _run_samples(node, lateness, lambda k: k not in late, controller)
    assert node.watchdog_trips == 1 and node.harness_trips == 1
    assert node.harness_overruns == 1 and node.worst_lateness_s == 0.070
    assert node.summary()["harness_overruns"] == 1


def test_a_stall_inside_the_horizon_and_a_silent_controller_are_not_harness_overruns():
    node, controller = _node(), Encoder(0)
    _run_samples(node, _stall(0.030), lambda k: True, controller)  # 30 ms late, every sample answered
    assert node.harness_overruns == 0 and node.watchdog_trips == 0
    silent, controller = _node(), Encoder(0)
    _run_samples(silent, [0.0001] * 40, lambda k: k < 10, controller)  # on time, the controller goes silent
    assert silent.watchdog_trips == 1 and silent.harness_trips == 0 and silent.harness_overruns == 0


def test_two_separate_stalls_count_twice():
    node, controller = _node(), Encoder(0)
    lateness = _stall(0.060) + _stall(0.080, before=0)
    _run_samples(node, lateness, lambda k: True, controller)
    assert node.harness_overruns == 2 and node.worst_lateness_s == 0.080
