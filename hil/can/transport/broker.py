"""A tiny CAN "bus" over a Unix-domain socket: fans every frame out to all other clients.

The broker listens on a ``SOCK_SEQPACKET`` socket (reliable, ordered, message boundaries
kept). Each frame record (``hil.can.transport.wire``) a client sends is stamped with the time
it reached the broker (``time.time()``, the role of a SocketCAN receive timestamp) and
queued to every *other* connected client whose receive filters it passes, like a vcan with
``CAN_RAW_FILTER`` on each socket (``hil.can.transport.filters``; a client sets its filters with
a filter record, ``hil.can.transport.wire.pack_filters``, and until then hears everything).
Frames leave the broker in the order they reached it, for every client, so the one client
without filters (the run's bus tap) sees the whole bus in one order. Each frame goes to the clients
with filters first (the nodes, one of them waiting for it) and to those that hear everything last.
A *burst record* (several frames in one datagram, ``hil.can.transport.wire.pack_burst``) is
stamped once and forwarded to each client as ONE datagram holding exactly the frames of the burst
that pass that client's filters, in their order (a plain frame record when only one passes,
nothing when none does): a node sending a sample's frames in one burst costs one receive here and
one send and one wake-up per receiver. Single records and bursts mix freely; the order of the
frames on the bus is the order in which their datagrams reached the broker. A client that does not
read keeps a backlog of up to ``BACKLOG_MAX_FRAMES`` frames; a datagram beyond that is dropped for
that client and its frames counted. Malformed records (a burst as a whole) are counted and dropped. At most ``MAX_CLIENTS`` connections are
served (every client costs a send per frame it passes): one more is answered ``REFUSED_FULL``,
closed and counted, and its ``UdsBus`` fails to open with that reason.

Run it as ``python -m hil.can.transport PATH``; ``start_broker(PATH)`` does that for the
orchestrator and returns a handle that stops it.
"""

from __future__ import annotations

import collections
import os
import select
import selectors
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can

from hil.can.transport.filters import FrameFilter
from hil.can.transport.lifeline import spawn
from hil.can.transport.wire import (
    CONTROL_MAX_BYTES,
    DATAGRAM_MAX_BYTES,
    FILTER_ACK,
    MAX_CLIENTS,
    RECORD_SIZE,
    REFUSED_FULL,
    burst_records,
    frames_in,
    id_and_extended,
    is_burst,
    pack_burst,
    unpack_filters,
    well_formed,
    with_timestamp,
)

BACKLOG_MAX_FRAMES = 100_000
SOCKET_BUFFER_BYTES = 1 << 20
START_TIMEOUT_S = 10.0
REFUSED_LINGER_S = 1.0
PASS_ALL = FrameFilter(())


@dataclass
class _Client:
    sock: socket.socket
    backlog: collections.deque[bytes] = field(default_factory=collections.deque)
    queued_frames: int = 0
    """Frames in ``backlog`` (a burst counts its frames, the filter acknowledgement none)."""
    filter: FrameFilter = field(default_factory=lambda: PASS_ALL)
    writing: bool = False
    """Registered for EVENT_WRITE too (a backlog waits): the selector is modified only when this changes."""


@dataclass
class BrokerStats:
    """Counts of one broker's life: frames forwarded (bursts: those of them), malformed records, frames dropped for
    full backlogs, refused clients."""

    frames: int = 0
    bursts: int = 0
    malformed: int = 0
    overflow_dropped: int = 0
    refused_clients: int = 0


