"""The rogue sender: foreign ids only, random payloads, its schedule."""

import time

import pytest

from hil.can.protocol import NODE_ID_MAX, Decoder, frame_id
from hil.can.transport import open_bus, start_broker
from hil.rig.rogue import MAX_BURST, RogueSender, check_rate, foreign_ids, start_rogue, stop_rogue


def test_every_rogue_id_is_foreign_to_every_node_id_and_no_flexlink_id_is_rogue():
    ids = set(foreign_ids())
    decoders = [Decoder(n) for n in range(NODE_ID_MAX + 1)]
    sender = RogueSender(1000.0, 0.0, seed=3)
    frames = [sender.frame() for _ in range(2000)]
    for frame in frames:
        assert all(d.decode(frame) is None for d in decoders)
    assert all(d.counters.foreign == len(frames) for d in decoders)
    assert not ids & {frame_id(name, n) for name in ("TorqueCommand", "SensorFrame", "PlantTruthAngles")
                      for n in range(NODE_ID_MAX + 1)}
    assert len({f.arbitration_id for f in frames}) > 200 and len({bytes(f.data) for f in frames}) > 1500
    assert {f.dlc for f in frames} == set(range(9))


def test_schedule_is_rate_times_elapsed_with_bounded_catch_up():
    sender = RogueSender(2000.0, 10.0)
    assert sender.due(10.0) == 1
    sender.frame()
    assert sender.due(10.0004) == 0 and sender.due(10.0005) == 1
    assert sender.due(11.0) == MAX_BURST  # 2000 due, at most a burst at once
    for _ in range(2000):
        sender.frame()
    assert sender.due(11.0) == 0 and sender.due(11.0005) == 1  # frames 0..2000 were due by 11.0
    assert sender.next_due_s() == pytest.approx(11.0005)


def test_bad_rate_is_refused_before_anything_runs():
    with pytest.raises(ValueError, match=r"rogue rate_hz = 0 is out of range; allowed 1 <= rate_hz <= 20000"):
        check_rate(0)
    with pytest.raises(ValueError, match="rate_hz = 1000000.0 is out of range"):
        start_rogue("uds:/nonexistent", 1e6)


def test_the_rogue_process_floods_the_bus_with_foreign_frames(tmp_path):
    with start_broker(tmp_path / "bus.sock") as broker, open_bus(broker.channel) as tap:
        rogue = start_rogue(broker.channel, 500.0)
        try:
            decoder, deadline = Decoder(0), time.monotonic() + 20.0
            while decoder.counters.received < 100 and time.monotonic() < deadline:
                if (frame := tap.recv(0.5)) is not None:
                    decoder.decode(frame)
        finally:
            stop_rogue(rogue)
    assert decoder.counters.received >= 100 and decoder.counters.foreign == decoder.counters.received
