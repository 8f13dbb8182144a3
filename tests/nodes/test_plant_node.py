"""The plant node core: sample frames, torque answers, the watchdog."""

import can
import numpy as np
import pytest

from flexsim.faults import Fault
from flexsim.stop_functions import StopFunction, StopSettings
from hil.can.contract import NodeState, StopRequest
from hil.can.protocol import Decoder, Encoder
from hil.can.secoc import Key, SecOcSender
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.nodes.plant_node import WATCHDOG_TIMEOUT_S, PlantNode, drain

KEY = Key(bytes(range(16)))
SETTLED_BOUND_S = 1.7
"""The SS2 stops below settle (0.1-s mean |hub rate| < 0.01 rad/s) in 1.61 s at most (docs/safety.md; the goal
of 1 s is not met on the undamped beam); a coast never settles."""


def _node(**config):
    return PlantNode(Plant(PlantConfig(**config)), parse_reference("step:0.5"), key=KEY)


def _names(frames):
    decoder = Decoder(0)
    return [decoder.decode(f).name for f in frames]


_AUTHENTICATORS = {}


def _genuine(node, frame, now_s):
    """The genuine controller's frame and, when its sample is due one, its SecOcAuth (protocol version 5)."""
    node.on_frame(frame, now_s)
    k = Decoder(0).decode(frame).signals["sample_counter"]
    if k % node.torque_auth_every == 0:
        sender = _AUTHENTICATORS.setdefault(id(node), SecOcSender(KEY))
        node.on_frame(sender.authenticate("TorqueCommand", [frame]), now_s)


def _torque(k, q15, encoder):
    return encoder.encode("TorqueCommand", {"torque_q15": q15, "sample_counter": k, "controller_state": 2})


def test_only_setpoint_and_sensor_frame_go_before_the_torque_and_truth_after_it():
    node = _node()
    assert _names(node.begin_sample(0.0)) == ["Setpoint", "SecOcAuth", "SensorFrame", "SecOcAuth"]
    after = _names(node.end_sample())
    assert after[0] == "PlantTruthAngles" and "PlantTruthModal" in after and "SensorFrame" not in after


@pytest.mark.parametrize("gauges", [1, 2])
def test_the_samples_authenticator_built_after_the_send_is_the_frame_sent_before(gauges):
    """``auth_after_send`` (the real-time loop): ``begin_sample`` without the sample's SecOcAuth, ``sample_auth``
    gives it: the same frames, bytes and order as ``begin_sample`` alone gives, and the controller's receiver
    authenticates the sensor frames with it."""
    from hil.can.secoc import SecOcReceiver

    together, split = _node(gauge_xi=(0.05, 0.5)[:gauges]), _node(gauge_xi=(0.05, 0.5)[:gauges])
    split.auth_after_send = True
    receiver, decoder = SecOcReceiver(KEY), Decoder(0, ["SecOcAuth"])
    for k in range(4):
        expected = together.begin_sample(0.008 * k)
        before = split.begin_sample(0.008 * k)
        after = split.sample_auth()
        assert [(f.arbitration_id, bytes(f.data)) for f in before + after] == \
            [(f.arbitration_id, bytes(f.data)) for f in expected]
        assert _names(before)[-1] in ("SensorFrame", "SensorStrain") and _names(after) == ["SecOcAuth"]
        assert split.sample_auth() == []  # once
        receiver.offer("SensorFrame", [f for f in before if _names([f])[0] in ("SensorFrame", "SensorStrain")])
        assert receiver.verify(decoder.decode(after[0]))[0] == "SensorFrame"
        together.end_sample()
        split.end_sample()


def test_every_setpoint_after_the_first_goes_a_period_ahead_with_the_previous_samples_deferred_frames():
    """Setpoint k (due every 100 ms: samples 0, 13, 26 at 8 ms) leaves with sample k - 1's deferred frames, off
    sample k's sensor -> torque path, with its SecOcAuth right behind it, carrying the reference at sample k's time;
    only sample 0's goes with its sensor frame."""
    from hil.core.trajectory import setpoint_counts

    node, decoder = _node(), Decoder(0)
    sent = {}
    for k in range(30):
        for when, frames in (("begin", node.begin_sample(0.008 * k)), ("end", node.end_sample())):
            names = _names(frames)
            for i, name in enumerate(names):
                if name == "Setpoint":
                    assert names[i + 1] == "SecOcAuth"
                    sent[k + (when == "end")] = (when, decoder.decode(frames[i]).signals["tip_setpoint_counts"])
    assert sorted(sent) == [0, 13, 26]
    assert [when for _, (when, _) in sorted(sent.items())] == ["begin", "end", "end"]
    counts = node.plant.encoder.counts_per_rev
    assert all(value == setpoint_counts(node.reference.angle_rad(0.008 * k), counts) for k, (_, value) in sent.items())


