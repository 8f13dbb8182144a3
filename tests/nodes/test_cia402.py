"""The cia402 link, the controller's CANopen master, with the pure cores wired frame by frame (no processes,
a simulated clock): against the emulated CiA 402 drive + gauge node, compared with the in-process loop, the
enable by SDO, and the faults (EMCY drive fault, silent controller, missing RPDOs, silent gauge node, lost
heartbeats, a wrong encoder resolution)."""

from __future__ import annotations

import struct
from collections import deque

import numpy as np
import pytest

from firmware_model.interface import ControllerState
from hil.can.contract import ModeCode
from hil.can.protocol import Encoder, frame_id
from hil.core.settings import prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from hil.can.id_plan import DEFAULT_MASTER_NODE_ID, canopen_master_ids, collisions, default_roles
from hil.nodes.drives.cia402 import MASTER_HEARTBEAT_PERIOD_S, CiA402Link, drive_torque_nm
from hil.nodes.drives.emulated_cia402 import (
    CONSUMER_HEARTBEAT_MS,
    EMCY_COMMUNICATION,
    EMCY_HEARTBEAT,
    EMCY_OVER_CURRENT,
    EMCY_RPDO_TIMEOUT,
    EmulatedCiA402Plant,
)
from hil.rig.scenario import scenario_from_dict, with_overrides
from hil.studies.closed_loop import ClosedLoop
from hil.can.secoc import Key, SecOcSender

KEY = Key(bytes(range(16)))

DRIVE = 4
GAUGE_ID = frame_id("GaugeFrame", 0)
TICK_S = 0.001


def _parts(seed: int = 3, torque_limit_nm: float = 2.0):
    scenario = scenario_from_dict(with_overrides({"name": "c4", "controller": "fixed", "duration_s": 2.0,
                                                  "plant": {"seed": seed, "torque_limit_nm": torque_limit_nm}},
                                                 drive="cia402"))
    return prepare(scenario.settings)


def _wired(parts, *, lockstep=True, fault_at_s=None, sync_timeout_s=0.05, steps=250):
    plant = EmulatedCiA402Plant(parts.plant, parts.reference, 0, DRIVE, drive_fault_at_s=fault_at_s,
                                sync_timeout_s=sync_timeout_s, key=KEY)
    plant.sample_limit = steps
    link = CiA402Link(DRIVE, parts.config.encoder_counts_per_rev, parts.config.period_s, parts.config.torque_limit_nm,
                      lockstep=lockstep)
    return plant, ControllerNode(parts.controller, 0, drive=link, key=KEY), link


class _Bus:
    """An ordered bus between the two cores: every frame is delivered at once; ``drop(frame, now_s, to)`` loses it
    (``to``: "plant" or "controller")."""

    def __init__(self, plant, controller, drop=lambda frame, now_s, to: False):
        self.plant, self.controller, self.drop = plant, controller, drop
        self.to_plant: list = []
        self.to_controller: list = []
        self.host, self.secoc = Encoder(0), SecOcSender(KEY)

    def run(self, frames_to_plant, frames_to_controller, now_s):
        queue = deque([(f, "plant") for f in frames_to_plant] + [(f, "controller") for f in frames_to_controller])
        while queue:
            frame, where = queue.popleft()
            if self.drop(frame, now_s, where):
                continue
            if where == "plant":
                self.to_plant.append(frame)
                queue.extend((f, "controller") for f in self.plant.on_frame(frame, now_s))
            else:
                self.to_controller.append(frame)
                answers = self.controller.on_frame(frame, now_s) + self.controller.poll(now_s)
                queue.extend((f, "plant") for f in answers)

    def enable(self, now_s=0.0):
        enable = self.host.encode("ModeCommand", {"command": int(ModeCode.ENABLE)})
        answers = [out for frame in self.secoc.secure("ModeCommand", enable) for out in self.controller.on_frame(frame, now_s)]
        self.run(answers, self.plant.poll(now_s), now_s)

    def until(self, done, end_s, start_s=0.0):
        """Tick the clock by ``TICK_S`` (both nodes poll) until ``done()`` or ``end_s``; the last time [s]."""
        now_s = start_s
        while not done() and now_s < end_s:
            now_s += TICK_S
            self.run(self.controller.poll(now_s), self.plant.poll(now_s), now_s)
        return now_s


