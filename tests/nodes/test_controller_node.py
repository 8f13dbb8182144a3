"""The controller node core: frames in, frames out, never crashing on bad input."""

import time

import can
import pytest

from firmware_model.interface import ControllerState
from hil.can.contract import AckResult, FaultCode, StopRequest
from hil.can.protocol import Decoder, Encoder, frame_id
from hil.can.secoc import Key, SecOcSender
from hil.core.settings import SimSettings, prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.plant_node import PlantNode
from hil.studies.closed_loop import ClosedLoop

KEY = Key(bytes(range(16)))


class _Host:
    """The host side in a test: each command with its SecOcAuth, straight into a node."""

    def __init__(self, key=KEY):
        self.encoder, self.secoc = Encoder(0), SecOcSender(key)

    def send(self, node, name, signals, now_s=0.0):
        """Every frame ``node`` answers the command and its authenticator with."""
        frames = self.secoc.secure(name, self.encoder.encode(name, signals))
        return [out for frame in frames for out in node.on_frame(frame, now_s)]


def _node(kind="float"):
    parts = prepare(SimSettings(controller=kind, duration_s=1.0))
    return ControllerNode(parts.controller, key=KEY), parts


def _enable(node, host, now_s=0.0):
    return host.send(node, "ModeCommand", {"command": 1}, now_s)


def test_sensor_frame_answered_with_torque_for_that_sample():
    node, _ = _node()
    host, plant = _Host(), Encoder(0)
    _enable(node, host)
    out = node.on_frame(plant.encode("SensorFrame", {"encoder_counts": 0}, counter=5), 0.001)
    signals = Decoder(0).decode(out[0]).signals
    assert Decoder(0).decode(out[0]).name == "TorqueCommand"
    assert signals["sample_counter"] == 5 and signals["controller_state"] == int(ControllerState.RUN)
    names = [Decoder(0, ["TelemetryCost", "TelemetryStatus", "TelemetryTiming", "HeartbeatController"]).decode(f)
             for f in node.poll(0.002)]
    assert {d.name for d in names if d} == {"TelemetryCost", "TelemetryStatus", "TelemetryTiming", "HeartbeatController"}


@pytest.mark.parametrize("frame", [
    can.Message(arbitration_id=0x690, data=bytes(8), is_extended_id=True),          # extended id
    can.Message(arbitration_id=0x111, data=bytes(8), is_extended_id=False),         # other node id
    can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False),         # unknown id
    can.Message(arbitration_id=0x690, data=bytes(3), is_extended_id=False),         # wrong length
    can.Message(arbitration_id=0x690, data=bytes(8), is_extended_id=False),         # bad CRC
    can.Message(arbitration_id=0x690, is_remote_frame=True, dlc=8, is_extended_id=False),
])
def test_malformed_and_foreign_frames_are_counted_and_dropped(frame):
    node, _ = _node()
    _enable(node, _Host())
    assert node.on_frame(frame, 0.001) == []
    c = node.counters()
    assert c["received"] == 3 and c["accepted"] == 2 and c["dropped"] == 1  # enable, its SecOcAuth, the frame


@pytest.mark.parametrize("name, signals", [("PlantTruthAngles", {"sample_counter": 1, "tip_angle_rad": 1.0}),
                                           ("PlantTruthModal", {"sample_counter": 1, "mode_index": 1,
                                                                "modal_coordinate": 1e-3})])
def test_plant_truth_is_never_read(name, signals):
    node, _ = _node()
    truth = Encoder(0).encode(name, signals, scaling=True)
    assert node.on_frame(truth, 0.0) == [] and node.counters()["ignored"] == 1


def test_sensor_timeout_latches_fault_in_run_only():
    node, _ = _node()
    node.poll(0.0)
    node.poll(10.0)
    assert node.state != ControllerState.FAULT  # not enabled: no timeout
    _enable(node, _Host(), 10.0)
    node.poll(10.0 + node.sensor_timeout_s / 2)
    assert node.state == ControllerState.RUN
    node.poll(10.0 + node.sensor_timeout_s)
    assert node.state == ControllerState.FAULT and node.stats.sensor_timeouts == 1


def _node_1khz(max_age_s=0.001, last_sample=None):
    """A controller node at 1 ms with the CLI's real-time settings: the sensor timeout scaled (6.25 ms), frames older
    than a period stale (``max_age_s``)."""
    from hil.core.plant import PlantConfig
    from hil.nodes.timing import scaled_to_period

    parts = prepare(SimSettings(controller="fixed", duration_s=1.0, plant=PlantConfig(period_s=0.001)))
    timeout_s = scaled_to_period(parts.config.sensor_timeout_s, 0.001)
    return ControllerNode(parts.controller, key=KEY, sensor_timeout_s=timeout_s, max_age_s=max_age_s,
                          last_sample=last_sample)


