"""Link faults on a send path, over python-can's in-process virtual bus."""

import can
import pytest

from hil.can.fault_injection import LinkFault, SendPath
from hil.can.protocol import Decoder, Encoder


@pytest.fixture
def buses():
    channel = f"fi-{id(object())}"
    tx, rx = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    yield tx, rx
    tx.shutdown()
    rx.shutdown()


def _frames(n):
    encoder = Encoder(0)
    return [encoder.encode("SensorFrame", {"encoder_counts": i}) for i in range(n)]


def _received(rx):
    out = []
    while (frame := rx.recv(timeout=0.01)) is not None:
        out.append(frame)
    return out


def test_drop_all_and_outside_window(buses):
    tx, rx = buses
    path = SendPath(tx, [LinkFault("drop", "plant", 1.0, 2.0, fraction=1.0)])
    frames = _frames(4)
    assert [path.send(f, t) for f, t in zip(frames, (0.5, 1.0, 1.5, 2.0))] == [True, False, False, True]
    assert len(_received(rx)) == 2
    assert path.injected["drop"] == 2


def test_corrupted_frames_fail_the_crc(buses):
    tx, rx = buses
    path = SendPath(tx, [LinkFault("corrupt", "plant", 0.0, 1.0, fraction=1.0)], seed=3)
    for frame in _frames(50):
        path.send(frame, 0.5)
    decoder = Decoder(0)
    results = [decoder.decode(f) for f in _received(rx)]
    assert len(results) == 50 and results.count(None) == 50
    assert decoder.counters.bad_crc == 50


def test_delay_holds_frames_until_release(buses):
    tx, rx = buses
    path = SendPath(tx, [LinkFault("delay", "controller", 0.0, 1.0, fraction=1.0, delay_s=0.1)])
    path.send(_frames(1)[0], 0.0)
    path.release(0.05)
    assert _received(rx) == []
    path.release(0.1)
    assert len(_received(rx)) == 1


def test_silent_sends_nothing(buses):
    tx, rx = buses
    path = SendPath(tx, [LinkFault("silent", "plant", 0.0, 1.0)])
    assert not any(path.send(f, 0.2) for f in _frames(5))
    assert _received(rx) == [] and path.injected["silent"] == 5


@pytest.mark.parametrize("kwargs", [
    {"kind": "explode", "node": "plant", "start_s": 0, "end_s": 1},
    {"kind": "drop", "node": "host", "start_s": 0, "end_s": 1},
    {"kind": "drop", "node": "plant", "start_s": 2, "end_s": 1},
    {"kind": "drop", "node": "plant", "start_s": 0, "end_s": 1, "fraction": 1.5},
    {"kind": "delay", "node": "plant", "start_s": 0, "end_s": 1, "delay_s": 0.0},
])
def test_invalid_link_faults(kwargs):
    with pytest.raises(ValueError):
        LinkFault(**kwargs)


class _BurstBus(can.BusABC):
    """A bus with ``send_many`` that records every write (a burst: one entry)."""

    def __init__(self) -> None:
        super().__init__(channel="burst")
        self.writes: list[list[can.Message]] = []

    def send(self, msg, timeout=None):
        self.writes.append([msg])

    def send_many(self, msgs, timeout=None):
        self.writes.append(list(msgs))

    def _recv_internal(self, timeout):
        return None, False


def test_send_many_makes_the_decisions_of_send_and_writes_what_goes_out_now_at_once(buses):
    """Same seed, same faults: ``send_many`` drops, delays and corrupts the frames ``send`` one by one would, and
    the frames that go out now leave in one write, in order; without ``send_many`` on the bus they go one by one."""
    faults = [LinkFault("drop", "plant", 0.0, 9.0, fraction=0.3), LinkFault("corrupt", "plant", 0.0, 9.0, fraction=0.3),
              LinkFault("delay", "plant", 0.0, 9.0, fraction=0.3, delay_s=0.5)]
    frames = _frames(40)
    one_by_one_bus, burst_bus = _BurstBus(), _BurstBus()
    one_by_one, burst = SendPath(one_by_one_bus, faults, seed=7), SendPath(burst_bus, faults, seed=7)
    flags = [one_by_one.send(f, 1.0) for f in frames]
    assert burst.send_many(frames, 1.0) == flags and 0 < sum(flags) < len(frames)
    assert len(burst_bus.writes) == 1 and burst.injected == one_by_one.injected and burst.sent == one_by_one.sent
    assert [bytes(m.data) for m in burst_bus.writes[0]] == [bytes(w[0].data) for w in one_by_one_bus.writes]
    clean = SendPath(burst_bus)
    assert clean.send_many(frames[:3], 0.0) == [True] * 3 and burst_bus.writes[-1] == frames[:3]
    tx, rx = buses
    assert SendPath(tx).send_many(frames[:3], 0.0) == [True] * 3
    assert [bytes(f.data) for f in _received(rx)] == [bytes(f.data) for f in frames[:3]]