def _closed_loop(parts_seed=3, torque_limit_nm=2.0, rated_torque_nm=1.0, max_permille=2000):
    reference = _parts(parts_seed, torque_limit_nm)
    return ClosedLoop(reference.plant, reference.controller, reference.reference,
                      drive_torque_nm=drive_torque_nm(rated_torque_nm, max_permille)).run(2.0)


def _rpdos(frames):
    return [struct.unpack("<Hh", bytes(f.data)) for f in frames if f.arbitration_id == cia301.RPDO1_BASE + DRIVE]


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep-sync", "periodic-sync"])
@pytest.mark.parametrize("torque_limit_nm", [2.0, 1.7])
def test_torques_equal_the_in_process_loop_with_permille_torque_bit_for_bit(lockstep, torque_limit_nm) -> None:
    """Position travels as increments (= the encoder counts, exact), torque as ‰ of the 1 N*m rated
    torque: the in-process loop with the same ‰ quantisation comes out bit for bit, SYNC paced by the
    answers (lock-step) or by the period on the clock."""
    parts = _parts(torque_limit_nm=torque_limit_nm)
    plant, controller, link = _wired(parts, lockstep=lockstep)
    bus = _Bus(plant, controller)
    bus.enable()
    assert link.fault is None and plant.state == states.OPERATION_ENABLED and plant.nmt_state == cia301.STATE_OPERATIONAL
    assert link.rated_torque_nm == 1.0 and link.max_torque_permille == round(torque_limit_nm * 1000)
    end_s = bus.until(lambda: plant.plant.periods >= 250 and not plant.in_sample, 10.0)
    expected = _closed_loop(torque_limit_nm=torque_limit_nm, max_permille=link.max_torque_permille)
    assert plant.log.column("applied_torque_nm").tolist() == expected.applied_torque_nm
    assert plant.log.column("tip_rad").tolist() == expected.tip_rad
    assert controller.stats.steps == 250 and controller.drive.stats.unpaired_samples == 0
    assert any(plant.log.column("torque_q15").tolist())
    if not lockstep:  # one SYNC per 8 ms of the clock
        assert abs(link.syncs_sent * parts.config.period_s - end_s) <= 2 * parts.config.period_s


def test_permille_quantisation_is_the_only_difference_from_the_unquantised_loop() -> None:
    """The stated tolerance: the first torque differs from the Q15 loop's by at most 0.5 ‰ of the rated torque."""
    parts = _parts()
    plant, controller, _ = _wired(parts)
    bus = _Bus(plant, controller)
    bus.enable()
    bus.until(lambda: plant.plant.periods >= 250 and not plant.in_sample, 10.0)
    reference = _parts()
    exact = ClosedLoop(reference.plant, reference.controller, reference.reference).run(2.0)
    applied = plant.log.column("applied_torque_nm")
    assert 0 < abs(applied[0] - exact.applied_torque_nm[0]) <= 0.5e-3
    assert np.max(np.abs(plant.log.column("tip_rad") - np.array(exact.tip_rad))) <= 1e-3


def test_enable_configures_the_drive_by_sdo_and_maps_the_pdos() -> None:
    parts = _parts()
    plant, controller, link = _wired(parts)
    bus = _Bus(plant, controller)
    bus.enable()
    od = plant.od
    assert od.sdo[0x6060].raw == states.MODE_CYCLIC_SYNCHRONOUS_TORQUE and od.sdo[0x6072].raw == 2000
    assert od.sdo[0x1017].raw == 100 and od.sdo[0x1006].raw == 8000
    assert [od.sdo[0x1600][i].raw for i in (0, 1, 2)] == [2, 0x60400010, 0x60710010]
    assert [od.sdo[0x1A00][i].raw for i in (0, 1, 2)] == [2, 0x60410010, 0x60640020]
    assert [od.sdo[0x1A01][i].raw for i in (0, 1)] == [1, 0x606C0020]
    assert od.sdo[0x1400][2].raw == 255 and od.sdo[0x1800][2].raw == 1
    nmt = [bytes(f.data) for f in bus.to_plant if f.arbitration_id == cia301.NMT_ID]
    assert nmt == [bytes((cia301.NMT_PRE_OPERATIONAL, DRIVE)), bytes((cia301.NMT_START, DRIVE))]
    controlwords = [struct.unpack_from("<H", bytes(f.data), 4)[0] for f in bus.to_plant
                    if f.arbitration_id == cia301.SDO_RX_BASE + DRIVE and f.data[1:3] == b"\x40\x60"]
    assert controlwords == [states.CW_SHUTDOWN, states.CW_SWITCH_ON, states.CW_ENABLE_OPERATION]
    sync = next(f for f in bus.to_plant if f.arbitration_id == cia301.SYNC_ID)
    assert bytes(sync.data) == b"\x01"  # the CiA 301 SYNC counter starts at 1