def _enable_fresh(node, now_s):
    """The host's enable stamped ``now_s`` (a node with a max age drops older frames)."""
    encoder, secoc = Encoder(0), SecOcSender(KEY)
    for frame in secoc.secure("ModeCommand", encoder.encode("ModeCommand", {"command": 1}, timestamp_s=now_s),
                              timestamp_s=now_s):
        node.on_frame(frame, now_s)
    assert node.state == ControllerState.RUN


def _authenticated_sample(node, k, now_s, plant, secoc, check_s=None):
    """Sensor sample k at ``now_s`` and its SecOcAuth, checked at ``check_s`` (default ``now_s``), as the node's loop
    feeds them (the authenticator after the answer)."""
    sensor = plant.encode("SensorFrame", {"encoder_counts": k}, counter=k % 16, timestamp_s=now_s)
    auth = secoc.authenticate("SensorFrame", [sensor], fv=k, timestamp_s=now_s)
    out = node.on_frame(sensor, now_s)
    node.on_frame(auth, now_s if check_s is None else check_s)
    return out


def test_at_1khz_the_start_up_grace_covers_the_first_sample_and_a_sensor_loss_then_faults_in_6_25_ms():
    """From the enable to the first fresh sample the timeout is the paper's 50 ms (the plant starts on the RUN
    heartbeat); after it a plant that stops sending faults the controller within the scaled 6.25 ms, not later."""
    from hil.nodes.controller_node import STARTUP_SENSOR_TIMEOUT_S

    node, plant, secoc = _node_1khz(), Encoder(0), SecOcSender(KEY)
    assert node.sensor_timeout_s == pytest.approx(0.05 * 0.001 / 0.008)
    _enable_fresh(node, 10.0)
    node.poll(10.0 + 0.02)  # 20 ms without a sample: beyond 6.25 ms, inside the grace
    assert node.state == ControllerState.RUN and node.sensor_timeout_now_s == STARTUP_SENSOR_TIMEOUT_S
    for k in range(4):
        t = 10.021 + k * 0.001
        _authenticated_sample(node, 2 * k, t, plant, secoc)
        node.poll(t)
    last_s = 10.021 + 3 * 0.001
    assert node.state == ControllerState.RUN and node.sensor_timeout_now_s == node.sensor_timeout_s
    node.poll(last_s + node.sensor_timeout_s - 1e-4)
    assert node.state == ControllerState.RUN
    node.poll(last_s + node.sensor_timeout_s + 1e-9)  # within the bound (1e-9: the float sum)
    assert node.state == ControllerState.FAULT and node.stats.sensor_timeouts == 1


def test_a_plant_that_never_starts_faults_the_controller_at_the_end_of_the_grace():
    from hil.nodes.controller_node import STARTUP_SENSOR_TIMEOUT_S

    node = _node_1khz()
    _enable_fresh(node, 10.0)
    node.poll(10.0 + STARTUP_SENSOR_TIMEOUT_S - 1e-4)
    assert node.state == ControllerState.RUN
    node.poll(10.0 + STARTUP_SENSOR_TIMEOUT_S)
    assert node.state == ControllerState.FAULT and node.stats.sensor_timeouts == 1


def test_a_sample_authenticator_checked_after_a_step_longer_than_the_max_age_still_counts():
    """At 1 kHz frames older than 1 ms are stale; the sample's SecOcAuth is checked only after the step on it (here
    1.5 ms later: a slow first step), yet it authenticates the sample (its age is the step's, not the data's), while a
    sensor frame that waited that long is dropped."""
    node, plant, secoc = _node_1khz(), Encoder(0), SecOcSender(KEY)
    _enable_fresh(node, 10.0)
    assert _torque_commands(_authenticated_sample(node, 0, 10.001, plant, secoc, check_s=10.0025))
    assert node.secoc.stats.authenticated == 2 and node.sensor_timeout_now_s == node.sensor_timeout_s  # sample fresh
    late = plant.encode("SensorFrame", {"encoder_counts": 1}, counter=1, timestamp_s=10.003)
    assert node.on_frame(late, 10.0045) == [] and node.counters()["stale"] == 1


def _ack(frames):
    """The one ParamAck, the last frame (a ModeCommand after a step not polled yet sends that step's telemetry first)."""
    (frame,) = [f for f in frames if f.arbitration_id == frame_id("ParamAck")]
    assert frame is frames[-1]
    decoded = Decoder(0, ["ParamAck"]).decode(frame)
    return decoded.signals


