"""A rogue CAN sender for load tests: foreign ids, random payloads, at a steady rate.

``python -m hil.rig.rogue --channel CH --rate-hz 2000 [--seed 1]`` sends until SIGTERM/SIGINT
(``start_rogue`` does that for the HIL benchmark and returns the process). The ids are
standard ids whose base (``id & BASE_ID_MASK``) is no flexlink message at all, so every receiver's
``Decoder`` calls them ``foreign`` and the nodes' receive filters keep them out; the payload
(0..8 bytes) is random. Frame ``n`` is due at ``start + n / rate_hz`` (absolute schedule, no
drift); a sender that fell behind catches up with at most ``MAX_BURST`` frames at once.
"""

from __future__ import annotations

import argparse
import math
import random
import subprocess
import sys
import time
from collections.abc import Callable

import can

from hil.can.protocol import BASE_ID_MASK, STANDARD_ID_MASK, database
from hil.can.transport import open_bus
from hil.nodes.timing import StopFlag

MAX_BURST = 16
RATE_RANGE_HZ = (1.0, 20_000.0)
SLEEP_FLOOR_S = 0.0002
STOP_TIMEOUT_S = 5.0
DEAF_FILTER = [{"can_id": 0, "can_mask": 0x1FFFFFFF, "extended": True}]
"""The rogue never reads: its connection subscribes to extended id 0 only, which nobody sends."""


def foreign_ids() -> tuple[int, ...]:
    """Every standard id whose base is no flexlink message (of any node id)."""
    bases = {m.frame_id & BASE_ID_MASK for m in database().messages}
    return tuple(i for i in range(STANDARD_ID_MASK + 1) if i & BASE_ID_MASK not in bases)


def check_rate(rate_hz: float) -> float:
    """``rate_hz`` as a float, or ``ValueError`` naming the allowed range."""
    low, high = RATE_RANGE_HZ
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not low <= rate_hz <= high:
        raise ValueError(f"rogue rate_hz = {rate_hz!r} is out of range; allowed {low:g} <= rate_hz <= {high:g}")
    return float(rate_hz)


class RogueSender:
    """Frames of the rogue schedule: ``due(now_s)`` how many are due, ``frame()`` the next one."""

    def __init__(self, rate_hz: float, start_s: float, seed: int = 1) -> None:
        self.rate_hz = check_rate(rate_hz)
        self.start_s = start_s
        self.sent = 0
        self._rng = random.Random(seed)
        self._ids = foreign_ids()

    def due(self, now_s: float) -> int:
        """Frames due by ``now_s`` and not sent yet (at most ``MAX_BURST``)."""
        scheduled = math.floor((now_s - self.start_s) * self.rate_hz) + 1
        return max(0, min(MAX_BURST, scheduled - self.sent))

    def next_due_s(self) -> float:
        """When the next frame is due."""
        return self.start_s + self.sent / self.rate_hz

    def frame(self) -> can.Message:
        """The next rogue frame (counted as sent)."""
        rng = self._rng
        self.sent += 1
        return can.Message(arbitration_id=rng.choice(self._ids), is_extended_id=False,
                           data=rng.randbytes(rng.randint(0, 8)))


def run_rogue(bus: can.BusABC, sender: RogueSender, should_stop: Callable[[], bool],
              clock: Callable[[], float] = time.monotonic) -> None:
    """Send ``sender``'s frames on ``bus`` on schedule until ``should_stop()``."""
    while not should_stop():
        for _ in range(sender.due(clock())):
            bus.send(sender.frame())
        time.sleep(max(SLEEP_FLOOR_S, sender.next_due_s() - clock()))


def start_rogue(channel: str, rate_hz: float, seed: int = 1) -> subprocess.Popen[bytes]:
    """A rogue sender process on ``channel`` (``stop_rogue`` ends it)."""
    check_rate(rate_hz)
    return subprocess.Popen([sys.executable, "-m", "hil.rig.rogue", "--channel", channel,
                             "--rate-hz", repr(float(rate_hz)), "--seed", str(seed)])


def stop_rogue(process: subprocess.Popen[bytes], timeout_s: float = STOP_TIMEOUT_S) -> None:
    """SIGTERM the rogue process, SIGKILL it when it has not ended after ``timeout_s``."""
    process.terminate()
    try:
        process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m hil.rig.rogue``; prints the frames sent to stderr when stopped."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--channel", required=True)
    parser.add_argument("--rate-hz", type=float, required=True)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    stop = StopFlag()
    bus = open_bus(args.channel, can_filters=DEAF_FILTER)
    sender = RogueSender(args.rate_hz, time.monotonic(), args.seed)
    try:
        run_rogue(bus, sender, stop)
    finally:
        bus.shutdown()
        print(f"rogue: {sender.sent} frames", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