def test_drive_fault_emcy_disables_the_controller_and_a_re_enable_resets_the_fault() -> None:
    parts = _parts()
    plant, controller, link = _wired(parts, fault_at_s=0.5)
    bus = _Bus(plant, controller)
    bus.enable()
    bus.until(lambda: plant.state == states.FAULT, 10.0)  # after the fault reaction (0x605E = 2)
    at_fault = plant.log.steps
    now_s = bus.until(lambda: plant.plant.periods >= at_fault + 20, 10.0)
    assert plant.state == states.FAULT and EMCY_OVER_CURRENT in plant.emcy_sent
    assert controller.stats.drive_faults == 1 and controller.state == ControllerState.READY
    assert link.fault.startswith("EMCY 0x2310")
    assert plant.log.column("torque_q15").tolist()[at_fault:] == [0] * (plant.log.steps - at_fault)  # FAULT: torque off
    assert _rpdos(bus.to_plant)[-1] == (states.CW_SHUTDOWN, 0)
    bus.enable(now_s)
    assert plant.state == states.OPERATION_ENABLED and link.fault is None and plant.emcy_sent[-1] == 0
    sdo_controlwords = [struct.unpack_from("<H", bytes(f.data), 4)[0] for f in bus.to_plant
                        if f.arbitration_id == cia301.SDO_RX_BASE + DRIVE and f.data[1:3] == b"\x40\x60"]
    assert sdo_controlwords[-4:] == [states.CW_FAULT_RESET, states.CW_SHUTDOWN, states.CW_SWITCH_ON,
                                     states.CW_ENABLE_OPERATION]


def test_silent_controller_stops_the_drive_torque_within_its_sync_timeout() -> None:
    parts = _parts()
    plant, controller, _ = _wired(parts, lockstep=False, sync_timeout_s=0.05)
    silent_from_s = 40 * parts.config.period_s + 1e-4
    bus = _Bus(plant, controller, drop=lambda frame, now_s, to: now_s >= silent_from_s and to == "plant")
    bus.enable()
    bus.until(lambda: plant.state == states.FAULT, 3.0)  # after the fault reaction (0x605E = 2) on the drive's clock
    assert plant.tripped and plant.state == states.FAULT and plant.emcy_sent[-1] == EMCY_COMMUNICATION
    assert plant.command_nm == 0.0 and plant.free_run_periods > 0
    assert plant._last_sync_s <= silent_from_s
    assert not all(q == 0 for q in plant.log.column("torque_q15").tolist()[:30])


def test_missing_rpdos_trip_the_drive_watchdog_in_plant_time() -> None:
    parts = _parts()
    plant, controller, _ = _wired(parts, lockstep=False)
    bus = _Bus(plant, controller, drop=lambda frame, now_s, to: plant.plant.periods >= 40
               and frame.arbitration_id == cia301.RPDO1_BASE + DRIVE)
    bus.enable()
    bus.until(lambda: plant.state == states.FAULT, 3.0)
    timeout_samples = round(plant.watchdog_timeout_s / parts.config.period_s)
    first = plant.log.column("watchdog").tolist().index(True)
    assert 40 <= first <= 40 + timeout_samples
    assert plant.state == states.FAULT and plant.emcy_sent[-1] == EMCY_RPDO_TIMEOUT
    at_fault = plant.log.steps  # the fault reaction (0x605E = 2) braked until here; from FAULT on: torque off
    bus.until(lambda: plant.log.steps >= at_fault + 20, 5.0)
    assert plant.log.column("torque_q15").tolist()[at_fault:] == [0] * (plant.log.steps - at_fault)


