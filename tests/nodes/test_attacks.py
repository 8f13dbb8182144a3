"""Issue 12's attacks on the two node cores, in process: what an attacker without the key can send.
The controller-side attacks run against the Python node and against the firmware image in the emulator
(``CONTROLLERS``).

Each test's docstring says what happened on main (measured there, see ``docs/security.md``); the
assertions show the attack detected and what it still got through (at most one sample of torque).
The attacker encodes with the public DBC (valid CRC, any counter it likes) but has no key.
"""

import math

import pytest

from firmware_model.interface import ControllerState
from flexsim.stop_functions import StopSettings
from hil.can.contract import AckRequest, ModeCode
from hil.can.protocol import Decoder, Encoder, frame_id
from hil.can.secoc import Key, SecOcSender
from hil.core.settings import SimSettings, prepare
from firmware_model.cortex_m.image_runner import image_target_available
from hil.nodes.controller_node import ControllerNode
from hil.nodes.pil_node import PilNode, build_pil_node
from hil.nodes.plant_node import PlantNode

RAW_KEY = bytes(range(16))
KEY = Key(RAW_KEY)
ATTACKER_KEY = Key(bytes(16))  # any key but the deployment's
PERIOD_S = 0.008


CONTROLLERS = ["fixed", pytest.param("pil", marks=pytest.mark.skipif(
    not image_target_available(), reason="no `make image` in firmware_model/c (the C application image)"))]
"""The Python node and the firmware image on the emulated board (``hil.nodes.pil_node``): the same attacks."""


class _Loop:
    """Plant and controller cores wired frame by frame, the host authenticating its commands; ``inject``
    puts an attacker's frames on the bus before or after the plant's frames of a sample. ``kind`` "pil": the
    controller is the firmware image (``PilNode``, its NOW_US the loop's clock)."""

    def __init__(self, kind="fixed"):
        parts = prepare(SimSettings(controller=kind, duration_s=20.0))
        self.plant = PlantNode(parts.plant, parts.reference, key=KEY)
        self.now_s = 0.0
        if kind == "pil":
            self.controller = build_pil_node(parts.config, RAW_KEY, lockstep=False,
                                             sensor_timeout_s=parts.config.sensor_timeout_s, profile="off",
                                             wall_s=lambda: self.now_s)
            for frame in self.controller.poll(self.now_s):  # the boot frames
                self.deliver(frame)
        else:
            self.controller = ControllerNode(parts.controller, key=KEY)
        self.host, self.secoc = Encoder(0), SecOcSender(KEY)
        self.acks = []

    def count(self, name):
        """A counter of the controller: the Python node's (SecOC, decoder, drive link, node) or the image's own."""
        node = self.controller
        if isinstance(node, PilNode):
            return node.image_stats()[name]
        for stats in (node.secoc.stats, node.decoder.counters, node.drive.stats, node.stats):
            if hasattr(stats, name):
                return getattr(stats, name)
        raise KeyError(name)

    def command(self, name, signals):
        for frame in self.secoc.secure(name, self.host.encode(name, signals)):
            self.deliver(frame)

    def deliver(self, frame):
        """``frame`` on the bus: every node that consumes it gets it; answers are delivered in turn."""
        for answer in self.controller.on_frame(frame, self.now_s) if self._for_controller(frame) else []:
            self._answer(answer)
        if frame.arbitration_id in (frame_id("TorqueCommand"), frame_id("HeartbeatController"), frame_id("SecOcAuth")):
            self.plant.on_frame(frame, self.now_s)

    def _answer(self, frame):
        if frame.arbitration_id == frame_id("ParamAck"):
            self.acks.append(Decoder(0, ("ParamAck",)).decode(frame).signals)
        self.deliver(frame)

    def _for_controller(self, frame):
        return frame.arbitration_id in {frame_id(n) for n in self.controller.accepts}

    def sample(self, before=(), after=(), plant_silent=False):
        """One period: attacker frames ``before``, the plant's frames (unless silent), ``after``; poll; end."""
        self.now_s += PERIOD_S
        frames = self.plant.begin_sample(self.now_s)
        for frame in [*before, *([] if plant_silent else frames), *after]:
            self.deliver(frame)
        for frame in self.controller.poll(self.now_s):
            self.deliver(frame)
        return self.plant.end_sample()

    def run(self, samples, **kw):
        for _ in range(samples):
            self.sample(**kw)


