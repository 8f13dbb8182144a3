"""``deploy check --drive cia402`` against the emulated CiA 402 drive + gauge node (python-can
``virtual`` bus, the drive's own I/O loop ``run_on_sync`` in a thread): every line passes on a
healthy drive, each fails alone when its item is missing, and the check never changes the drive's
state (a watcher on the bus sees no NMT command, no SDO download, no RPDO)."""

from __future__ import annotations

import itertools
import threading

import can
import pytest

from hil.can.fault_injection import SendPath
from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.can.protocol import Encoder, frame_id
from hil.can.secoc import Key
from hil.cli import main
from hil.core.settings import prepare
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.emulated_cia402 import EMCY_OVER_CURRENT, EmulatedCiA402Plant, run_on_sync
from hil.rig.preflight.cia402 import READS, ROWS, cia402_checklist, listen_cia402
from hil.rig.scenario import scenario_from_dict

NODE = 3
LISTEN_S = 1.0
_channels = itertools.count()
PARTS = prepare(scenario_from_dict({"name": "pf402", "drive": {"profile": "cia402", "node_id": NODE}}).settings)
CONFIG = PARTS.config
LIMIT_NM = 1.0
"""The controller's torque limit at the hub the check is given: the emulated drive's own (1000 ‰ of 1 N*m)."""


class _NoGauge(EmulatedCiA402Plant):
    def _on_sync(self, counter, now_s):
        return [f for f in super()._on_sync(counter, now_s) if f.arbitration_id != frame_id("GaugeFrame", 0)]


class _GaugeOffByOne(EmulatedCiA402Plant):
    """A gauge node whose ``sync_counter`` is one SYNC ahead of the SYNC's counter byte."""

    def _on_sync(self, counter, now_s):
        return super()._on_sync(cia301.next_sync_counter(counter), now_s)


def _run_check(setup=lambda node: None, node_class=EmulatedCiA402Plant, drive=True, before=(), limit_nm=LIMIT_NM,
               gear_ratio=1.0):
    """The check against a drive prepared by ``setup(node)``; (items, the drive, every frame on the bus).
    ``before``: frames another node sends as the check starts; ``limit_nm``, ``gear_ratio``: the controller's."""
    channel = f"pf402-{next(_channels)}"
    parts = prepare(scenario_from_dict({"name": "pf402", "drive": {"profile": "cia402", "node_id": NODE}}).settings)
    node = node_class(parts.plant, parts.reference, 0, NODE, watchdog_timeout_s=1.0, sync_timeout_s=1.0,
                      key=Key(bytes(16)))
    setup(node)
    stop = threading.Event()
    watcher = can.Bus(interface="virtual", channel=channel)
    bus = can.Bus(interface="virtual", channel=channel)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    server = threading.Thread(target=run_on_sync, args=(node, drive_bus, SendPath(drive_bus, (), seed=1), 100_000,
                                                        stop.is_set, 60.0), daemon=True)
    try:
        if drive:
            server.start()
        for frame in before:
            watcher.send(frame)
        heard = listen_cia402(bus, NODE, 0, CONFIG.period_s, LISTEN_S)
    finally:
        stop.set()
        if drive:
            server.join(5.0)
        drive_bus.shutdown()
        bus.shutdown()
    frames = list(iter(lambda: watcher.recv(0), None))
    watcher.shutdown()
    items = cia402_checklist(heard, NODE, limit_nm, CONFIG.encoder_counts_per_rev, gear_ratio=gear_ratio)
    return items, node, frames


def _failed(items):
    return {i.name for i in items if not i.passed}


@pytest.fixture(scope="module")
def healthy():
    return _run_check()


def test_a_healthy_drive_passes_every_line(healthy) -> None:
    items, _, _ = healthy
    assert _failed(items) == set(), [i for i in items if not i.passed]
    assert len(items) == len(ROWS) == 13
    by_name = {i.name: i for i in items}
    assert "vendor id 0x00000000, product code 0x00000402, revision 0x00010000" == by_name["identity 0x1018"].detail
    assert by_name["NMT state"].detail.startswith("PRE-OPERATIONAL")
    assert "300 ms" in by_name["consumer heartbeat 0x1016"].detail


