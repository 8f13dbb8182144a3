"""A tiny text progress bar on stderr for long closed-loop runs (``ClosedLoop.run``'s ``on_step``).

The bar appears only once a run has taken ``delay_s`` of wall time (short runs stay silent) and
only when the stream is a terminal, unless ``force`` is set. It redraws at most every
``REDRAW_INTERVAL_S`` and ends its line when the run completes.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 30
REDRAW_INTERVAL_S = 0.2
DEFAULT_DELAY_S = 2.0


class ProgressBar:
    """``on_step(k, total)`` callable drawing ``label [####----]  42%  k/total`` on ``stream``."""

    def __init__(self, label: str = "sim", stream: TextIO | None = None, delay_s: float = DEFAULT_DELAY_S,
                 force: bool = False) -> None:
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.delay_s = delay_s
        self.enabled = force or _is_tty(self.stream)
        self._start_s = time.monotonic()
        self._last_draw_s = float("-inf")
        self.drawn = False

    def __call__(self, k: int, total: int) -> None:
        """Report that ``k`` of ``total`` periods are done."""
        if not self.enabled:
            return
        now = time.monotonic()
        done = k >= total
        if now - self._start_s < self.delay_s or (now - self._last_draw_s < REDRAW_INTERVAL_S and not done):
            return
        self._last_draw_s = now
        self.stream.write("\r" + render(self.label, k, total))
        if done:
            self.stream.write("\n")
        self.stream.flush()
        self.drawn = True


def render(label: str, k: int, total: int) -> str:
    """One bar line (no carriage return or newline) for ``k`` of ``total`` done."""
    fraction = min(max(k / total, 0.0), 1.0) if total > 0 else 1.0
    filled = int(fraction * BAR_WIDTH)
    return f"{label} [{'#' * filled}{'-' * (BAR_WIDTH - filled)}] {fraction * 100:3.0f}%  {k}/{total}"


def _is_tty(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())
