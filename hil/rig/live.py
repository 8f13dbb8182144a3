"""What the tap can tell while a run goes on: plant time, frames, and the plant's live lateness.

The plant sends one ``PlantTruthAngles`` frame per sample (sample counter in its first two bytes)
at the start of the sample, so the frames' receive times show the plant's schedule from outside:
``offset_k = t_k - k * period_s`` is constant for a plant on time; ``offset_k - min(offset)`` is
the sample's lateness against the best-kept deadline seen so far (an estimate: the receive path
adds its own delay). ``LiveStatus.line()`` is the progress line of ``flexlink hil run``.
"""

from __future__ import annotations

import can

PROGRESS_INTERVAL_S = 0.5
SAMPLE_COUNTER_MODULO = 1 << 16


class LiveStatus:
    """Counters the tap updates per frame (``on_frame``) and reads as one line (``line``)."""

    def __init__(self, duration_s: float, period_s: float, truth_id: int) -> None:
        self.duration_s = duration_s
        self.period_s = period_s
        self.truth_id = truth_id
        self.frames = 0
        self.samples = 0
        self._last_counter: int | None = None
        self._min_offset_s: float | None = None
        self.window_late_s = 0.0
        self.max_late_s = 0.0

    def on_frame(self, frame: can.Message) -> None:
        """Count ``frame``; a truth frame advances the plant time and the lateness estimate."""
        self.frames += 1
        if frame.arbitration_id != self.truth_id or len(frame.data) < 2:
            return
        counter = int.from_bytes(frame.data[:2], "little")
        if self._last_counter is not None:
            self.samples += (counter - self._last_counter) % SAMPLE_COUNTER_MODULO
        self._last_counter = counter
        offset_s = frame.timestamp - self.samples * self.period_s
        if self._min_offset_s is None or offset_s < self._min_offset_s:
            self._min_offset_s = offset_s
        late_s = offset_s - self._min_offset_s
        self.window_late_s = max(self.window_late_s, late_s)
        self.max_late_s = max(self.max_late_s, late_s)

    @property
    def plant_time_s(self) -> float:
        """Plant time [s] reached (samples since the first truth frame times the period)."""
        return self.samples * self.period_s

    def line(self) -> str:
        """``hil run  12.3/60 s (47.7 s left)  frames 12345  late 0.4 ms (max 2.1 ms)``; resets the window."""
        left_s = max(0.0, self.duration_s - self.plant_time_s)
        text = (f"hil run {self.plant_time_s:7.1f}/{self.duration_s:g} s ({left_s:.1f} s left)  frames {self.frames}  "
                f"late {self.window_late_s * 1e3:.1f} ms (max {self.max_late_s * 1e3:.1f} ms)")
        self.window_late_s = 0.0
        return text