def test_receive_filters_name_exactly_the_consumed_ids():
    node = PlantNode(Plant(PlantConfig()), parse_reference("step:0.5"), node_id=3, key=KEY)
    assert node.receive_filters() == [{"can_id": 0x688 + 3, "can_mask": 0x7FF, "extended": False},  # TorqueCommand
                                      {"can_id": 0x6D8 + 3, "can_mask": 0x7FF, "extended": False},  # HeartbeatController
                                      {"can_id": 0x6F8 + 3, "can_mask": 0x7FF, "extended": False}]  # SecOcAuth


def test_modal_truth_is_decimated_to_one_set_per_8_ms_and_angles_stay_per_sample():
    node, controller = _node(period_s=0.001), Encoder(0)
    sets, angles = [], 0
    for k in range(32):
        node.begin_sample(0.0)
        _genuine(node, _torque(k, 0, controller), 0.0)
        names = _names(node.end_sample())
        angles += names.count("PlantTruthAngles")
        if "PlantTruthModal" in names:
            sets.append(k)
    assert angles == 32 and sets == [0, 8, 16, 24]


def test_answer_is_applied_and_stale_answers_dropped():
    node, controller = _node(), Encoder(0)
    node.begin_sample(0.0)
    _genuine(node, _torque(7, 1000, controller), 0.001)  # answers another sample
    assert node.stale_torque == 1 and node.awaiting_torque
    _genuine(node, _torque(0, 1000, controller), 0.002)
    assert node.answered and node.log.steps == 0
    node.end_sample()
    assert node.log.column("torque_q15").tolist() == [1000] and node.log.column("roundtrip_s").tolist()[0] == 0.002


def test_watchdog_zeroes_torque_after_timeout_and_reports_fault():
    node, controller = _node(), Encoder(0)
    node.begin_sample(0.0)
    _genuine(node, _torque(0, 2000, controller), 0.0)
    node.end_sample()
    for _ in range(20):
        node.begin_sample(0.0)
        trip = node.end_sample()  # the frames of the sample that tripped, the heartbeat first
        if node.tripped:
            break
    silent_s = node.time_s - node.plant.config.period_s
    assert node.tripped and node.watchdog_trips == 1
    assert abs(silent_s - WATCHDOG_TIMEOUT_S) < node.plant.config.period_s + 1e-9
    torque = node.log.column("torque_q15").tolist()
    hub_rate = np.diff(node.log.column("hub_rad"))[-1]
    assert torque[-2] == 2000 and torque[-1] < 0 < hub_rate  # no coast: the plant's SS2 brakes the hub
    assert node.summary()["stop_records"][0]["cause"] == "watchdog"
    heartbeat = Decoder(0).decode(trip[0])
    assert heartbeat.name == "HeartbeatPlant" and heartbeat.signals["node_state"] == NodeState.FAULT


def test_dropout_sends_a_sensor_frame_with_its_fault_flag_and_waits_for_no_answer():
    """On main a dropout sent no SensorFrame and the flags were never set."""
    node = _node(encoder_faults=(Fault("dropout", 0.0, 1.0),))
    sensor = [f for f in map(Decoder(0).decode, node.begin_sample(0.0)) if f.name == "SensorFrame"]
    assert [(s.signals["encoder_fault"], s.signals["strain_fault"]) for s in sensor] == [(1, 0)]
    assert not node.awaiting_torque and node.summary()["sensor_fault_frames"] == 1


def test_a_torque_command_not_in_run_is_zero_torque_and_counted():
    """On main the plant applied a TorqueCommand that said controller_state = FAULT."""
    node, controller = _node(), Encoder(0)
    node.begin_sample(0.0)
    _genuine(node, controller.encode("TorqueCommand", {"torque_q15": 32767, "sample_counter": 0,
                                                      "controller_state": 3}), 0.0)
    node.end_sample()
    assert node.log.column("torque_q15").tolist() == [0] and node.torque_outside_run == 1


