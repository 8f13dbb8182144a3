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
