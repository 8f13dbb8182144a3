"""The verdict of ``hil.core.metrics.run_metrics`` for N runs at once, fed one period at a time.

A batch of 10,000 runs of 100 s cannot keep its trajectories (2 GB per signal); the verdict
needs little of them. Per reference step ``StreamingMetrics`` keeps running figures — first 10 % /
90 % crossings, the peak, the dip before the 10 % crossing, the last sample outside the 2 % band,
the torque's running sum — and a buffer of only the step's last samples (the dwell, the chatter
filter's half window before it, and the last 10 % for the steady-state error). At the end of each
step it computes the ``StepMetrics`` with the same arithmetic as ``step_metrics`` (the same
element-wise formulas, ``numpy.cumsum``'s sequential sums, ``numpy.mean`` over buffered rows, and
``dwell_figures`` itself); the run's RMS error uses numpy's pairwise summation order
(``PairwiseSum``). The result is ``run_verdict``'s ``RunMetrics``, equal to ``run_metrics`` on
the full trajectory bit for bit (``tests/studies/test_batched_metrics.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hil.core.metrics import (
    CHATTER_WINDOW_S,
    DWELL_PEAK_TO_PEAK,
    SETTLING_BAND,
    RunMetrics,
    Segment,
    StepMetrics,
    VerdictBasis,
    dwell_start,
    reference_segments,
    run_verdict,
)

BLOCK_SAMPLES = 32
"""Samples are buffered and taken into the running figures this many at a time (fewer at a step's start, end and
buffer start): one numpy call per figure and block rather than per sample."""
PAIRWISE_BLOCK = 128
"""numpy's pairwise summation sums blocks of at most this many elements with 8 accumulators."""


class PairwiseSum:
    """Sums of N streams of ``length`` values each, in numpy's pairwise order (``np.sum`` of the stream).

    numpy splits ``n > 128`` values at ``n2 = n // 2 - (n // 2) % 8`` recursively; a block of 8..128
    values is summed by 8 interleaved accumulators, combined as ``((r0 + r1) + (r2 + r3)) +
    ((r4 + r5) + (r6 + r7))``, then the remainder one by one; fewer than 8 values one by one from -0.0.
    ``add(values)`` takes the next value of every stream; ``total()`` after the last.
    """

    def __init__(self, streams: int, length: int) -> None:
        self._leaves = self._split(0, length)
        self._leaf_sums = np.zeros((streams, len(self._leaves)))
        self._acc = np.zeros((8, streams))  # accumulator r of every stream in row r
        self._res = np.zeros(streams)
        self._leaf = 0
        self._i = 0
        self.length = length

    @staticmethod
    def _split(start: int, n: int) -> list[tuple[int, int]]:
        if n <= PAIRWISE_BLOCK:
            return [(start, n)]
        n2 = n // 2
        n2 -= n2 % 8
        return PairwiseSum._split(start, n2) + PairwiseSum._split(start + n2, n - n2)

    def add(self, values: np.ndarray) -> None:
        """The next value of each stream."""
        _, m = self._leaves[self._leaf]
        i = self._i
        if m < 8:
            self._res = (np.full_like(values, -0.0) if i == 0 else self._res) + values
        elif i < 8:
            self._acc[i] = values
        elif i < m - m % 8:
            self._acc[i % 8] += values
        else:
            self._res += values
        if m >= 8 and i == m - m % 8 - 1:
            r = self._acc
            self._res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        self._i += 1
        if self._i == m:
            self._end_leaf()

    def _end_leaf(self) -> None:
        self._leaf_sums[:, self._leaf] = self._res
        self._leaf += 1
        self._i = 0

    def add_rows(self, rows: np.ndarray) -> None:
        """The next ``len(rows)`` values of each stream, (rows, N): as many ``add`` calls, with the whole groups of
        8 that fall on a block's 8 accumulators added as one (8, N) operation each."""
        r = 0
        while r < len(rows):
            _, m = self._leaves[self._leaf]
            i, main_end = self._i, m - m % 8
            groups = min(main_end - i, len(rows) - r) // 8 if m >= 8 and i % 8 == 0 else 0
            if groups == 0:
                self.add(rows[r])
                r += 1
                continue
            for group in rows[r:r + 8 * groups].reshape(groups, 8, -1):
                if self._i == 0:
                    np.copyto(self._acc, group)
                else:
                    self._acc += group
                self._i += 8
            r += 8 * groups
            if self._i == main_end:
                acc = self._acc
                self._res = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
            if self._i == m:
                self._end_leaf()

    def total(self) -> np.ndarray:
        """(N,) the sums, once ``length`` values were added."""
        if self._leaf != len(self._leaves):
            raise ValueError(f"PairwiseSum.total: {self._leaf} of {len(self._leaves)} blocks complete")
        return self._combine(0, self.length, iter(range(len(self._leaves))))

    def _combine(self, start: int, n: int, leaf_ids) -> np.ndarray:
        if n <= PAIRWISE_BLOCK:
            return self._leaf_sums[:, next(leaf_ids)]
        n2 = n // 2
        n2 -= n2 % 8
        left = self._combine(start, n2, leaf_ids)
        return left + self._combine(start + n2, n - n2, leaf_ids)