@pytest.mark.parametrize("rogue_counter", [1, 2])  # the genuine frame's counter (E2E conflicting), the next one
def test_a_second_different_answer_to_a_sample_latches_the_plants_stop(rogue_counter):
    """On main a second sender's torque frame with a valid CRC and counter was obeyed (only ``repeated`` counted)."""
    node, controller, rogue = _node(), Encoder(0), Encoder(0)
    node.begin_sample(0.0)
    _genuine(node, _torque(0, 1000, controller), 0.0)
    node.end_sample()
    node.begin_sample(0.0)
    _genuine(node, _torque(1, 1000, controller), 0.0)
    node.on_frame(rogue.encode("TorqueCommand", {"torque_q15": 32767, "sample_counter": 1, "controller_state": 2},
                               counter=rogue_counter), 0.0)
    frames = [Decoder(0).decode(f) for f in node.end_sample()]
    assert node.conflicts == 1 and node.tripped and node.log.column("torque_q15").tolist()[-1] == 0
    assert any(f.name == "HeartbeatPlant" and f.signals["node_state"] == NodeState.FAULT for f in frames)
    for k in range(2, 6):  # latched: further answers change nothing
        node.begin_sample(0.0)
        _genuine(node, _torque(k, 1000, controller), 0.0)
        node.end_sample()
    limit_q15 = StopSettings().torque_limit_nm / node.plant.config.torque_limit_nm * 32768
    assert all(q15 != 1000 and abs(q15) <= limit_q15 for q15 in node.log.column("torque_q15").tolist()[-4:])
    assert [r["cause"] for r in node.summary()["stop_records"]] == ["conflict"]  # the plant's SS2, not the answers


def test_one_modal_truth_frame_per_mode_with_the_plant_state():
    node, controller = _node(), Encoder(0)
    for k in range(30):
        node.begin_sample(0.0)
        _genuine(node, _torque(k, 20000, controller), 0.0)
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
            _genuine(node, _torque(node.plant.periods, 1000, controller), 0.0)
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


def _command(k, encoder, state, stop_request, q15=0):
    return encoder.encode("TorqueCommand", {"torque_q15": q15, "sample_counter": k, "controller_state": state,
                                            "stop_request": stop_request})


def _moving_node(samples=20, q15=4000):
    """A plant whose hub was driven for ``samples`` by a RUN controller (the hub turning)."""
    node, controller = _node(), Encoder(0)
    for k in range(samples):
        node.begin_sample(0.0)
        _genuine(node, _torque(k, q15, controller), 0.0)
        node.end_sample()
    return node, controller


@pytest.mark.parametrize(("state", "cause"), [(NodeState.FAULT, "controller_fault"), (NodeState.READY, "host_disable")])
def test_a_stop_request_runs_ss2_on_the_plants_encoder_until_the_controller_runs_again(state, cause):
    """Protocol version 3 had no stop request: a FAULT or READY TorqueCommand was zero torque, a coast."""
    node, controller = _moving_node()
    k = node.plant.periods
    node.begin_sample(0.0)
    _genuine(node, _command(k, controller, state, StopRequest.SS2), 0.0)
    assert node.answered  # the request answers its sample: no wait for a torque
    node.end_sample()
    for k in range(k + 1, k + 250):  # 2 s of the controller's requests
        node.begin_sample(0.0)
        _genuine(node, _command(k, controller, state, StopRequest.SS2), 0.0)
        node.end_sample()
    record = node.summary()["stop_records"][0]
    assert (record["cause"], record["function"]) == (cause, "SS2") and record["hub_rate_at_fault_rad_s"] > 0.1
    assert record["settled_s"] is not None and record["settled_s"] < SETTLED_BOUND_S
    assert node.safe_stop.active and not node.tripped  # a requested stop is no plant fault
    node.begin_sample(0.0)
    _genuine(node, _torque(node.plant.periods, 1000, controller), 0.0)
    node.end_sample()
    assert not node.safe_stop.active and node.log.column("torque_q15").tolist()[-1] == 1000
    assert node.summary()["stop_records"][0]["ended_at_s"] == pytest.approx(node.time_s - 0.008)


def test_a_stop_request_between_samples_is_obeyed_and_counted_stale():
    node, controller = _moving_node()
    _genuine(node, _command(node.plant.periods + 3, controller, NodeState.READY, StopRequest.SS2), 0.0)
    assert node.stale_torque == 1
    node.begin_sample(0.0)
    node.end_sample()
    assert node.safe_stop.active and node.summary()["stop_records"][0]["cause"] == "host_disable"


