"""What both pre-flight checks share (``hil.rig.preflight.checklist``): the gauge and ids lines, the
printed form, and the frames of the nodes besides the drive."""

from __future__ import annotations

from hil.can.protocol import Encoder
from hil.nodes.drives import cia301
from hil.rig.preflight.checklist import Bystanders, CheckItem, Heard, format_checklist, gauge_item, ids_item


def test_the_gauge_line_follows_the_sync_counter_across_its_wrap() -> None:
    syncs = list(range(235, 241)) + [1, 2, 3]
    assert gauge_item(syncs[1:], syncs, "SYNCs", cia301.next_sync_counter).passed
    assert not gauge_item([s % 240 for s in syncs], syncs, "SYNCs", cia301.next_sync_counter).passed


def _step(counter: int) -> int:
    return counter + 1


def test_the_gauge_line_needs_three_frames_one_per_trigger() -> None:
    assert not gauge_item([1, 2], 2, "frames", _step).passed
    assert gauge_item([1, 2, 3, 4], 5, "frames", _step).passed
    assert not gauge_item([1, 2, 3, 4], 9, "frames", _step).passed
    assert gauge_item([1, 2, 4, 5], 4, "frames", _step).detail.endswith("jumps [2]")


def test_the_printed_lines_and_the_ids_line() -> None:
    items = [ids_item(0, "these ids"), CheckItem("drive found", False, "0 heartbeats")]
    assert format_checklist(items) == ["  [PASS] flexlink ids free: 0 frames on these ids from another node",
                                       "  [FAIL] drive found: 0 heartbeats"]


def test_bystanders_count_the_gauge_node_and_foreign_frames() -> None:
    heard = Heard()
    bystanders = Bystanders(0, frozenset({cia301.HEARTBEAT_BASE + 127}))
    encoder = Encoder(0)
    torque = encoder.encode("TorqueCommand", {"torque_q15": 0, "sample_counter": 0, "controller_state": 0})
    for frame in (torque, cia301.heartbeat(127, cia301.STATE_OPERATIONAL), cia301.heartbeat(3, 0x7F)):
        bystanders.note(heard, frame)
    assert heard.foreign_flexlink == 2 and heard.gauges == []
