"""The PIL node (hil.nodes.pil_node): the bus bridged to the emulated board, the lock-step clock, the budgets.

Against the runner's echo image (``tests/firmware_model/echo_image``, every frame answered with id + 1,
TICK sends NOW_US), so the bridge is tested without the controller application: frames in order, NOW_US
in lock-step and in real time, the per-sample budget sums against a hand sum of the interrupts.
"""

from __future__ import annotations

import can
import pytest

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")

from firmware_model.cortex_m.image_runner import ImageRunner, IsrRecord  # noqa: E402
from hil.can.protocol import frame_id  # noqa: E402
from hil.nodes.pil_node import IRQ_IDLE_TICK, PilBudgets, PilNode, SampleClock  # noqa: E402

PERIOD_S = 0.008


class FakeWall:
    """A wall clock the test moves [s]."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _node(echo_image, lockstep: bool, wall: FakeWall) -> PilNode:
    runner = ImageRunner(echo_image["elf"], echo_image["ld"], "hil")
    return PilNode(runner, PERIOD_S, 0, lockstep=lockstep, sensor_timeout_s=0.024,
                   sizes=runner.sizes(echo_image["map"]), wall_s=wall)


def _now_us(frames: list[can.Message]) -> int:
    (tick,) = [f for f in frames if f.arbitration_id == 0x100]
    return int.from_bytes(tick.data[:4], "little")


def test_sample_clock_counts_periods_and_keeps_stalls() -> None:
    wall = FakeWall()
    clock = SampleClock(PERIOD_S, stall_s=2.0, wall_s=wall)
    wall.t += 0.5  # before the first sample the wall time runs
    assert clock.now_us() == 500_000
    assert clock.on_sample() == 508_000
    wall.t += 1.9  # a slow lock-step step: not a stall
    assert clock.now_us() == 508_000
    assert clock.on_sample() == 516_000
    wall.t += 3.0  # a stalled plant: the wall time counts
    assert clock.now_us() == 3_516_000
    assert clock.on_sample() == 3_524_000  # and stays counted
    assert clock.now_us() == 3_524_000


def test_frames_go_to_the_image_and_its_answers_to_the_bus(echo_image) -> None:
    node = _node(echo_image, lockstep=True, wall=FakeWall())
    boot = node.poll(0.0)
    assert [f.arbitration_id for f in boot] == [0x7FF, 0x100]  # the boot frame, then the first TICK
    out = node.on_frame(can.Message(arbitration_id=0x321, is_extended_id=False, data=b"\x0f\xf0"), 5.0)
    assert [(f.arbitration_id, bytes(f.data), f.timestamp) for f in out] == [(0x322, b"\xf0\x0f", 5.0)]
    assert node.on_frame(can.Message(arbitration_id=0x1, is_remote_frame=True), 5.0) == []
    assert (node.stats.frames_in, node.stats.dropped_in) == (1, 1)


def test_lockstep_now_us_is_the_sample_time(echo_image) -> None:
    wall = FakeWall()
    node = _node(echo_image, lockstep=True, wall=wall)
    node.poll(0.0)
    sensor = frame_id("SensorFrame", 0)
    for _ in range(3):
        wall.t += 0.3  # wall time between lock-step samples means nothing
        node.on_frame(can.Message(arbitration_id=sensor, is_extended_id=False, data=bytes(8)), wall.t)
    assert _now_us(node.poll(wall.t)) == 300_000 + 3 * 8000  # the wall time before the first sample, then periods


def test_realtime_now_us_is_the_host_clock(echo_image) -> None:
    wall = FakeWall()
    node = _node(echo_image, lockstep=False, wall=wall)
    wall.t += 0.0125
    assert _now_us(node.poll(wall.t)) == 12_500


def test_budgets_sum_the_interrupts_of_each_answered_sample() -> None:
    budgets = PilBudgets()
    records = [IsrRecord(0, 10, 100, 1e-4, ()), IsrRecord(0, 20, 300, 2e-4, ()), IsrRecord(2, 5, 50, 1e-4, ()),
               IsrRecord(0, 11, 110, 1e-4, ()), IsrRecord(2, 4, 40, 1e-4, ()),  # a sample without an answer
               IsrRecord(0, 12, 120, 1e-4, ()), IsrRecord(0, 30, 500, 3e-4, ())]
    flags = [(True, False), (False, True), (False, False), (True, False), (False, False), (True, False), (False, True)]
    for record, (starts, answers) in zip(records, flags):
        budgets.add(record, starts, answers)
    result = budgets.as_dict(stack_bytes=256)
    assert budgets.sample_cycles == [100 + 300 + 50, 120 + 500]
    assert result["isr_cycles_max"] == 620 and result["isr_instructions_max"] == 42
    assert result["control_isr_cycles_max"] == 500 and result["any_isr_cycles_max"] == 500
    assert result["samples"] == 2 and result["interrupts"] == 7 and result["stack_bytes"] == 256


def test_the_node_reports_its_image_budgets(echo_image) -> None:
    node = _node(echo_image, lockstep=True, wall=FakeWall())
    node.poll(0.0)
    torque = frame_id("TorqueCommand", 0)
    node.on_frame(can.Message(arbitration_id=frame_id("SensorFrame", 0), is_extended_id=False, data=bytes(8)), 0.0)
    node.on_frame(can.Message(arbitration_id=torque - 1, is_extended_id=False, data=bytes(8)), 0.0)  # echoed as torque id
    node.poll(0.0)
    report = node.report()
    pil = report["pil"]
    records = node.runner.stats.records[1:]  # after the first TICK: sensor, "torque", TICK
    assert [r.irq for r in records] == [0, 0, IRQ_IDLE_TICK]
    assert pil["isr_cycles_max"] == sum(r.cycles for r in records)
    assert pil["flash_bytes"] > 0 and pil["ram_bytes"] >= 1024 and pil["stack_bytes"] > 0
    assert report["bridge"]["delivered"] == 2 and report["counters"]["sent"] == node.stats.frames_out