def test_sto_request_and_a_controller_outside_run_without_request_are_torque_off():
    node, controller = _moving_node()
    for request in (StopRequest.STO, StopRequest.NONE):
        k = node.plant.periods
        node.begin_sample(0.0)
        _genuine(node, _command(k, controller, NodeState.READY, request, q15=500), 0.0)
        node.end_sample()
        assert node.log.column("torque_q15").tolist()[-1] == 0 and node.plant.applied_torque_nm == 0.0
    assert node.torque_outside_run == 2 and node.summary()["stop_records"][0]["function"] == "STO"


def test_the_end_of_run_stop_brakes_the_hub_and_logs_no_step():
    node, _ = _moving_node(samples=30)
    steps = node.log.steps
    node.finish_run(3.0)
    record = node.summary()["stop_records"][0]
    assert (record["cause"], record["function"]) == ("end_of_run", "SS2") and node.log.steps == steps
    assert record["settled_s"] is not None and record["settled_s"] < SETTLED_BOUND_S and record["drift_rad"] < 0.003


def test_losing_the_encoder_during_a_stop_is_sto():
    node, controller = _moving_node()
    node.begin_sample(0.0)
    _genuine(node, _command(node.plant.periods, controller, NodeState.FAULT, StopRequest.SS2), 0.0)
    node.end_sample()
    node.plant.encoder.read = lambda angle_rad, time_s: None  # the drive's own encoder is gone
    for _ in range(3):
        node.begin_sample(0.0)
        node.end_sample()
    assert node.safe_stop.drive.torque_off and node.log.column("torque_q15").tolist()[-3:] == [0, 0, 0]
    assert node.summary()["stop_records"][0]["function"] == "SS2+STO"


def test_a_drive_profile_without_its_own_fault_stop_keeps_sto():
    class Profile(PlantNode):
        pass

    class Braking(PlantNode):
        fault_stop = StopFunction.SS1

    assert (PlantNode.fault_stop, PlantNode.end_of_run_stop) == (StopFunction.SS2, StopFunction.SS2)
    assert (Profile.fault_stop, Profile.end_of_run_stop) == (StopFunction.STO, StopFunction.STO)
    assert (Braking.fault_stop, Braking.end_of_run_stop) == (StopFunction.SS1, StopFunction.STO)


def test_the_latched_stop_ends_when_a_drive_profile_clears_its_latch():
    """An emulated drive's fault reset clears ``tripped`` itself: its torque must flow again."""
    node, controller = _node(), Encoder(0)
    for _ in range(10):  # silent controller: the watchdog trips
        node.begin_sample(0.0)
        node.end_sample()
    assert node.tripped and node.safe_stop.active
    node.tripped = False  # what EmulatedCiA402Plant._set_state does on a fault reset
    node.begin_sample(0.0)
    _genuine(node, _torque(node.plant.periods, 1000, controller), 0.0)
    node.end_sample()
    assert not node.safe_stop.active and node.log.column("torque_q15").tolist()[-1] == 1000


def test_a_forged_run_answer_ahead_of_the_controllers_stop_request_latches_the_plants_stop():
    """Without the check a forged RUN frame answering first would end the stop the controller asked for."""
    node, controller = _moving_node()
    rogue = Encoder(0)
    k = node.plant.periods
    node.begin_sample(0.0)
    # the forged frame takes the genuine one's next E2E counter; the genuine one comes with the counter after it
    # (as after a frame of its own lost on the link), so E2E passes both and only the sample tells them apart
    node.on_frame(rogue.encode("TorqueCommand", {"torque_q15": 32767, "sample_counter": k, "controller_state": 2},
                               counter=k % 16), 0.0)
    _genuine(node, controller.encode("TorqueCommand", {"torque_q15": 0, "sample_counter": k, "controller_state": 3,
                                                      "stop_request": StopRequest.SS2}, counter=(k + 1) % 16), 0.0)
    node.end_sample()
    assert node.tripped and node.conflicts == 1
    assert node.log.column("torque_q15").tolist()[-1] != 32767