def _running_loop(kind="fixed"):
    loop = _Loop(kind)
    loop.command("ModeCommand", {"command": ModeCode.ENABLE})
    loop.run(50)
    assert loop.controller.state == ControllerState.RUN and all(loop.plant.log.column("answered").tolist()[-45:])
    return loop


def test_torque_spoof_with_valid_crc_and_next_counter_latches_the_plant_within_one_sample():
    """Main: a second process's valid-CRC full torque was obeyed in 1,965 of 2,500 samples; PASSED."""
    loop = _running_loop()
    rogue = Encoder(0)
    applied_full = 0
    for i in range(20):
        counter = (loop.controller.encoder._rolling["TorqueCommand"]) % 16  # the genuine frame's next counter
        k = loop.plant.plant.periods % 65536
        forged = rogue.encode("TorqueCommand", {"torque_q15": 32767, "sample_counter": k, "controller_state": 2},
                              counter=counter)
        accepted = loop.plant.decoder.counters.accepted
        loop.sample(before=[forged])
        assert i > 0 or loop.plant.decoder.counters.accepted > accepted  # E2E alone takes the forged frame
        applied_full += loop.plant.log.column("torque_q15").tolist()[-1] == 32767
    assert loop.plant.conflicts >= 1 and loop.plant.tripped
    assert applied_full <= 1  # the first forged answer may land before the genuine one exposes it
    limit_q15 = StopSettings().torque_limit_nm / loop.plant.plant.config.torque_limit_nm * 32768
    assert all(abs(q15) <= limit_q15 for q15 in loop.plant.log.column("torque_q15").tolist()[-19:])


