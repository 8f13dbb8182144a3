"""The bus tap of a HIL run: every frame on the bus, raw as it arrives, decoded in batches."""

from __future__ import annotations

import socket
import time

import can

from hil.can.protocol import Decoder
from hil.logs.mcap_log import RunLog
from hil.rig.host import Host

TAP_RECEIVE_BUFFER_BYTES = 16 << 20


def enlarge_receive_buffer(bus: can.BusABC) -> None:
    """Give the tap's SocketCAN socket room for lock-step bursts (no-op for the UDS bus)."""
    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, TAP_RECEIVE_BUFFER_BYTES)
            return
        except OSError:
            continue



class TapLog:
    """The tap's frames: raw on ``/can/frames`` as they arrive, decoded by ``decode_all`` in batches.

    Checking and decoding a frame (E2E, cantools scaling, JSON of the signals) costs several
    times what logging the raw frame costs; batching it (the orchestrator calls ``decode_all``
    about once a second) keeps it out of the way of each sample's frames, and RAM holds one
    batch at most. The ``decoder`` sees every frame in bus order, so its counters are those of
    a live decode.
    """

    def __init__(self, log: RunLog, decoder: Decoder) -> None:
        self.log = log
        self.decoder = decoder
        self._pending: list[tuple[can.Message, str]] = []

    def add(self, frame: can.Message, direction: str) -> None:
        """Log ``frame`` (``rx``/``tx``) on ``/can/frames`` now; keep it for ``decode_all``."""
        self.log.log_can(frame, direction)
        self._pending.append((frame, direction))

    def decode_all(self) -> None:
        """Decode the frames kept so far, in order, onto ``/can/<Message>`` (log time = frame time)."""
        pending, self._pending = self._pending, []
        for frame, direction in pending:
            decoded = self.decoder.decode(frame)
            if decoded is not None:
                self.log.log_decoded(decoded, direction)


def drain(frames: TapLog, bus: can.BusABC, host: Host, quiet_s: float = 0.1, max_s: float = 1.5) -> None:
    """Log the frames still arriving, until the bus is quiet for ``quiet_s`` (and the host's last
    ModeCommand is answered or given up on) or ``max_s`` passed.

    The host still follows them: a lock-step plant may finish before the tap caught up, and an
    answer to the host's last command may be among them (the host resends it when it is not).
    """
    end = time.monotonic() + max_s
    while time.monotonic() < end:
        host.poll()
        frame = bus.recv(timeout=quiet_s)
        if frame is None:
            if not host.awaiting_mode_ack:
                return
            continue
        frames.add(frame, host.direction(frame))
        host.on_frame(frame)