@pytest.mark.parametrize("kind", ["float", "fixed", "c"])
def test_param_command_applied_in_init_refused_in_run_invalid_out_of_range(kind):
    node, _ = _node(kind)
    host = _Host()
    ack = _ack(host.send(node, "ParamCommand", {"param_id": 4, "param_value": 250_000}, 0.0))
    assert ack == {"crc": ack["crc"], "counter": 0, "request": 1, "param_id": 4, "result": 0, "param_value": 250_000}
    assert node.controller.config.learning_rate == 250_000 * 1e-6
    assert _ack(host.send(node, "ParamCommand", {"param_id": 1, "param_value": -1}, 0.0))["result"] == 2
    assert _ack(host.send(node, "ParamCommand", {"param_id": 10, "param_value": 1}, 0.0))["result"] == 2
    _enable(node, host)
    assert _ack(host.send(node, "ParamCommand", {"param_id": 2, "param_value": 3_000_000}, 0.0))["result"] == 1
    assert node.controller.config.q == 1.0 and node.controller.config.r == 1.0
    s = node.stats
    assert (s.param_accepted, s.param_refused, s.refused) == (1, 3, 3)


def test_reset_weights_refused_in_run_then_restores_the_initial_checksum():
    node, parts = _node("fixed")
    initial = node.controller.telemetry()["weight_crc32"]
    host, plant = _Host(), Encoder(0)
    _enable(node, host)
    for k in range(20):
        node.on_frame(plant.encode("SensorFrame", {"encoder_counts": 40 * k, "strain_adc_0": 5 * k}, counter=k % 16), 0.0)
    assert node.controller.telemetry()["weight_crc32"] != initial
    assert _ack(host.send(node, "ModeCommand", {"command": 6}, 0.0))["result"] == 1
    host.send(node, "ModeCommand", {"command": 2}, 0.0)
    ack = _ack(host.send(node, "ModeCommand", {"command": 6}, 0.0))
    assert (ack["request"], ack["result"]) == (2, 0)
    assert node.controller.telemetry()["weight_crc32"] == initial
    assert (node.stats.param_accepted, node.stats.param_refused) == (1, 1)


def test_baseline_answers_learning_parameters_as_invalid_and_has_no_weights_to_reset():
    node, _ = _node("baseline")
    host = _Host()
    assert _ack(host.send(node, "ParamCommand", {"param_id": 4, "param_value": 1000}, 0.0))["result"] == 2
    assert _ack(host.send(node, "ParamCommand", {"param_id": 3, "param_value": 1000}, 0.0))["result"] == 0
    assert _ack(host.send(node, "ModeCommand", {"command": 6}, 0.0))["result"] == 1


def test_learning_rate_sent_before_enable_gives_the_torques_of_a_controller_built_with_it():
    """Cores wired directly: ParamCommand learning_rate before enable == an in-process loop with that rate."""
    raw = 400_000
    settings = SimSettings(controller="fixed", duration_s=1.0)
    changed = SimSettings(controller="fixed", duration_s=1.0, controller_settings={"learning_rate": raw * 1e-6})
    expected = _closed_loop_torques(changed)
    assert expected != _closed_loop_torques(settings)
    b = prepare(settings)
    plant, controller = PlantNode(b.plant, b.reference, key=KEY), ControllerNode(b.controller, key=KEY)
    host = _Host()
    assert _ack(host.send(controller, "ParamCommand", {"param_id": 4, "param_value": raw}, 0.0))["result"] == 0
    _enable(controller, host)
    assert _wired(plant, controller, len(expected)) == expected


def _closed_loop_torques(settings):
    a = prepare(settings)
    return ClosedLoop(a.plant, a.controller, a.reference).run(settings.duration_s).torque_q15


def _wired(plant, controller, steps):
    for _ in range(steps):
        for frame in plant.begin_sample(0.0):
            for answer in controller.on_frame(frame, 0.0):
                plant.on_frame(answer, 0.0)
        controller.poll(0.0)
        plant.end_sample()
    return plant.log.column("torque_q15").tolist()


@pytest.mark.parametrize("kind", ["fixed", "baseline"])
def test_cores_wired_directly_reproduce_closed_loop(kind):
    settings = SimSettings(controller=kind, duration_s=1.0)
    a = prepare(settings)
    expected = ClosedLoop(a.plant, a.controller, a.reference).run(1.0).torque_q15
    b = prepare(settings)
    plant, controller = PlantNode(b.plant, b.reference, key=KEY), ControllerNode(b.controller, key=KEY)
    _enable(controller, _Host())
    assert _wired(plant, controller, len(expected)) == expected