def test_the_check_never_changes_the_drive_state(healthy) -> None:
    _, node, frames = healthy
    ids = {f.arbitration_id for f in frames}
    assert cia301.NMT_ID not in ids and cia301.RPDO1_BASE + NODE not in ids
    requests = [f for f in frames if f.arbitration_id == cia301.SDO_RX_BASE + NODE]
    assert requests and all(f.data[0] == cia301.SDO_UPLOAD_REQUEST for f in requests)  # reads only
    assert node.nmt_state == cia301.STATE_PRE_OPERATIONAL and node.state == states.SWITCH_ON_DISABLED
    assert node.command_nm == 0.0 and node.plant.periods == 0


def _put(index, subindex, fmt, value):
    return lambda node: node._put(index, subindex, fmt, value)


def _foreign_controller():
    torque = Encoder(0).encode("TorqueCommand", {"torque_q15": 0, "sample_counter": 0, "controller_state": 0})
    return [torque, torque, cia301.heartbeat(DEFAULT_MASTER_NODE_ID, cia301.STATE_OPERATIONAL)]


CASES = {
    "no drive": ({"drive": False}, {"drive found", "identity 0x1018", "device type 0x1000 = 402", "NMT state",
                                    "statusword 0x6041", "cyclic synchronous torque (0x6502 bit 9)", "max torque 0x6072",
                                    "heartbeat producer 0x1017", "consumer heartbeat 0x1016", "TPDO1 feedback mapping",
                                    "encoder resolution 0x608F", "gauge node present"}),
    "wrong device type": ({"setup": _put(0x1000, 0, "<I", 0x0002_0191)}, {"device type 0x1000 = 402"}),
    "mode 10 unsupported": ({"setup": _put(0x6502, 0, "<I", 0x0000_0100)}, {"cyclic synchronous torque (0x6502 bit 9)"}),
    "max torque below the controller's": ({"setup": _put(0x6072, 0, "<H", 999)}, {"max torque 0x6072"}),
    # no producer: only the boot-up is heard, so the NMT state line fails with it
    "no heartbeat producer": ({"setup": _put(0x1017, 0, "<H", 0)}, {"heartbeat producer 0x1017", "NMT state"}),
    "consumer heartbeat too long": ({"setup": _put(0x1016, 1, "<I", 0x007F_07D0)}, {"consumer heartbeat 0x1016"}),
    "wrong encoder resolution": ({"setup": _put(0x608F, 1, "<I", 4096)}, {"encoder resolution 0x608F"}),
    "TPDO1 not synchronous": ({"setup": _put(0x1800, 2, "<B", 255)}, {"TPDO1 feedback mapping"}),
    "drive in FAULT": ({"setup": lambda node: node._fault(EMCY_OVER_CURRENT, 0x03)}, {"statusword 0x6041"}),
    "no gauge node": ({"node_class": _NoGauge}, {"gauge node present"}),
    "gauge node not on the SYNC counter": ({"node_class": _GaugeOffByOne}, {"gauge node present"}),
    "a foreign flexlink controller on the ids": ({"before": _foreign_controller()}, {"flexlink ids free"}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_missing_item_fails_its_own_line(case) -> None:
    kwargs, expected = CASES[case]
    items, _, _ = _run_check(**kwargs)
    assert _failed(items) == expected, [i for i in items if not i.passed]


@pytest.mark.parametrize("entry", [0, 0x0005_012C], ids=["disarmed", "another node's"])
def test_no_entry_for_the_master_passes_as_the_master_arms_it_itself(entry) -> None:
    items, _, _ = _run_check(setup=_put(0x1016, 1, "<I", entry))
    assert _failed(items) == set()
    assert "no entry (deploy run arms 0x1016:1 with 300 ms" in {i.name: i for i in items}["consumer heartbeat 0x1016"].detail


def test_the_drive_limit_is_judged_at_the_hub_with_the_gear_ratio() -> None:
    """0x6072 1000 ‰ x 0x6076 1 N*m = 1 N*m at the motor, x 4 = 4 N*m at the hub: a 3.9 N*m controller passes."""
    assert _failed(_run_check(limit_nm=3.9, gear_ratio=4.0)[0]) == set()
    assert _failed(_run_check(limit_nm=4.1, gear_ratio=4.0)[0]) == {"max torque 0x6072"}


def test_an_operation_enabled_drive_fails_the_statusword_line() -> None:
    def enabled(node):
        node.state = states.OPERATION_ENABLED
        node._put(0x6041, 0, "<H", states.statusword(states.OPERATION_ENABLED))

    items, _, _ = _run_check(setup=enabled)
    assert _failed(items) == {"statusword 0x6041"}


def _serve(channel, stop):
    node = EmulatedCiA402Plant(PARTS.plant, PARTS.reference, 0, NODE, watchdog_timeout_s=1.0, sync_timeout_s=1.0,
                               key=Key(bytes(16)))
    drive_bus = can.Bus(interface="virtual", channel=channel)
    try:
        run_on_sync(node, drive_bus, SendPath(drive_bus, (), seed=1), 100_000, stop.is_set, 60.0)
    finally:
        drive_bus.shutdown()


def test_cli_passes_against_the_emulated_drive_and_prints_every_line(capsys) -> None:
    stop = threading.Event()
    server = threading.Thread(target=_serve, args=("pf402-cli", stop), daemon=True)
    server.start()
    try:
        code = main(["deploy", "check", "--drive", "cia402", "--node-id", str(NODE), "--interface", "virtual",
                     "--channel", "pf402-cli", "--listen-s", "1", "--torque-limit-nm", "1"])
    finally:
        stop.set()
        server.join(5.0)
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.startswith(f"pre-flight, cia402 node {NODE} on ") and out.count("[PASS]") == 13


def test_cli_exits_1_when_no_drive_answers(capsys) -> None:
    code = main(["deploy", "check", "--drive", "cia402", "--node-id", "5", "--interface", "virtual",
                 "--channel", "pf402-empty", "--listen-s", "0.3"])
    out = capsys.readouterr().out
    assert code == 1 and "[FAIL] drive found" in out and "[FAIL] gauge node present" in out


@pytest.mark.parametrize("option", ["--drive-torque-limit-nm", "--drive-watchdog-s"])
def test_cli_refuses_the_odrive_only_options(option, capsys) -> None:
    code = main(["deploy", "check", "--drive", "cia402", "--interface", "virtual", "--channel", "pf402-x", option, "1"])
    assert code == 2 and option.lstrip("-").replace("-", "_") in capsys.readouterr().err


@pytest.mark.parametrize("action", ["check", "run"])
def test_cli_refuses_the_masters_own_node_id(action, capsys) -> None:
    code = main(["deploy", action, "--drive", "cia402", "--node-id", str(DEFAULT_MASTER_NODE_ID), "--interface",
                 "virtual", "--channel", "pf402-127"])
    assert code == 2 and "node_id = 127 is not allowed" in capsys.readouterr().err


def test_the_check_reads_each_object_of_the_table_once_in_row_order(healthy) -> None:
    """``READS`` (the table's objects), with the entries of 0x1016 read right after their count."""
    keys = [obj.key for obj in READS]
    assert len(keys) == len(set(keys))
    _, _, frames = healthy
    read = [(f.data[1] | f.data[2] << 8, f.data[3]) for f in frames if f.arbitration_id == cia301.SDO_RX_BASE + NODE]
    entries = [key for key in read if key[0] == 0x1016 and key[1] > 0]
    assert entries == [(0x1016, sub) for sub in range(1, len(entries) + 1)] and entries
    counter = keys.index((0x1016, 0)) + 1
    assert read == keys[:counter] + entries + keys[counter:]
