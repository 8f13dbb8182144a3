"""Receive filters: python-can's rule compiled for the broker, and no unsubscribed id reaching a node."""

from __future__ import annotations

import random
import time
from collections.abc import Iterator

import can
import pytest

from hil.can.protocol import frame_id, receive_filters
from hil.can.transport import BrokerHandle, open_bus, start_broker
from hil.can.transport.filters import FrameFilter, check_filters
from hil.can.transport.wire import pack_filters, unpack_filters

CONTROLLER_CONSUMES = ("SensorFrame", "Setpoint", "ModeCommand", "ParamCommand")
EXTENDED_PROBES = (0x100, 0x110, 0x1ABCDEF0, 0x1FFFFFFF)


@pytest.fixture(scope="module")
def broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BrokerHandle]:
    with start_broker(tmp_path_factory.mktemp("uds") / "bus.sock") as handle:
        yield handle


class _Rule(can.BusABC):
    """python-can's own software filter (``BusABC._matches_filters``), the reference for the compiled one."""

    def __init__(self, filters):
        super().__init__(channel="rule", can_filters=filters)

    def send(self, msg, timeout=None):
        raise NotImplementedError

    def _recv_internal(self, timeout):
        return None, False


def _random_filters(rng: random.Random) -> list[dict]:
    filters = []
    for _ in range(rng.randint(0, 4)):
        entry = {"can_id": rng.randrange(0x20000000), "can_mask": rng.choice([0x7FF, 0x7F0, 0x00F, 0, 0x1FFFFFFF,
                                                                             rng.randrange(0x20000000)])}
        if rng.random() < 0.6:
            entry["extended"] = rng.random() < 0.5
        filters.append(entry)
    return filters


def test_compiled_filter_agrees_with_python_can_on_random_lists_and_ids():
    rng = random.Random(14)
    for _ in range(200):
        filters = _random_filters(rng)
        compiled, rule = FrameFilter(check_filters(filters)), _Rule(filters)
        for _ in range(50):
            extended = rng.random() < 0.3
            fid = rng.randrange(0x20000000 if extended else 0x800)
            msg = can.Message(arbitration_id=fid, is_extended_id=extended)
            assert compiled.matches(fid, extended) == rule._matches_filters(msg), (filters, hex(fid), extended)


def test_filter_record_round_trip_and_bad_filters():
    triples = check_filters([{"can_id": 0x110, "can_mask": 0x7FF, "extended": False},
                             {"can_id": 0x1ABCDEF0, "can_mask": 0x1FFFFFFF}])
    assert triples == [(0x110, 0x7FF, 0), (0x1ABCDEF0, 0x1FFFFFFF, -1)]
    assert unpack_filters(pack_filters(triples)) == triples
    assert unpack_filters(pack_filters([])) == []
    assert unpack_filters(b"FLTR\x05\x00\x00\x00") is None  # count without entries
    with pytest.raises(ValueError, match=r"can_filters\[0\]\.can_mask = -1 is out of range"):
        check_filters([{"can_id": 1, "can_mask": -1}])
    with pytest.raises(ValueError, match=r"can_filters\[1\]\.extended = 'yes'"):
        check_filters([{"can_id": 1, "can_mask": 1}, {"can_id": 1, "can_mask": 1, "extended": "yes"}])


def _every_id() -> list[can.Message]:
    frames = [can.Message(arbitration_id=i, data=bytes([i & 0xFF]), is_extended_id=False) for i in range(0x800)]
    return frames + [can.Message(arbitration_id=i, data=b"x", is_extended_id=True) for i in EXTENDED_PROBES]


def assert_only_subscribed_ids_arrive(channel: str) -> None:
    """Every standard id and a few extended ones go out; the subscriber gets exactly its ids, in order."""
    filters = receive_filters(CONTROLLER_CONSUMES, node_id=2)
    wanted = [frame_id(name, 2) for name in CONTROLLER_CONSUMES]
    with open_bus(channel) as sender, open_bus(channel, can_filters=filters) as node, \
            open_bus(channel, receive_buffer_bytes=1 << 22) as tap:
        sent = _every_id()
        for i, frame in enumerate(sent):
            sender.send(frame)
            if i % 100 == 99:
                time.sleep(0.005)  # stay inside the default socket buffers
        got = []
        while (frame := node.recv(0.5)) is not None:
            got.append((frame.arbitration_id, frame.is_extended_id))
        heard = 0
        while tap.recv(0.2) is not None:
            heard += 1
    assert got == [(i, False) for i in sorted(wanted)]
    assert heard == len(sent)  # an unfiltered client still hears the whole bus


def test_a_node_receives_only_the_ids_it_subscribed_to_over_uds(broker: BrokerHandle):
    assert_only_subscribed_ids_arrive(broker.channel)


@pytest.mark.vcan
def test_a_node_receives_only_the_ids_it_subscribed_to_over_socketcan():
    assert_only_subscribed_ids_arrive("vcan0")


def test_set_filters_takes_effect_for_every_later_frame(broker: BrokerHandle):
    with open_bus(broker.channel) as sender, open_bus(broker.channel) as node:
        for round_ in range(20):
            fid = 0x100 + round_
            node.set_filters([{"can_id": fid, "can_mask": 0x7FF, "extended": False}])
            sender.send(can.Message(arbitration_id=fid - 1, is_extended_id=False))
            sender.send(can.Message(arbitration_id=fid, is_extended_id=False))
            assert node.recv(1.0).arbitration_id == fid
            assert node.recv(0.02) is None
