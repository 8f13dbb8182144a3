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

import math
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


class Distribution:
    """``{p50, p99, max}`` of a stream of durations [s] in constant memory (a log-binned histogram).

    Bins grow by ``RATIO`` (0.1 %) from ``MIN_S`` (1 µs) to ``MAX_S`` (1,000 s); a percentile is
    the geometric centre of its bin, so it is within 0.05 % of the exact nearest-rank percentile
    (no interpolation between samples); values at or below 0 count as 0, values in (0, 1 µs] as
    1 µs; the maximum is exact. 16,120 bins of int64: 129 kB whatever the run length.
    """

    MIN_S = 1e-6
    MAX_S = 1e3
    RATIO = 1.001

    def __init__(self) -> None:
        self._log_ratio = math.log(self.RATIO)
        self.bins = math.ceil(math.log(self.MAX_S / self.MIN_S) / self._log_ratio) + 1
        self.counts = np.zeros(self.bins + 1, dtype=np.int64)  # index 0: zero
        self.count = 0
        self.max_s: float | None = None

    def add(self, value_s: float) -> None:
        """Record one duration [s]."""
        self.count += 1
        self.max_s = value_s if self.max_s is None else max(self.max_s, value_s)
        if value_s <= 0.0:
            self.counts[0] += 1
            return
        index = math.ceil(math.log(max(value_s, self.MIN_S) / self.MIN_S) / self._log_ratio)
        self.counts[1 + min(index, self.bins - 1)] += 1

    def percentile(self, q: float) -> float | None:
        """The ``q``-th percentile (0..100, nearest rank) [s]; None when empty."""
        if self.count == 0:
            return None
        rank = max(1, math.ceil(q / 100 * self.count))
        index = int(np.searchsorted(np.cumsum(self.counts), rank))
        if index == 0:
            return 0.0
        centre = self.MIN_S * self.RATIO ** (index - 1.5) if index > 1 else self.MIN_S
        return min(centre, self.max_s)

    def summary(self) -> dict[str, float | None]:
        """``{p50, p99, max}`` (all None when empty), as ``percentiles`` gives for a list."""
        return {"p50": self.percentile(50), "p99": self.percentile(99), "max": self.max_s}


@dataclass
class LatenessStats:
    """Lateness of every real-time step [s] (as a ``Distribution``) and the deadline misses among them."""

    period_s: float
    lateness_s: Distribution = field(default_factory=Distribution)
    misses: int = 0

    @property
    def tolerance_s(self) -> float:
        """Lateness beyond which a step is a deadline miss."""
        return DEADLINE_TOLERANCE_FRACTION * self.period_s

    def record(self, lateness_s: float) -> None:
        """Record one step's lateness (negative values are clamped to 0)."""
        lateness_s = max(0.0, lateness_s)
        self.lateness_s.add(lateness_s)
        if lateness_s > self.tolerance_s:
            self.misses += 1

    def summary(self) -> dict[str, object]:
        """``{p50, p99, max}`` of the lateness plus the miss count."""
        return {**self.lateness_s.summary(), "deadline_misses": self.misses}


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
