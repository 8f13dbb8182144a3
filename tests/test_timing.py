"""Deadline waiting and lateness statistics."""

import time

from hil.timing import LatenessStats, percentiles, wait_until


def test_wait_until_returns_at_or_after_the_deadline_and_idles_before():
    idled = []
    deadline = time.monotonic() + 0.01
    now = wait_until(deadline, lambda timeout: (idled.append(timeout), time.sleep(timeout)))
    assert deadline <= now < deadline + 0.002
    assert idled and all(t > 0 for t in idled)


def test_lateness_misses_beyond_tolerance():
    stats = LatenessStats(period_s=0.008)
    for lateness in (0.0, 0.0005, 0.0011, -0.001):
        stats.record(lateness)
    assert stats.misses == 1
    assert stats.summary()["max"] == 0.0011
    assert min(stats.lateness_s) == 0.0


def test_percentiles_empty_and_values():
    assert percentiles([]) == {"p50": None, "p99": None, "max": None}
    assert percentiles([1.0, 2.0, 3.0])["p50"] == 2.0