def test_the_forged_torque_attack_ends_with_the_hub_stopped_and_held():
    """Issue 21, measured on protocol version 3: the plant latched zero torque at once, with the hub at
    -0.25 rad/s; the frictionless arm coasted on (tip -4.38 rad at 18 s). Now the latch is the plant's SS2
    on its own encoder: the hub stops and stays."""
    loop = _running_loop()
    rogue = Encoder(0)
    samples = round(4.0 / PERIOD_S)
    for _ in range(samples):
        k = loop.plant.plant.periods % 65536
        counter = loop.controller.encoder._rolling["TorqueCommand"] % 16
        loop.sample(after=[rogue.encode("TorqueCommand", {"torque_q15": 32767, "sample_counter": k,
                                                          "controller_state": 2}, counter=counter)])
    record = loop.plant.summary()["stop_records"][0]
    assert loop.plant.tripped and record["cause"] == "conflict" and record["function"] == "SS2"
    assert abs(record["hub_rate_at_fault_rad_s"]) > 0.05  # the hub was moving: a coast would keep it moving
    assert record["settled_s"] is not None and record["settled_s"] < 1.5  # the 0.1-s mean |hub rate| < 0.01 rad/s
    hub = loop.plant.log.column("hub_rad")[-round(1.0 / PERIOD_S):]
    assert hub.max() - hub.min() < 0.003  # held over the last second (a coast at 0.05 rad/s: 0.05 rad)


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_forged_enable_param_and_reset_with_consecutive_counters_are_refused_and_counted(kind):
    """Main: two frames with consecutive counters always passed: forged enable, learning_rate = 100,
    reset + enable out of FAULT all worked."""
    loop = _Loop(kind)
    rogue, forger = Encoder(0), SecOcSender(ATTACKER_KEY)
    enable = rogue.encode("ModeCommand", {"command": ModeCode.ENABLE})
    loop.deliver(enable)  # no authenticator at all
    for frame in forger.secure("ModeCommand", rogue.encode("ModeCommand", {"command": ModeCode.ENABLE})):
        loop.deliver(frame)  # an authenticator made with another key
    for frame in forger.secure("ParamCommand", rogue.encode("ParamCommand", {"param_id": 4, "param_value": 100_000_000})):
        loop.deliver(frame)
    assert loop.controller.state == ControllerState.INIT and loop.acks == []  # no ParamAck: nothing applied
    assert loop.count("unauthenticated") == 2 and loop.count("authenticated") == 0
    loop.command("ModeCommand", {"command": ModeCode.ENABLE})  # the host's own enable still works
    assert loop.controller.state == ControllerState.RUN


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_a_replayed_authenticated_command_is_refused(kind):
    loop = _Loop(kind)
    frames = loop.secoc.secure("ModeCommand", loop.host.encode("ModeCommand", {"command": ModeCode.ENABLE}))
    for frame in frames:
        loop.deliver(frame)
    loop.command("ModeCommand", {"command": ModeCode.DISABLE})
    for frame in frames:  # recorded enable + its authenticator, sent again
        loop.deliver(frame)
    assert loop.controller.state == ControllerState.READY and loop.count("unauthenticated") == 1


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_a_forged_out_of_order_frame_does_not_make_the_host_disable_drop(kind):
    """Main: one forged out-of-order ModeCommand resynchronised the checker on it, the host's next (real)
    disable was dropped as out of order and the controller stayed in RUN; no acknowledgement told the host."""
    loop = _running_loop(kind)
    forged = Encoder(0).encode("ModeCommand", {"command": ModeCode.LEARNING_OFF}, counter=12)
    loop.deliver(forged)
    loop.acks.clear()
    loop.command("ModeCommand", {"command": ModeCode.DISABLE})
    assert loop.controller.state == ControllerState.READY
    assert [(a["request"], a["param_id"], a["param_value"]) for a in loop.acks] == [
        (AckRequest.MODE_COMMAND, ModeCode.DISABLE, ControllerState.READY)]


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_a_forged_frame_between_a_command_and_its_authenticator_does_not_make_it_fail(kind):
    loop = _Loop(kind)
    genuine, auth = loop.secoc.secure("ModeCommand", loop.host.encode("ModeCommand", {"command": ModeCode.ENABLE}))
    loop.deliver(genuine)
    loop.deliver(Encoder(0).encode("ModeCommand", {"command": ModeCode.RESET}, counter=3))
    loop.deliver(auth)
    assert loop.controller.state == ControllerState.RUN and loop.count("unanswered") == 0


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_a_replayed_16_frame_sensor_cycle_faults_the_controller_at_its_first_authenticator(kind):
    """Main: replaying a recorded 16-frame SensorFrame cycle kept the controller in RUN, 625 of 625 torques
    non-zero over 5 s (the 4-bit counter repeats every 16 samples; the broker re-stamps, so max_age_s is blind)."""
    loop = _running_loop(kind)
    recorded = []
    for _ in range(16):
        loop.now_s += PERIOD_S
        frames = loop.plant.begin_sample(loop.now_s)
        recorded.append([f for f in frames if f.arbitration_id == frame_id("SensorFrame") or _is_sensor_auth(f)])
        for frame in frames:
            loop.deliver(frame)
        for frame in loop.controller.poll(loop.now_s):
            loop.deliver(frame)
        loop.plant.end_sample()
    torques = []
    start_s = loop.now_s
    for cycle in range(40):  # the plant is gone; the attacker plays the recording in a loop
        loop.now_s += PERIOD_S
        for frame in recorded[cycle % 16]:
            for answer in loop.controller.on_frame(frame, loop.now_s):
                if answer.arbitration_id == frame_id("TorqueCommand"):
                    torques.append(Decoder(0, ("TorqueCommand",)).decode(answer).signals)
        loop.controller.poll(loop.now_s)
        if loop.controller.state == ControllerState.FAULT:
            break
    assert loop.controller.state == ControllerState.FAULT
    assert loop.count("out_of_order") == 0  # the 4-bit counter alone let the cycle through
    assert loop.now_s - start_s <= PERIOD_S + 1e-9  # at the first replayed sample's authenticator
    assert loop.count("sensor_auth_failures") == 1
    assert sum(t["torque_q15"] != 0 and t["controller_state"] == ControllerState.RUN for t in torques) <= 1


