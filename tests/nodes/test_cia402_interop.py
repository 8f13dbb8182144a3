"""Interop with python ``canopen`` (third-party code) over python-can's ``virtual`` bus:

* canopen's own ``BaseNode402`` (a RemoteNode) reads the standalone emulated drive's PDO
  configuration by SDO, walks it through the CiA 402 state machine to OPERATION ENABLED, sets
  cyclic synchronous torque, commands a torque by RPDO, reads the position from the TPDO after its
  own SYNC, and sees the drive's watchdog fault (FAULT, EMCY 0x8250) when its RPDOs stop;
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
from hil.nodes.drives.cia402 import CiA402Link
from hil.nodes.drives.emulated_cia402 import EDS_PATH, EMCY_RPDO_TIMEOUT, EmulatedCiA402Plant, run_on_sync
from hil.rig.scenario import scenario_from_dict
from hil.can.secoc import Key

KEY = Key(bytes(range(16)))

NODE = 6
WATCHDOG_S = 0.3


def _serve(node, channel, stop):
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        run_on_sync(node, bus, SendPath(bus, (), seed=1), 100_000, stop.is_set, 20.0)
    finally:
        bus.shutdown()


def test_canopen_base_node_402_drives_the_emulated_drive() -> None:
    channel = "flexlink-cia402-interop"
    parts = prepare(scenario_from_dict({"name": "interop", "drive": {"profile": "cia402", "node_id": NODE}}).settings)
    drive = EmulatedCiA402Plant(parts.plant, parts.reference, 0, NODE, watchdog_timeout_s=WATCHDOG_S, sync_timeout_s=1.0, key=KEY)
    stop = threading.Event()
    server = threading.Thread(target=_serve, args=(drive, channel, stop), daemon=True)
    server.start()
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        node = canopen.BaseNode402(NODE, EDS_PATH)
        network.add_node(node)
        node.nmt.wait_for_heartbeat(2.0)
        assert node.nmt.state == "PRE-OPERATIONAL"
        assert node.sdo[0x1018][2].raw == 0x402 and node.sdo[0x1000].raw == 0x00020192
        node.setup_402_state_machine()
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.sdo[0x6060].raw == 10
        node.nmt.state = "OPERATIONAL"
        network.sync.start(0.01)
        time.sleep(0.05)
        assert node.state == "SWITCH ON DISABLED"
        node.rpdo[1]["Target torque"].raw = 0
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED" and drive.operation_enabled
        node.rpdo[1]["Target torque"].raw = 300  # 0.3 of the 1 N*m rated torque
        node.rpdo[1].start(0.01)
        node.tpdo[1].wait_for_reception(1.0)
        start = node.tpdo[1]["Position actual value"].raw
        time.sleep(0.4)
        moved = node.tpdo[1]["Position actual value"].raw - start
        assert drive.command_nm == pytest.approx(0.3)
        node.rpdo[1].stop()  # silence: the drive's watchdog must fault it
        deadline = time.monotonic() + 2.0
        while node.state != "FAULT" and time.monotonic() < deadline:
            time.sleep(0.02)
        assert node.state == "FAULT"
        assert any(err.code == EMCY_RPDO_TIMEOUT for err in node.emcy.log)
        network.sync.stop()
    finally:
        stop.set()
        server.join(5.0)
        network.disconnect()
    assert moved > 0  # +0.3 N*m turns the hub the positive way, in increments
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
