"""Issue 23 item 4, security as deployed (one key for years), on the two node cores in process:
a recorded ModeCommand replayed after a power cycle, and the silenced-controller attack.

Each test shows the hole first where it can (a controller without a trip counter takes the replay, as on
main) and then what protocol version 5 does: refused, counted, the arm stopped by the plant's own stop.
"""

import math

import pytest

from firmware_model.interface import ControllerState
from flexsim.stop_functions import StopSettings
from hil.can.contract import ModeCode, NodeState
from hil.can.freshness_store import NvmCounter
from hil.can.protocol import Encoder, frame_id
from hil.can.secoc import Key, SecOcSender, TripFollower
from hil.core.settings import SimSettings, prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.plant_node import PlantNode

KEY = Key(bytes(range(16)))
ATTACKER_KEY = Key(bytes(16))
PERIOD_S = 0.008
PLANT_IDS = {frame_id(n) for n in ("TorqueCommand", "HeartbeatController", "SecOcAuth")}


class _Host:
    """The host: authenticates its commands in the controller's trip, which it takes from the trip sync."""

    def __init__(self):
        self.encoder, self.secoc = Encoder(0), SecOcSender(KEY)
        self.follower = TripFollower(KEY, self.secoc)

    def hear(self, frame):
        self.follower.on_frame(frame)

    def command(self, name, signals):
        return self.secoc.secure(name, self.encoder.encode(name, signals))


class _Bus:
    """Plant, controller and host cores wired frame by frame (every frame reaches every core that reads it)."""

    def __init__(self, freshness=None, plant=None):
        parts = prepare(SimSettings(controller="fixed", duration_s=20.0))
        self.parts = parts
        self.plant = plant or PlantNode(parts.plant, parts.reference, key=KEY)
        self.controller = ControllerNode(parts.controller, key=KEY, freshness=freshness)
        self.host = _Host()
        self.controller_silent = False
        self.now_s = 0.0
        self.recorded = []

    def restart_controller(self, freshness):
        """A power cycle of the controller (its RAM gone; the NVM page, the plant and the host stay)."""
        self.controller = ControllerNode(self.parts.controller, key=KEY, freshness=freshness)
        self.controller_silent = False

    def deliver(self, frame):
        self.recorded.append(frame)
        if not self.controller_silent and frame.arbitration_id in {frame_id(n) for n in self.controller.accepts}:
            for answer in self.controller.on_frame(frame, self.now_s):
                self.deliver(answer)
        if frame.arbitration_id in PLANT_IDS:
            self.plant.on_frame(frame, self.now_s)
        self.host.hear(frame)

    def command(self, name, signals):
        frames = self.host.command(name, signals)
        for frame in frames:
            self.deliver(frame)
        return frames

    def poll(self):
        for frame in [] if self.controller_silent else self.controller.poll(self.now_s):
            self.deliver(frame)

    def sample(self, before=(), after=()):
        self.now_s += PERIOD_S
        for frame in [*before, *self.plant.begin_sample(self.now_s), *after]:
            self.deliver(frame)
        self.poll()
        for frame in self.plant.end_sample():  # truth and the plant's heartbeat (its uptime resyncs the controller)
            self.deliver(frame)

    def run(self, samples):
        for _ in range(samples):
            self.sample()


def _enabled(bus, samples=40):
    bus.poll()  # the first heartbeat and its trip sync
    enable = bus.command("ModeCommand", {"command": ModeCode.ENABLE})
    bus.run(samples)
    assert bus.controller.state == ControllerState.RUN
    assert all(bus.plant.log.column("answered").tolist()[-samples + 2:])
    return enable


def test_without_a_trip_counter_a_recorded_enable_is_taken_after_a_restart():
    """The hole (docs/security.md, protocol version 4): FVs restart with the controller, so the recording fits."""
    bus = _Bus()
    enable = _enabled(bus)
    bus.restart_controller(None)
    for frame in enable:
        bus.controller.on_frame(frame, bus.now_s)
    assert bus.controller.state == ControllerState.RUN  # replayed: accepted


