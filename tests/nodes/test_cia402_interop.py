"""Interop with python ``canopen`` (third-party code) over python-can's ``virtual`` bus, the project's UDS
broker and vcan0 (``bus_factory``, ``tests/nodes/conftest.py``):

* canopen's own ``BaseNode402`` (a RemoteNode) reads the standalone emulated drive's PDO
  configuration by SDO, sets cyclic synchronous torque and reads it back (``op_mode``: 0x6061),
  is refused an unsupported mode with the SDO abort a drive gives (0x06090030), walks the drive to
  OPERATION ENABLED by SDO in PRE-OPERATIONAL and moves the hub with an SDO-written target torque
  there (SYNC running, no PDOs), then in OPERATIONAL commands a torque by RPDO and reads the
  position from the TPDO, quick-stops the drive (0x605A = 2: the quick stop ramp on the drive's own
  encoder, then SWITCH ON DISABLED) with the hub at standstill by the plant's truth, and after a
  re-enable sees the drive's watchdog fault (FAULT REACTION ACTIVE, then FAULT, EMCY 0x8250) when
  its RPDOs stop;
* the project's CiA 402 master configures a plain canopen ``LocalNode`` made from the shipped EDS,
  and canopen's own PDO reader parses the mapping the master wrote.
"""

from __future__ import annotations

import threading
import time

import can
import canopen
import pytest

from hil.can.fault_injection import SendPath
from hil.core.settings import prepare
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.cia402 import CiA402Link
from hil.nodes.drives.emulated_cia402 import EDS_PATH, EMCY_RPDO_TIMEOUT, EmulatedCiA402Plant, run_on_sync
from hil.rig.scenario import scenario_from_dict
from hil.can.secoc import Key

KEY = Key(bytes(range(16)))

NODE = 6
WATCHDOG_S = 0.3


def _serve(node, bus, stop):
    try:
        run_on_sync(node, bus, SendPath(bus, (), seed=1), 100_000, stop.is_set, 20.0)
    finally:
        bus.shutdown()


def _hub_rate_rad_s(drive: EmulatedCiA402Plant) -> float:
    """The hub's angular rate from the plant's state (truth, not the encoder)."""
    ss = drive.plant.model.ss
    row = ss.c[ss.output_index("hub_angle_rad")]
    n = len(row) // 2
    return float(row[:n] @ drive.plant.state[n:])


