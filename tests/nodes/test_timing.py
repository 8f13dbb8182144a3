"""Deadline waiting and lateness statistics."""

import math
import time

import numpy as np
import pytest

from hil.nodes.timing import Distribution, LatenessStats, percentiles, wait_until


class FakeClock:
    """A clock that moves only when idle blocks (by its timeout) or polls (by ``poll_s``)."""

    def __init__(self, poll_s=0.0001):
        self.now, self.poll_s, self.calls = 0.0, poll_s, []

    def __call__(self):
        return self.now

    def idle(self, timeout_s):
        self.calls.append((self.now, timeout_s))
        self.now += timeout_s if timeout_s > 0 else self.poll_s


def test_wait_until_blocks_up_to_the_spin_margin_then_polls_until_the_deadline():
    clock = FakeClock()
    now = wait_until(0.01, clock.idle, spin_margin_s=0.003, clock=clock)
    assert 0.01 <= now < 0.01 + clock.poll_s
    (first_at, first_timeout), *polls = clock.calls
    assert (first_at, first_timeout) == (0.0, 0.007)
    assert polls and all(timeout == 0.0 for _, timeout in polls)
    assert all(0.007 - 1e-12 <= at < 0.01 for at, _ in polls)  # frames are received while spinning


def test_wait_until_on_the_real_clock_returns_at_or_after_the_deadline():
    deadline = time.monotonic() + 0.01
    now = wait_until(deadline, lambda timeout: time.sleep(timeout))
    assert now >= deadline


def test_lateness_misses_beyond_tolerance():
    stats = LatenessStats(period_s=0.008)
    for lateness in (0.0, 0.0005, 0.0011, -0.001):
        stats.record(lateness)
    assert stats.misses == 1
    assert stats.summary()["max"] == 0.0011
    assert stats.lateness_s.percentile(0) == 0.0 and stats.lateness_s.count == 4  # the negative one clamped


def test_percentiles_empty_and_values():
    assert percentiles([]) == {"p50": None, "p99": None, "max": None}
    assert percentiles([1.0, 2.0, 3.0])["p50"] == 2.0


def _nearest_rank(values, q):
    ordered = sorted(values)
    return ordered[max(1, math.ceil(q / 100 * len(ordered))) - 1]


@pytest.mark.parametrize("seed", [0, 1])
def test_the_streamed_distribution_matches_exact_nearest_rank_percentiles(seed):
    """Log-normal durations from 10 µs to seconds, plus zeros: every percentile within the 0.05 % bin half-width."""
    rng = np.random.default_rng(seed)
    values = list(np.exp(rng.normal(math.log(1e-3), 2.0, 20_000))) + [0.0] * 50
    dist = Distribution()
    for value in values:
        dist.add(value)
    for q in (0, 1, 50, 90, 99, 99.9, 100):
        exact = _nearest_rank(values, q)
        assert dist.percentile(q) == pytest.approx(exact, rel=5.1e-4, abs=1e-12), q
    assert dist.summary() == {"p50": dist.percentile(50), "p99": dist.percentile(99), "max": max(values)}
    assert Distribution().summary() == percentiles([])


def test_the_distribution_keeps_constant_memory():
    dist = Distribution()
    size = dist.counts.nbytes
    for k in range(100_000):
        dist.add(1e-4 * (1 + k % 1000))
    assert dist.counts.nbytes == size < 200_000 and dist.count == 100_000