class Broker:
    """The fan-out loop (single thread, ``selectors``); ``serve_forever`` until ``stop``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.stats = BrokerStats()
        self._selector = selectors.DefaultSelector()
        self._clients: dict[int, _Client] = {}
        self._fan_order: tuple[_Client, ...] = ()
        """The clients in the order a frame is sent to them: those with receive filters (the nodes, waiting for it)
        first, those that hear everything (a bus tap, a logger) last; each client's own order is unaffected."""
        self._refused: dict[int, tuple[socket.socket, float]] = {}
        self._running = False
        self.path.unlink(missing_ok=True)
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._listener.bind(str(self.path))
        self._listener.listen(64)
        self._listener.setblocking(False)
        self._selector.register(self._listener, selectors.EVENT_READ)
        self._pending = select.poll()
        """The listener alone: readable while a connection waits (one poll per frame, no failed accept)."""
        self._pending.register(self._listener, select.POLLIN)

    def serve_forever(self) -> None:
        """Forward frames until ``stop`` is called (from a signal handler); then clean up."""
        self._running = True
        try:
            while self._running:
                for key, events in self._selector.select(timeout=0.2):
                    self._handle(key.fileobj, events)
                self._expire_refused()
        finally:
            self.close()

    def stop(self) -> None:
        """Make ``serve_forever`` return after the current iteration."""
        self._running = False

    def close(self) -> None:
        """Close every socket and remove the socket file."""
        for client in list(self._clients.values()):
            self._drop(client)
        for sock, _ in list(self._refused.values()):
            self._close_refused(sock)
        self._selector.close()
        self._listener.close()
        self.path.unlink(missing_ok=True)

    def _handle(self, sock: socket.socket, events: int) -> None:
        if sock is self._listener:
            self._accept()
            return
        if sock.fileno() in self._refused:
            self._drain_refused(sock)
            return
        client = self._clients.get(sock.fileno())
        if client is None:
            return
        if events & selectors.EVENT_WRITE:
            self._flush(client)
        if events & selectors.EVENT_READ:
            self._read(client)

    def _accept(self) -> None:
        """Register every pending connection (like binding a CAN socket: it hears frames from then on)."""
        while True:
            try:
                sock, _ = self._listener.accept()
            except BlockingIOError:
                return
            if len(self._clients) >= MAX_CLIENTS:
                self._refuse(sock)
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER_BYTES)
            self._clients[sock.fileno()] = _Client(sock)
            self._selector.register(sock, selectors.EVENT_READ)
            self._order_fan_out()

    def _refuse(self, sock: socket.socket) -> None:
        """Tell a connection beyond ``MAX_CLIENTS`` why; it is closed once the client hangs up (or after
        ``REFUSED_LINGER_S``): closing at once with the client's filter record unread would reset the
        connection and lose the answer."""
        self.stats.refused_clients += 1
        sock.setblocking(False)
        try:
            sock.send(REFUSED_FULL)
        except OSError:
            sock.close()
            return
        self._refused[sock.fileno()] = (sock, time.monotonic() + REFUSED_LINGER_S)
        self._selector.register(sock, selectors.EVENT_READ)
        print(f"flexlink UDS broker {self.path}: refused a client, {MAX_CLIENTS} already connected", file=sys.stderr)

    def _drain_refused(self, sock: socket.socket) -> None:
        """Discard what a refused client sends; close it when it hangs up."""
        try:
            if sock.recv(CONTROL_MAX_BYTES):
                return
        except BlockingIOError:
            return
        except OSError:
            pass
        self._close_refused(sock)

    def _close_refused(self, sock: socket.socket) -> None:
        self._refused.pop(sock.fileno(), None)
        self._selector.unregister(sock)
        sock.close()

    def _expire_refused(self) -> None:
        now_s = time.monotonic()
        for sock, deadline_s in list(self._refused.values()):
            if now_s >= deadline_s:
                self._close_refused(sock)

    def _read(self, client: _Client) -> None:
        while True:
            try:
                record = client.sock.recv(DATAGRAM_MAX_BYTES + 1)
            except BlockingIOError:
                return
            except OSError:
                record = b""
            if not record:
                self._drop(client)
                return
            if len(record) != RECORD_SIZE:
                if is_burst(record):
                    self._burst(client, record)
                else:
                    self._control(client, record)
                continue
            if not well_formed(record):
                self.stats.malformed += 1
                continue
            if self._pending.poll(0):  # a client that connected before this frame was sent must receive it
                self._accept()
            self._fan_out(client, with_timestamp(record, time.time()))

    def _burst(self, sender: _Client, datagram: bytes) -> None:
        """A burst record: its frames stamped once, each client sent one datagram with those that pass its filters."""
        records = burst_records(datagram, time.time())
        if records is None:
            self.stats.malformed += 1
            return
        if self._pending.poll(0):
            self._accept()
        self.stats.frames += len(records)
        self.stats.bursts += 1
        keys = [id_and_extended(record) for record in records]
        for client in self._fan_order:
            if client is sender:
                continue
            matches = client.filter.matches
            passing = [record for record, (arbitration_id, extended) in zip(records, keys) if matches(arbitration_id, extended)]
            if passing:
                self._deliver(client, passing[0] if len(passing) == 1 else pack_burst(passing), len(passing))

    def _control(self, client: _Client, record: bytes) -> None:
        """A filter record: the client's new filters, acknowledged behind the frames already queued to it."""
        triples = unpack_filters(record)
        if triples is None:
            self.stats.malformed += 1
            return
        client.filter = FrameFilter(triples)
        self._order_fan_out()
        client.backlog.append(FILTER_ACK)
        self._flush(client)

    def _order_fan_out(self) -> None:
        """Filtered clients first, pass-all ones last, each group in connection order (``_fan_order``)."""
        clients = list(self._clients.values())
        self._fan_order = tuple(c for c in clients if not c.filter.passes_all) + tuple(
            c for c in clients if c.filter.passes_all)

    def _fan_out(self, sender: _Client, record: bytes) -> None:
        self.stats.frames += 1
        arbitration_id, extended = id_and_extended(record)
        for client in self._fan_order:
            if client is sender or not client.filter.matches(arbitration_id, extended):
                continue
            self._deliver(client, record, 1)

    def _deliver(self, client: _Client, datagram: bytes, frames: int) -> None:
        """Send ``datagram`` (``frames`` frames) to ``client`` at once, or queue it behind its backlog (dropped and
        counted when the backlog holds ``BACKLOG_MAX_FRAMES`` frames)."""
        if not client.backlog and self._send_now(client, datagram):
            return
        if client.queued_frames + frames > BACKLOG_MAX_FRAMES:
            self.stats.overflow_dropped += frames
            return
        client.backlog.append(datagram)
        client.queued_frames += frames
        self._flush(client)

    def _send_now(self, client: _Client, record: bytes) -> bool:
        """Send ``record`` straight to a client with nothing queued (one system call, no queue); False when its
        socket is full (the record then waits in its backlog). A failed connection drops the client (True: done)."""
        try:
            client.sock.send(record)
        except BlockingIOError:
            return False
        except OSError:
            self._drop(client)
        return True

    def _flush(self, client: _Client) -> None:
        backlog = client.backlog
        try:
            while backlog:
                client.sock.send(backlog[0])
                client.queued_frames -= frames_in(backlog.popleft())
        except BlockingIOError:
            pass
        except OSError:
            self._drop(client)
            return
        if client.writing != bool(backlog):
            client.writing = bool(backlog)
            self._selector.modify(client.sock, selectors.EVENT_READ | (selectors.EVENT_WRITE if backlog else 0))

    def _drop(self, client: _Client) -> None:
        if self._clients.pop(client.sock.fileno(), None) is None:
            return
        self._order_fan_out()
        self._selector.unregister(client.sock)
        client.sock.close()