def _wait(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def test_canopen_base_node_402_drives_the_emulated_drive(bus_factory) -> None:
    parts = prepare(scenario_from_dict({"name": "interop", "drive": {"profile": "cia402", "node_id": NODE}}).settings)
    drive = EmulatedCiA402Plant(parts.plant, parts.reference, 0, NODE, watchdog_timeout_s=WATCHDOG_S, sync_timeout_s=1.0, key=KEY)
    stop = threading.Event()
    server = threading.Thread(target=_serve, args=(drive, bus_factory(), stop), daemon=True)
    server.start()
    network = canopen.Network(bus_factory())
    network.connect()
    results = {}
    try:
        node = canopen.BaseNode402(NODE, EDS_PATH)
        network.add_node(node)
        node.nmt.wait_for_heartbeat(2.0)
        assert node.nmt.state == "PRE-OPERATIONAL"
        assert node.sdo[0x1018][2].raw == 0x402 and node.sdo[0x1000].raw == 0x00020192
        node.setup_402_state_machine()
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.sdo[0x6060].raw == 10 and node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"  # read back from 0x6061
        with pytest.raises(canopen.SdoAbortedError) as refused:
            node.sdo[0x6060].raw = 9  # cyclic synchronous velocity: not a mode of this drive
        results["mode_abort"] = refused.value.code
        network.sync.start(0.01)  # SYNC in PRE-OPERATIONAL: the drive samples, sends no PDOs
        for controlword in (0x06, 0x07, 0x0F):
            node.sdo[0x6040].raw = controlword
        results["pre_op_state"] = states.state_of(node.sdo[0x6041].raw)
        node.sdo[0x6071].raw = 300  # 0.3 of the 1 N*m rated torque, by SDO
        start = node.sdo[0x6064].raw
        time.sleep(0.3)
        results["pre_op_moved"] = node.sdo[0x6064].raw - start
        node.sdo[0x6071].raw = 0  # the hub coasts on
        results["pre_op_tpdos"] = node.tpdo[1].timestamp
        node.nmt.state = "OPERATIONAL"
        node.rpdo[1]["Controlword"].raw = states.CW_ENABLE_OPERATION
        node.rpdo[1]["Target torque"].raw = -300
        node.rpdo[1].start(0.01)
        node.tpdo[1].wait_for_reception(1.0)
        assert node.state == "OPERATION ENABLED" and drive.operation_enabled
        time.sleep(0.1)
        results["op_command_nm"] = drive.command_nm
        positions, first = [], drive.plant.periods
        for window in range(3):  # mean velocities over two windows of 38 periods of plant time (the VM is slow; the
            _wait(lambda: drive.plant.periods >= first + 38 * window, 5.0)  # beam's 2.2 Hz mode rings the hub)
            node.tpdo[1].wait_for_reception(1.0)
            positions.append(node.tpdo[1]["Position actual value"].raw)
        results["op_accelerated"] = (positions[2] - positions[1]) - (positions[1] - positions[0])
        results["speed_at_quick_stop"] = _hub_rate_rad_s(drive)
        node.state = "QUICK STOP ACTIVE"
        results["stopped"] = _wait(lambda: drive.state == states.SWITCH_ON_DISABLED, 20.0)  # the VM: plant time is slow
        results["rate_after_stop"] = _hub_rate_rad_s(drive)
        node.rpdo[1]["Target torque"].raw = 0
        node.state = "OPERATION ENABLED"
        node.rpdo[1].stop()  # silence: the drive's watchdog must fault it, after its fault reaction
        results["faulted"] = _wait(lambda: node.state == "FAULT", 20.0)
        results["emcy"] = [err.code for err in node.emcy.log]
        network.sync.stop()
    finally:
        stop.set()
        server.join(5.0)
        network.disconnect()
    assert results["mode_abort"] == 0x0609_0030
    assert results["pre_op_state"] == states.OPERATION_ENABLED and results["pre_op_moved"] > 0
    assert results["pre_op_tpdos"] is None  # no TPDO in PRE-OPERATIONAL
    assert results["op_command_nm"] == pytest.approx(-0.3) and results["op_accelerated"] < 0
    assert abs(results["speed_at_quick_stop"]) > 0.1 and results["stopped"]
    assert abs(results["rate_after_stop"]) < 0.05
    assert results["faulted"] and EMCY_RPDO_TIMEOUT in results["emcy"]
    assert drive.tripped and drive.command_nm == 0.0


def test_the_project_master_configures_a_plain_canopen_local_node() -> None:
    channel = "flexlink-cia402-master"
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    local = canopen.LocalNode(NODE, EDS_PATH)
    network.add_node(local)
    local.sdo[0x608F][1].raw = 4096
    link = CiA402Link(NODE, 4096, 0.008, 2.0)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        out = link.enable_frames(time.time())
        deadline = time.monotonic() + 5.0
        while link.fault is None and time.monotonic() < deadline:
            for frame in out:
                bus.send(frame)
            message = bus.recv(0.01)
            now_s = time.time()
            if message is not None and link.owns(message):
                link.on_frame(message, now_s)
            out = link.poll(now_s)
        assert local.nmt.state == "OPERATIONAL"
        local.rpdo.read()
        local.tpdo.read()
        assert [v.name for v in local.rpdo[1].map] == ["Controlword", "Target torque"]
        assert local.rpdo[1].trans_type == 255 and local.rpdo[1].cob_id == 0x200 + NODE and local.rpdo[1].enabled
        assert [v.name for v in local.tpdo[1].map] == ["Statusword", "Position actual value"]
        assert [v.name for v in local.tpdo[2].map] == ["Velocity actual value"]
        assert local.tpdo[1].trans_type == 1 and local.tpdo[1].cob_id == 0x180 + NODE
        assert local.sdo[0x6060].raw == 10 and local.sdo[0x6072].raw == 2000 and local.sdo[0x1006].raw == 8000
        assert local.sdo[0x6040].raw == 0x06  # shutdown was written
        assert link.heard  # the heartbeat the LocalNode produces after the 0x1017 write
        # a plain object dictionary has no state machine: its statusword never leaves SWITCH ON DISABLED
        assert "state machine stuck in SWITCH ON DISABLED" in link.fault
    finally:
        bus.shutdown()
        network.disconnect()