def _serve(controller, plant_node, samples, now_s):
    """Run ``samples`` plant samples through ``controller``; how many torque answers the plant accepted."""
    accepted = 0
    for _ in range(samples):
        now_s += 0.008
        for frame in plant_node.begin_sample(now_s):
            for answer in controller.on_frame(frame, now_s):
                stale = plant_node.stale_torque
                plant_node.on_frame(answer, now_s)
                accepted += plant_node.stale_torque == stale and answer.arbitration_id == frame_id("TorqueCommand")
        for frame in controller.poll(now_s):
            plant_node.on_frame(frame, now_s)
        for frame in plant_node.end_sample():  # deferred frames: truth (ignored) and the heartbeat
            controller.on_frame(frame, now_s)
    return accepted


def _plant():
    parts = prepare(SimSettings(controller="float", duration_s=10.0))
    return PlantNode(parts.plant, parts.reference, key=KEY)


def test_reset_and_enable_resync_the_sample_counter_after_a_plant_restart():
    """A restarted plant counts from 0 again; the controller's tracker is 500 ahead (a multiple of 16 off
    after the wrap). Without a resync none of its answers match; after the host's reset + enable all do."""
    node, _ = _node()
    host = _Host()
    _enable(node, host)
    assert _serve(node, _plant(), 500, 0.0) == 500
    restarted = _plant()
    assert _serve(node, restarted, 100, 10.0) == 0
    host.send(node, "ModeCommand", {"command": 5}, 20.0)  # reset: the one resync path (host only)
    _enable(node, host, 20.0)
    again = _plant()
    assert _serve(node, again, 100, 20.0) == 100


def _stall(plant_node, samples):
    """The plant runs on while the controller hears nothing (a SIGSTOPped controller)."""
    for _ in range(samples):
        plant_node.begin_sample(0.0)
        plant_node.end_sample()


@pytest.mark.parametrize("gap", [16, 48, 125])
def test_reset_and_enable_resync_after_a_gap_of_16_samples_or_more(gap):
    """After a gap the 4-bit rolling counter is ambiguous: the tracker is a multiple of 16 off and no answer
    matches, even after reset alone; the plant's heartbeat (uptime = plant time) reseeds it after the host's
    reset, the plant's watchdog re-arms on the controller's authenticated reset -> RUN answers, and the answers are
    accepted again."""
    node, _ = _node()
    host = _Host()
    _enable(node, host)
    plant = _plant()
    assert _serve(node, plant, 200, 0.0) == 200
    _stall(plant, gap)
    assert plant.tripped
    assert _serve(node, plant, 50, 1.6 + gap * 0.008) == 0  # before: 0 of 50 accepted
    now_s = 10.0
    for frame in host.send(node, "ModeCommand", {"command": 5}, now_s):  # the reset's authenticated stop (INIT)
        plant.on_frame(frame, now_s)
    for frame in node.poll(now_s):
        plant.on_frame(frame, now_s)
    _enable(node, host, now_s)
    accepted = _serve(node, plant, 100, now_s)
    # the plant re-arms on the controller's first authenticated RUN answer (protocol version 5; the heartbeat
    # before) and sends its own heartbeat with the next sample, which reseeds the controller: from then on
    # every answer is accepted and applied
    assert accepted >= 98 and node.drive.stats.resyncs == 1 and plant.rearms == 1
    assert not plant.tripped and all(plant.log.column("answered").tolist()[-98:])


def test_a_loop_gap_beyond_the_sensor_timeout_is_a_harness_overrun():
    node, _ = _node()
    for gap_s in (0.002, 0.003, 0.049):
        node.note_gap(gap_s)
    assert node.stats.harness_overruns == 0 and node.stats.worst_gap_s == 0.049
    node.note_gap(node.sensor_timeout_s + 0.001)
    node.note_gap(0.3)
    assert node.stats.harness_overruns == 2 and node.stats.worst_gap_s == 0.3
def _retained_and_transient_bytes(call, frames, between):
    """Per ``call(frame)``: bytes still allocated after it returned, and its peak above the start (tracemalloc)."""
    import tracemalloc

    retained, transient = [], []
    tracemalloc.start()
    try:
        for frame in frames:
            before = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            call(frame)
            after, peak = tracemalloc.get_traced_memory()
            retained.append(after - before)
            transient.append(peak - before)
            between()
    finally:
        tracemalloc.stop()
    return retained, transient