def _is_sensor_auth(frame):
    decoded = Decoder(0).decode(frame)
    return decoded is not None and decoded.name == "SecOcAuth" and decoded.signals["secured_message"] == 4


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_a_replayed_cycle_without_authenticators_faults_on_the_sensor_timeout(kind):
    loop = _running_loop(kind)
    recorded = [f for f in loop.plant.begin_sample(loop.now_s) if f.arbitration_id == frame_id("SensorFrame")]
    loop.plant.end_sample()
    for _ in range(20):
        loop.now_s += PERIOD_S
        for frame in recorded:
            loop.controller.on_frame(frame, loop.now_s)
        loop.controller.poll(loop.now_s)
    assert loop.controller.state == ControllerState.FAULT and loop.count("sensor_timeouts") == 1


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_a_second_sender_on_the_sensor_id_faults_the_controller(kind):
    """Main: a second sender's SensorFrame with the plant's counter was counted ``repeated`` and ignored,
    one with the next counter was stepped on."""
    loop = _running_loop(kind)
    k = loop.plant.plant.periods
    forged = Encoder(0).encode("SensorFrame", {"encoder_counts": 5000, "strain_adc_0": 0}, counter=k % 16)
    loop.sample(after=[forged])
    assert loop.controller.state == ControllerState.FAULT and loop.count("sensor_conflicts") == 1
    loop.run(3)
    assert [r["cause"] for r in loop.plant.summary()["stop_records"]] == ["controller_fault"]  # the SS2 it asked for


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_reset_and_enable_from_fault_need_the_key(kind):
    loop = _running_loop(kind)
    loop.run(10, plant_silent=True)
    assert loop.controller.state == ControllerState.FAULT
    rogue = Encoder(0)
    for command in (ModeCode.RESET, ModeCode.ENABLE):
        loop.deliver(rogue.encode("ModeCommand", {"command": command}))
        loop.deliver(SecOcSender(ATTACKER_KEY).authenticate("ModeCommand", [rogue.encode("ModeCommand",
                                                                                       {"command": command})]))
    assert loop.controller.state == ControllerState.FAULT


def test_sensor_fault_flags_degrade_then_fault_on_the_sensor_timeout():
    """Main: the plant never set encoder_fault / strain_fault and the controller never read them."""
    parts = prepare(SimSettings(controller="fixed", duration_s=2.0))
    controller = ControllerNode(parts.controller, key=KEY)
    plant, secoc = Encoder(0), SecOcSender(KEY)
    for frame in secoc.secure("ModeCommand", Encoder(0).encode("ModeCommand", {"command": ModeCode.ENABLE})):
        controller.on_frame(frame, 0.0)
    answers = []
    for k in range(10):
        sensor = plant.encode("SensorFrame", {"encoder_counts": 0, "encoder_fault": 1}, counter=k % 16)
        for frame in (sensor, secoc.authenticate("SensorFrame", [sensor], fv=k)):
            answers += controller.on_frame(frame, k * PERIOD_S)
        controller.poll(k * PERIOD_S)
    assert answers == [] and controller.drive.stats.sensor_faults == 10  # no step on a flagged sample
    assert controller.state == ControllerState.FAULT and controller.stats.sensor_timeouts == 1


