"""Deadline pacing and timing statistics for the real-time HIL nodes.

A real-time node runs on absolute deadlines ``start + k * period`` of ``time.monotonic()`` (no
drift from accumulated sleeps). ``wait_until`` hands the time before a deadline to an ``idle``
callback (the node's receive loop, which blocks in ``select``) until ``spin_margin_s`` before it,
then spins polling ``idle`` without blocking, because a sleep or ``select`` may wake a
millisecond late. Every step's lateness
(actual start - deadline) is recorded; a step later than ``DEADLINE_TOLERANCE_FRACTION`` of the
period counts as a deadline miss.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

SPIN_MARGIN_S = 0.003
"""Stop blocking this long before a deadline and spin. A blocking ``select`` wakes up to ~1.5 ms
late (p99) on the loaded 2-core host and 2.4-4 ms late in the uniprocessor vcan VM, where an
idle VM is also slow to wake for the next frame; 3 ms of an 8 ms period is the spin's cost."""

PAPER_PERIOD_S = 0.008
"""The paper's control period: the constants here and the nodes' watchdogs are given for it."""

DEADLINE_TOLERANCE_FRACTION = 0.125
"""A step starting more than this fraction of the period late is a deadline miss (1 ms at 8 ms)."""


def scaled_to_period(value_s: float, period_s: float) -> float:
    """A time given for the paper's 8 ms period, scaled to ``period_s`` (unchanged at 8 ms).

    The watchdogs (plant torque watchdog, controller sensor timeout) and the spin margin keep
    the same number of periods: at 1 ms the 50 ms watchdog becomes 6.25 ms, the 3 ms spin 0.375 ms.
    """
    return value_s * (period_s / PAPER_PERIOD_S)


def wait_until(deadline_s: float, idle: Callable[[float], None], spin_margin_s: float = SPIN_MARGIN_S,
               clock: Callable[[], float] = time.monotonic) -> float:
    """Return ``clock()`` at or after ``deadline_s``, calling ``idle(timeout_s)`` all the while.

    Until ``spin_margin_s`` before the deadline ``idle`` may block for the time left up to
    there; after that it is called with ``timeout_s = 0`` in a spin (a poll), so a frame that
    arrives in the last ``spin_margin_s`` is handled at once, not after the deadline.
    ``idle`` must return within about ``timeout_s`` (it may return early, e.g. after a frame).
    """
    while (now := clock()) < deadline_s:
        idle(max(0.0, deadline_s - now - spin_margin_s))
    return now


def percentiles(values: Sequence[float]) -> dict[str, float | None]:
    """``{p50, p99, max}`` of ``values`` (all ``None`` when empty)."""
    if len(values) == 0:
        return {"p50": None, "p99": None, "max": None}
    array = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(array, 50)), "p99": float(np.percentile(array, 99)),
            "max": float(np.max(array))}


@dataclass
class LatenessStats:
    """Lateness of every real-time step [s] and the deadline misses among them."""

    period_s: float
    lateness_s: list[float] = field(default_factory=list)
    misses: int = 0

    @property
    def tolerance_s(self) -> float:
        """Lateness beyond which a step is a deadline miss."""
        return DEADLINE_TOLERANCE_FRACTION * self.period_s

    def record(self, lateness_s: float) -> None:
        """Record one step's lateness (negative values are clamped to 0)."""
        lateness_s = max(0.0, lateness_s)
        self.lateness_s.append(lateness_s)
        if lateness_s > self.tolerance_s:
            self.misses += 1

    def summary(self) -> dict[str, object]:
        """``{p50, p99, max}`` of the lateness plus the miss count."""
        return {**percentiles(self.lateness_s), "deadline_misses": self.misses}


class StopFlag:
    """Set by SIGTERM or SIGINT: a node's loop polls it and ends cleanly (its report still written)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, self._handle)

    def _handle(self, signum: int, _frame: object) -> None:
        self.signum = signum

    def __call__(self) -> bool:
        """True once a stop signal arrived."""
        return self.signum is not None