def test_the_sensor_to_torque_path_keeps_nothing_per_step():
    """A list append, a log line or a per-frame string kept on the path would leave bytes behind every step.

    The deferred work (poll: telemetry, the step-time record) runs between the measured calls.
    Python allocates the frame objects themselves (decoded signals, the Measurement, the torque
    frame); they are gone when the call returns, and stay within a few kB while it runs.
    """
    import statistics

    node, _ = _node("fixed")
    host, plant, secoc = _Host(), Encoder(0), SecOcSender(KEY)
    _enable(node, host)
    sensors = [plant.encode("SensorFrame", {"encoder_counts": 3 * k, "strain_adc_0": 7 * k % 100}, counter=k % 16)
               for k in range(3000)]
    frames = [(s, secoc.authenticate("SensorFrame", [s], fv=k)) for k, s in enumerate(sensors)]
    clock = iter(0.008 * k for k in range(1, 10_000))
    for sensor, auth in frames[:500]:  # warm up: caches, E2E state, first telemetry
        now = next(clock)
        node.on_frame(sensor, now)
        node.on_frame(auth, now)
        node.poll(now)
    now_s = [0.0]

    def step(pair):
        now_s[0] = next(clock)
        assert len(node.on_frame(pair[0], now_s[0])) == 2  # the TorqueCommand and its SecOcAuth (version 5)
        assert node.on_frame(pair[1], now_s[0]) == []  # the authenticator, checked after the torque answer

    retained, transient = _retained_and_transient_bytes(step, frames[500:], lambda: node.poll(now_s[0]))
    assert node.state == ControllerState.RUN and node.secoc.stats.authenticated == 3001  # enable + 3000 samples
    assert statistics.median(retained) <= 0 and sum(r > 0 for r in retained) < len(retained) // 2
    assert statistics.median(transient) < 8192


def test_a_step_time_kept_on_the_path_would_be_seen():
    """The check above can fail: the same measurement on a path that appends one float per step."""
    import statistics

    kept = []
    frames = [float(k) + 0.5 for k in range(2000)]
    retained, _ = _retained_and_transient_bytes(lambda x: kept.append(x * 1.5), frames, lambda: None)
    assert statistics.median(retained) >= 24


def test_the_answer_is_the_torque_frame_alone_and_its_authenticator_follows_it():
    """``answer`` gives the TorqueCommand; ``follow_up`` its SecOcAuth, which the plant's receiver verifies for
    exactly that frame; ``on_frame`` is the two in one list; nothing is left to follow a frame without an answer."""
    from hil.can.secoc import SecOcReceiver

    node, _ = _node("fixed")
    host, plant = _Host(), Encoder(0)
    _enable(node, host)
    assert node.follow_up(0.0) == []
    sensor = plant.encode("SensorFrame", {"encoder_counts": 120, "strain_adc_0": 30}, counter=4)
    answer = node.answer(sensor, 0.008)
    assert [f.arbitration_id for f in answer] == [frame_id("TorqueCommand")]
    follow = node.follow_up(0.008)
    assert [f.arbitration_id for f in follow] == [frame_id("SecOcAuth")] and node.follow_up(0.008) == []
    receiver, decoder = SecOcReceiver(KEY), Decoder(0, ["SecOcAuth"])
    receiver.offer("TorqueCommand", answer)
    assert receiver.verify(decoder.decode(follow[0])) == ("TorqueCommand", tuple(answer))
    twin, _ = _node("fixed")  # the same frames through on_frame: the same bytes, in that order
    _enable(twin, _Host())
    together = twin.on_frame(sensor, 0.008)
    assert [bytes(f.data) for f in together] == [bytes(f.data) for f in answer + follow]


class _ScriptedBus(can.BusABC):
    """A bus for ``run_controller``: ``recv`` hands out the scripted frames (None: a receive that times out; after
    the script: nothing), ``send`` records the frames in order, each with how many script entries were taken."""

    def __init__(self, frames):
        self.script, self.taken, self.sent = list(frames), 0, []
        super().__init__(channel="scripted")

    def _recv_internal(self, timeout):
        frame = None
        if self.taken < len(self.script):
            self.taken += 1
            frame = self.script[self.taken - 1]
        if frame is None and timeout:
            time.sleep(timeout)  # the receive times out (python-can's recv asks again until its timeout is over)
        return frame, True

    def send(self, msg, timeout=None):
        self.sent.append((self.taken, msg))