def test_out_of_range_heartbeat_and_nan_truth_decode_raw_flagged_and_counted():
    """Main: two HeartbeatController frames with node_state = 57 made ``hil run`` exit 2 (ControllerState(57))."""
    loop = _running_loop()
    rogue = Encoder(0)
    for counter in (9, 10):
        loop.deliver(rogue.encode("HeartbeatController", {"node_state": 57, "protocol_version": 3}, counter=counter))
    assert loop.plant.controller_state == ControllerState.RUN and loop.plant.decoder.counters.out_of_range >= 1
    tap = Decoder(0)
    heartbeat = tap.decode(rogue.encode("HeartbeatController", {"node_state": 57, "protocol_version": 3}))
    assert heartbeat.signals["node_state"] == 57 and heartbeat.out_of_range == ("node_state",)
    truth = tap.decode(rogue.encode("PlantTruthModal", {"mode_index": 1, "modal_coordinate": math.nan}))
    assert truth.out_of_range == ("modal_coordinate",) and tap.counters.out_of_range == 2


@pytest.mark.parametrize("kind", CONTROLLERS)
@pytest.mark.parametrize("command", [0, 7, 255])
def test_an_authenticated_unknown_mode_command_is_answered_invalid(command, kind):
    loop = _Loop(kind)
    loop.command("ModeCommand", {"command": command})
    assert [(a["request"], a["param_id"], a["result"]) for a in loop.acks] == [(AckRequest.MODE_COMMAND, command, 2)]


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_a_stalled_plants_recovery_is_no_second_sender(kind):
    """Not an attack: the recovery path (``recover = true``) must not look like one. The plant stalls (SIGSTOP in
    tests/rig/test_run.py), the controller's sensor timeout sends its stop, the host answers the FAULT with reset +
    enable, three times over; every stop names the sample after the last answered, which the stalled plant never
    sent. When it resumes, it reads one stop before its next sample, the rest after: main took the second as the
    sample's answer and latched each later, different stop as a second sender (``conflicts`` 6 here; 6–9 in a
    recovered run), and the controller's RUN answer to that sample once its counter is resynced would be another.
    Now a stop after a stop for one sample is the controller's next state, obeyed, and a sample a stop named gets no
    TorqueCommand of the controller in any state: no conflict, and the sample after it is answered in RUN."""
    loop = _running_loop(kind)
    named = loop.plant.plant.periods  # the sample after the last answered: the stops name it
    queued = []
    plant_on_frame, loop.plant.on_frame = loop.plant.on_frame, lambda frame, now_s: queued.append(frame) or []
    for _ in range(3):  # the plant stalls: timeout, the host's reset on the FAULT heartbeat, its enable on READY
        for _ in range(8):
            loop.now_s += PERIOD_S
            for frame in loop.controller.poll(loop.now_s):
                loop.deliver(frame)
        assert loop.controller.state == ControllerState.FAULT
        loop.command("ModeCommand", {"command": ModeCode.RESET})
        loop.command("ModeCommand", {"command": ModeCode.ENABLE})
    loop.plant.on_frame = plant_on_frame
    heartbeat = [f for f in loop.plant.status_frames(loop.now_s) if f.arbitration_id == frame_id("HeartbeatPlant")]
    loop.deliver(heartbeat[0])  # the resync the plant's heartbeat gives (its uptime: the sample it is at)
    stops = [f for f in queued if f.arbitration_id == frame_id("TorqueCommand")]
    assert len(stops) == 6
    loop.now_s += PERIOD_S
    loop.plant.on_frame(queued[0], loop.now_s)  # the frame it was receiving when it stopped
    frames = loop.plant.begin_sample(loop.now_s)
    for frame in queued[1:]:
        loop.plant.on_frame(frame, loop.now_s)
    for frame in frames:
        loop.deliver(frame)
    loop.plant.end_sample()
    loop.run(10)
    assert loop.plant.conflicts == 0 and not loop.plant.tripped
    answered = loop.plant.log.column("answered").tolist()[-11:]
    assert answered == [True] * 11 and loop.plant.log.column("sample").tolist()[-11] == named
    assert loop.controller.state == ControllerState.RUN