def _dwell_columns(tip_rad: np.ndarray, before: float, step: float,
                   torque_hf_nm: np.ndarray) -> tuple[list, list, list, list]:
    """``dwell_figures``' figures of N dwells at once: tip_rad (N, L) the tip [rad], normalised here as
    ``step_metrics`` does (``(tip - before) / step``); torque_hf_nm (N, L) [N*m], squared in place.

    Per run (lists of N): peak-to-peak [rad], HF torque RMS [N*m], whether every tip sample is finite,
    and the largest |tip - 1| — each the same value as ``dwell_figures`` on the run's normalised row: the
    normalisation and ``x - 1`` are monotonic in each sample (IEEE rounding is), so the extreme normalised
    samples are the normalised extremes and only the row's max and min need normalising; a non-finite sample
    makes the max or the min non-finite; the mean of a contiguous row is summed pairwise as ``np.mean`` of the row.
    """
    high, low = np.max(tip_rad, axis=1), np.min(tip_rad, axis=1)
    if step < 0:
        high, low = low, high
    z_max, z_min = (high - before) / step, (low - before) / step
    p2p = (z_max - z_min) * abs(step)
    hf_rms = np.sqrt(np.mean(np.square(torque_hf_nm, out=torque_hf_nm), axis=1))
    worst = np.maximum(z_max - 1.0, 1.0 - z_min)
    finite = np.isfinite(z_max) & np.isfinite(z_min)
    return p2p.tolist(), hf_rms.tolist(), finite.tolist(), worst.tolist()


def _dwell_verdict(p2p: float, hf_rms: float, finite: bool, worst: float, step: float,
                   basis: VerdictBasis) -> tuple[float, float, bool, str]:
    """``dwell_figures``' (peak-to-peak [rad], HF torque RMS [N*m], settled, reason) from one run's
    ``_dwell_columns`` figures: the same tests in the same order, the same reasons."""
    if not finite or not math.isfinite(hf_rms):
        return p2p, hf_rms, False, "non-finite samples in the dwell"
    if worst > SETTLING_BAND:
        return p2p, hf_rms, False, f"left the 2 % band in the dwell (by up to {worst * 100:.1f} % of the step)"
    if p2p > DWELL_PEAK_TO_PEAK * abs(step):
        return p2p, hf_rms, False, (f"peak-to-peak {p2p:.4g} rad > {DWELL_PEAK_TO_PEAK * 100:g} % of the step "
                                    "in the dwell")
    if hf_rms > basis.chatter_limit_nm:
        return p2p, hf_rms, False, f"torque chatter {hf_rms:.3g} N*m RMS > {basis.chatter_limit_nm:.3g} N*m"
    return p2p, hf_rms, True, "settled"


@dataclass
class _StepPlan:
    """What is fixed about one reference step before it runs: its samples, times, dwell and buffer."""

    segment: Segment
    time_s: np.ndarray
    half: int
    tail_start: int
    dwell_first: dict[float, tuple[int | None, str]]
    buffer_start: int