def test_the_io_loop_sends_the_torque_frame_then_its_authenticator_before_the_next_frame_is_read():
    """``run_controller``: the answer to a sample leaves first, its MAC is computed after that send and its SecOcAuth
    goes right behind it, before the loop reads the sample's own authenticator; the telemetry only after that."""
    from hil.can.fault_injection import SendPath
    from hil.nodes.controller_node import run_controller

    node, _ = _node("fixed")
    host, plant, secoc = _Host(), Encoder(0), SecOcSender(KEY)
    sensor = plant.encode("SensorFrame", {"encoder_counts": 40, "strain_adc_0": 11}, counter=0)
    enable = host.secoc.secure("ModeCommand", host.encoder.encode("ModeCommand", {"command": 1}))
    bus = _ScriptedBus([*enable, None, sensor, secoc.authenticate("SensorFrame", [sensor], fv=0)])
    authenticate = node.authenticator.authenticate

    def noted(name, frames, **kwargs):  # the MAC's computation, in the order of the sends
        bus.sent.append((bus.taken, f"MAC of {name}"))
        return authenticate(name, frames, **kwargs)

    node.authenticator.authenticate = noted
    loops = iter(range(50))
    run_controller(node, bus, SendPath(bus), lambda: next(loops, None) is None, lambda: 0.0, idle_timeout_s=0.0)
    names = {frame_id(n): n for n in ("TorqueCommand", "SecOcAuth", "TelemetryTiming", "ParamAck",
                                      "HeartbeatController")}
    after_sensor = [(taken, m if isinstance(m, str) else names.get(m.arbitration_id)) for taken, m in bus.sent
                    if taken >= 4]
    assert after_sensor[:3] == [(4, "TorqueCommand"), (4, "MAC of TorqueCommand"), (4, "SecOcAuth")]
    telemetry = [taken for taken, name in after_sensor if name == "TelemetryTiming"]
    assert telemetry and min(telemetry) >= 5  # after the sample's authenticator was read
    assert node.secoc.stats.authenticated == 2  # the enable and the sample
    bus.shutdown()


class _ScriptedBurstBus(_ScriptedBus):
    """``_ScriptedBus`` with the UDS transport's ``send_many``: each write (a single frame's too) recorded as the list
    of its frames' names."""

    def send(self, msg, timeout=None):
        self.send_many([msg])

    def send_many(self, msgs, timeout=None):
        self.sent.append((self.taken, [self.names.get(m.arbitration_id) for m in msgs]))


@pytest.mark.parametrize("torque_first", [False, True])
def test_on_a_burst_bus_the_io_loop_writes_what_a_frame_leaves_to_send_at_once(torque_first):
    """``run_controller`` over a bus with ``send_many`` (the UDS transport). Lock-step (``torque_first`` False): the
    torque frame and its SecOcAuth leave in ONE write, torque first, before the loop reads the sample's own
    authenticator; the next sample's answer, its SecOcAuth, the first step's telemetry (no poll between the two
    samples) and the poll that follows the second answer (the second step's telemetry) in one write too, in that
    order. Real time (``torque_first``): the torque frame alone first, the rest of the answer in one write behind it;
    then the frames already waiting are taken (the sample's own authenticator: ``_take_waiting``, before the sensor
    timeout is judged) and the poll's frames leave after them — an answer never waits behind the frames queued after
    it."""
    from hil.can.fault_injection import SendPath
    from hil.nodes.controller_node import run_controller

    node, _ = _node("fixed")
    host, plant, secoc = _Host(), Encoder(0), SecOcSender(KEY)
    sensors = [plant.encode("SensorFrame", {"encoder_counts": 40 + k, "strain_adc_0": 11}, counter=k) for k in (0, 1)]
    enable = host.secoc.secure("ModeCommand", host.encoder.encode("ModeCommand", {"command": 1}))
    script = [*enable, None]
    for k, sensor in enumerate(sensors):
        script += [sensor, secoc.authenticate("SensorFrame", [sensor], fv=k)]
    bus = _ScriptedBurstBus(script)
    bus.names = {frame_id(n): n for n in ("TorqueCommand", "SecOcAuth", "TelemetryCost", "TelemetryStatus",
                                          "TelemetryTiming", "ParamAck", "HeartbeatController")}
    node.torque_auth_every = 1
    loops = iter(range(50))
    run_controller(node, bus, SendPath(bus), lambda: next(loops, None) is None, lambda: 0.0, idle_timeout_s=0.0,
                   torque_first=torque_first)
    writes = [(taken, names) for taken, names in bus.sent if taken >= 4]
    telemetry = ["TelemetryCost", "TelemetryStatus", "TelemetryTiming"]
    if torque_first:
        assert writes[:5] == [(4, ["TorqueCommand"]), (4, ["SecOcAuth"]), (6, ["TorqueCommand"]),
                              (6, ["SecOcAuth", *telemetry]), (7, telemetry)]
    else:
        assert writes[:2] == [(4, ["TorqueCommand", "SecOcAuth"]),
                              (6, ["TorqueCommand", "SecOcAuth", *telemetry, *telemetry])]
    assert node.secoc.stats.authenticated == 3  # the enable and both samples
    bus.shutdown()