@dataclass
class BrokerHandle:
    """A broker running in a child process; ``stop`` ends it (also as a context manager)."""

    path: Path
    process: subprocess.Popen[bytes]

    @property
    def channel(self) -> str:
        """The python-can channel name of this bus, ``uds:<path>``."""
        return f"uds:{self.path}"

    def stop(self, timeout_s: float = 5.0) -> None:
        """Terminate the broker (SIGTERM, then SIGKILL after ``timeout_s``) and remove the socket."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.path.unlink(missing_ok=True)

    def __enter__(self) -> BrokerHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_broker(path: str | Path, timeout_s: float = START_TIMEOUT_S,
                 launch: Callable[[Path], subprocess.Popen[bytes]] | None = None) -> BrokerHandle:
    """Start a broker process on socket ``path`` and wait until it accepts connections.

    launch: starts the process running ``main([path])`` and returns it (something with ``subprocess.Popen``'s
    ``pid``, ``poll``, ``wait``, ``terminate``, ``kill``; e.g. forked from an orchestrator that has this module
    loaded); None: a fresh interpreter, ``python -m hil.can.transport PATH``, with a lifeline.
    ``can.CanInitializationError`` (one line) when the socket's directory is missing or not
    writable, or the broker does not come up.
    """
    path = Path(path)
    directory = path.parent
    if not directory.is_dir():
        raise can.CanInitializationError(f"UDS broker {path}: directory {str(directory)!r} does not exist")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise can.CanInitializationError(f"UDS broker {path}: directory {str(directory)!r} is not writable")
    process = spawn([sys.executable, "-m", "hil.can.transport", str(path)]) if launch is None else launch(path)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise can.CanInitializationError(f"UDS broker {path} exited with status {process.returncode}")
        if _accepts(path):
            return BrokerHandle(path, process)
        time.sleep(0.01)
    process.kill()
    process.wait()
    raise can.CanInitializationError(f"UDS broker {path} did not start within {timeout_s} s")


def _accepts(path: Path) -> bool:
    with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as probe:
        try:
            probe.connect(str(path))
        except OSError:
            return False
    return True


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``python -m hil.can.transport PATH``; SIGTERM/SIGINT stop it cleanly."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m hil.can.transport SOCKET_PATH", file=sys.stderr)
        return 2
    broker = Broker(args[0])
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: broker.stop())
    broker.serve_forever()
    return 0