class StreamingMetrics:
    """``run_metrics`` of N runs sampled at ``time_s`` [s] against ``reference_rad`` [rad] (shared).

    bases: one ``VerdictBasis`` per run. ``add(k, output, torque_nm)`` takes sample k of every run
    (true tip [rad], applied torque [N*m]); ``results()`` after the last sample.
    """

    def __init__(self, time_s: np.ndarray, reference_rad: np.ndarray, bases: Sequence[VerdictBasis]) -> None:
        self.time_s = np.asarray(time_s, dtype=float)
        self.reference_rad = np.asarray(reference_rad, dtype=float)
        if not len(self.time_s) == len(self.reference_rad) >= 2:
            raise ValueError("StreamingMetrics: time_s and reference_rad need equal lengths >= 2")
        segments = reference_segments(self.reference_rad)
        if not segments:
            raise ValueError("StreamingMetrics: the reference has no step")
        self.bases = tuple(bases)
        self.n = len(self.bases)
        self._dwell_bases = {b.dwell_s: b for b in self.bases}  # dwell_start depends on the basis's dwell only
        self._plans = [self._plan(g) for g in segments]
        self._segment_of = np.full(len(self.time_s), -1)
        for i, g in enumerate(segments):
            self._segment_of[g.start:g.end] = i
        self._steps: list[list[StepMetrics]] = [[] for _ in range(self.n)]
        self._squares = PairwiseSum(self.n, len(self.time_s))
        self._peak_torque = np.zeros(self.n)
        self._peak_output = np.zeros(self.n)
        self._flush_after = self._block_ends()
        block = (BLOCK_SAMPLES, self.n)
        self._output_block, self._torque_block = np.empty(block), np.empty(block)
        self._error_block, self._z_block = np.empty(block), np.empty(block)
        self._mask_block = np.empty(block, dtype=bool)
        self._cum_block = np.empty((BLOCK_SAMPLES + 1, self.n))
        self._row_index = np.arange(BLOCK_SAMPLES)
        self._mask = np.empty(self.n, dtype=bool)
        self._block_start = 0
        self._work_arrays: dict[str, np.ndarray] = {}
        self._samples = 0

    def _block_ends(self) -> np.ndarray:
        """(samples,) bool: the samples after which the buffered block is taken in — every ``BLOCK_SAMPLES``, the
        last of a step (and of the samples between steps), the one before a step's buffer starts, the last one."""
        count = len(self.time_s)
        ends = np.zeros(count, dtype=bool)
        ends[-1] = True
        ends[:-1] = self._segment_of[1:] != self._segment_of[:-1]
        for plan in self._plans:
            if plan.buffer_start > 0:
                ends[plan.segment.start + plan.buffer_start - 1] = True
        start = 0
        for k in range(count):
            if ends[k] or k - start + 1 == BLOCK_SAMPLES:
                ends[k], start = True, k + 1
        return ends

    def _plan(self, g: Segment) -> _StepPlan:
        t = self.time_s[g.start:g.end]
        period = float(np.median(np.diff(t))) if len(t) > 1 else CHATTER_WINDOW_S
        half = max(1, int(round(CHATTER_WINDOW_S / period / 2)))
        length = g.end - g.start
        tail_start = int(0.9 * length)
        firsts = {dwell_s: dwell_start(t, basis, g.complete) for dwell_s, basis in self._dwell_bases.items()}
        earliest = min([tail_start] + [first - half for first, _ in firsts.values() if first is not None])
        return _StepPlan(g, t, half, tail_start, firsts, max(0, earliest))

    def _open(self, plan: _StepPlan) -> None:
        """Reset the running figures at the start of a step; buffers batch-last: one row (N,) per buffered sample."""
        n, size = self.n, plan.segment.end - plan.segment.start - plan.buffer_start
        self._reach10 = np.full(n, -1)
        self._reach90 = np.full(n, -1)
        self._zmax = np.full(n, -np.inf)
        self._dip = np.full(n, np.inf)
        self._last_out = np.full(n, -1)
        self._cum = np.zeros(n)
        self._tip_buf = self._work("tip", size, n)
        self._torque_buf = self._work("torque", size, n)
        self._cum_buf = self._work("cum", size + 1, n)

    def _work(self, name: str, rows: int, columns: int) -> np.ndarray:
        """A (rows, columns) work array kept from step to step under ``name`` (grown when a step needs more):
        large fresh arrays would cost their page faults at every step."""
        array = self._work_arrays.get(name)
        if array is None or array.size < rows * columns:
            array = self._work_arrays[name] = np.empty(rows * columns)
        return array[:rows * columns].reshape(rows, columns)

    def add(self, k: int, output: np.ndarray, torque_nm: np.ndarray) -> None:
        """Sample ``k`` (0, 1, 2, ... in order) of every run: ``output`` [rad] and ``torque_nm`` [N*m], shape (N,)
        (copied: the caller may reuse its arrays)."""
        if k != self._samples:
            raise ValueError(f"StreamingMetrics.add: sample {k} given, {self._samples} expected")
        self._samples += 1
        row = k - self._block_start
        np.copyto(self._output_block[row], output)
        np.copyto(self._torque_block[row], torque_nm)
        if self._flush_after[k]:
            self._flush(k + 1)

    def _flush(self, end: int) -> None:
        """The buffered samples ``_block_start`` .. ``end - 1`` (one step, or none, and one side of its buffer
        start) into the running figures, as ``end - _block_start`` samples fed one by one would leave them."""
        start, rows = self._block_start, end - self._block_start
        output, torque = self._output_block[:rows], self._torque_block[:rows]
        error = np.subtract(self.reference_rad[start:end, None], output, out=self._error_block[:rows])
        self._squares.add_rows(np.multiply(error, error, out=error))
        # the running peaks propagate NaN and inf: they tell at the end whether every sample was finite
        np.maximum(self._peak_output, np.abs(output, out=self._error_block[:rows]).max(axis=0), out=self._peak_output)
        np.maximum(self._peak_torque, np.abs(torque, out=self._error_block[:rows]).max(axis=0), out=self._peak_torque)
        s = int(self._segment_of[start])
        if s >= 0:
            self._add_to_step(self._plans[s], start - self._plans[s].segment.start, output, torque)
        self._block_start = end

    def _add_to_step(self, plan: _StepPlan, j0: int, output: np.ndarray, torque_nm: np.ndarray) -> None:
        """Samples ``j0`` .. ``j0 + rows - 1`` of a step ((rows, N) each) into its running figures and buffers; the
        step's metrics after its last sample."""
        g = plan.segment
        rows = len(output)
        if j0 == 0:
            self._open(plan)
        z = np.subtract(output, g.before, out=self._z_block[:rows])
        z /= g.after - g.before
        self._first_crossing(z, j0, 0.1, self._reach10, self._dip)  # the dip window ends with it, that sample included
        self._first_crossing(z, j0, 0.9, self._reach90, None)
        np.maximum(self._zmax, z.max(axis=0), out=self._zmax)
        distance = np.subtract(z, 1.0, out=self._error_block[:rows])
        np.abs(distance, out=distance)
        outside = np.greater(distance, SETTLING_BAND, out=self._mask_block[:rows])
        last = rows - 1 - outside[::-1].argmax(axis=0)
        np.putmask(self._last_out, outside.any(axis=0), last + j0)
        b = j0 - plan.buffer_start
        if b >= 0:
            self._tip_buf[b:b + rows] = output
            self._torque_buf[b:b + rows] = torque_nm
            cum = self._cum_buf[b:b + rows + 1]  # row r: the running sum before sample r, summed one by one
        else:
            cum = self._cum_block[:rows + 1]
        cum[0] = self._cum
        cum[1:] = torque_nm
        np.add.accumulate(cum, axis=0, out=cum)
        np.copyto(self._cum, cum[rows])
        if j0 + rows == g.end - g.start:
            self._close(plan)

    def _first_crossing(self, z: np.ndarray, j0: int, level: float, reach: np.ndarray, dip: np.ndarray | None) -> None:
        """``reach`` (N,): the first sample index where ``z`` (rows, N) >= ``level`` (rows ``j0``, ...), for the runs
        without one yet (-1); ``dip``: the least ``z`` of those runs up to their crossing, that sample included."""
        open_runs = np.less(reach, 0, out=self._mask)
        if not open_runs.any():
            return
        crossed = np.greater_equal(z, level, out=self._mask_block[:len(z)])
        hit, first = crossed.any(axis=0), crossed.argmax(axis=0)
        if dip is not None:
            last_row = np.where(hit, first, len(z) - 1)
            window = np.where(self._row_index[:len(z), None] <= last_row, z, np.inf)
            np.putmask(dip, open_runs, np.minimum(dip, window.min(axis=0)))
        np.putmask(reach, open_runs & hit, first + j0)

    def _close(self, plan: _StepPlan) -> None:
        """The ``StepMetrics`` of every run for the step that just ended."""
        g, t, b0 = plan.segment, plan.time_s, plan.buffer_start
        step = g.after - g.before
        length = g.end - g.start
        tip = self._work("tip_rows", *self._tip_buf.shape[::-1])
        np.copyto(tip, self._tip_buf.T)  # (N, buffered): each run's samples contiguous, as step_metrics sees them
        steady = np.mean(tip[:, plan.tail_start - b0:], axis=1)
        dwells = {first: _dwell_columns(tip[:, first - b0:], g.before, step, self._high_pass(plan, first))
                  for first, _ in plan.dwell_first.values() if first is not None}
        t0, t_list = float(t[0]), t.tolist()
        columns = zip(self._reach10.tolist(), self._reach90.tolist(), self._last_out.tolist(), self._zmax.tolist(),
                      self._dip.tolist(), steady.tolist(), self.bases)
        for m, (r10, r90, last, zmax, dip, steady_m, basis) in enumerate(columns):
            first, reason = plan.dwell_first[basis.dwell_s]
            if first is None:
                p2p, hf_rms, settled = None, None, False
            else:
                p2p, hf_rms, settled, reason = _dwell_verdict(*(column[m] for column in dwells[first]), step, basis)
            if last < 0:
                settling: float | None = 0.0
            elif last == length - 1:
                settling = None
            else:
                settling = t_list[last + 1] - t0
            self._steps[m].append(StepMetrics(
                start_s=t0,
                end_s=t_list[-1],
                step_rad=float(step),
                rise_time_s=None if r10 < 0 or r90 < 0 else t_list[r90] - t_list[r10],
                overshoot_pct=max(0.0, zmax - 1.0) * 100.0,
                undershoot_pct=max(0.0, -dip) * 100.0,
                settling_time_s=settling,
                steady_state_error_rad=g.after - steady_m,
                dwell_peak_to_peak_rad=p2p,
                dwell_torque_hf_rms_nm=hf_rms,
                complete=g.complete,
                settled=settled,
                reason=reason,
            ))

    def _high_pass(self, plan: _StepPlan, first: int) -> np.ndarray:
        """(N, dwell) ``torque_high_pass`` of every run's step over the dwell starting at sample ``first``
        (a work array: the caller may overwrite it)."""
        length = plan.segment.end - plan.segment.start
        index = np.arange(first, length)
        low = np.maximum(index - plan.half, 0)
        high = np.minimum(index + plan.half + 1, length)
        b0 = plan.buffer_start
        cum = self._cum_buf
        window = np.take(cum, high - b0, axis=0, out=self._work("window", len(index), self.n))
        window -= np.take(cum, low - b0, axis=0, out=self._work("window_low", len(index), self.n))
        window /= (high - low)[:, None]
        np.subtract(self._torque_buf[first - b0:], window, out=window)
        rows = self._work("high_pass", self.n, len(index))
        np.copyto(rows, window.T)
        return rows

    def results(self) -> list[RunMetrics]:
        """Each run's ``RunMetrics`` (as ``run_metrics`` on its full trajectory), once every sample is in."""
        if self._samples != len(self.time_s):
            raise ValueError(f"StreamingMetrics.results: {self._samples} of {len(self.time_s)} samples given")
        rms = np.sqrt(self._squares.total() / len(self.time_s))
        finite = np.isfinite(self._peak_output) & np.isfinite(self._peak_torque)
        peak_output = np.where(finite, self._peak_output, np.nan)
        return [run_verdict(tuple(self._steps[m]), float(rms[m]), float(self._peak_torque[m]), float(peak_output[m]),
                            bool(finite[m]), self.bases[m]) for m in range(self.n)]