def test_telemetry_sent_with_the_next_answer_reports_the_step_it_names():
    """Two samples with no poll between them (lock-step): the telemetry that rides on the second
    answer is the first step's (its sample counter, cost and state), not the second's."""
    from hil.nodes.controller_node import COST_FULL_SCALE, COST_SIGNALS

    node, _ = _node()
    host, plant = _Host(), Encoder(0)
    _enable(node, host)
    node.on_frame(plant.encode("SensorFrame", {"encoder_counts": 400}, counter=5), 0.001)
    after_first = dict(node.controller.telemetry())
    out = node.on_frame(plant.encode("SensorFrame", {"encoder_counts": -900}, counter=6), 0.002)
    after_second = node.controller.telemetry()
    decoded = {d.name: d.signals for d in (Decoder(0, ["TelemetryCost", "TelemetryTiming"]).decode(f) for f in out) if d}
    assert decoded["TelemetryTiming"]["sample_counter"] == 5

    def wire(t):
        return {s: round(min(COST_FULL_SCALE, max(0.0, float(t[k]))) * 1e4) for s, k in COST_SIGNALS.items()}

    assert wire(after_first) != wire(after_second)  # else the test could not tell the two steps apart
    sent = {s: v for s, v in decoded["TelemetryCost"].items() if s in COST_SIGNALS}  # raw: 1e-4 per count
    assert sent == wire(after_first)


def _torque_commands(frames):
    decoder = Decoder(0, ["TorqueCommand"])
    return [d.signals for d in map(decoder.decode, frames) if d is not None]


def test_every_torque_command_carries_the_stop_request_of_its_state():
    """Protocol version 3 had no stop request: a disabled or faulted controller's zero torque was a coast."""
    node, _ = _node()
    host, plant = _Host(), Encoder(0)
    _enable(node, host)
    run = _torque_commands(node.on_frame(plant.encode("SensorFrame", {"encoder_counts": 0}, counter=5), 0.001))
    assert [(c["controller_state"], c["stop_request"]) for c in run] == [(ControllerState.RUN, StopRequest.NONE)]
    assert _torque_commands(host.send(node, "ModeCommand", {"command": 2}, 0.002)) == []  # the next answer asks
    ready = _torque_commands(node.on_frame(plant.encode("SensorFrame", {"encoder_counts": 0}, counter=6), 0.003))
    assert [(c["controller_state"], c["stop_request"]) for c in ready] == [(ControllerState.READY, StopRequest.SS2)]


def test_a_sensor_timeout_asks_the_plant_for_ss2_at_once():
    """The controller has no sample to answer: the request goes out at once, naming the next sample."""
    node, _ = _node()
    host, plant = _Host(), Encoder(0)
    _enable(node, host)
    node.on_frame(plant.encode("SensorFrame", {"encoder_counts": 0}, counter=0), 0.0)
    frames = node.poll(0.0 + node.sensor_timeout_s + 0.001)
    assert [(c["controller_state"], c["stop_request"], c["fault_code"], c["sample_counter"])
            for c in _torque_commands(frames)] == [(ControllerState.FAULT, StopRequest.SS2, FaultCode.SENSOR_TIMEOUT, 1)]
@pytest.mark.parametrize("kind", ["fixed", "baseline"])
def test_the_report_carries_the_learning_supervisor_counters(kind) -> None:
    from unittest.mock import MagicMock

    from hil.nodes.controller_node import SUPERVISOR_COUNTERS, controller_report

    node, _ = _node(kind)
    telemetry = node.controller.telemetry()
    path = MagicMock()
    path.stats.return_value = {}
    report = controller_report(node, path)
    assert set(report["supervisor"]) == set(SUPERVISOR_COUNTERS)
    expected = {n: telemetry.get(f"supervisor_{n}", 0) for n in SUPERVISOR_COUNTERS}
    assert report["supervisor"] == expected and ("supervisor_freezes" in telemetry) == (kind == "fixed")


@pytest.mark.parametrize("authenticated", [True, False])
def test_after_a_host_stall_the_sensor_timeout_is_judged_on_the_frames_waiting_behind(authenticated):
    """Run b-3 of the 1 kHz benchmark, scripted: the last fresh (authenticated) sample is older than the 6.25-ms
    timeout (both nodes stalled ~4 ms and the stale authenticated sample in between was dropped), and the samples the
    plant caught up with wait in the socket, the authenticated one's SecOcAuth last. Before, the loop ran its periodic
    work right after answering the second of them, with that authenticator unread: a sensor timeout, the controller
    latched in FAULT and every later sample of the run answered with a stop. The frames already waiting are taken
    first now; without the authenticator (a sensor that is not trustworthy) the timeout still trips."""
    from hil.can.fault_injection import SendPath
    from hil.nodes.controller_node import run_controller

    node, plant, secoc = _node_1khz(max_age_s=None), Encoder(0), SecOcSender(KEY)  # script frames: no arrival time
    now_s = time.time()
    _enable_fresh(node, now_s)
    _authenticated_sample(node, 0, now_s, plant, secoc)
    node._last_sensor_s = now_s - 2 * node.sensor_timeout_s  # the stall: that fresh sample is past the timeout now
    waiting = [plant.encode("SensorFrame", {"encoder_counts": k}, counter=k) for k in (1, 2)]
    auth = [secoc.authenticate("SensorFrame", [waiting[1]], fv=2)] if authenticated else []
    bus = _ScriptedBus([*waiting, *auth])
    loops = iter(range(2))  # two turns: the samples; what the second turn's periodic work sees decides
    run_controller(node, bus, SendPath(bus), lambda: next(loops, None) is None, lambda: 0.0, idle_timeout_s=0.0)
    answered = [Decoder(0).decode(f).signals for _, f in bus.sent if f.arbitration_id == frame_id("TorqueCommand")]
    assert [a["sample_counter"] for a in answered][:2] == [1, 2]
    assert all(a["controller_state"] == ControllerState.RUN for a in answered[:2])
    if authenticated:
        assert node.state == ControllerState.RUN and node.stats.sensor_timeouts == 0
    else:
        assert node.state == ControllerState.FAULT and node.stats.sensor_timeouts == 1
    bus.shutdown()


