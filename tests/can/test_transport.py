"""Transports: the UDS broker and its python-can plugin on the host, SocketCAN in the vcan VM."""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import can
import can.util
import pytest

from hil.can.transport import BrokerHandle, UdsBus, open_bus, start_broker
from hil.can.transport.broker import Broker
from hil.can.transport.wire import (
    BURST_MAX_FRAMES,
    CONTROL_MAX_BYTES,
    DATAGRAM_MAX_BYTES,
    FILTER_ACK,
    MAX_CLIENTS,
    RECORD_SIZE,
    burst_records,
    frames_in,
    is_burst,
    pack,
    pack_burst,
    pack_filters,
    unpack,
)

BURST_FRAMES = 1000


@pytest.fixture(scope="module")
def broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BrokerHandle]:
    with start_broker(tmp_path_factory.mktemp("uds") / "bus.sock") as handle:
        yield handle


def frame(arbitration_id: int, data: bytes, **kwargs: object) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, **kwargs)


def assert_exchange(a: can.BusABC, b: can.BusABC) -> None:
    """Frames go both ways with id, DLC, data and flags intact and a plausible timestamp."""
    before = time.time()
    a.send(frame(0x112, bytes(range(8))))
    got = b.recv(2.0)
    assert got is not None and before <= got.timestamp <= time.time()
    assert (got.arbitration_id, got.dlc, bytes(got.data), got.is_extended_id) == (0x112, 8, bytes(range(8)), False)
    b.send(can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01\x02\x03", is_extended_id=True))
    back = a.recv(2.0)
    assert (back.arbitration_id, back.dlc, bytes(back.data), back.is_extended_id) == (0x1ABCDEF0, 3, b"\x01\x02\x03", True)


def assert_burst_in_order(a: can.BusABC, b: can.BusABC) -> None:
    for i in range(BURST_FRAMES):
        a.send(frame(0x100 + i % 16, i.to_bytes(2, "little") * 4))
    got = []
    while (g := b.recv(1.0)) is not None:
        got.append(g)
    assert [int.from_bytes(g.data[:2], "little") for g in got] == list(range(BURST_FRAMES))
    assert [g.arbitration_id for g in got] == [0x100 + i % 16 for i in range(BURST_FRAMES)]


def assert_timeout(bus: can.BusABC) -> None:
    start = time.monotonic()
    assert bus.recv(0.1) is None
    assert 0.09 <= time.monotonic() - start < 1.0


def test_wire_record_round_trip_and_refusals() -> None:
    msg = can.Message(timestamp=12.5, arbitration_id=0x7FF, data=b"\xAA", is_extended_id=False)
    back = unpack(pack(msg))
    assert (back.timestamp, back.arbitration_id, back.dlc, bytes(back.data)) == (12.5, 0x7FF, 1, b"\xAA")
    assert unpack(b"\x00" * (RECORD_SIZE - 1)) is None
    with pytest.raises(ValueError):
        pack(frame(0x800, b""))
    with pytest.raises(ValueError):
        pack(can.Message(arbitration_id=1, data=bytes(12), is_fd=True))


def test_uds_exchange_burst_and_timeout(broker: BrokerHandle) -> None:
    with open_bus(broker.channel) as a, open_bus(broker.channel) as b:
        assert isinstance(a, UdsBus)
        assert_exchange(a, b)
        assert_burst_in_order(a, b)
        assert_timeout(b)


def test_python_can_finds_the_plugin(broker: BrokerHandle) -> None:
    with can.Bus(interface="flexlink_uds", channel=broker.channel) as a, \
            can.Bus(interface="flexlink_uds", channel=str(broker.path)) as b:
        assert isinstance(a, UdsBus)
        a.send(frame(0x7, b"x"))
        assert bytes(b.recv(2.0).data) == b"x"


def test_fan_out_reaches_all_others_but_not_the_sender(broker: BrokerHandle) -> None:
    with open_bus(broker.channel) as a, open_bus(broker.channel) as b, open_bus(broker.channel) as c:
        a.send(frame(0x55, b"\x01"))
        assert b.recv(2.0).arbitration_id == 0x55
        assert c.recv(2.0).arbitration_id == 0x55
        assert a.recv(0.05) is None


def test_receive_own_messages_and_filters(broker: BrokerHandle) -> None:
    with open_bus(broker.channel, receive_own_messages=True) as a, \
            open_bus(broker.channel, can_filters=[{"can_id": 0x20, "can_mask": 0x7FF}]) as b:
        a.send(frame(0x10, b"\x01"))
        a.send(frame(0x20, b"\x02"))
        assert [a.recv(1.0).arbitration_id for _ in range(2)] == [0x10, 0x20]
        assert b.recv(1.0).arbitration_id == 0x20
        assert b.recv(0.05) is None


def test_recv_record_hands_out_the_wire_record_recv_makes_a_message_of(broker: BrokerHandle) -> None:
    """``UdsBus.recv_record`` (the HIL tap's receive): the record as ``pack`` wrote it (``unpack`` gives the frame
    back), None after its timeout; an own frame too."""
    with open_bus(broker.channel, receive_own_messages=True) as a, open_bus(broker.channel) as b:
        sent = [frame(0x55, b"\x01\x02", timestamp=12.5), can.Message(arbitration_id=0x1ABCDE, data=bytes(range(8)), is_extended_id=True)]
        for message in sent:
            a.send(message)
        records = [b.recv_record(2.0) for _ in sent]
        assert [unpack(r).equals(m, timestamp_delta=None) for r, m in zip(records, sent)] == [True, True]
        assert records[0][8:] == pack(sent[0])[8:] and b.recv_record(0.05) is None
        assert unpack(a.recv_record(1.0)).arbitration_id == 0x55


def test_broker_drops_malformed_records_and_keeps_going(broker: BrokerHandle) -> None:
    with open_bus(broker.channel) as b, socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as raw:
        raw.connect(str(broker.path))
        raw.send(b"garbage")
        raw.send(pack(frame(0x33, b"ok")))
        got = b.recv(2.0)
        assert (got.arbitration_id, bytes(got.data)) == (0x33, b"ok")


def test_fileno_becomes_readable_when_a_frame_waits(broker: BrokerHandle) -> None:
    with open_bus(broker.channel) as a, open_bus(broker.channel) as b:
        assert select.select([b.fileno()], [], [], 0.05)[0] == []
        a.send(frame(0x1, b""))
        assert select.select([b.fileno()], [], [], 2.0)[0] == [b.fileno()]


def test_open_bus_errors(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    with pytest.raises(ValueError, match="does not name its interface"):
        open_bus("COM3")
    with pytest.raises(can.CanInitializationError, match="no flexlink UDS broker"):
        open_bus(f"uds:{tmp_path / 'absent.sock'}")
    with pytest.raises(ValueError, match="names no socket path"):
        open_bus("uds:")


def test_broker_stop_removes_the_socket(tmp_path: Path) -> None:
    handle = start_broker(tmp_path / "b.sock")
    assert handle.path.exists()
    handle.stop()
    assert handle.process.returncode == 0 and not handle.path.exists()


@pytest.mark.vcan
def test_socketcan_exchange_burst_and_timeout() -> None:
    with open_bus("vcan0") as a, open_bus("vcan0", receive_buffer_bytes=1 << 21) as b:
        assert a.__class__.__name__ == "SocketcanBus"
        assert_exchange(a, b)
        assert_burst_in_order(a, b)
        assert_timeout(b)


def test_a_client_hears_every_frame_sent_after_it_connected(broker: BrokerHandle) -> None:
    """Like a bound CAN socket: no frame sent after ``open_bus`` returned is lost to a late registration."""
    with open_bus(broker.channel) as a:
        for i in range(50):
            with open_bus(broker.channel) as late:
                a.send(frame(0x40 + i % 8, bytes([i])))
                got = late.recv(2.0)
                assert got is not None and bytes(got.data) == bytes([i])


def test_the_broker_refuses_a_client_beyond_its_limit_and_serves_the_rest(tmp_path: Path) -> None:
    """MAX_CLIENTS connections are served; one more fails to open with the reason; a freed slot is usable."""
    with start_broker(tmp_path / "bus.sock") as handle, ExitStack() as stack:
        buses = [stack.enter_context(open_bus(handle.channel)) for _ in range(MAX_CLIENTS)]
        with pytest.raises(can.CanInitializationError, match=f"refused the connection: it already serves {MAX_CLIENTS}"):
            open_bus(handle.channel)
        buses[0].send(frame(0x42, b"\x07"))
        assert buses[-1].recv(2.0).arbitration_id == 0x42
        buses.pop(0).shutdown()
        time.sleep(0.2)  # the broker sees the closed connection
        with open_bus(handle.channel) as late:
            buses[0].send(frame(0x43, b"\x08"))
            assert late.recv(2.0).arbitration_id == 0x43


def test_the_broker_fans_a_frame_out_to_the_filtered_clients_before_the_pass_all_ones(tmp_path: Path) -> None:
    """A node waiting for a frame (it set receive filters) gets it before the bus tap (it hears everything)."""
    broker = Broker(tmp_path / "bus.sock")
    thread = threading.Thread(target=broker.serve_forever)
    thread.start()
    try:
        with open_bus(f"uds:{broker.path}") as tap, \
                open_bus(f"uds:{broker.path}", can_filters=[{"can_id": 0x42, "can_mask": 0x7FF}]) as node:
            tap.send(frame(0x41, b"\x01"))  # the broker has registered both once the node's filters are acknowledged
            order = [client.filter.passes_all for client in broker._fan_order]
            assert order == [False, True]
            tap.send(frame(0x42, b"\x02"))
            assert bytes(node.recv(2.0).data) == b"\x02"
    finally:
        broker.stop()
        thread.join(5.0)


def test_a_send_the_socket_cannot_take_fails_after_its_timeout(tmp_path: Path) -> None:
    """A broker that stops reading: the sender's frames fill the socket, then ``send`` says it timed out (timeout 0:
    at once), without a socket timeout left on the connection (the next recv still blocks as asked)."""
    path = tmp_path / "stalled.sock"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(str(path))
    listener.listen(1)
    accepted: list[socket.socket] = []

    def serve_filter_ack_then_stall() -> None:
        conn, _ = listener.accept()
        accepted.append(conn)
        conn.recv(CONTROL_MAX_BYTES)
        conn.send(FILTER_ACK)

    thread = threading.Thread(target=serve_filter_ack_then_stall)
    thread.start()
    try:
        with UdsBus(f"uds:{path}") as bus:
            thread.join(5.0)
            sent = 0
            with pytest.raises(can.CanOperationError, match="timed out after 0 s"):
                while sent < 1_000_000:
                    bus.send(frame(0x10, sent.to_bytes(4, "little")), timeout=0)
                    sent += 1
            with pytest.raises(can.CanOperationError, match="timed out after 0.05 s"):
                bus.send(frame(0x10, b"late"), timeout=0.05)
            first = accepted[0].recv(RECORD_SIZE + 1)
            assert bytes(unpack(first).data) == (0).to_bytes(4, "little") and sent > 0
            assert bus._sock.gettimeout() is None
    finally:
        for conn in accepted:
            conn.close()
        listener.close()


def test_a_reader_that_falls_behind_gets_every_frame_in_order(broker: BrokerHandle) -> None:
    """The broker sends straight to a client with nothing queued and queues behind a full socket: a reader that
    reads nothing while 6,000 frames pass (more than its socket holds) still gets them all, in order."""
    frames = 6000
    with open_bus(broker.channel) as writer, open_bus(broker.channel) as reader:
        for i in range(frames):
            writer.send(frame(0x100, i.to_bytes(4, "little")), timeout=5.0)
        got = []
        while (g := reader.recv(1.0)) is not None:
            got.append(int.from_bytes(g.data, "little"))
    assert got == list(range(frames))


# -- burst records: several frames in one datagram (UDS transport only) ----------------------------------------------

def raw_client(path: Path, triples: list[tuple[int, int, int]] | None = None) -> socket.socket:
    """A bare SEQPACKET connection to the broker (sees datagrams as they come), with filters set when given."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    sock.connect(str(path))
    sock.settimeout(2.0)
    if triples is not None:
        sock.send(pack_filters(triples))
        assert sock.recv(DATAGRAM_MAX_BYTES) == FILTER_ACK
    return sock


def datagram_frames(datagram: bytes) -> list[tuple[int, bytes]]:
    """(id, data) of every frame of one datagram: a burst's or a single record's."""
    records = burst_records(datagram) if is_burst(datagram) else [datagram]
    return [(m.arbitration_id, bytes(m.data)) for m in map(unpack, records)]


@pytest.fixture()
def own_broker(tmp_path: Path) -> Iterator[Broker]:
    """A broker in a thread of this process, so a test can read its ``stats``."""
    broker = Broker(tmp_path / "bus.sock")
    thread = threading.Thread(target=broker.serve_forever)
    thread.start()
    yield broker
    broker.stop()
    thread.join(5.0)


def test_a_burst_record_round_trips_and_malformed_ones_are_refused() -> None:
    """The burst layout of ``wire``: 8 + 22 n bytes, the records back to back in order, restamped on request; wrong
    magic, count, size or a DLC above 8 anywhere make the whole burst malformed."""
    sent = [frame(0x100 + i, bytes([i]) * (i % 9), timestamp=float(i)) for i in range(5)]
    records = [pack(m) for m in sent]
    burst = pack_burst(records)
    assert len(burst) == 8 + 5 * RECORD_SIZE and burst[:4] == b"BRST" and is_burst(burst)
    assert burst_records(burst) == records and frames_in(burst) == 5 and frames_in(records[0]) == 1
    assert [unpack(r).timestamp for r in burst_records(burst, 42.0)] == [42.0] * 5
    assert [r[8:] for r in burst_records(burst, 42.0)] == [r[8:] for r in records]
    bad_dlc = bytearray(burst)
    bad_dlc[8 + 3 * RECORD_SIZE + 13] = 9  # the fourth frame's DLC
    wrong_count = bytearray(burst)
    wrong_count[4] = 4
    for malformed in (burst[:-1], bytes(bad_dlc), bytes(wrong_count), b"BRST\x00\x00\x00\x00", b"BRS"):
        assert burst_records(malformed) is None
    assert frames_in(FILTER_ACK) == 0
    with pytest.raises(ValueError, match="allowed 1 to"):
        pack_burst([])
    with pytest.raises(ValueError, match="allowed 1 to"):
        pack_burst(records[:1] * (BURST_MAX_FRAMES + 1))


def test_the_broker_forwards_a_burst_as_one_datagram_per_client_with_the_frames_its_filters_pass(
        own_broker: Broker) -> None:
    """One burst in; each client gets ONE datagram holding exactly the frames that pass its filters, in the burst's
    order (a plain record when one passes, nothing when none does); the sender gets none; all stamped alike."""
    ids = [0x10, 0x20, 0x11, 0x30, 0x21, 0x12]
    sent = [frame(i, bytes([n])) for n, i in enumerate(ids)]
    with ExitStack() as stack:
        tens = stack.enter_context(raw_client(own_broker.path, [(0x10, 0x7F0, -1)]))
        twenties = stack.enter_context(raw_client(own_broker.path, [(0x20, 0x7F0, 0)]))
        one = stack.enter_context(raw_client(own_broker.path, [(0x30, 0x7FF, -1)]))
        none = stack.enter_context(raw_client(own_broker.path, [(0x40, 0x7FF, -1)]))
        everything = stack.enter_context(raw_client(own_broker.path))
        sender = stack.enter_context(open_bus(f"uds:{own_broker.path}"))
        before = time.time()
        sender.send_many(sent)
        expected = {tens: [0x10, 0x11, 0x12], twenties: [0x20, 0x21], everything: ids}
        for client, want in expected.items():
            datagram = client.recv(DATAGRAM_MAX_BYTES + 1)
            assert is_burst(datagram) and datagram_frames(datagram) == [(i, bytes([ids.index(i)])) for i in want]
            stamps = {unpack(r).timestamp for r in burst_records(datagram)}
            assert len(stamps) == 1 and before <= stamps.pop() <= time.time()
        single = one.recv(DATAGRAM_MAX_BYTES + 1)
        assert len(single) == RECORD_SIZE and datagram_frames(single) == [(0x30, bytes([3]))]
        assert select.select([tens, twenties, one, none, everything], [], [], 0.05)[0] == []
        assert sender.recv(0.05) is None
    assert (own_broker.stats.frames, own_broker.stats.bursts, own_broker.stats.malformed) == (6, 1, 0)


def test_a_malformed_burst_is_counted_and_dropped_and_the_broker_keeps_serving(own_broker: Broker) -> None:
    good = [pack(frame(0x51, b"a")), pack(frame(0x52, b"b"))]
    bad_dlc = bytearray(pack_burst(good))
    bad_dlc[8 + RECORD_SIZE + 13] = 15
    malformed = [pack_burst(good)[:-3], bytes(bad_dlc), b"BRST\x03\x00\x00\x00" + b"".join(good),
                 b"BRST" + bytes(DATAGRAM_MAX_BYTES)]
    with open_bus(f"uds:{own_broker.path}") as reader, raw_client(own_broker.path) as writer:
        for datagram in malformed:
            writer.send(datagram)
        writer.send(pack_burst(good))
        assert [(m.arbitration_id, bytes(m.data)) for m in (reader.recv(2.0), reader.recv(2.0))] == [
            (0x51, b"a"), (0x52, b"b")]
        assert reader.recv(0.05) is None
    assert own_broker.stats.malformed == len(malformed) and own_broker.stats.frames == 2


def test_single_records_and_bursts_mix_in_order(broker: BrokerHandle) -> None:
    """One sender's singles and bursts keep its order; another sender's burst, once received, is ordered among them
    as it reached the broker; ``recv`` and ``recv_record`` hand a burst out a frame at a time; a list longer than
    ``BURST_MAX_FRAMES`` goes as several bursts; a frame that cannot be packed fails ``send_many`` before anything."""
    with open_bus(broker.channel) as a, open_bus(broker.channel) as b, open_bus(broker.channel) as reader:
        a.send(frame(0x1, b"\x00"))
        a.send_many([frame(0x2, b"\x01"), frame(0x3, b"\x02")])
        a.send(frame(0x4, b"\x03"))
        assert [reader.recv(2.0).arbitration_id for _ in range(4)] == [1, 2, 3, 4]
        b.send_many([frame(0x5, b"\x04"), frame(0x6, b"\x05"), frame(0x7, b"\x06")])
        assert unpack(reader.recv_record(2.0)).arbitration_id == 5
        a.send_many([frame(0x8, b"\x07")])
        assert [unpack(reader.recv_record(2.0)).arbitration_id for _ in range(2)] + [
            reader.recv(2.0).arbitration_id] == [6, 7, 8]
        many = [frame(0x100 + i % 16, i.to_bytes(2, "little")) for i in range(BURST_MAX_FRAMES * 2 + 3)]
        a.send_many(many)
        got = [int.from_bytes(reader.recv(2.0).data, "little") for _ in many]
        assert got == list(range(len(many))) and reader.recv(0.05) is None
        with pytest.raises(can.CanOperationError, match="out of range"):
            a.send_many([frame(0x9, b""), frame(0x800, b"")])
        assert reader.recv(0.05) is None


def test_send_many_keeps_own_frames_for_receive_own_messages(broker: BrokerHandle) -> None:
    with open_bus(broker.channel, receive_own_messages=True) as a, open_bus(broker.channel) as b:
        a.send_many([frame(0x21, b"\x01"), frame(0x22, b"\x02")])
        assert [a.recv(1.0).arbitration_id for _ in range(2)] == [0x21, 0x22]
        assert [b.recv(1.0).arbitration_id for _ in range(2)] == [0x21, 0x22]


def test_a_burst_reaches_every_client_of_a_full_broker(tmp_path: Path) -> None:
    """At ``MAX_CLIENTS`` connections a burst reaches the other 31, each its filtered share in order, in one
    datagram; the connection beyond the limit is still refused."""
    with start_broker(tmp_path / "bus.sock") as handle, ExitStack() as stack:
        sender = stack.enter_context(open_bus(handle.channel))
        clients = [stack.enter_context(raw_client(handle.path, [(i % 4, 0x7FF, -1)] if i % 2 else None))
                   for i in range(MAX_CLIENTS - 1)]
        with pytest.raises(can.CanInitializationError, match="refused the connection"):
            open_bus(handle.channel)
        sender.send_many([frame(n % 4, bytes([n])) for n in range(8)])
        for i, client in enumerate(clients):
            want = [(n % 4, bytes([n])) for n in range(8) if not i % 2 or n % 4 == i % 4]
            assert datagram_frames(client.recv(DATAGRAM_MAX_BYTES + 1)) == want


def test_a_reader_that_falls_behind_gets_every_burst_in_order(broker: BrokerHandle) -> None:
    """Bursts queue behind a full socket like single frames (the backlog counts their frames)."""
    bursts, size = 300, 20
    with open_bus(broker.channel) as writer, open_bus(broker.channel) as reader:
        for b in range(bursts):
            writer.send_many([frame(0x100, (b * size + i).to_bytes(4, "little")) for i in range(size)], timeout=5.0)
        got = []
        while (g := reader.recv(1.0)) is not None:
            got.append(int.from_bytes(g.data, "little"))
    assert got == list(range(bursts * size))