def test_silent_gauge_node_faults_the_controller_and_shuts_the_drive_down() -> None:
    parts = _parts()
    plant, controller, _ = _wired(parts, lockstep=False)
    bus = _Bus(plant, controller, drop=lambda frame, now_s, to: plant.plant.periods > 30 and frame.arbitration_id == GAUGE_ID)
    bus.enable()
    bus.until(lambda: controller.state == ControllerState.FAULT, 2.0)
    assert controller.state == ControllerState.FAULT and controller.stats.sensor_timeouts == 1
    assert _rpdos(bus.to_plant)[-1] == (states.CW_SHUTDOWN, 0)
    assert plant.state == states.READY_TO_SWITCH_ON and plant.command_nm == 0.0


def test_lost_heartbeat_faults_the_link_and_disables_the_controller() -> None:
    parts = _parts()
    plant, controller, link = _wired(parts, lockstep=False)
    heartbeat = cia301.HEARTBEAT_BASE + DRIVE
    bus = _Bus(plant, controller, drop=lambda frame, now_s, to: now_s > 0.3 and frame.arbitration_id == heartbeat)
    bus.enable()
    bus.until(lambda: link.fault is not None, 2.0)
    assert link.fault.startswith("heartbeat lost") and controller.stats.drive_faults == 1
    assert controller.state == ControllerState.READY and plant.state == states.READY_TO_SWITCH_ON


def test_the_master_sends_its_heartbeat_every_100_ms_and_its_id_collides_with_nothing() -> None:
    parts = _parts()
    plant, controller, _ = _wired(parts, lockstep=False)
    bus = _Bus(plant, controller)
    bus.enable()
    bus.until(lambda: False, 1.0)
    master = cia301.HEARTBEAT_BASE + DEFAULT_MASTER_NODE_ID
    beats = [f for f in bus.to_plant if f.arbitration_id == master]
    assert all(bytes(f.data) == bytes((cia301.STATE_OPERATIONAL,)) for f in beats)
    assert len(beats) == pytest.approx(1.0 / MASTER_HEARTBEAT_PERIOD_S, abs=1)
    assert master in canopen_master_ids() and collisions(default_roles()) == {}


def test_a_lost_master_heartbeat_faults_the_drive_within_its_consumer_time() -> None:
    parts = _parts()
    plant, controller, _ = _wired(parts, lockstep=False)
    assert plant.consumer_heartbeats() == {DEFAULT_MASTER_NODE_ID: CONSUMER_HEARTBEAT_MS / 1000}
    master = cia301.HEARTBEAT_BASE + DEFAULT_MASTER_NODE_ID
    silent_from_s = 0.5
    bus = _Bus(plant, controller, drop=lambda frame, now_s, to: now_s >= silent_from_s and frame.arbitration_id == master)
    bus.enable()
    bus.until(lambda: plant.state == states.FAULT, 4.0)  # after the fault reaction (0x605E = 2)
    last_beat_s = max(f.timestamp for f in bus.to_plant if f.arbitration_id == master)
    assert plant.state == states.FAULT and plant.emcy_sent[-1] == EMCY_HEARTBEAT and plant.command_nm == 0.0
    emcy_s = next(f.timestamp for f in bus.to_controller
                  if f.arbitration_id == cia301.EMCY_BASE + DRIVE and f.data[:2] == EMCY_HEARTBEAT.to_bytes(2, "little"))
    assert CONSUMER_HEARTBEAT_MS / 1000 < emcy_s - last_beat_s <= CONSUMER_HEARTBEAT_MS / 1000 + 2 * TICK_S


@pytest.mark.parametrize("kwargs, field", [({"master_node_id": 0}, "master_node_id"),
                                           ({"master_node_id": DRIVE}, "node_id")])
def test_bad_master_node_ids_are_refused(kwargs, field) -> None:
    with pytest.raises(ValueError, match=field):
        CiA402Link(DRIVE, 4096, 0.008, 2.0, **kwargs)


def test_a_wrong_encoder_resolution_is_a_drive_fault_before_any_torque() -> None:
    parts = _parts()
    plant, controller, link = _wired(parts)
    plant._put(0x608F, 1, "<I", parts.config.encoder_counts_per_rev * 2)
    bus = _Bus(plant, controller)
    bus.enable()
    bus.until(lambda: controller.state != ControllerState.RUN, 0.1)
    assert "0x608F" in link.fault and controller.state == ControllerState.READY and not plant.sampling