@pytest.mark.parametrize("last_sample", [7, 8])
def test_the_sensor_timeout_after_the_runs_last_sample_ends_the_run_and_before_it_faults(last_sample):
    """The plant stops sampling after the run's last sample and the host's disable follows the tap, which trails
    the bus at 1 kHz: every run ended with a sensor timeout after its last sample (FAULT, the verdict's "unexpected
    FAULT"). Once the run's last sample (7) was answered the same timeout, at the same time, stops the drive as the
    host's disable would (READY, the stop request SS2 at once), and the host's late disable is accepted; a plant that
    goes silent one sample before the end (the run's last sample 8) still faults the controller within 6.25 ms."""
    node, plant, secoc = _node_1khz(last_sample=last_sample), Encoder(0), SecOcSender(KEY)
    host = SecOcSender(KEY)

    def mode(command, now_s):
        frame = Encoder(0).encode("ModeCommand", {"command": command}, timestamp_s=now_s)
        return [out for f in host.secure("ModeCommand", frame, timestamp_s=now_s) for out in node.on_frame(f, now_s)]

    mode(1, 10.0)
    for k in range(8):  # one sample in two authenticated at 1 ms: the last fresh one is 6
        now_s = 10.001 + k * 0.001
        sensor = plant.encode("SensorFrame", {"encoder_counts": k}, counter=k, timestamp_s=now_s)
        assert _torque_commands(node.on_frame(sensor, now_s))
        if k % 2 == 0:
            node.on_frame(secoc.authenticate("SensorFrame", [sensor], fv=k, timestamp_s=now_s), now_s)
    fresh_s = 10.001 + 6 * 0.001
    node.poll(fresh_s + node.sensor_timeout_s - 1e-4)
    assert node.state == ControllerState.RUN
    stop = _torque_commands(node.poll(fresh_s + node.sensor_timeout_s + 1e-9))
    assert [s["stop_request"] for s in stop] == [StopRequest.SS2]
    if last_sample == 7:
        assert node.state == ControllerState.READY and node.stats.run_ends == 1 and node.stats.sensor_timeouts == 0
        assert _ack(mode(2, fresh_s + 1.0))["result"] == AckResult.ACCEPTED
    else:
        assert node.state == ControllerState.FAULT and node.stats.sensor_timeouts == 1 and node.stats.run_ends == 0


def test_the_sample_a_timeouts_stop_named_gets_no_second_torque_command():
    """Run g-1 of the 1 kHz benchmark: after a stall the sensor timeout sent its stop at once, naming the sample after
    the last answered (1177), and that sample, already on its way, was then answered with a FAULT TorqueCommand of its
    own: two different frames for one sample, which the plant latches as a second sender (``conflicts``, a "bus attack"
    in the verdict). The stop is that sample's answer now; the samples after it are answered (FAULT, SS2) as before."""
    node, plant, secoc = _node_1khz(), Encoder(0), SecOcSender(KEY)
    _enable_fresh(node, 10.0)
    for k in range(4):
        _authenticated_sample(node, 2 * k, 10.001 + k * 0.001, plant, secoc)
    stop = _torque_commands(node.poll(10.004 + node.sensor_timeout_s + 1e-9))
    assert node.state == ControllerState.FAULT and [s["sample_counter"] for s in stop] == [7]
    answers = {}
    for k in (7, 8):
        now_s = 10.011 + k * 0.0001
        sensor = plant.encode("SensorFrame", {"encoder_counts": k}, counter=k, timestamp_s=now_s)
        answers[k] = _torque_commands(node.on_frame(sensor, now_s))
    assert answers[7] == [] and [(a["sample_counter"], a["stop_request"]) for a in answers[8]] == [(8, StopRequest.SS2)]
