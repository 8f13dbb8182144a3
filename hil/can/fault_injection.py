"""Link faults injected on a node's CAN send path: drop, delay, corrupt, silence.

A ``LinkFault`` acts on the frames one node (``"plant"`` or ``"controller"``) sends while
``start_s <= clock_s < end_s`` on that node's clock (the plant: simulated time; the controller:
seconds since it started — equal to the plant's time within a few ms in real-time runs):

- ``drop``: each frame is lost with probability ``fraction``.
- ``delay``: each frame is held back ``delay_s`` with probability ``fraction``, then sent.
- ``corrupt``: each frame gets one random bit flipped with probability ``fraction`` (the
  receiver's E2E CRC must catch it: CRC-8 detects every single-bit error).
- ``silent``: the node sends nothing at all (``fraction`` is ignored): the other side's
  watchdog must act.

``SendPath`` wraps a bus: ``send(frame, clock_s)`` applies the active faults and sends,
``send_many(frames, clock_s)`` does the same for a node's frames of one moment and sends those that go out
now together (one burst record on the UDS transport, ``bus.send_many``; frame by frame on any other bus),
``release(clock_s)`` sends delayed frames that are due. Decisions come from one seeded
generator, so a run repeats exactly. ``injected`` counts each injected fault by kind; send
errors of the bus (e.g. a full transmit queue) are counted, never raised.
"""

from __future__ import annotations

import math
import random
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import can

LINK_FAULT_KINDS = ("drop", "delay", "corrupt", "silent")
LINK_FAULT_NODES = ("plant", "controller")
MAX_DELAY_S = 10.0


@dataclass(frozen=True)
class LinkFault:
    """One timed fault on ``node``'s send path (see the module docstring)."""

    kind: str
    node: str
    start_s: float
    end_s: float
    fraction: float = 1.0
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in LINK_FAULT_KINDS:
            raise ValueError(f"LinkFault.kind = {self.kind!r} is not allowed; choose one of {', '.join(LINK_FAULT_KINDS)}")
        if self.node not in LINK_FAULT_NODES:
            raise ValueError(f"LinkFault.node = {self.node!r} is not allowed; choose one of {', '.join(LINK_FAULT_NODES)}")
        for name in ("start_s", "end_s", "fraction", "delay_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"LinkFault.{name} = {value!r} is not a finite number")
        if not 0.0 <= self.start_s < self.end_s:
            raise ValueError(f"LinkFault start_s = {self.start_s!r}, end_s = {self.end_s!r}; allowed 0 <= start_s < end_s")
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"LinkFault.fraction = {self.fraction!r} is out of range; allowed 0 <= fraction <= 1")
        if not 0.0 <= self.delay_s <= MAX_DELAY_S or (self.kind == "delay" and self.delay_s == 0.0):
            raise ValueError(f"LinkFault.delay_s = {self.delay_s!r} is out of range; allowed 0 < delay_s <= {MAX_DELAY_S}"
                             " for kind 'delay'")

    def active(self, clock_s: float) -> bool:
        """True when ``start_s <= clock_s < end_s``."""
        return self.start_s <= clock_s < self.end_s


def flip_bit(frame: can.Message, bit: int) -> can.Message:
    """A copy of ``frame`` with data bit ``bit`` (0 = LSB of byte 0) inverted."""
    data = bytearray(frame.data)
    data[bit // 8] ^= 1 << (bit % 8)
    return can.Message(arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=frame.is_extended_id,
                       timestamp=frame.timestamp)


class SendPath:
    """A node's send path through ``bus`` with the ``faults`` of that node applied."""

    def __init__(self, bus: can.BusABC, faults: Sequence[LinkFault] = (), seed: int = 0) -> None:
        self.bus = bus
        self.faults = tuple(faults)
        self.injected: Counter[str] = Counter()
        self.sent = 0
        self.send_errors = 0
        self._rng = random.Random(seed)
        self._delayed: list[tuple[float, can.Message]] = []

    def send(self, frame: can.Message, clock_s: float) -> bool:
        """Send ``frame`` at node time ``clock_s`` through the active faults; True if it left intact now."""
        if not self.faults:
            return self._transmit(frame)
        out, intact = self._route(frame, clock_s)
        return out is not None and self._transmit(out) and intact

    @property
    def bursts(self) -> bool:
        """True when the bus writes several frames at once (``send_many``: the UDS transport's burst record)."""
        return callable(getattr(self.bus, "send_many", None))

    def send_many(self, frames: list[can.Message], clock_s: float) -> list[bool]:
        """``send`` for each of ``frames`` in order (the same fault decisions), the frames that go out now sent in one
        ``bus.send_many`` where the bus has one (the UDS transport's burst); per frame, True if it left intact now."""
        if not self.bursts or len(frames) < 2:
            return [self.send(frame, clock_s) for frame in frames]
        if self.faults:
            routed = [self._route(frame, clock_s) for frame in frames]
            out = [frame for frame, _ in routed if frame is not None]
            intact = [frame is not None and ok for frame, ok in routed]
        else:
            out, intact = frames, [True] * len(frames)
        try:
            self.bus.send_many(out, timeout=0.01)
        except can.CanError:
            self.send_errors += len(out)
            return [False] * len(frames)
        self.sent += len(out)
        return intact

    def _route(self, frame: can.Message, clock_s: float) -> tuple[can.Message | None, bool]:
        """The active faults' decision on ``frame``: the frame to transmit now (None: none) and whether it is intact."""
        active = [f for f in self.faults if f.active(clock_s)]
        if any(f.kind == "silent" for f in active):
            self.injected["silent"] += 1
            return None, False
        for fault in active:
            if self._rng.random() >= fault.fraction:
                continue
            self.injected[fault.kind] += 1
            if fault.kind == "drop":
                return None, False
            if fault.kind == "delay":
                self._delayed.append((clock_s + fault.delay_s, frame))
                return None, False
            return flip_bit(frame, self._rng.randrange(8 * len(frame.data))), False
        return frame, True

    def release(self, clock_s: float) -> None:
        """Send the delayed frames whose time has come (in the order they were delayed)."""
        due = [item for item in self._delayed if item[0] <= clock_s]
        if due:
            self._delayed = [item for item in self._delayed if item[0] > clock_s]
            for _, frame in due:
                self._transmit(frame)

    def _transmit(self, frame: can.Message) -> bool:
        try:
            self.bus.send(frame, timeout=0.01)
        except can.CanError:
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    def stats(self) -> dict[str, object]:
        """Injected faults by kind, frames sent, send errors."""
        return {"injected": dict(self.injected), "sent": self.sent, "send_errors": self.send_errors}