def test_a_stop_after_a_stop_for_one_sample_is_the_next_state_and_a_run_answer_after_it_a_second_sender():
    """The controller's sensor timeout (FAULT) and the host's reset (READY) both name the sample after the last one
    answered while the plant stalled: the second stop is obeyed and counted stale, no latch (main latched it as a
    second sender, ``conflicts`` 6-9 in a recovered run). A RUN answer to the sample a stop answered still latches."""
    node, controller = _moving_node()
    k = node.plant.periods
    node.begin_sample(0.0)
    _genuine(node, _command(k, controller, NodeState.FAULT, StopRequest.SS2), 0.0)
    _genuine(node, _command(k, controller, NodeState.READY, StopRequest.SS2), 0.0)
    assert node.conflicts == 0 and not node.tripped and node.stale_torque == 1
    _genuine(node, _torque(k, 1000, controller), 0.0)
    node.end_sample()
    assert node.conflicts == 1 and node.tripped and node.safe_stop.active

class _Waiting(can.BusABC):
    """A bus whose receive queue holds ``frames`` already (what came while the plant ran late)."""

    def __init__(self, frames):
        self._frames = list(frames)
        super().__init__(channel="waiting")

    def _recv_internal(self, timeout):
        return (self._frames.pop(0) if self._frames else None), True

    def send(self, msg, timeout=None):
        raise AssertionError("the plant sends nothing here")


@pytest.mark.parametrize("drained", [True, False])
def test_frames_waiting_at_a_deadline_are_taken_before_the_sample_ends(drained):
    """The plant took the answer to sample 0 (due a SecOcAuth at 1 kHz: one in 4), then ran late: sample 1 starts
    after its own end's deadline. The authenticator, waiting in the queue, is taken first (``drain``); ending the
    sample without it would count it missing and latch the plant's stop on the plant's own lateness."""
    node, encoder, sender = _node(period_s=0.001), Encoder(0), SecOcSender(KEY)
    assert node.torque_auth_every == 4
    node.begin_sample(0.0)
    answer = _torque(0, 1000, encoder)
    node.on_frame(answer, 0.0005)
    node.end_sample()
    node.begin_sample(0.0025, lateness_s=0.0015)
    bus = _Waiting([sender.authenticate("TorqueCommand", [answer])])
    if drained:
        drain(node, bus)
    node.end_sample()
    assert node.tripped is not drained and node.torque_auth_missing == int(not drained)
    assert node.decoder.counters.accepted == 1 + drained


def test_drain_takes_at_most_its_limit_of_waiting_frames():
    node, encoder = _node(), Encoder(0)
    heartbeats = [encoder.encode("HeartbeatController", {"node_state": 2, "protocol_version": 5}) for _ in range(10)]
    bus = _Waiting(heartbeats)
    drain(node, bus, max_frames=4)
    assert node.decoder.counters.received == 4 and len(bus._frames) == 6


def _khz_node():
    """A plant node at 1 ms with the real-time watchdog scaled to the period (6.25 ms)."""
    return PlantNode(Plant(PlantConfig(period_s=0.001)), parse_reference("step:0.5"), key=KEY,
                     watchdog_timeout_s=WATCHDOG_TIMEOUT_S * 0.001 / 0.008)


def _late_run(node, lag, late=range(10, 20), samples=40, authenticate=True):
    """``samples`` samples at 1 kHz answered in time, except that the answer to each sample in ``late`` arrives
    ``lag`` samples late (during sample k + lag, before that sample's own answer); the q15 of the answer to k is
    100 + k. Returns the q15 logged per sample."""
    controller = Encoder(0)
    for k in range(samples):
        node.begin_sample(0.0)
        if k - lag in late:
            frame = _torque(k - lag, 100 + k - lag, controller)
            _genuine(node, frame, 0.0) if authenticate else node.on_frame(frame, 0.0)
        if k not in late:
            _genuine(node, _torque(k, 100 + k, controller), 0.0)
        node.end_sample()
    return node.log.column("torque_q15").tolist()


def test_at_1khz_a_controller_answering_late_for_ten_samples_keeps_the_run_answered_after_it():
    """Run a-3 of the 1 kHz benchmark, scripted: a host stall made the controller answer each sample about a period
    late for a stretch (each answer reached the plant after its sample ended). Before, no answer was taken, the
    6.25-ms watchdog tripped after six samples and latched the plant's SS2, so every later answer was stale: 9,826 of
    10,000 samples unanswered. A late answer is the newest command now (held from the sample it arrives in) and feeds
    the watchdog: only the late samples are unanswered, no trip, the answers after the stretch are applied."""
    node = _khz_node()
    torque = _late_run(node, lag=1)
    answered = node.log.column("answered").tolist()
    assert node.watchdog_trips == 0 and not node.tripped and node.safe_stop.summary()["stops"] == 0
    assert [k for k, a in enumerate(answered) if not a] == list(range(10, 20))
    assert node.late_torque == 10 and node.stale_torque == 0 and node.summary()["late_torque"] == 10
    assert torque[10] == 109 and torque[11:20] == [100 + k - 1 for k in range(11, 20)]  # held: the newest command
    assert torque[20:] == [100 + k for k in range(20, 40)]