def test_a_recorded_enable_is_refused_after_a_power_cycle_and_a_legit_restart_still_arms(tmp_path):
    nvm = tmp_path / "controller-nvm.bin"
    bus = _Bus(NvmCounter.open(nvm))
    assert bus.controller.trip == 1 and bus.host.secoc.trip == 0
    enable = _enabled(bus)
    assert bus.host.secoc.trip == bus.plant.secoc.trip == 1  # both followed the sync
    # power cycle: the controller comes back with the same NVM page, the recording is replayed to it
    bus.restart_controller(NvmCounter.open(nvm))
    assert bus.controller.trip == 2
    for frame in enable:
        assert bus.controller.on_frame(frame, bus.now_s) == []
    assert bus.controller.state == ControllerState.INIT
    assert bus.controller.counters()["unauthenticated"] == 1 and bus.controller.secoc.unauthenticated_by["ModeCommand"] == 1
    # the legit restart: the sync moves host and plant to trip 2, the host's reset + enable arm the loop again
    bus.run(15)  # the second heartbeat's sync (100 ms); the plant's latch (the new controller answers no sample)
    assert bus.plant.tripped and bus.host.secoc.trip == bus.plant.secoc.trip == 2
    bus.command("ModeCommand", {"command": ModeCode.RESET})
    bus.run(2)
    bus.command("ModeCommand", {"command": ModeCode.ENABLE})
    bus.run(30)
    assert bus.controller.state == ControllerState.RUN and bus.plant.rearms == 1 and not bus.plant.tripped
    assert all(bus.plant.log.column("answered").tolist()[-25:])
    refused = bus.controller.secoc.unauthenticated_by
    assert refused["ModeCommand"] == 1  # the replay only; no genuine command refused
    # the plant's samples and setpoints of trip 1 until its sync (the restarted controller's second heartbeat, 100 ms
    # after its first: 13 samples at 8 ms, and the one it is polled after) are refused too, and counted (not in RUN)
    assert refused["SensorFrame"] <= math.ceil(0.1 / PERIOD_S) + 1 and refused["Setpoint"] <= 2
    assert bus.controller.counters()["unauthenticated"] == sum(refused.values())
    assert NvmCounter.open(nvm).value == 2


def test_a_replayed_old_trip_sync_is_refused_by_a_plant_that_keeps_its_last_trip(tmp_path):
    nvm = tmp_path / "controller-nvm.bin"
    bus = _Bus(NvmCounter.open(nvm))
    bus.poll()
    old_sync = [f for f in bus.recorded if f.arbitration_id in (frame_id("HeartbeatController"), frame_id("SecOcAuth"))]
    bus.restart_controller(NvmCounter.open(nvm))
    for _ in range(2):  # E2E takes the restarted heartbeat counter from its second frame, the sync with it
        bus.poll()
        bus.now_s += 0.1
    assert bus.plant.secoc.trip == 2
    seen = NvmCounter.open(tmp_path / "plant-nvm.bin")
    seen.raise_to(2)
    restarted = PlantNode(bus.parts.plant, bus.parts.reference, key=KEY, freshness=seen)  # the plant's power cycle
    assert restarted.secoc.trip == 2
    for frame in old_sync:  # trip 1's genuine sync, replayed
        restarted.on_frame(frame, bus.now_s)
    assert restarted.secoc.trip == 2 and restarted.summary()["sync_refused"] == 1


def _silenced_attack(bus, forge_auth):
    """Silence the controller, then answer each sample with full torque in RUN and try to re-arm with heartbeats."""
    rogue = Encoder(0)
    rogue._rolling = dict(bus.controller.encoder._rolling)  # the attacker continues the genuine counters
    bus.controller_silent = True
    forged_applied = 0
    for i in range(30):
        k = bus.plant.plant.periods % 65536
        forged = rogue.encode("TorqueCommand", {"torque_q15": 32767, "sample_counter": k, "controller_state": 2})
        frames = [forged]
        if forge_auth:
            frames.append(SecOcSender(ATTACKER_KEY).authenticate("TorqueCommand", [forged]))
        state = NodeState.INIT if i % 2 else NodeState.RUN  # INIT then RUN: what re-armed the latch before
        frames.append(rogue.encode("HeartbeatController", {"node_state": int(state), "protocol_version": 5}))
        bus.sample(after=frames)
        forged_applied += bus.plant.log.column("torque_q15").tolist()[-1] == 32767
    return forged_applied


@pytest.mark.parametrize("forge_auth", [False, True])
def test_the_silenced_controller_attack_is_refused_counted_and_the_arm_stopped(forge_auth):
    """Version 4: with the controller silenced nothing conflicts, the forged answers drove the plant and the
    forged heartbeats re-armed it after a latch. Version 5: the first forged answer is the last."""
    bus = _Bus()
    _enabled(bus)
    forged_applied = _silenced_attack(bus, forge_auth)
    plant = bus.plant
    assert forged_applied <= 1  # one sample of forged torque before its authenticator is missed (8 ms)
    assert plant.tripped and plant.rearms == 0  # the forged heartbeats re-arm nothing
    summary = plant.summary()
    assert (summary["torque_auth_failures"] >= 1) if forge_auth else (summary["torque_auth_missing"] == 1)
    record = summary["stop_records"][0]
    assert (record["cause"], record["function"]) == ("unauthenticated", "SS2")
    limit_q15 = StopSettings().torque_limit_nm / plant.plant.config.torque_limit_nm * 32768
    assert all(abs(q15) <= limit_q15 for q15 in plant.log.column("torque_q15").tolist()[-28:])


def test_only_the_controllers_authenticated_reset_and_enable_re_arm_the_plant_after_the_attack():
    bus = _Bus()
    _enabled(bus)
    _silenced_attack(bus, forge_auth=False)
    bus.controller_silent = False  # the controller back on the bus (the host's recovery)
    bus.command("ModeCommand", {"command": ModeCode.RESET})
    bus.run(2)
    bus.command("ModeCommand", {"command": ModeCode.ENABLE})
    bus.run(20)
    assert bus.plant.rearms == 1 and not bus.plant.tripped and bus.controller.state == ControllerState.RUN