def test_at_1khz_answers_later_than_the_watchdog_horizon_or_none_still_trip_it_within_6_25_ms():
    """The bound is kept: answers that arrive more than the 6.25-ms horizon after their sample are not taken (the
    watchdog counts from the sample an answer answers), and a silent controller trips it, both within 6.25 ms of the
    last sample answered."""
    for lag in (7, None):
        node = _khz_node()
        _late_run(node, lag=lag if lag is not None else 10**6)
        watchdog = node.log.column("watchdog").tolist()
        assert node.watchdog_trips == 1 and node.late_torque == 0
        assert watchdog.index(True) - 9 == 7  # the last answer: sample 9; 7 ms later 6.25 ms had passed
        assert node.summary()["stop_records"][0]["cause"] == "watchdog"


def test_a_late_answer_whose_authenticator_never_comes_latches_the_plants_stop():
    """A late answer due a SecOcAuth (one in 4 at 1 ms) is held to the same rule as one in time: without its
    authenticator by the end of the sample after the one it was taken in, the plant's own stop."""
    node = _khz_node()
    _late_run(node, lag=1, late=range(12, 13), samples=16, authenticate=False)  # 12: an authenticated sample
    assert node.tripped and node.torque_auth_missing == 1
    assert [r["cause"] for r in node.summary()["stop_records"]] == ["unauthenticated"]


class _AnsweringBus(can.BusABC):
    """A bus for ``run_lockstep`` that answers every SensorFrame written to it with the genuine controller's
    TorqueCommand (and its SecOcAuth when due) and records each write (``send``: one frame)."""

    def __init__(self):
        super().__init__(channel="answering")
        self.writes, self._answers, self._sensors = [], [], 0
        self._encoder, self._decoder, self._sender = Encoder(0), Decoder(0), SecOcSender(KEY)

    def send(self, msg, timeout=None):
        self._write([msg])

    def _write(self, msgs):
        self.writes.append([(m.arbitration_id, bytes(m.data)) for m in msgs])
        for msg in msgs:
            decoded = self._decoder.decode(msg)
            if decoded is not None and decoded.name == "SensorFrame":  # sample k = the k-th SensorFrame
                k = self._sensors
                self._sensors += 1
                torque = _torque(k, 1000 + 7 * k, self._encoder)
                self._answers += [torque, self._sender.authenticate("TorqueCommand", [torque])]

    def _recv_internal(self, timeout):
        return (self._answers.pop(0) if self._answers else None), True


class _AnsweringBurstBus(_AnsweringBus):
    def send_many(self, msgs, timeout=None):
        self._write(list(msgs))


def test_the_lockstep_loop_writes_each_sample_once_on_a_burst_bus_and_the_same_frames_as_one_by_one():
    """``run_lockstep`` over a bus with ``send_many``: one write a sample (the last sample's deferred frames, the
    Setpoint when due, the sensor frames, the sample's SecOcAuth), one more for the last sample's deferred
    frames; the frames, their bytes and order are those the loop sends one by one on a CAN bus, and the plant's
    record (every logged number) is the same."""
    from hil.can.fault_injection import SendPath
    from hil.nodes.plant_node import run_lockstep

    steps, records, streams = 40, [], []
    for bus in (_AnsweringBus(), _AnsweringBurstBus()):
        node = _node()
        run_lockstep(node, bus, SendPath(bus), steps, lambda: False)
        streams.append([frame for write in bus.writes for frame in write])
        records.append(node.log.records())
        bus.shutdown()
        assert node.log.steps == steps and node.watchdog_trips == 0
    assert len(bus.writes) == steps + 1 and all(len(write) >= 2 for write in bus.writes)
    sensor_id = Encoder(0).encode("SensorFrame", {"encoder_counts": 0}).arbitration_id
    assert [sum(frame[0] == sensor_id for frame in write) for write in bus.writes] == [1] * steps + [0]
    assert streams[0] == streams[1] and len(streams[0]) > 4 * steps
    for name in ("time_s", "tip_rad", "hub_rad", "torque_q15", "applied_torque_nm", "answered"):
        assert np.array_equal(records[0][name], records[1][name])
    assert set(records[1]["torque_q15"][1:]) != {0}
